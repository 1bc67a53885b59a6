"""What each strapdown setting buys on the real car drive: the tuning table of docs/results.md.

Runs ``scenarios/car-drive-15s.toml`` and ``car-drive-60s.toml`` (ins15, forward and RTS
smoothed) through the runner with ``--set`` overrides for each step, cumulatively, and prints per
step: the horizontal error at the end of the 11 outages of 15 s and the 3 of 60 s (median, max),
and the mean horizontal NEES over the run (``metrics.json`` ``nees_horizontal_mean``: the
RTK-fixed epochs, outages and GNSS-on alike; 2 degrees of freedom) of the forward filter and
of the smoother, both on the 15 s schedule.

Usage: ``.venv/bin/python benchmarks/drive_tuning.py [--tried] [--grid] [--nhc-lever] [--move-off] [--mount] [--alone] [--step NAME=KEY=VALUE,KEY=VALUE ...]``
(without options: the cumulative table of docs/results.md; ``--tried``: the changes tried on
top of the bundled scenarios one at a time; ``--grid``: the 24 settings the bundled ones were
chosen from, by their NEES alone: forward on both schedules and smoothed in 1.0-2.5;
``--nhc-lever``: NHC lever arms from the IMU to the rear axle, each alone on the bundled
scenarios; ``--move-off``: the rows of docs/results.md "The z-gyro bias at the move-off";
``--mount``: the mount misalignment states of three priors, each alone on the bundled scenarios,
with the final estimated angles of each run).  The last step of the cumulative table is a
change tried and not kept, added to the bundled settings.
"""

import argparse
import json
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hybridnav.evaluation import errors_from_columns
from hybridnav.io.csv_formats import read_reference_csv, read_solution_csv
from hybridnav.runner import load_scenario_for_run, run_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = {"15s": ROOT / "scenarios" / "car-drive-15s.toml", "60s": ROOT / "scenarios" / "car-drive-60s.toml"}
P = "imu.filter.ins15."
#: the steps of the table, each adding its overrides to the previous ones (the first: as bundled)
STEPS = [
    ("issue 6's settings (heading at 1 m/s, floor 0.05 m, gyro 0.152 deg/s/rtHz, NHC 0.3 m/s)",
     [P + "heading_speed_mps=1.0", P + "fix_sigma_floor_m=0.05", P + "gyro_arw_degps_rthz=0.152",
      P + "nhc_sigma_mps=0.3"]),
    ("+ heading at 5 sigmas of the GNSS velocity (heading_speed_mps = 0)", [P + "heading_speed_mps=0"]),
    ("+ GNSS position floor 0.03 m", [P + "fix_sigma_floor_m=0.03"]),
    ("+ gyro noise 0.22 deg/s/rtHz", [P + "gyro_arw_degps_rthz=0.22"]),
    ("+ NHC sigma 0.5 m/s (= the scenarios as bundled)", [P + "nhc_sigma_mps=0.5"]),
    ("tried, not kept: + scale-factor states (21)", [P + "scale_factors=true"]),
]
#: the consistency grid (``--grid``): every combination, each alone over issue 6's settings
GRID = [("floor %s, vfloor %s, gyro %s, NHC %s" % (fl, vf, arw, nhc),
         [P + "heading_speed_mps=0", P + "fix_sigma_floor_m=%s" % fl, P + "vel_sigma_floor_mps=%s" % vf,
          P + "gyro_arw_degps_rthz=%s" % arw, P + "nhc_sigma_mps=%s" % nhc])
        for fl in ("0.03", "0.05") for vf in ("0.1", "0.15") for arw in ("0.152", "0.22", "0.3")
        for nhc in ("0.3", "0.5")]
