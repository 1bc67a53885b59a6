"""The source's next block made in a worker thread (:mod:`hybridnav.runner.prefetch`).

References: the generator iterated in the caller's thread (the blocks, their order, the exception
and where it comes); the run folders of runs whose sources are iterated in the caller's thread.
"""

import json
import os
import subprocess
import sys
import threading
import time

import pytest

from conftest import REPO_ROOT, shared_path
from hybridnav.runner import load_scenario_for_run, run_scenario
from hybridnav.runner import run as run_module
from hybridnav.runner.prefetch import DEPTH, Prefetched, usable_cpus


def _blocks(n, log, fail_at=None):
    try:
        for k in range(n):
            log.append(("made", k, threading.current_thread().name))
            if k == fail_at:
                raise ValueError("bad block %d" % k)
            yield [k] * 3
    finally:
        log.append(("closed", threading.current_thread().name))


def test_the_blocks_come_in_order_made_in_a_worker_that_starts_at_the_first_next():
    log = []
    worker = Prefetched(_blocks(50, log), name="test-source")
    time.sleep(0.05)
    assert log == []  # nothing made before the first next(): sources taken one after another never overlap
    got = list(worker)
    assert got == [[k] * 3 for k in range(50)]
    assert {entry[-1] for entry in log} == {"test-source"}
    assert log[-1] == ("closed", "test-source")
    assert not any(t.name == "test-source" for t in threading.enumerate())
    with pytest.raises(StopIteration):
        next(worker)


def test_the_worker_is_never_more_than_its_depth_ahead():
    log = []
    worker = Prefetched(_blocks(20, log))
    for k, block in enumerate(worker):
        time.sleep(0.01)  # the worker has had time to run ahead as far as it may
        made = sum(1 for entry in log if entry[0] == "made")
        assert made <= k + 1 + DEPTH + 1, (k, made)  # the one taken, the queue, the one waiting to be put
        assert block == [k] * 3


def test_an_error_of_the_source_is_raised_in_the_caller_after_the_good_blocks():
    log = []
    got = []
    with pytest.raises(ValueError, match="bad block 7") as info:
        for block in Prefetched(_blocks(20, log, fail_at=7)):
            got.append(block)
    assert got == [[k] * 3 for k in range(7)]  # every block made before it reached the caller
    # the traceback still names the generator's line that raised
    assert any(entry.name == "_blocks" for entry in info.traceback)
    assert log[-1][0] == "closed"


def test_close_stops_the_worker_and_closes_the_generator():
    log = []
    worker = Prefetched(_blocks(10 ** 6, log), name="closing")
    assert next(worker) == [0, 0, 0]
    worker.close()
    assert log[-1] == ("closed", "closing")
    made = sum(1 for entry in log if entry[0] == "made")
    assert made <= 2 + DEPTH
    assert not any(t.name == "closing" for t in threading.enumerate())
    with pytest.raises(StopIteration):
        next(worker)
    worker.close()  # again: nothing to do


def _folder_bytes(path):
    out = {}
    for item in sorted(path.iterdir()):
        if item.is_file() and item.name != "run.json":
            out[item.name] = item.read_bytes()
    run = json.loads((path / "run.json").read_text())
    run.pop("elapsed_s")
    out["run.json"] = run
    return out


@pytest.mark.parametrize("scenario_name, data", [("thesis-route.toml", None),
                                                 ("car-drive-15s.toml", ("gnss_imu", "drive_0708"))])
def test_a_run_with_its_sources_in_a_worker_writes_the_run_folder_of_a_run_without(tmp_path, monkeypatch,
                                                                                   scenario_name, data):
    """The thesis route (two simulated IMUs, taken one after the other) and the real drive (a raw log,
    the wheel-vibration speedometer in the source), against the same run with ``source_thread=False``
    (a sweep's runs; no worker made): every file of the run folder byte for byte."""
    data_dir = shared_path(*data) if data else None
    scenario, text = load_scenario_for_run(REPO_ROOT / "scenarios" / scenario_name, data_dir=data_dir)
    threads = []
    real = run_module.Prefetched

    def recording(blocks):
        worker = real(blocks)
        threads.append(worker)
        return worker

    monkeypatch.setattr(run_module, "Prefetched", recording)
    monkeypatch.setattr(run_module, "jit_enabled", lambda: True)  # the worker also when numba is off
    run_scenario(scenario, tmp_path / "worker", scenario_text=text)
    assert len(threads) == len(scenario.imus)
    run_scenario(scenario, tmp_path / "caller", scenario_text=text, source_thread=False)
    assert len(threads) == len(scenario.imus)  # no worker for that one
    worker, caller = _folder_bytes(tmp_path / "worker"), _folder_bytes(tmp_path / "caller")
    assert sorted(worker) == sorted(caller) and len(worker) > 4
    for name in caller:
        assert worker[name] == caller[name], name



def test_usable_cpus_follow_the_process_affinity():
    """``taskset`` or a container's cpuset limit what the process may use: one CPU is one."""
    assert usable_cpus() == len(os.sched_getaffinity(0))
    code = ("import os; os.sched_setaffinity(0, {min(os.sched_getaffinity(0))}); "
            "from hybridnav.runner.prefetch import usable_cpus; print(usable_cpus())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "1"


def test_a_process_allowed_one_cpu_runs_its_sources_in_its_own_thread(tmp_path, monkeypatch):
    scenario, text = load_scenario_for_run(REPO_ROOT / "scenarios" / "thesis-route.toml")
    made = []
    real = run_module.Prefetched
    monkeypatch.setattr(run_module, "Prefetched", lambda blocks: made.append(1) or real(blocks))
    monkeypatch.setattr(run_module, "jit_enabled", lambda: True)
    monkeypatch.setattr(run_module, "usable_cpus", lambda: 1)
    run_scenario(scenario, tmp_path / "one", scenario_text=text)
    assert made == []
    monkeypatch.setattr(run_module, "usable_cpus", lambda: 2)
    run_scenario(scenario, tmp_path / "two", scenario_text=text)
    assert len(made) == len(scenario.imus)
    assert _folder_bytes(tmp_path / "one") == _folder_bytes(tmp_path / "two")
