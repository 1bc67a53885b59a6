"""The data-quality policy of IMU streams (``[imu.data_quality]``, :mod:`hybridnav.runner.quality`).

Every run here reads a user's files written in ``tmp_path``: the simulated logs of the short
scenario (``hybridnav sim``), one IMU CSV edited line by line.  Independent references: the run
of the same log with the bad line deleted by hand (bit-for-bit the same solution), the line
numbers of the edits, the pipeline's own counts of what reached the filters, and the same rows
fed to the policy in blocks of other sizes.
"""

import json
import shutil
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from conftest import shared_path
from typer.testing import CliRunner

from hybridnav.cli import app
from hybridnav.core.stream import IM_ACC, IM_GYRO, IM_SIZE, IM_STALE, IM_T
from hybridnav.io.csv_formats import read_solution_csv
from hybridnav.io.json_formats import load_schema
from hybridnav.runner import RunError, run_scenario, simulate_scenario
from hybridnav.runner.quality import StreamQuality, first_time_s
from hybridnav.scenario import DataQuality, ScenarioError, load_scenario

DATA = Path(__file__).resolve().parent / "data"
SHORT = DATA / "scenario_short_run.toml"
N_ROWS = 2364  # 47.26 s at 50 Hz


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("dq_sim")
    simulate_scenario(load_scenario(SHORT), out)
    return out


def _scenario(folder, imus=(("mti", 4.0),), extra=""):
    """A log scenario over ``folder``: one ``[[imu]]`` per ``(name, convergence_s)`` on imu_<name>.csv."""
    text = '[run]\nname = "dq"\n'
    for name, convergence_s in imus:
        text += ('[[imu]]\nname = "%s"\nfile = "imu_%s.csv"\neuler_convention = "nwu"\n%s'
                 '  [imu.filter]\n  models = ["corrected"]\n  convergence_s = %g\n  levelling_s = 3.0\n'
                 % (name, name, extra, convergence_s))
    text += ('[gnss]\nsource = "file"\nfile = "gnss.nmea"\ngnss_delay_s = 0.5\n'
             '[evaluation]\ncheckpoints_s = [4.0]\nreference = "reference.csv"\n')
    path = Path(folder) / "logs.toml"
    path.write_text(text)
    return path


def _logs(sim_dir, folder, edit=None, extra=""):
    """The simulated logs copied into ``folder`` (mti only), ``edit(lines)`` applied to imu_mti.csv's lines."""
    folder = Path(folder)
    folder.mkdir(parents=True)
    for name in ("imu_mti.csv", "gnss.nmea", "reference.csv"):
        shutil.copy(sim_dir / name, folder / name)
    if edit is not None:
        lines = (folder / "imu_mti.csv").read_text().splitlines()
        edit(lines)
        (folder / "imu_mti.csv").write_text("\n".join(lines) + "\n")
    return _scenario(folder, extra=extra)


def _set(lines, line_no, column, value):
    header = lines[0].split(",")
    fields = lines[line_no - 1].split(",")
    fields[header.index(column)] = value
    lines[line_no - 1] = ",".join(fields)


def _time(lines, line_no):
    return float(lines[line_no - 1].split(",")[0])


def _cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


# ------------------------------------------------------------------------------ time


