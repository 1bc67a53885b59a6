"""The bundled vendor-style logs (``src/hybridnav/data/sample_logs``) and their two scenarios.

References: the generator run again (the same bytes: the files are what the script says), the
simulator's truth (``reference.csv``) for the errors, and the drive's geometry (the outage is on a
lap of turns: the seed's filter, which integrates the AHRS attitude without gyro-bias states,
drifts further than the strapdown INS with its vehicle constraint).
"""

import sys

import pytest

from conftest import REPO_ROOT
from hybridnav.runner import load_scenario_for_run, run_scenario

sys.path.insert(0, str(REPO_ROOT / "tools"))
import make_sample_logs  # noqa: E402

BUNDLED = REPO_ROOT / "src" / "hybridnav" / "data" / "sample_logs"


def test_the_generator_writes_the_bundled_bytes(tmp_path):
    written = make_sample_logs.main(tmp_path)
    assert [p.name for p in written] == ["vendor_imu.csv", "gnss.nmea", "reference.csv"]
    for path in written:
        assert path.read_bytes() == (BUNDLED / path.name).read_bytes(), path.name


def test_the_vendor_csv_is_in_the_devices_units():
    header, first = (BUNDLED / "vendor_imu.csv").read_text().splitlines()[:2]
    assert header == "time_ms,ax_g,ay_g,az_g,wx_dps,wy_dps,wz_dps,roll_deg,pitch_deg,yaw_deg"
    values = dict(zip(header.split(","), map(float, first.split(","))))
    assert 1.7e12 < values["time_ms"] < 1.8e12  # 2024 in milliseconds
    assert -1.05 < values["az_g"] < -0.95  # parked and level: about -1 g
    assert 80.0 < values["yaw_deg"] < 100.0  # the car faces east


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for name in ("vendor-csv-ins15", "vendor-csv-ahrs9"):
        scenario, text = load_scenario_for_run(REPO_ROOT / "scenarios" / (name + ".toml"))
        out[name] = run_scenario(scenario, tmp_path_factory.mktemp(name), scenario_text=text)
    return out


def _checkpoint(result, solution, t_into_s):
    (cp,) = [c for c in result.metrics["checkpoints"] if c["imu"] == solution and c["t_into_outage_s"] == t_into_s]
    return cp["horizontal_m"]


def test_ins15_reads_the_raw_columns_in_g_and_degps_and_dead_reckons_30_s(runs):
    res = runs["vendor-csv-ins15"]
    assert list(res.solutions) == ["imu-ins15"]
    assert res.stats["imu_csv"]["imu"]["rejected"] == {}
    ins = res.stats["ins15"]["imu"]
    assert ins["position_updates"] > 80 and ins["fixes_unusable"] == 0 and ins["heading_init_t_s"] is not None
    # the consumer IMU's gyro bias (1 deg/s turn-on) is estimated before the outage: 30 s of
    # dead reckoning on a lap of four turns stays within 5 m
    for t in (10.0, 20.0, 30.0):
        assert _checkpoint(res, "imu-ins15", t) < 5.0
    assert res.metrics["summary"]["imu-ins15"]["horizontal_rms_m"] < 2.0


def test_ahrs9_reads_the_euler_columns_in_degrees(runs):
    res = runs["vendor-csv-ahrs9"]
    assert list(res.solutions) == ["imu-faithful", "imu-corrected"]
    ins = runs["vendor-csv-ins15"]
    for name in ("imu-faithful", "imu-corrected"):
        # the seed's filters follow the truth: 10 s into the outage still within 5 m (the RMS over
        # the run, the outage's 90 m included, is ~20 m) ...
        assert res.metrics["summary"][name]["horizontal_rms_m"] < 30.0
        assert _checkpoint(res, name, 10.0) < 5.0
        # ... and drift further than the strapdown INS once the outage's turns begin
        assert _checkpoint(res, name, 30.0) > 5.0 * _checkpoint(ins, "imu-ins15", 30.0)


def _copy_with(tmp_path, old, new):
    """The bundled logs in ``tmp_path`` and the ins15 scenario with ``old`` replaced by ``new``."""
    for p in BUNDLED.iterdir():
        (tmp_path / p.name).write_bytes(p.read_bytes())
    text = (REPO_ROOT / "scenarios" / "vendor-csv-ins15.toml").read_text().replace('data_dir = "../sample_logs"',
                                                                                 'data_dir = "."')
    assert old in text
    path = tmp_path / "run.toml"
    path.write_text(text.replace(old, new))
    return path


def test_accelerations_in_another_unit_than_stated_are_refused_before_anything_is_written(tmp_path):
    from hybridnav.runner import RunError

    path = _copy_with(tmp_path, 'acc = "g"', 'acc = "mps2"')
    with pytest.raises(RunError, match=r"imu\[0\]\.file: .*vendor_imu\.csv: the median specific force of the first "
                                       r"\d+ samples is 1\.0\d m/s\^2, expected about 9\.81 .*units = \{ acc = \"g\" \}"):
        run_scenario(load_scenario_for_run(path)[0], tmp_path / "out")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_imu_times_in_another_unit_than_stated_are_refused_naming_both_spans(tmp_path):
    from hybridnav.runner import RunError

    path = _copy_with(tmp_path, 'units = { time = "ms", ', 'units = { ')  # milliseconds read as seconds
    with pytest.raises(RunError, match=r"imu\[0\]\.file: its samples \(1715947200000\.0+ to .* and the GNSS fixes "
                                       r"\(1715947200\.0+ to .*do not overlap in time: is the IMU time in another unit"):
        run_scenario(load_scenario_for_run(path)[0], tmp_path / "out")
