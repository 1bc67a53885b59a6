"""Seeded Monte Carlo of the strapdown filter's horizontal NEES against its chi-square band (docs/results.md).

``--runs`` runs (default 50) of one simulated drive (``SCENARIO`` below: the ``consumer`` IMU
preset, 1 Hz GNSS of 1.5 m noise with a GNSS velocity, NHC, a 30 s outage), seeds 500, 501, ...:
every sensor error, the GNSS noise and the IMU's turn-on biases drawn anew.  At each 1 Hz
reference epoch the horizontal NEES ``e' P^-1 e`` (north/east, the diagonal sigmas of the
solution file) is averaged over the runs; for consistent sigmas ``M`` times that average is
chi-square with ``2 M`` degrees of freedom, so the two-sided 95 % band of the average is
``chi2_quantile([0.025, 0.975], 2M) / M`` (``core.ekf.chi2_quantile_int``, fine to 100 dof).  Printed: the average over epochs and runs, the share of
epochs whose run-average lies inside the band (95 % expected), below and above it, with GNSS
and inside the outage, for the forward filter and the RTS smoother; and the horizontal error at the
outage's last epoch over the runs (median, 90th percentile, max).  With ``--breakdown`` also
the run-average by phase (the stationary start, the first 10 s after the heading, GNSS on,
stationary, straight or turning, the outage's first 10 s and the
rest, the 10 s after it) and by component (north, east, down position; horizontal and down
velocity from the filter's velocity sigmas; roll, pitch, yaw from its Euler-angle sigmas, the
forward filter only), each against the band of its own degrees of freedom.

The filter's noise is the simulator's: the IMU's from the preset (``ImuNoise.from_error_model``),
the GNSS position sigma from the HDOP written in GGA (0.375, written "0.38": 1.52 m against the
1.5 m drawn), the down sigma (3 m) and the velocity sigma (0.1 m/s) written in the scenario.
What the filter does not estimate are the preset's scale factors (1 %; the 21-state filter,
``--scale-factors``, does) and its misalignments (0.01 rad per cross-axis term, gyro and
accelerometer; no state in either filter, except the gyro's x and y coupling to the z rate with
``--gyro-coupling``: two more states, docs/results.md "The gyro's coupling to the turn rate as
states").  ``--misalignment`` gives the filter the preset's
misalignment as ``gyro_misalignment_rad`` / ``accel_misalignment_rad`` (the gyro's a process
noise on the attitude, the accelerometer's gravity part in its turn-on bias sigma); without it
(the default since the turn-on bias variance holds, docs/results.md "The Monte Carlo as merged")
both are 0: with the held turn-on variance the noise leaves the outage pessimistic.

Usage: ``.venv/bin/python benchmarks/nees_monte_carlo.py [--runs N] [--scale-factors] [--gyro-coupling] [--misalignment] [--breakdown] [--set KEY=VALUE ...]``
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
from hybridnav.core.stream import ROW_ATT, ROW_SIG_ATT, ROW_SIG_VEL, ROW_T, ROW_VEL
from hybridnav.runner import load_scenario_for_run, run_scenario
from hybridnav.runner.sinks import RecordSink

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
  # the receiver's velocity noise ([gnss] sigma_velocity_mps): NMEA carries no velocity sigma, so
  # without this the filter would take its 0.2 m/s default, twice what the simulator draws
  vel_sigma_default_mps = 0.1
  # with --misalignment the preset's misalignment (consumer: misalignment_rad = 0.01): the gyro's as
  # a process noise on the attitude, the accelerometer's gravity part in its turn-on bias sigma
  gyro_misalignment_rad = {misalignment_rad}
  accel_misalignment_rad = {misalignment_rad}

[gnss]
source = "sim"
rate_hz = 1.0
latency_s = 0.0
noise_h_m = 1.5
noise_v_m = 3.0
sigma_velocity_mps = 0.1
hdop = 0.375

[[outage]]
start_s = 90.0
end_s = 120.0

[evaluation]
checkpoints_s = [10.0, 20.0, 30.0]
reference = "sim"
"""


#: the filter's misalignment sigma, gyro and accelerometer: the ``consumer`` preset's ``misalignment_rad``
MISALIGNMENT_RAD = 0.01
#: ``--gyro-coupling``: the gyro coupling states (x and y from the z rate) with that prior sigma
GYRO_COUPLING_OVERRIDE = "imu.filter.ins15.gyro_coupling_sigma_rad=%r" % MISALIGNMENT_RAD