def test_a_timestamp_far_in_the_future_costs_one_sample_and_the_run_covers_the_log(sim_dir, tmp_path):
    """One line stamped 1e5 s ahead: dropped alone (not taken as the new clock); the solution is the
    one of the same log with that line deleted, bit for bit, and runs to the log's end."""
    bad_line = 1000

    def future(lines):
        _set(lines, bad_line, "t_s", "%.6f" % (_time(lines, bad_line) + 1e5))

    def deleted(lines):
        del lines[bad_line - 1]

    path = _logs(sim_dir, tmp_path / "future", future)
    result = run_scenario(load_scenario(path), tmp_path / "run")
    dq = result.stats["data_quality"]["mti"]
    assert dq["rules"]["time_outlier"] == {"action": "drop", "count": 1, "first_lines": [bad_line]}
    assert dq["rows_in"] == N_ROWS and dq["rows_used"] == N_ROWS - 1
    assert all(r["count"] == 0 for name, r in dq["rules"].items() if name != "time_outlier")
    assert dq["gaps"] == [] and result.warnings == []  # 1 in 2,364 is below warn_fraction
    counts = result.stats["pipeline"]["mti"]["imu"]["mti"]
    assert counts["rejected_time_backwards"] == 0 and counts["pushed"] == N_ROWS - 1

    run_scenario(load_scenario(_logs(sim_dir, tmp_path / "deleted", deleted)), tmp_path / "ref")
    got = read_solution_csv(tmp_path / "run" / "solution_mti-corrected.csv")
    want = read_solution_csv(tmp_path / "ref" / "solution_mti-corrected.csv")
    assert np.array_equal(got["t_s"], want["t_s"]) and np.array_equal(got["lat_deg"], want["lat_deg"])
    log_t = np.loadtxt(sim_dir / "imu_mti.csv", delimiter=",", skiprows=1, usecols=0)
    assert got["t_s"][-1] == pytest.approx(log_t[-1], abs=1e-6)

    run = _cli("run", path, "--out", tmp_path / "cli")
    assert run.exit_code == 0, run.output
    assert "time_outlier: 1 sample(s), action drop (first lines %d)" % bad_line in run.stderr


def test_a_first_line_stamped_zero_is_dropped_and_the_run_starts_at_the_log_s_clock(sim_dir, tmp_path):
    def zero(lines):
        _set(lines, 2, "t_s", "0.000000")

    path = _logs(sim_dir, tmp_path / "zero", zero)
    result = run_scenario(load_scenario(path), tmp_path / "run")
    log_t = np.loadtxt(sim_dir / "imu_mti.csv", delimiter=",", skiprows=1, usecols=0)
    assert result.t0_s == log_t[1]  # not 0, not the dropped line's true time
    assert result.stats["data_quality"]["mti"]["rules"]["time_outlier"]["first_lines"] == [2]
    assert result.stats["data_quality"]["mti"]["gaps"] == [] and result.warnings == []


def test_a_ten_second_gap_is_bridged_flagged_with_its_line_and_exits_3(sim_dir, tmp_path):
    first, last = 1001, 1500  # 500 rows, 10 s at 50 Hz

    def hole(lines):
        del lines[first - 1:last]

    path = _logs(sim_dir, tmp_path / "gap", hole)
    lines = (tmp_path / "gap" / "imu_mti.csv").read_text().splitlines()
    t_before, t_after = _time(lines, first - 1), _time(lines, first)
    run = _cli("run", path, "--out", tmp_path / "run")
    assert run.exit_code == 3, run.output
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    jsonschema.validate(info, load_schema("run"))
    dq = info["stats"]["data_quality"]["mti"]
    assert dq["rules"]["gap"] == {"action": "bridge", "count": 1, "first_lines": [first]}
    assert dq["gaps"] == [{"start_s": t_before, "end_s": t_after, "duration_s": pytest.approx(10.02, abs=1e-6),
                           "line": first, "action": "bridge"}]
    assert dq["rows_used"] == dq["rows_in"] == N_ROWS - 500
    assert len(info["warnings"]) == 1 and "1 gap(s)" in info["warnings"][0] and "line %d" % first in info["warnings"][0]
    assert "warning: imu mti: 1 gap(s) longer than 10 sample periods" in run.stderr
    assert "gap: 1 sample(s), action bridge (first lines %d)" % first in run.stderr
    solution = read_solution_csv(tmp_path / "run" / "solution_mti-corrected.csv")
    assert solution["t_s"][-1] == pytest.approx(_time(lines, len(lines)), abs=1e-6)  # bridged: the run went on

    stop = _cli("run", path, "--out", tmp_path / "stop", "--set", "imu.data_quality.gap_action=stop")
    assert stop.exit_code == 2
    message = " ".join(stop.stderr.split())
    assert "imu_mti.csv:%d" % first in message and "imu[0].data_quality.gap_action = 'stop'" in message