#: tried on top of the bundled scenarios, each alone (``--tried``)
TRIED = [
    ("bundled", []),
    ("+ scale-factor states (21 states)", [P + "scale_factors=true"]),
    ("+ IMU time offset estimated from the data (-0.075 s)", ["imu.time_offset_s=estimate"]),
    ("+ GNSS velocity floor 0.15 m/s", [P + "vel_sigma_floor_mps=0.15"]),
    ("+ gyro noise 0.3 deg/s/rtHz", [P + "gyro_arw_degps_rthz=0.3"]),
    ("+ accelerometer noise 2800 ug/rtHz", [P + "accel_vrw_ug_rthz=2800"]),
    ("+ stationary detector: mean rate below 0.1 rad/s, specific force within 0.6 m/s^2 of g", [P + "static_gyro_mean_max_radps=0.1",
                                                                   P + "static_acc_tol_mps2=0.6"]),
    # 2026-12-24, after the levelling fix (docs/results.md, "The first 15 s outage after the levelling fix")
    ("+ accelerometer turn-on bias sigma 10 mg (the upstream configuration's 0.1 m/s^2)",
     [P + "accel_bias_sigma0_mg=10"]),
    # the Gauss-Markov biases (0.5 mg and 10 deg/h over 300 s) as random walks of the same driving
    # noise (2 sigma^2 / tau): tau 1e6 s, sigma x sqrt(1e6 / 300); the turn-on uncertainty no longer decays
    ("+ biases as random walks (tau 1e6 s, the same driving noise)",
     [P + "bias_tau_s=1e6", P + "accel_bias_instability_ug=28868", P + "gyro_bias_instability_degph=577.4"]),
    ("+ NHC vertical sigma 0.4 m/s (the vertical body velocity's white equivalent)",
     [P + "nhc_vertical_sigma_mps=0.4"]),
]

#: the first 60 s outage after the detector's vertical-rate test (``--move-off``; docs/results.md, "The
#: z-gyro bias at the move-off"), each alone on the bundled scenarios: the test off (1000 deg/s never
#: fails), a looser vertical NHC (the along-track error is its position corrections on a crest), the
#: mounting pitch +-0.47 deg (the smoothed forward accelerometer bias, 8.2 mg, seen as a pitch through g)
MOVE_OFF = [
    ("bundled", []),
    ("without the vertical-rate test", [P + "static_yaw_rate_tol_degps=1000"]),
    ("+ NHC vertical sigma 1.0 m/s", [P + "nhc_vertical_sigma_mps=1.0"]),
    ("+ NHC vertical sigma 2.0 m/s", [P + "nhc_vertical_sigma_mps=2.0"]),
    ("+ NHC lateral sigma 1.0 m/s (vertical 0.5)", [P + "nhc_sigma_mps=1.0", P + "nhc_vertical_sigma_mps=0.5"]),
    ("+ mounting pitch -6.32 deg (upstream -6.79 + 0.47)", ["imu.misalignment_deg=[0.0, -6.32, 5.35]"]),
    ("+ mounting pitch -5.85 deg", ["imu.misalignment_deg=[0.0, -5.85, 5.35]"]),
    ("+ mounting pitch -7.26 deg", ["imu.misalignment_deg=[0.0, -7.26, 5.35]"]),
]

#: the mount misalignment states (``--mount``), each alone on the bundled scenarios: the prior of a mount
#: known from a drawing or a tape measure (1 deg), of a careful measurement (0.5 deg) and of a rough
#: one (2 deg); then 1 deg with a random walk of 0.5 deg/sqrt(h) (a mount that settles on its rubber)
MOUNT = [("bundled", [])] + [
    ("+ mount states, prior %s deg" % sig, [P + "mount_misalignment_sigma_deg=[%s, %s]" % (sig, sig)])
    for sig in ("0.5", "1.0", "2.0")] + [
    ("+ mount states, prior 1.0 deg, random walk 0.5 deg/rth",
     [P + "mount_misalignment_sigma_deg=[1.0, 1.0]", P + "mount_misalignment_rw_degprth=0.5"])] + [
    # a user's given mount off by a degree: the upstream misalignment's pitch or yaw moved by 1 deg, without
    # and with the states (prior 1 deg)
    (name + states, ["imu.misalignment_deg=%s" % angles] + sets)
    for name, angles in (("given pitch off by 1 deg (-5.79)", "[0.0, -5.79, 5.35]"),
                         ("given yaw off by 1 deg (6.35)", "[0.0, -6.79, 6.35]"))
    for states, sets in (("", []), (", + mount states 1.0 deg", [P + "mount_misalignment_sigma_deg=[1.0, 1.0]"]))]