def one_run(seed, work, scale_factors=False, overrides=(), breakdown=False, misalignment=False, time_offsets=None,
            outage_ends=None):
    """Per solution: (reference epoch times, horizontal NEES at them, in-outage flags); with
    ``breakdown`` also the squared normalised errors of each component and the phase of each epoch
    (:func:`component_errors`, :func:`phases`).  With the time-offset state on, its final estimate
    and sigma (run.json) are appended to ``time_offsets`` (a list) when one is given; the horizontal
    error at each outage's last reference epoch to ``outage_ends[solution]`` (a dict of lists) when
    one is given."""
    path = work / "mc.toml"
    path.write_text(SCENARIO.format(seed=seed, scale_factors="true" if scale_factors else "false",
                                    misalignment_rad=MISALIGNMENT_RAD if misalignment else 0.0))
    scenario, text = load_scenario_for_run(path, overrides=overrides)
    record = RecordSink()
    result = run_scenario(scenario, work / "run", scenario_text=text, overrides=overrides, overwrite=True,
                          sinks=[record] if breakdown else ())
    ref = dict(read_reference_csv(result.out_dir / "reference.csv").columns)
    # the reference at 1 Hz (every 100th truth sample): the GNSS epochs' rate
    keep = np.arange(0, len(ref["t_s"]), 100)
    ref = {k: v[keep] for k, v in ref.items()}
    t_head = result.stats["ins15"]["imu"]["heading_init_t_s"]
    st = result.stats["ins15"]["imu"]
    if time_offsets is not None and "time_offset_residual_s" in st:
        time_offsets.append((st["time_offset_residual_s"], st["time_offset_sigma_s"]))
    out = {}
    for name, sol in result.solutions.items():
        err = errors_from_columns(dict(read_solution_csv(sol.path).columns), ref)
        q = (err["north_m"] / err["sigma_north_m"]) ** 2 + (err["east_m"] / err["sigma_east_m"]) ** 2
        inside = np.zeros(len(q), dtype=bool)
        for a, b, _ in result.windows:
            inside |= (err["t_s"] >= a) & (err["t_s"] < b)
        ok = err["valid"] & np.isfinite(q) & (err["t_s"] >= t_head + 10.0)
        out[name] = (err["t_s"] - result.t0_s, np.where(ok, q, np.nan), inside)
        if outage_ends is not None:
            for a, b, _ in result.windows:
                last = np.flatnonzero((err["t_s"] >= a) & (err["t_s"] < b) & err["valid"])
                if len(last):
                    outage_ends.setdefault(name, []).append(float(err["horizontal_m"][last[-1]]))
        if breakdown:
            z2 = component_errors(err, record.rows(name), ref)
            out[name] += (z2, phases(ref, result.windows, t_head))
    return out


#: Components of :func:`component_errors`, each with its degrees of freedom.
COMPONENTS = {"pos NE": 2, "pos N": 1, "pos E": 1, "pos D": 1, "vel NE": 2, "vel D": 1,
              "roll": 1, "pitch": 1, "yaw": 1}


def component_errors(err, rows, ref):
    """Squared normalised errors ``(e / sigma)^2`` at the reference epochs (NaN where unknown), by
    :data:`COMPONENTS` (the NE entries the sum of their two): position from the evaluation's
    ``err``, velocity and attitude from the filter's rows at the epochs' samples (the 1 Hz
    reference epochs fall on 100 Hz IMU samples) with their ``ROW_SIG_VEL`` / ``ROW_SIG_ATT``."""
    z2 = {"pos N": (err["north_m"] / err["sigma_north_m"]) ** 2, "pos E": (err["east_m"] / err["sigma_east_m"]) ** 2,
          "pos D": (err["down_m"] / err["sigma_down_m"]) ** 2}
    i = np.searchsorted(rows[:, ROW_T], ref["t_s"])
    i = np.clip(i, 0, len(rows) - 1)
    at = np.abs(rows[i, ROW_T] - ref["t_s"]) < 1e-4
    vel_ref = np.column_stack([ref["vel_north_mps"], ref["vel_east_mps"], ref["vel_down_mps"]])
    dv = (rows[i, ROW_VEL:ROW_VEL + 3] - vel_ref) / rows[i, ROW_SIG_VEL:ROW_SIG_VEL + 3]
    att_ref = np.radians(np.column_stack([ref["roll_deg"], ref["pitch_deg"], ref["yaw_deg"]]))
    datt = (rows[i, ROW_ATT:ROW_ATT + 3] - att_ref + np.pi) % (2.0 * np.pi) - np.pi
    datt /= rows[i, ROW_SIG_ATT:ROW_SIG_ATT + 3]
    for k, name in enumerate(("vel N", "vel E", "vel D")):
        z2[name] = np.where(at, dv[:, k] ** 2, np.nan)
    for k, name in enumerate(("roll", "pitch", "yaw")):
        z2[name] = np.where(at, datt[:, k] ** 2, np.nan)
    z2["pos NE"] = z2["pos N"] + z2["pos E"]
    z2["vel NE"] = z2.pop("vel N") + z2.pop("vel E")
    return {name: np.where(err["valid"], z2[name], np.nan) for name in COMPONENTS}