def test_backward_time_out_of_range_and_stale_samples_are_counted_with_their_rule(sim_dir, tmp_path):
    def edit(lines):
        _set(lines, 800, "t_s", "%.6f" % (_time(lines, 800) - 0.5))  # back in time
        _set(lines, 900, "acc_x_mps2", "500.0")  # 51 g: beyond the default 160 m/s^2
        _set(lines, 1000, "gyro_z_radps", "50.0")  # 2865 deg/s: beyond 2000 deg/s
        six = lines[1100 - 1].split(",")[1:7]
        for line_no in (1101, 1102, 1103):  # the sensor repeats line 1100's reading
            fields = lines[line_no - 1].split(",")
            fields[1:7] = six
            lines[line_no - 1] = ",".join(fields)

    path = _logs(sim_dir, tmp_path / "logs", edit)
    result = run_scenario(load_scenario(path), tmp_path / "run")
    rules = result.stats["data_quality"]["mti"]["rules"]
    assert rules["time_backward"] == {"action": "drop", "count": 1, "first_lines": [800]}
    assert rules["out_of_range"] == {"action": "drop", "count": 2, "first_lines": [900, 1000]}
    assert rules["stale"] == {"action": "flag", "count": 3, "first_lines": [1101, 1102, 1103]}
    counts = result.stats["pipeline"]["mti"]["imu"]["mti"]
    assert counts["pushed"] == N_ROWS - 3 and counts["stale_skipped"] == 3  # flagged: kept, not measurements
    assert result.warnings and "3 of 2364 samples dropped" in result.warnings[0]

    dropped = run_scenario(load_scenario(_logs(sim_dir, tmp_path / "drop", edit, 'data_quality = { stale_action = '
                                               '"drop", warn_fraction = 0.01 }\n')), tmp_path / "run_drop")
    dq = dropped.stats["data_quality"]["mti"]
    assert dq["rules"]["stale"]["action"] == "drop" and dq["rows_used"] == N_ROWS - 6
    assert dropped.stats["pipeline"]["mti"]["imu"]["mti"]["stale_skipped"] == 0 and dropped.warnings == []

    scenario = load_scenario(_logs(sim_dir, tmp_path / "stop", edit, 'data_quality = { out_of_range_action = '
                                   '"stop" }\n'))
    with pytest.raises(RunError) as info:
        run_scenario(scenario, tmp_path / "run_stop")
    assert "imu_mti.csv:900: specific force up to 500 m/s^2 (range 160)" in str(info.value)
    assert "imu[0].data_quality.out_of_range_action = 'stop'" in str(info.value)


def test_a_nan_in_an_ahrs_or_accel_column_names_its_line_on_the_terminal(sim_dir, tmp_path):
    def edit(lines):
        _set(lines, 600, "acc_y_mps2", "nan")
        _set(lines, 700, "yaw_rad", "")  # an empty field is a missing value: NaN

    run = _cli("run", _logs(sim_dir, tmp_path / "logs", edit), "--out", tmp_path / "run")
    assert run.exit_code == 0, run.output  # 2 of 2,364: below warn_fraction
    assert "nonfinite: 2 sample(s), action drop (first lines 600, 700)" in run.stderr
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["stats"]["data_quality"]["mti"]["rules"]["nonfinite"]["first_lines"] == [600, 700]
    assert info["stats"]["pipeline"]["mti"]["imu"]["mti"]["rejected_nonfinite"] == 0
    assert info["warnings"] == []