#: NHC lever arms (``--nhc-lever``): IMU -> the middle of the rear axle, body axes (forward, right,
#: down) [m], each alone on the bundled scenarios.  The data README gives the IMU 0.65 m above the
#: system origin and no forward offset from it; where the origin sits against the rear axle is not
#: given: first the origin taken as the rear axle's middle (the IMU 0.65 m straight above it), then
#: the forward offset over a car's plausible range (a roof IMU 0.5-2 m ahead of the rear axle, or
#: up to 1 m behind it), the axle 1.2 m below a roof IMU (or at its height)
NHC_LEVERS = [("bundled (NHC at the IMU)", [])] + [
    ("+ NHC lever arm [%s, 0, %s] m" % (x, z), [P + "nhc_lever_arm_b_m=[%s, 0.0, %s]" % (x, z)])
    for x, z in (("0.0", "0.65"), ("1.0", "1.2"), ("0.5", "1.2"), ("0.0", "1.2"), ("-0.5", "1.2"), ("-1.0", "1.2"),
                 ("-1.5", "1.2"), ("-2.0", "1.2"), ("0.5", "0.0"), ("-0.5", "0.0"), ("-1.0", "0.0"))]


def run_once(schedule, overrides, out_dir, smooth):
    """(metrics.json, seconds, NEES split, the optional states' estimates) of one run."""
    scenario, text = load_scenario_for_run(SCENARIOS[schedule], overrides=overrides)
    t = time.perf_counter()
    result = run_scenario(scenario, out_dir, scenario_text=text, overrides=overrides, smooth=smooth,
                          overwrite=True)
    seconds = time.perf_counter() - t
    return (json.loads((result.out_dir / "metrics.json").read_text()), seconds, nees_split(result, scenario),
            state_estimates(result.out_dir / "run.json"))


def state_estimates(run_json):
    """The optional states' final estimates in run.json ``stats.ins15``, where they are on: ``{"mount": {imu:
    mount_misalignment}, "time_offset": {imu: (estimate_s, sigma_s)}}``."""
    stats = json.loads(Path(run_json).read_text()).get("stats", {}).get("ins15", {})
    return {"mount": {imu: st["mount_misalignment"] for imu, st in stats.items() if "mount_misalignment" in st},
            "time_offset": {imu: (st["time_offset_estimate_s"], st["time_offset_sigma_s"])
                            for imu, st in stats.items() if "time_offset_estimate_s" in st}}


def nees_split(result, scenario):
    """Mean horizontal NEES (the metrics' diagonal form, at the reference epochs) with GNSS and inside
    the outages, per solution."""
    imu = scenario.imus[0]
    lever = tuple(np.asarray(imu.lever_arm_b_m) - np.asarray(scenario.gnss.antenna_lever_arm_b_m))
    ref = dict(read_reference_csv(result.out_dir / "reference.csv").columns)
    out = {}
    for name, sol in result.solutions.items():
        err = errors_from_columns(dict(read_solution_csv(sol.path).columns), ref, lever_arm_b_m=lever)
        ok = err["valid"] & np.isfinite(err["horizontal_m"])
        q = (err["north_m"] / err["sigma_north_m"]) ** 2 + (err["east_m"] / err["sigma_east_m"]) ** 2
        inside = np.zeros(len(q), dtype=bool)
        for a, b, _ in result.windows:
            inside |= (err["t_s"] >= a) & (err["t_s"] < b)
        ok &= (err["sigma_north_m"] > 0) & (err["sigma_east_m"] > 0)
        out[name] = (float(np.mean(q[ok & ~inside])), float(np.mean(q[ok & inside])))
    return out


def end_errors_m(metrics, name, t_end_s):
    """Horizontal errors at ``t_end_s`` into each outage (the last checkpoint) for one solution."""
    return np.array([c["horizontal_m"] for c in metrics["checkpoints"]
                     if c["imu"] == name and c["t_into_outage_s"] == t_end_s])


