"""``hybridnav run`` on raw IMU logs streams: chunked reading, filtering, writing and evaluation.

The run folder must not depend on how the log is cut into chunks (the solution CSV byte for
byte, metrics.json and the counts), and the working set must not grow with the log's length.
References: the same run in one chunk (the whole log at once, as the runner did before it
streamed), and a log twice as long for the memory bound.
"""

import json
import sys
import tracemalloc

import numpy as np
import pytest

from conftest import REPO_ROOT, shared_path
from hybridnav.runner import run as run_module
from hybridnav.runner import sources
from hybridnav.runner import load_scenario_for_run, run_scenario

sys.path.insert(0, str(REPO_ROOT / "tests" / "fusion"))
sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
from test_pipeline_ins15 import _imu, _write_files  # noqa: E402  (the generated raw-log fixture)


def _folder(path):
    out = {}
    for name in ("solution_imu-ins15.csv", "gnss.csv", "reference.csv"):
        out[name] = (path / name).read_bytes()
    out["metrics"] = json.loads((path / "metrics.json").read_text())
    run = json.loads((path / "run.json").read_text())
    run.pop("elapsed_s")
    out["run"] = run
    return out


def _run(scenario_path, out, chunk_rows, monkeypatch, data_dir=None):
    monkeypatch.setattr(sources, "CHUNK_ROWS", chunk_rows)
    scenario, text = load_scenario_for_run(scenario_path, data_dir=data_dir)
    return run_scenario(scenario, out, scenario_text=text)


def test_a_generated_raw_log_gives_the_same_run_folder_in_any_chunking(tmp_path, monkeypatch):
    _write_files(tmp_path, _imu())
    whole = _run(tmp_path / "run.toml", tmp_path / "whole", 10 ** 7, monkeypatch)
    rows = whole.stats["imu_log"]["imu"]["rows"]
    assert rows > 10000
    ref = _folder(tmp_path / "whole")
    for chunk in (997, 4096):
        _run(tmp_path / "run.toml", tmp_path / str(chunk), chunk, monkeypatch)
        got = _folder(tmp_path / str(chunk))
        for key in ref:
            assert got[key] == ref[key], (chunk, key)
    assert ref["metrics"]["checkpoints"] and ref["run"]["stats"]["imu_log"]["imu"]["bad_lines"] == 2


def test_the_real_drive_gives_the_same_run_folder_in_chunks(tmp_path, monkeypatch):
    data = shared_path("gnss_imu", "drive_0708")
    scenario = REPO_ROOT / "scenarios" / "car-drive-15s.toml"
    whole = _run(scenario, tmp_path / "whole", 10 ** 7, monkeypatch, data)
    _run(scenario, tmp_path / "chunks", 4096, monkeypatch, data)  # 14 chunks
    a, b = _folder(tmp_path / "whole"), _folder(tmp_path / "chunks")
    for key in a:
        assert a[key] == b[key], key
    # the streamed solution is read back from the file on demand, with every row
    sol = whole.solutions["imu-ins15"]
    n = whole.stats["ins15"]["imu"]
    assert 50000 < len(sol["t_s"]) <= n["imu_samples"] - n["stale_skipped"]
    assert np.all(np.diff(sol["t_s"]) > 0) and set(sol) == set(whole.solutions["imu-ins15"].keys())


def test_the_working_set_does_not_grow_with_the_log(tmp_path, monkeypatch):
    """Peak traced memory (numpy buffers included) of a 1-pass and a 3-pass replay of the drive."""
    shared_path("gnss_imu", "drive_0708")
    from replay_drive import write_replay

    peaks = {}
    for passes in (1, 3):
        path, facts = write_replay(tmp_path / ("replay%d" % passes), passes)
        monkeypatch.setattr(sources, "CHUNK_ROWS", 8192)
        scenario, text = load_scenario_for_run(path)
        tracemalloc.start()
        res = run_scenario(scenario, tmp_path / ("out%d" % passes), scenario_text=text)
        peaks[passes] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert res.stats["imu_log"]["imu"]["rows"] == facts["imu_rows"]
    # three times the log: the GNSS-rate data (fixes, reference, errors at 4 Hz) grow, the
    # IMU-rate working set does not; the whole-log runner held ~25 MB more per pass
    print("peak traced memory [MB]:", {k: round(v / 1e6, 1) for k, v in peaks.items()})
    assert peaks[3] < 1.25 * peaks[1], peaks


def test_a_smoothed_run_keeps_its_history_on_disk_above_the_limit(tmp_path, monkeypatch):
    """--smooth: the history bound is stated in run.json; over the limit (memmap files) the smoothed
    solution is the one kept in memory."""
    _write_files(tmp_path, _imu())
    scenario, text = load_scenario_for_run(tmp_path / "run.toml")
    in_memory = run_scenario(scenario, tmp_path / "mem", scenario_text=text, smooth=True)
    monkeypatch.setattr(run_module, "SMOOTHER_MEMORY_LIMIT_BYTES", 1)
    on_disk = run_scenario(scenario, tmp_path / "disk", scenario_text=text, smooth=True)
    name = "solution_imu-ins15_smoothed.csv"
    assert (tmp_path / "mem" / name).read_bytes() == (tmp_path / "disk" / name).read_bytes()
    bound = json.loads((tmp_path / "disk" / "run.json").read_text())["stats"]["ins15"]["imu"]["smoother_bytes_bound"]
    epochs = on_disk.stats["ins15"]["imu"]["smoother_epochs"]
    # the bound holds the epochs used (730 floats of 8 bytes an epoch for 15 states)
    assert bound >= epochs * 8 * (1 + 39 + 3 * 225 + 15) and epochs > 100
    assert in_memory.stats["ins15"]["imu"]["smoother_bytes_bound"] == bound


def test_a_raw_log_cut_short_against_its_tag_is_refused(tmp_path):
    """The CSV cut at 60 % of the drive: stretched over the tag's span every time would be 65 % off;
    the run refuses it, naming the file, before it writes a solution."""
    from hybridnav.runner import RunError
    from replay_drive import write_replay

    shared_path("gnss_imu", "drive_0708")
    path, _ = write_replay(tmp_path / "replay", 1)
    imu = tmp_path / "replay" / "imu.csv"
    lines = imu.read_text().splitlines(keepends=True)
    imu.write_text("".join(lines[: int(0.6 * len(lines))]))
    scenario, text = load_scenario_for_run(path)
    with pytest.raises(RunError, match=r"imu\[0\]\.file: .*imu\.csv: .*clock scale 1\.6.*cut short"):
        run_scenario(scenario, tmp_path / "out", scenario_text=text)
    assert not (tmp_path / "out" / "solution_imu-ins15.csv").exists()