def _imu_bag(path, columns, stamps_ns):
    """A ROS 1 bag of ``/imu`` (sensor_msgs/Imu) from generic IMU CSV columns (FRD as FLU ``(x, -y, -z)``,
    REP-103; identity orientation), the header stamps ``stamps_ns``, log times 10 ms apart in order."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    types = store.types

    def vec(x, y, z):
        return types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))

    zeros9 = np.zeros(9)
    log_ns = int(stamps_ns[0])
    with Writer(path) as writer:
        conn = writer.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=store)
        for k, t_ns in enumerate(stamps_ns):
            sec, nsec = divmod(int(t_ns), 1_000_000_000)
            header = types["std_msgs/msg/Header"](seq=k, stamp=types["builtin_interfaces/msg/Time"](
                sec=sec, nanosec=nsec), frame_id="imu_link")
            msg = types["sensor_msgs/msg/Imu"](
                header=header, orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=zeros9, angular_velocity_covariance=zeros9,
                linear_acceleration_covariance=zeros9,
                angular_velocity=vec(columns["gyro_x_radps"][k], -columns["gyro_y_radps"][k],
                                     -columns["gyro_z_radps"][k]),
                linear_acceleration=vec(columns["acc_x_mps2"][k], -columns["acc_y_mps2"][k],
                                        -columns["acc_z_mps2"][k]))
            writer.write(conn, log_ns + 10_000_000 * k, store.serialize_ros1(msg, "sensor_msgs/msg/Imu"))
    return path


def test_a_ros_bag_message_stamped_in_the_future_costs_one_sample(sim_dir, tmp_path):
    """The bag's reader no longer applies its own time rule in a run: the policy drops the one
    message stamped 1e5 s ahead (named by its index in the topic) and the strapdown filter runs to
    the end of the topic."""
    from hybridnav.io.csv_formats import read_imu_csv

    columns = read_imu_csv(sim_dir / "imu_mti.csv").columns
    stamps_ns = [int(round(t * 1e6)) * 1000 for t in columns["t_s"]]
    stamps_ns[1000] += 100_000 * 10 ** 9
    folder = tmp_path / "logs"
    _logs(sim_dir, folder)
    _imu_bag(folder / "imu.bag", columns, stamps_ns)
    path = folder / "bag.toml"
    path.write_text('[run]\nname = "bag"\n[[imu]]\nname = "mti"\nformat = "rosbag"\nfile = "imu.bag"\n'
                    'topic = "/imu"\nrate_hz = 50.0\n  [imu.filter]\n  models = ["ins15"]\n'
                    '[gnss]\nsource = "file"\nfile = "gnss.nmea"\ngnss_delay_s = 0.5\n'
                    '[evaluation]\ncheckpoints_s = [4.0]\nreference = "reference.csv"\n')
    result = run_scenario(load_scenario(path), tmp_path / "run")
    dq = result.stats["data_quality"]["mti"]
    assert dq["rules"]["time_outlier"] == {"action": "drop", "count": 1, "first_samples": [1000]}
    assert dq["rows_in"] == N_ROWS and dq["rows_used"] == N_ROWS - 1 and result.warnings == []
    assert result.stats["rosbag_imu"]["mti"]["kept"] == N_ROWS
    solution = read_solution_csv(tmp_path / "run" / "solution_mti-ins15.csv")
    assert solution["t_s"][-1] == pytest.approx(columns["t_s"][-1], abs=1e-6)


# ------------------------------------------------------------------------------ never initialised


def _first_fixes(sim_dir, folder, n_seconds):
    """Keep only the first ``n_seconds`` fixes (RMC + GGA pairs) of the simulated NMEA log."""
    lines = (sim_dir / "gnss.nmea").read_text().splitlines()
    (Path(folder) / "gnss.nmea").write_text("\n".join(lines[:2 * n_seconds]) + "\n")


def test_a_run_whose_filters_never_initialise_exits_2_naming_why(sim_dir, tmp_path):
    """Fixes only in the first 3 s, a 4 s convergence wait: no filter can start."""
    path = _logs(sim_dir, tmp_path / "logs")
    _first_fixes(sim_dir, tmp_path / "logs", 3)
    run = _cli("run", path, "--out", tmp_path / "run")
    assert run.exit_code == 2
    message = " ".join(run.stderr.split())
    assert "no filter of the run was ever initialised" in message
    assert "mti-corrected: never initialised: no usable GNSS fix after the 4 s convergence wait" in message
    assert "the usable fixes run from +0.500 to +2.500 s" in message  # stamped 1-3 s, measured 0.5 s earlier
    assert "the IMU samples run from +0.000 to +47.260 s" in message


def _nmea(body):
    return "$%s*%02X" % (body, _xor(body))


def _xor(body):
    out = 0
    for c in body.encode("ascii"):
        out ^= c
    return out


def test_a_run_without_any_usable_fix_exits_2_naming_why(sim_dir, tmp_path):
    """Every fix of the log without a position fix (GGA quality 0, RMC status V)."""
    path = _logs(sim_dir, tmp_path / "logs")
    out = []
    for line in (sim_dir / "gnss.nmea").read_text().splitlines():
        fields = line[1:line.index("*")].split(",")
        if fields[0].endswith("GGA"):
            fields[6] = "0"
        elif fields[0].endswith("RMC"):
            fields[2] = "V"
        out.append(_nmea(",".join(fields)))
    (tmp_path / "logs" / "gnss.nmea").write_text("\n".join(out) + "\n")
    run = _cli("run", path, "--out", tmp_path / "run")
    assert run.exit_code == 2, run.output
    message = " ".join(run.stderr.split())
    assert "mti-corrected: never initialised: no usable GNSS fix among the 47 in the log (not used: invalid 47)" \
        in message, message


def test_a_filter_that_never_initialises_beside_one_that_does_is_a_warning(sim_dir, tmp_path):
    folder = tmp_path / "logs"
    _logs(sim_dir, folder)
    shutil.copy(sim_dir / "imu_inemo.csv", folder / "imu_inemo.csv")
    _first_fixes(sim_dir, folder, 3)
    path = _scenario(folder, imus=(("mti", 4.0), ("inemo", 0.0)))
    run = _cli("run", path, "--out", tmp_path / "run")
    assert run.exit_code == 3, run.output
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["solutions"] == ["inemo-corrected"]
    assert len(info["warnings"]) == 1 and info["warnings"][0].startswith(
        "mti-corrected: never initialised: no usable GNSS fix after the 4 s convergence wait")


# ------------------------------------------------------------------------------ the scenario keys


@pytest.mark.parametrize("table, key", [
    ('{ gap_action = "drop" }', "imu[0].data_quality.gap_action"),
    ("{ max_gap_periods = 0.5 }", "imu[0].data_quality.max_gap_periods"),
    ("{ warn_fraction = 2.0 }", "imu[0].data_quality.warn_fraction"),
    ('{ stale_action = "bridge" }', "imu[0].data_quality.stale_action"),
    ("{ gap_periods = 3 }", "imu[0].data_quality.gap_periods"),
])
def test_bad_data_quality_keys_are_refused_naming_the_key(tmp_path, table, key):
    path = _scenario(tmp_path, extra="data_quality = %s\n" % table)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert key in str(info.value)


# ------------------------------------------------------------------------------ the stream filter


def _rows(t_s):
    rng = np.random.default_rng(1)
    rows = np.full((len(t_s), IM_SIZE), np.nan)
    rows[:, IM_T] = t_s
    rows[:, IM_ACC:IM_ACC + 3] = rng.normal(0.0, 1.0, (len(t_s), 3)) + (0.0, 0.0, -9.8)
    rows[:, IM_GYRO:IM_GYRO + 3] = rng.normal(0.0, 0.01, (len(t_s), 3))
    rows[:, IM_STALE] = 0.0
    return rows


def _filtered(rows, block):
    quality = StreamQuality(DataQuality(), 0.01, "test.csv", "imu[0].data_quality", False, True)
    lines = np.arange(2, len(rows) + 2)
    blocks = ((rows[a:a + block], lines[a:a + block], ()) for a in range(0, len(rows), block))
    out = list(quality.filter(blocks))
    return (np.concatenate(out) if out else np.empty((0, IM_SIZE))), quality.summary()


def test_block_boundaries_change_nothing_and_an_outlier_at_the_start_is_dropped():
    t = 100.0 + 0.01 * np.arange(3000)
    t[0] += 1e5  # the first sample is the outlier
    t[1499] += 1e5  # one at a block boundary for blocks of 500 and 1500
    t[2000:] += 5.0  # a real 5 s gap
    t[2500] -= 3.0  # back in time
    rows = _rows(t)
    rows[2700, IM_ACC:IM_GYRO + 3] = rows[2699, IM_ACC:IM_GYRO + 3]  # a stale sample
    whole, summary = _filtered(rows, len(rows))
    assert summary["rules"]["time_outlier"]["first_lines"] == [2, 1501]
    assert summary["rules"]["time_backward"]["first_lines"] == [2502]
    assert summary["rules"]["stale"]["first_lines"] == [2702]
    assert [(g["line"], round(g["duration_s"], 6)) for g in summary["gaps"]] == [(2002, 5.01)]
    assert summary["rows_used"] == 3000 - 3 and np.all(np.diff(whole[:, IM_T]) > 0)
    assert whole[:, IM_STALE].sum() == 1.0
    for block in (1, 7, 500, 1500):
        rows_b, summary_b = _filtered(rows, block)
        assert np.array_equal(rows_b, whole, equal_nan=True) and summary_b == summary


@pytest.mark.parametrize("first_t_s", [0.0, 100.0 + 1e5])
def test_a_first_sample_stamped_in_the_past_or_the_future_is_the_outlier_not_the_clock(first_t_s):
    t = 100.0 + 0.01 * np.arange(1000)
    t[0] = first_t_s
    rows, summary = _filtered(_rows(t), 300)
    assert summary["rules"]["time_outlier"]["first_lines"] == [2] and summary["gaps"] == []
    assert np.array_equal(rows[:, IM_T], t[1:])
    assert first_time_s(t, 8, 0.1) == t[1]
    assert first_time_s(t[1:], 8, 0.1) == t[1]  # a clean log starts at its first sample


def _drive_copy(folder, edit):
    """The real drive's logs (raw IMU CSV + TIMETAG, RTKLIB .pos) copied into ``folder``, the IMU CSV's
    lines edited by ``edit``; the bundled car-drive-15s scenario reads them with --data-dir."""
    drive = shared_path("gnss_imu", "drive_0708")
    folder.mkdir()
    for name in ("imu_1934.csv.tag", "gnss_1934_sf.pos"):
        shutil.copy(drive / name, folder / name)
    lines = (drive / "imu_1934.csv").read_text().splitlines()
    edit(lines)
    (folder / "imu_1934.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_a_raw_log_counter_glitch_costs_one_row_of_the_real_drive(tmp_path):
    """One counter of the drive's raw IMU CSV 1e8 ms (28 h) ahead: before, every later row was a
    non-increasing counter (or the log was refused); now the one row is dropped and the solution is
    the one of the log with that line deleted, bit for bit."""
    bad_line = 30_000  # mid-drive, no stale row beside it

    def glitch(lines):
        fields = lines[bad_line - 1].split(",")
        fields[6] = str(int(fields[6]) + 100_000_000)
        lines[bad_line - 1] = ",".join(fields)

    def deleted(lines):
        del lines[bad_line - 1]

    scenario = DATA.parent.parent / "scenarios" / "car-drive-15s.toml"
    runs = {}
    for name, edit in (("glitch", glitch), ("deleted", deleted)):
        folder = _drive_copy(tmp_path / name, edit)
        run = _cli("run", scenario, "--data-dir", folder, "--out", tmp_path / ("run_" + name))
        assert run.exit_code == 0, run.output
        runs[name] = json.loads((tmp_path / ("run_" + name) / "run.json").read_text())
    dq = runs["glitch"]["stats"]["data_quality"]["imu"]
    assert dq["rules"]["time_outlier"] == {"action": "drop", "count": 1, "first_lines": [bad_line]}
    assert dq["rows_used"] == dq["rows_in"] - 1 == runs["deleted"]["stats"]["data_quality"]["imu"]["rows_used"]
    assert runs["glitch"]["warnings"] == []
    got = read_solution_csv(tmp_path / "run_glitch" / "solution_imu-ins15.csv")
    want = read_solution_csv(tmp_path / "run_deleted" / "solution_imu-ins15.csv")
    assert np.array_equal(got["t_s"], want["t_s"]) and np.array_equal(got["lat_deg"], want["lat_deg"])