#: Phases of :func:`phases`, in the order printed.
PHASES = ("stationary start, before the heading", "first 10 s after the heading", "stationary, GNSS",
          "moving straight, GNSS", "turning, GNSS", "outage: first 10 s", "outage: 10-30 s",
          "first 10 s after the outage")


def phases(ref, windows, t_head_s):
    """The phase (index into :data:`PHASES`) of each reference epoch, from the truth's speed and
    yaw rate (turning: above 2 deg/s), the time the heading was set and the dead-reckoning
    windows (POSIX; ``ref["t_s"]`` likewise)."""
    t = ref["t_s"]
    speed = np.hypot(ref["vel_north_mps"], ref["vel_east_mps"])
    yaw_rate = np.abs(np.gradient(np.unwrap(np.radians(ref["yaw_deg"])), t))
    phase = np.where(speed < 0.1, 2, np.where(yaw_rate > np.radians(2.0), 4, 3))
    for a, b, _ in windows:
        phase = np.where((t >= a) & (t < a + 10.0), 5, phase)
        phase = np.where((t >= a + 10.0) & (t < b), 6, phase)
        phase = np.where((t >= b) & (t < b + 10.0), 7, phase)
    phase = np.where(t < t_head_s + 10.0, 1, phase)
    return np.where(t < t_head_s, 0, phase)


def phase_average(runs, phase_index, comp):
    """The run-average of component ``comp``'s squared normalised error at the epochs of phase ``phase_index``
    (into :data:`PHASES`; the first run's phases: the heading's time differs by a second or so between runs),
    the epochs with a finite average only (runs of :func:`one_run` with ``breakdown``)."""
    n = min(len(r[0]) for r in runs)
    sel = runs[0][4][:n] == phase_index
    avg = np.mean([r[3][comp][:n][sel] for r in runs], axis=0)
    return avg[np.isfinite(avg)]


def print_breakdown(name, runs, n_runs):
    """The run-average of each component's squared normalised error by phase: its mean over the
    phase's epochs and (in brackets) the share of them inside the 95 % band of that component's
    degrees of freedom."""
    n = min(len(r[0]) for r in runs)
    phase = runs[0][4][:n]
    bands = {k: nees_band(n_runs, k) for k in (1, 2)}
    print("%s: run-average NEES by phase, mean over the phase's epochs [share inside the 95 %% band]" % name)
    print("| phase | epochs | " + " | ".join("%s (%d dof)" % kv for kv in COMPONENTS.items()) + " |")
    print("|---|---|" + "---|" * len(COMPONENTS))
    for p, label in enumerate(PHASES):
        sel = phase == p
        cells = []
        for comp, dof in COMPONENTS.items():
            avg = phase_average(runs, p, comp)
            if not len(avg):
                cells.append("-")
                continue
            lo, hi = bands[dof]
            cells.append("%.2f [%.0f %%]" % (avg.mean(), 100 * np.mean((avg >= lo) & (avg <= hi))))
        print("| %s | %d | %s |" % (label, sel.sum(), " | ".join(cells)))


def monte_carlo(n_runs, scale_factors=False, overrides=(), breakdown=False, first_seed=500, misalignment=False,
                time_offsets=None, outage_ends=None):
    """:func:`one_run` for seeds ``first_seed`` .. ``first_seed + n_runs - 1``: per solution, the list of its runs
    (and the time-offset state's estimates into ``time_offsets``, the outages' end errors into ``outage_ends``)."""
    per = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(n_runs):
            for name, run in one_run(first_seed + r, Path(tmp), scale_factors, overrides, breakdown, misalignment,
                                     time_offsets, outage_ends).items():
                per.setdefault(name, []).append(run)
    return per