def measure(overrides, work):
    """The row of one step: 15 s and 60 s end errors, the forward and smoothed NEES (15 s schedule)."""
    m15, s15, split, est15 = run_once("15s", overrides, work / "15s", smooth=True)
    m60, s60, _split60, est60 = run_once("60s", overrides, work / "60s", smooth=False)
    e15 = end_errors_m(m15, "imu-ins15", 15.0)
    e60 = end_errors_m(m60, "imu-ins15", 60.0)
    return {
        "15s": e15, "60s": e60,
        "nees_forward": m15["summary"]["imu-ins15"]["nees_horizontal_mean"],
        "nees_smoothed": m15["summary"]["imu-ins15_smoothed"]["nees_horizontal_mean"],
        "nees_forward_60s": m60["summary"]["imu-ins15"]["nees_horizontal_mean"],
        "seconds": s15 + s60, "split": split,
        "mount": {"15s": est15["mount"], "60s": est60["mount"]},
        "time_offset": {"15s": est15["time_offset"], "60s": est60["time_offset"]},
    }


def parse_step(text):
    """``NAME=KEY=VALUE,KEY=VALUE``: the commas inside a list value (``KEY=[1, 2]``) do not split."""
    name, _, sets = text.partition("=")
    return name, [s.strip() for s in re.split(r",(?![^\[]*\])", sets) if s.strip()]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step", action="append", type=parse_step, help="NAME=KEY=VALUE,KEY=VALUE (cumulative)")
    ap.add_argument("--alone", action="store_true", help="each --step on its own over the first (not cumulative)")
    ap.add_argument("--tried", action="store_true", help="the TRIED table: each change alone on the bundled scenarios")
    ap.add_argument("--grid", action="store_true", help="the 24-point consistency grid (each alone)")
    ap.add_argument("--nhc-lever", action="store_true", help="the NHC lever arms to the rear axle (each alone)")
    ap.add_argument("--move-off", action="store_true", help="the first 60 s outage after the move-off fix (each alone)")
    ap.add_argument("--mount", action="store_true", help="the mount misalignment states of three priors (each alone)")
    args = ap.parse_args(argv)
    steps = args.step or (TRIED if args.tried else [STEPS[0]] + GRID if args.grid
                          else NHC_LEVERS if args.nhc_lever else MOVE_OFF if args.move_off
                          else MOUNT if args.mount else STEPS)
    args.alone = args.alone or args.tried or args.grid or args.nhc_lever or args.move_off or args.mount
    print("| step | 15 s median | 15 s max | 60 s median | 60 s max | NEES forward | NEES smoothed | "
          "NEES forward (60 s sched.) |")
    print("|---|---|---|---|---|---|---|---|")
    acc = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, sets) in enumerate(steps):
            overrides = (steps[0][1] + sets) if args.alone else (acc + sets)
            if not args.alone:
                acc = overrides
            r = measure(overrides, Path(tmp) / str(i))
            print("| %s | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f |" % (
                name, np.median(r["15s"]), r["15s"].max(), np.median(r["60s"]), r["60s"].max(),
                r["nees_forward"], r["nees_smoothed"], r["nees_forward_60s"]), flush=True)
            print("    15 s: %s; 60 s: %s  (%s; %.1f s)" % (
                " ".join("%.2f" % e for e in r["15s"]), " ".join("%.2f" % e for e in r["60s"]),
                ", ".join(overrides) or "no overrides", r["seconds"]), file=sys.stderr, flush=True)
            print("    NEES with GNSS / in the outages: %s" % "; ".join(
                "%s %.2f / %.2f" % (k, a, b) for k, (a, b) in r["split"].items()), file=sys.stderr, flush=True)
            for schedule, per_imu in r["mount"].items():
                for imu, m in per_imu.items():
                    print("    mount estimate (%s, %s, forward at the end): pitch %+.3f +- %.3f deg, "
                          "yaw %+.3f +- %.3f deg" % (schedule, imu, m["pitch_deg"], m["pitch_sigma_deg"],
                                                     m["yaw_deg"], m["yaw_sigma_deg"]), flush=True)
            for schedule, est in r["time_offset"].items():
                for imu, (offset_s, sigma_s) in est.items():
                    print("    time offset (%s schedule, %s): %+.4f s, sigma %.4f s" % (schedule, imu, offset_s,
                                                                                      sigma_s),
                          file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
