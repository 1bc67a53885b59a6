"""The odometer scale-factor state through a whole run: the simulator's odometer with a 2 % scale error
(``[imu.odometer] scale_error``), ``hybridnav run`` with and without ``odometer_scale_sigma``.

References: the simulator's scale error (the estimate in ``run.json`` ``stats.ins15.<imu>`` within 3
sigma of it), the simulator's truth (``reference.csv``: the outages' horizontal errors from
``metrics.json`` smaller with the state), and the CLI's contract for a bad key (exit 2, one line naming
the file and the field, no run folder).
"""

import json
import sys

import pytest
from typer.testing import CliRunner

from conftest import REPO_ROOT
from hybridnav.cli import app
from hybridnav.runner import run_scenario
from hybridnav.scenario import load_scenario

sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
from odometer_scale_sim import SCENARIO  # noqa: E402  (the benchmark's drive: one scenario text)

SCALE_ERROR = 0.02


def _scenario(tmp_path, name, seed, keys=""):
    path = tmp_path / (name + ".toml")
    path.write_text(SCENARIO.format(seed=seed, scale_error=SCALE_ERROR, keys=keys))
    return path


def _run(tmp_path, name, seed, keys=""):
    out = tmp_path / name
    result = run_scenario(load_scenario(_scenario(tmp_path, name, seed, keys)), out)
    run = json.loads((out / "run.json").read_text())
    metrics = json.loads((out / "metrics.json").read_text())
    return result, run, metrics


def _outage_errors_m(metrics, key):
    """The error ``key`` (``horizontal_m``, ``along_track_m``) at each outage's 30 s checkpoint (``metrics.json``)."""
    return [abs(c[key]) for c in metrics["checkpoints"] if c["imu"] == "imu-ins15"]


@pytest.mark.parametrize("seed", [1, 2])
def test_the_run_estimates_the_simulated_odometers_scale_error(tmp_path, seed):
    result, run, metrics = _run(tmp_path, "on", seed, "  odometer_scale_sigma = 0.03")
    st = run["stats"]["ins15"]["imu"]
    scale, sigma = st["odometer_scale"], st["odometer_scale_sigma"]
    # measured (seeds 1, 2): 0.0198 and 0.0205, sigma 0.0008 (prior 0.03)
    assert abs(scale - SCALE_ERROR) < 3.0 * sigma, (scale, sigma)
    assert sigma < 0.05 * 0.03
    assert any("odometer scale factor estimated" in note for note in result.notes)
    _result, run_off, metrics_off = _run(tmp_path, "off", seed)
    assert "odometer_scale" not in run_off["stats"]["ins15"]["imu"]
    # measured (seeds 1, 2): 30 s into the outages 1.4 / 2.6 m and 2.5 / 0.7 m with the state, 13.2 / 15.8 m
    # and 15.9 / 16.7 m without (a 2 % speed error the filter takes as exact tilts and turns it)
    on = _outage_errors_m(metrics, "horizontal_m")
    off = _outage_errors_m(metrics_off, "horizontal_m")
    assert len(on) == len(off) == 2
    assert max(on) < 0.3 * min(off), (on, off)


def test_a_bad_key_exits_2_naming_the_file_and_the_field_and_writes_no_folder(tmp_path):
    path = _scenario(tmp_path, "keys", 1)
    cases = [("imu.filter.ins15.odometer_scale_sigma=-0.02", "imu[0].filter.ins15.odometer_scale_sigma"),
             ("imu.filter.ins15.odometer_delay_s=-1", "imu[0].filter.ins15.odometer_delay_s"),
             ("imu.filter.ins15.odometer_delay_s=inf", "imu[0].filter.ins15.odometer_delay_s"),
             # beyond the filter's history of its speed (62 constraint intervals)
             ("imu.filter.ins15.odometer_delay_s=7", "odometer_delay_s = 7 s reaches further back"),
             ("imu.filter.ins15.odometer_scale_rw_rths=1e-5", "odometer_scale_sigma"),
             ("imu.filter.ins15.odometer=false", "odometer = true")]
    runner = CliRunner()
    for override, field in cases:
        out = tmp_path / "out"
        args = ["run", str(path), "--out", str(out), "--set", override]
        if override.endswith("odometer=false"):
            args += ["--set", "imu.filter.ins15.odometer_scale_sigma=0.02"]
        result = runner.invoke(app, args)
        lines = result.stderr.strip().splitlines()
        assert result.exit_code == 2, (override, result.output)
        assert len(lines) == 1 and lines[0].startswith("error: %s: " % path), lines
        assert field in lines[0], (field, lines[0])
        assert not out.exists()
