"""The odometer scale-factor state on a simulated drive: its estimate of the simulator's scale error and
the outage errors with and without it.

Runs a simulated drive (the ``mti`` preset at 100 Hz, GNSS at 1 Hz with 1 m of noise, two 30 s outages,
the simulator's odometer: ``(1 + scale_error)`` times the speed plus 0.05 m/s of white noise) through
``hybridnav run`` per seed, ``[imu.filter.ins15] odometer = true`` with and without
``odometer_scale_sigma``, and prints per seed the estimate and its sigma (``run.json``
``stats.ins15.imu``), the horizontal error 30 s into each outage (``metrics.json``) of both, and over
the seeds the state's NEES (``(estimate - scale_error)^2 / sigma^2``: 1 is consistent) and the RMS of
the outage errors.

Usage: ``.venv/bin/python benchmarks/odometer_scale_sim.py [--seeds N] [--scale-error S] [--sigma S]``
"""

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from hybridnav.runner import run_scenario
from hybridnav.scenario import load_scenario

SCENARIO = """
[run]
name = "odometer_scale"
seed = {seed}
t0_utc = 2012-06-15T10:00:00Z

[trajectory]
start = {{ lat_deg = 43.70, lon_deg = 10.40, alt_hae_m = 50.0, heading_deg = 30.0 }}
rate_hz = 100.0
segments = [
  {{ kind = "wait", duration_s = 20.0 }},
  {{ kind = "accelerate", speed_mps = 12.0, accel_mps2 = 1.5 }},
  {{ kind = "straight", duration_s = 15.0 }},
  {{ kind = "turn", angle_deg = 90.0, radius_m = 40.0 }},
  {{ kind = "straight", duration_s = 15.0 }},
  {{ kind = "turn", angle_deg = -90.0, radius_m = 40.0 }},
  {{ kind = "accelerate", speed_mps = 16.0, accel_mps2 = 1.0 }},
  {{ kind = "straight", duration_s = 30.0 }},
  {{ kind = "turn", angle_deg = 120.0, radius_m = 60.0 }},
  {{ kind = "straight", duration_s = 30.0 }},
  {{ kind = "turn", angle_deg = -60.0, radius_m = 60.0 }},
  {{ kind = "straight", duration_s = 25.0 }},
  {{ kind = "stop", decel_mps2 = 1.5 }},
  {{ kind = "wait", duration_s = 3.0 }},
]

[[imu]]
name = "imu"
preset = "mti"
rate_hz = 100.0
  [imu.odometer]
  noise_mps = 0.05
  scale_error = {scale_error}
  [imu.filter]
  models = ["ins15"]
  [imu.filter.ins15]
  odometer = true
{keys}

[gnss]
latency_s = 0.0
gnss_delay_s = 0.0
noise_h_m = 1.0

[[outage]]
start_s = 95.0
end_s = 125.5

[[outage]]
start_s = 140.0
end_s = 170.5

[evaluation]
checkpoints_s = [30.0]
"""


def run_one(folder, seed, scale_error, keys):
    """``(stats.ins15.imu, [horizontal error at each outage's checkpoint])`` of one run."""
    path = folder / "scenario.toml"
    path.write_text(SCENARIO.format(seed=seed, scale_error=scale_error, keys=keys))
    out = folder / "run"
    run_scenario(load_scenario(path), out)
    stats = json.loads((out / "run.json").read_text())["stats"]["ins15"]["imu"]
    metrics = json.loads((out / "metrics.json").read_text())
    return stats, [c["horizontal_m"] for c in metrics["checkpoints"] if c["imu"] == "imu-ins15"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--scale-error", type=float, default=0.02)
    ap.add_argument("--sigma", type=float, default=0.03, help="odometer_scale_sigma (the prior)")
    args = ap.parse_args(argv)
    nees = []
    on_all = []
    off_all = []
    print("seed  estimate   sigma     (est-true)/sigma  outages with [m]    without [m]")
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, args.seeds + 1):
            on_dir = Path(tmp) / ("on%d" % seed)
            off_dir = Path(tmp) / ("off%d" % seed)
            on_dir.mkdir()
            off_dir.mkdir()
            st, on = run_one(on_dir, seed, args.scale_error, "  odometer_scale_sigma = %r" % args.sigma)
            _st, off = run_one(off_dir, seed, args.scale_error, "")
            z = (st["odometer_scale"] - args.scale_error) / st["odometer_scale_sigma"]
            nees.append(z * z)
            on_all += on
            off_all += off
            print("%4d  %+.5f  %.5f  %+6.2f            %-18s  %s" % (
                seed, st["odometer_scale"], st["odometer_scale_sigma"], z, " ".join("%.2f" % e for e in on),
                " ".join("%.2f" % e for e in off)))
            sys.stdout.flush()
    print("scale-state NEES mean %.2f over %d seeds (1: consistent); outage errors RMS %.2f m with the state, "
          "%.2f m without" % (np.mean(nees), len(nees), np.sqrt(np.mean(np.square(on_all))),
                              np.sqrt(np.mean(np.square(off_all)))))


if __name__ == "__main__":
    main()
