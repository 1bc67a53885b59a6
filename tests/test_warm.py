"""First runs on a cold numba cache (:mod:`hybridnav.runner.warm`): the plan, the estimate, and a
real ``hybridnav run`` process on an empty cache that runs interpreted, starts the background
compilation and writes the same run folder as a compiled run.

References: the sample counts a run reports (``run.json``), the solution files of a compiled
in-process run of the same scenario, and the process table (the warm-up's pid is alive).
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import REPO_ROOT
from hybridnav.core import _jit
from hybridnav.runner import load_scenario_for_run, run_scenario, warm

DATA = Path(__file__).resolve().parent / "data"
SHORT = DATA / "scenario_short_run.toml"
THESIS = REPO_ROOT / "scenarios" / "thesis-route.toml"


def _scenario(path, overrides=()):
    return load_scenario_for_run(path, overrides=overrides)[0]


def test_the_sample_estimate_of_a_simulated_route_is_within_5_percent_of_the_run(tmp_path):
    scenario = _scenario(THESIS)
    result = run_scenario(scenario, tmp_path / "run")
    pushed = 0
    for imu in scenario.imus:
        n = result.stats["pipeline"][imu.name]["imu"][imu.name]["samples"]
        pushed += n * len(imu.filter.models)
    estimate = warm.estimated_imu_samples(scenario)
    assert abs(estimate - pushed) < 0.05 * pushed, (estimate, pushed)


def test_a_log_estimate_follows_the_file_size(tmp_path):
    """A 60 MB generic IMU CSV: about 400,000 rows, longer interpreted than compiling."""
    path = tmp_path / "big.toml"
    (tmp_path / "gnss.nmea").write_text("")
    with open(tmp_path / "imu.csv", "wb") as fh:
        fh.truncate(60_000_000)
    path.write_text(_log_scenario_text("imu.csv"))
    scenario = _scenario(path)
    assert warm.estimated_imu_samples(scenario) == pytest.approx(60_000_000 / warm.BYTES_PER_ROW["generic"] * 2)


def _log_scenario_text(imu_file):
    return """
[run]
name = "big"
[[imu]]
name = "a"
file = "%s"
  [imu.filter]
  models = ["faithful", "corrected"]
[gnss]
source = "file"
file = "gnss.nmea"
[evaluation]
reference = "gnss"
""" % imu_file


@pytest.fixture()
def cold(monkeypatch):
    """No loop in the cache (the markers absent) and numba on."""
    monkeypatch.setattr(_jit, "is_warm", lambda name: False)
    monkeypatch.delenv(warm.JIT_MODE_VARIABLE, raising=False)
    if not _jit.ENABLED:
        pytest.skip("numba is off in this interpreter (HYBRIDNAV_NO_JIT): nothing to plan")


def test_plan_on_a_cold_cache_runs_the_short_route_interpreted(cold):
    interpreted, reason = warm.plan(_scenario(THESIS))
    assert interpreted and "no compiled ahrs9" in reason and "interpreted" in reason


def test_plan_compiles_a_long_log_and_follows_the_variable(cold, tmp_path, monkeypatch):
    (tmp_path / "gnss.nmea").write_text("")
    with open(tmp_path / "imu.csv", "wb") as fh:
        fh.truncate(60_000_000)
    path = tmp_path / "big.toml"
    path.write_text(_log_scenario_text("imu.csv"))
    interpreted, reason = warm.plan(_scenario(path))
    assert not interpreted and "compiling ahrs9" in reason
    monkeypatch.setenv(warm.JIT_MODE_VARIABLE, "never")
    assert warm.plan(_scenario(path))[0]
    monkeypatch.setenv(warm.JIT_MODE_VARIABLE, "always")
    assert not warm.plan(_scenario(THESIS))[0]
    monkeypatch.setenv(warm.JIT_MODE_VARIABLE, "sometimes")
    with pytest.raises(ValueError, match="HYBRIDNAV_JIT='sometimes': expected one of auto, always, never"):
        warm.plan(_scenario(THESIS))


def test_a_warm_cache_compiles(monkeypatch):
    monkeypatch.setattr(_jit, "is_warm", lambda name: True)
    monkeypatch.delenv(warm.JIT_MODE_VARIABLE, raising=False)
    assert warm.plan(_scenario(THESIS))[0] is False


def test_a_compiled_run_marks_its_loops_warm(tmp_path):
    if not _jit.ENABLED:
        pytest.skip("numba is off in this interpreter")
    run_scenario(_scenario(SHORT), tmp_path / "run")
    assert _jit.is_warm("ahrs9")


def test_a_first_command_on_an_empty_cache_runs_interpreted_and_compiles_in_the_background(tmp_path):
    """``hybridnav run`` as a newcomer types it, on an empty cache: it says it runs interpreted,
    starts the warm-up (alive, its log in the cache folder) and writes the compiled run's files."""
    if not _jit.ENABLED:
        pytest.skip("numba is off in this interpreter")
    cache = tmp_path / "cache"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    env.pop("HYBRIDNAV_NO_JIT", None)
    env.pop(warm.JIT_MODE_VARIABLE, None)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "hybridnav", "run", str(SHORT), "--out", str(tmp_path / "cold")],
                          env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    elapsed = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr
    assert "this run is interpreted while numba compiles in the background (pid" in proc.stderr, proc.stderr
    pid = int(proc.stderr.split("(pid ")[1].split(",")[0])
    folders = list(cache.glob("core-*"))
    try:
        assert len(folders) == 1 and (folders[0] / warm.LOG_FILE).exists()
        alive = True
        try:
            os.kill(pid, 0)
        except OSError:
            alive = False
        assert alive, "the warm-up process ended at once: %s" % (folders[0] / warm.LOG_FILE).read_text()
    finally:
        try:
            os.killpg(pid, signal.SIGTERM)  # do not keep compiling beside the rest of the suite
        except OSError:
            pass
    # the interpreted kernels are the compiled ones' source: the same files, byte for byte
    compiled = tmp_path / "compiled"
    run_scenario(_scenario(SHORT), compiled)
    names = sorted(p.name for p in compiled.iterdir() if p.name.startswith("solution_"))
    assert names
    for name in names + ["gnss.csv", "reference.csv", "metrics.json"]:
        assert (tmp_path / "cold" / name).read_bytes() == (compiled / name).read_bytes(), name
    cold_info, compiled_info = (json.loads((d / "run.json").read_text()) for d in (tmp_path / "cold", compiled))
    assert cold_info["solutions"] == compiled_info["solutions"] and cold_info["stats"] == compiled_info["stats"]
    print("cold-cache command: %.1f s (interpreted run + start)" % elapsed)


