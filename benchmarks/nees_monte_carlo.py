"""Seeded Monte Carlo of the strapdown filter's horizontal NEES against its chi-square band (docs/results.md).

``--runs`` runs (default 50) of one simulated drive (``SCENARIO`` below: the ``consumer`` IMU
preset, 1 Hz GNSS of 1.5 m noise with a GNSS velocity, NHC, a 30 s outage), seeds 500, 501, ...:
every sensor error, the GNSS noise and the IMU's turn-on biases drawn anew.  At each 1 Hz
reference epoch the horizontal NEES ``e' P^-1 e`` (north/east, the diagonal sigmas of the
solution file) is averaged over the runs; for consistent sigmas ``M`` times that average is
chi-square with ``2 M`` degrees of freedom, so the two-sided 95 % band of the average is
``chi2_quantile([0.025, 0.975], 2M) / M`` (``core.ekf.chi2_quantile_int``, fine to 100 dof).  Printed: the average over epochs and runs, the share of
epochs whose run-average lies inside the band (95 % expected), below and above it, with GNSS
and inside the outage, for the forward filter and the RTS smoother.

Usage: ``.venv/bin/python benchmarks/nees_monte_carlo.py [--runs N] [--scale-factors] [--set KEY=VALUE ...]``
(``--set``: ``hybridnav run --set`` overrides of the scenario below, e.g.
``imu.filter.ins15.bias_tau_s=1e6``)
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from hybridnav.core.ekf import chi2_quantile_int
from hybridnav.evaluation import errors_from_columns
from hybridnav.io.csv_formats import read_reference_csv, read_solution_csv
from hybridnav.runner import load_scenario_for_run, run_scenario

SCENARIO = """
[run]
name = "nees_mc"
seed = {seed}
t0_utc = 2024-06-15T10:00:00Z

[trajectory]
start = {{ lat_deg = 45.0, lon_deg = 7.6, alt_hae_m = 250.0, heading_deg = 20.0 }}
rate_hz = 100.0
segments = [
  {{ kind = "wait", duration_s = 20.0 }},
  {{ kind = "accelerate", speed_mps = 8.0, accel_mps2 = 1.0 }},
  {{ kind = "straight", length_m = 300.0 }},
  {{ kind = "turn", angle_deg = 90.0, radius_m = 25.0 }},
  {{ kind = "straight", length_m = 250.0 }},
  {{ kind = "turn", angle_deg = -90.0, radius_m = 25.0 }},
  {{ kind = "straight", length_m = 400.0 }},
  {{ kind = "turn", angle_deg = 120.0, radius_m = 30.0 }},
  {{ kind = "straight", length_m = 300.0 }},
  {{ kind = "stop", decel_mps2 = 1.0 }},
]

[[imu]]
name = "imu"
preset = "consumer"
rate_hz = 100.0
  [imu.filter]
  models = ["ins15"]
  [imu.filter.ins15]
  smooth = true
  scale_factors = {scale_factors}
  static_gyro_mean_max_radps = 0.1
  static_acc_tol_mps2 = 0.6

[gnss]
source = "sim"
rate_hz = 1.0
latency_s = 0.0
noise_h_m = 1.5
noise_v_m = 3.0
hdop = 0.375

[[outage]]
start_s = 90.0
end_s = 120.0

[evaluation]
checkpoints_s = [10.0, 20.0, 30.0]
reference = "sim"
"""


def one_run(seed, work, scale_factors=False, overrides=()):
    """Per solution: (reference epoch times, horizontal NEES at them, in-outage flags)."""
    path = work / "mc.toml"
    path.write_text(SCENARIO.format(seed=seed, scale_factors="true" if scale_factors else "false"))
    scenario, text = load_scenario_for_run(path, overrides=overrides)
    result = run_scenario(scenario, work / "run", scenario_text=text, overrides=overrides, overwrite=True)
    ref = dict(read_reference_csv(result.out_dir / "reference.csv").columns)
    # the reference at 1 Hz (every 100th truth sample): the GNSS epochs' rate
    keep = np.arange(0, len(ref["t_s"]), 100)
    ref = {k: v[keep] for k, v in ref.items()}
    out = {}
    for name, sol in result.solutions.items():
        err = errors_from_columns(dict(read_solution_csv(sol.path).columns), ref)
        q = (err["north_m"] / err["sigma_north_m"]) ** 2 + (err["east_m"] / err["sigma_east_m"]) ** 2
        inside = np.zeros(len(q), dtype=bool)
        for a, b, _ in result.windows:
            inside |= (err["t_s"] >= a) & (err["t_s"] < b)
        t_head = result.stats["ins15"]["imu"]["heading_init_t_s"]
        ok = err["valid"] & np.isfinite(q) & (err["t_s"] >= t_head + 10.0)
        out[name] = (err["t_s"] - result.t0_s, np.where(ok, q, np.nan), inside)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--scale-factors", action="store_true", help="the 21-state filter (scale-factor states)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override (repeatable)")
    args = ap.parse_args(argv)
    per = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.runs):
            for name, (t, q, inside) in one_run(500 + r, Path(tmp), args.scale_factors, args.set).items():
                per.setdefault(name, []).append((t, q, inside))
    lo, hi = (chi2_quantile_int(p, 2 * args.runs) / args.runs for p in (0.025, 0.975))
    print("%d runs; 95 %% band of the run-average NEES: %.2f .. %.2f (2 dof)" % (args.runs, lo, hi))
    print("| solution | epochs | mean NEES | inside the band | below | above | mean NEES with GNSS | in the outage |")
    print("|---|---|---|---|---|---|---|---|")
    for name, runs in per.items():
        n = min(len(t) for t, _, _ in runs)
        q = np.array([r[1][:n] for r in runs])
        inside = runs[0][2][:n]
        good = np.all(np.isfinite(q), axis=0)
        avg = q[:, good].mean(axis=0)
        print("| %s | %d | %.2f | %.1f %% | %.1f %% | %.1f %% | %.2f | %.2f |" % (
            name, good.sum(), avg.mean(), 100 * np.mean((avg >= lo) & (avg <= hi)), 100 * np.mean(avg < lo),
            100 * np.mean(avg > hi), avg[~inside[good]].mean(), avg[inside[good]].mean()))
        per_run = q[:, good].mean(axis=1)
        print("    %s: per-run mean NEES median %.2f, runs above 10: %d of %d, largest %.1f (seed %d)" % (
            name, np.median(per_run), int(np.sum(per_run > 10.0)), len(per_run), per_run.max(),
            500 + int(np.argmax(per_run))))


if __name__ == "__main__":
    main()