def nees_band(n_runs, dof=2):
    """The two-sided 95 % band of the average over ``n_runs`` runs of a consistent ``dof``-dof NEES."""
    return tuple(chi2_quantile_int(p, dof * n_runs) / n_runs for p in (0.025, 0.975))


def band_summary(runs):
    """One solution's runs (:func:`one_run` items) against :func:`nees_band`: a dict of ``epochs``
    (those finite in every run), ``mean`` (over epochs and runs), ``inside``, ``below``, ``above``
    (shares of the epochs whose run-average lies inside the band, below and above it), ``with_gnss``
    and ``outage`` (mean NEES outside and inside the dead-reckoning windows) and ``per_run`` (each
    run's mean over the epochs)."""
    lo, hi = nees_band(len(runs))
    n = min(len(r[0]) for r in runs)
    q = np.array([r[1][:n] for r in runs])
    in_outage = runs[0][2][:n]
    good = np.all(np.isfinite(q), axis=0)
    avg = q[:, good].mean(axis=0)
    return {"epochs": int(good.sum()), "mean": float(avg.mean()), "inside": float(np.mean((avg >= lo) & (avg <= hi))),
            "below": float(np.mean(avg < lo)), "above": float(np.mean(avg > hi)),
            "with_gnss": float(avg[~in_outage[good]].mean()), "outage": float(avg[in_outage[good]].mean()),
            "per_run": q[:, good].mean(axis=1)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--scale-factors", action="store_true", help="the 21-state filter (scale-factor states)")
    ap.add_argument("--misalignment", action="store_true",
                    help="the filter given the preset's misalignment (gyro_misalignment_rad, accel_misalignment_rad)")
    ap.add_argument("--gyro-coupling", action="store_true",
                    help="the gyro coupling states (x and y from the z rate), prior sigma the preset's misalignment")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override (repeatable)")
    ap.add_argument("--breakdown", action="store_true",
                    help="also the NEES by phase and component (position, velocity, attitude)")
    args = ap.parse_args(argv)
    if args.gyro_coupling:
        args.set.append(GYRO_COUPLING_OVERRIDE)
    time_offsets = []
    outage_ends = {}
    per = monte_carlo(args.runs, args.scale_factors, args.set, args.breakdown, misalignment=args.misalignment,
                      time_offsets=time_offsets, outage_ends=outage_ends)
    print("%d runs; 95 %% band of the run-average NEES: %.2f .. %.2f (2 dof)" % ((args.runs,) + nees_band(args.runs)))
    print("| solution | epochs | mean NEES | inside the band | below | above | mean NEES with GNSS | in the outage |")
    print("|---|---|---|---|---|---|---|---|")
    for name, runs in per.items():
        b = band_summary(runs)
        print("| %s | %d | %.2f | %.1f %% | %.1f %% | %.1f %% | %.2f | %.2f |" % (
            name, b["epochs"], b["mean"], 100 * b["inside"], 100 * b["below"], 100 * b["above"], b["with_gnss"],
            b["outage"]))
        per_run = b["per_run"]
        print("    %s: per-run mean NEES median %.2f, runs above 10: %d of %d, largest %.1f (seed %d)" % (
            name, np.median(per_run), int(np.sum(per_run > 10.0)), len(per_run), per_run.max(),
            500 + int(np.argmax(per_run))))
        ends = np.array(outage_ends.get(name, []))
        if len(ends):
            print("    %s: horizontal error at the outage's last epoch: median %.2f, 90th percentile %.2f, max %.2f m"
                  % (name, np.median(ends), np.percentile(ends, 90), ends.max()))
    if time_offsets:
        # the simulator has no IMU time offset: each final estimate's NEES (tau / sigma)^2, 1 dof
        tau, sig = np.array(time_offsets).T
        lo, hi = nees_band(len(tau), 1)
        print("time-offset state (truth 0): estimates mean %+.4f s, RMS %.4f s, mean sigma %.4f s; mean NEES %.2f "
              "(95 %% band %.2f .. %.2f, 1 dof)" % (tau.mean(), np.sqrt(np.mean(tau ** 2)), sig.mean(),
                                                   np.mean((tau / sig) ** 2), lo, hi))
    if args.breakdown:
        for name, runs in per.items():
            print_breakdown(name, runs, args.runs)


if __name__ == "__main__":
    main()