@pytest.mark.parametrize("command", ["demo", "run with its report"])
def test_the_commands_that_also_report_choose_before_the_report_layer_loads_the_kernels(tmp_path, command):
    """The demo and a run with ``output.report`` import the report layer (which loads the kernels)
    only after the run chose interpreted kernels on a cold cache: they run interpreted too."""
    if not _jit.ENABLED:
        pytest.skip("numba is off in this interpreter")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("HYBRIDNAV_NO_JIT", None)
    env.pop(warm.JIT_MODE_VARIABLE, None)
    argv = (["demo", "--out", str(tmp_path / "demo")] if command == "demo" else
            ["run", str(SHORT), "--out", str(tmp_path / "run"), "--set", "output.report=true"])
    proc = subprocess.run([sys.executable, "-m", "hybridnav"] + argv, env=env, capture_output=True, text=True,
                          timeout=600, cwd=tmp_path)
    try:
        assert proc.returncode == 0, proc.stderr
        assert "this run is interpreted while numba compiles in the background (pid" in proc.stderr, proc.stderr
        assert (tmp_path / ("demo" if command == "demo" else "run") / "report" / "report.html").is_file()
    finally:
        if "(pid " in proc.stderr:
            try:
                os.killpg(int(proc.stderr.split("(pid ")[1].split(",")[0]), signal.SIGTERM)
            except OSError:
                pass


@pytest.mark.parametrize("name", sorted(p.name for p in (REPO_ROOT / "scenarios").glob("*.toml")))
def test_loading_a_bundled_scenario_decorates_no_kernel(name):
    """The plan is made after the scenario is loaded and before any kernel is decorated (``_jit.disable``
    refuses after): loading and validating a scenario, its [imu.vibration] included, imports no kernel
    module (a fresh interpreter; sim.vibration once imported the Mahony kernels through sim.ahrs)."""
    code = ("import sys; from hybridnav.core import _jit; from hybridnav.runner import load_scenario_for_run; "
            "load_scenario_for_run(sys.argv[1]); print(_jit._decorated[0])")
    proc = subprocess.run([sys.executable, "-c", code, str(REPO_ROOT / "scenarios" / name)], capture_output=True,
                          text=True, timeout=120, env=dict(os.environ, NUMBA_CACHE_DIR=os.environ.get(
                              "NUMBA_CACHE_DIR", str(REPO_ROOT / ".numba-cache"))))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "0", proc.stdout
