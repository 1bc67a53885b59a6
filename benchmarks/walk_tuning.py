"""The real walk's IMU time offset and consistency: docs/results.md, "The walk".

``--offsets``: the IMU time offset scanned (``imu.time_offset_s``, on top of the bundled scenario),
each with the horizontal RMS of the forward filter against the RTK-fixed fixes with GNSS on
throughout, the residual the offset is chosen by (the walk is below the 2 m/s that
``time_offset_s = "estimate"`` needs), and the four NEES below.  Without it:

Runs ``scenarios/walk-10s.toml`` (10 s outages) and the same with GNSS on throughout, each with
the RTS smoother, for every pair of ``fix_sigma_floor_m`` x ``vel_sigma_floor_mps`` below, and
prints per setting: the mean horizontal NEES (``metrics.json`` ``nees_horizontal_mean``, the
RTK-fixed epochs, 2 degrees of freedom, 2 consistent) of the forward filter and of the smoother on
both schedules, the outage errors at 5 and 10 s (the RTK-fixed checkpoints) and the GNSS-on
horizontal RMS.  The settings are judged by the NEES alone (all four in 1.0-2.5), the rule the car
drive's were chosen by (``drive_tuning.py --grid``), not by the outage errors.  With
``--alignments`` each setting is run with each ``heading_alignment`` given (``course``,
``velocity_match``; default: the scenario's own), and the row also says when the heading became
known (``run.json`` ``heading_init_t_s``, from the filter's start, GNSS on; "never": not at all).

Usage: ``.venv/bin/python benchmarks/walk_tuning.py [--offsets [S ...]] [--floors-m A B ...] [--vel-floors-mps A B ...]
[--alignments A ...]``
"""

import argparse
import json
import tempfile
from pathlib import Path

from hybridnav.runner import load_scenario_for_run, run_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "walk-10s.toml"
P = "imu.filter.ins15."
GNSS_ON = "outage_schedule.first_start_after_first_epoch_s=10000"


def run_once(overrides, out_dir):
    """metrics.json of one smoothed run, and when its heading became known after the filter's start
    [s] (None: never)."""
    scenario, text = load_scenario_for_run(SCENARIO, overrides=overrides)
    result = run_scenario(scenario, out_dir, scenario_text=text, overrides=overrides, smooth=True, overwrite=True)
    st = json.loads((result.out_dir / "run.json").read_text())["stats"]["ins15"]["imu"]
    heading_s = None if st["heading_init_t_s"] is None else st["heading_init_t_s"] - st["init_t_s"]
    return json.loads((result.out_dir / "metrics.json").read_text()), heading_s


def row(overrides, work):
    """``(nees, ends, rms, heading_s)``: the four NEES, the outage errors at 5 and 10 s, the GNSS-on RMS
    and when the GNSS-on run's heading became known."""
    outages, _h = run_once(overrides, work / "outages")
    gnss_on, heading_s = run_once(overrides + [GNSS_ON], work / "gnss_on")
    nees = [m["summary"][name]["nees_horizontal_mean"] for m in (outages, gnss_on)
            for name in ("imu-ins15", "imu-ins15_smoothed")]
    ends = {t: [c["horizontal_m"] for c in outages["checkpoints"]
                if c["imu"] == "imu-ins15" and c["t_into_outage_s"] == t] for t in (5.0, 10.0)}
    rms = gnss_on["summary"]["imu-ins15"]["horizontal_rms_m"]
    return nees, ends, rms, heading_s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--floors-m", type=float, nargs="+", default=[0.05, 0.1, 0.2])
    ap.add_argument("--vel-floors-mps", type=float, nargs="+", default=[0.1, 0.2])
    ap.add_argument("--alignments", nargs="+", default=[None], choices=["course", "velocity_match"],
                    help="heading_alignment of each row (default: the scenario's)")
    ap.add_argument("--offsets", type=float, nargs="*", default=None,
                    help="scan the IMU time offset [s] instead (default -0.125 .. 0.1 in 25 ms steps)")
    args = ap.parse_args(argv)
    if args.offsets is not None:
        offsets = args.offsets or [round(-0.125 + 0.025 * k, 3) for k in range(10)]
        print("| IMU time offset [s] | GNSS-on horizontal RMS, forward [m] | NEES forward / smoothed, 10 s outages | "
              "NEES forward / smoothed, GNSS on | consistent (all in 1.0-2.5) | outage errors at 5 s [m] | at 10 s [m] |")
        print("|---|---|---|---|---|---|---|")
        with tempfile.TemporaryDirectory() as tmp:
            for offset in offsets:
                nees, ends, rms, _h = row(["imu.time_offset_s=%g" % offset], Path(tmp))
                ok = all(1.0 <= q <= 2.5 for q in nees)
                print("| %g | %.4f | %.2f / %.2f | %.2f / %.2f | %s | %s | %s |" % (
                    offset, rms, *nees, "yes" if ok else "no",
                    ", ".join("%.2f" % e for e in ends[5.0]), ", ".join("%.2f" % e for e in ends[10.0])), flush=True)
        return 0
    print("| heading alignment | fix floor [m] | velocity floor [m/s] | heading known after [s] | NEES forward / "
          "smoothed, 10 s outages | NEES forward / smoothed, GNSS on | consistent (all in 1.0-2.5) | "
          "outage errors at 5 s [m] | at 10 s [m] | GNSS-on RMS [m] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for alignment in args.alignments:
            chosen = [] if alignment is None else [P + "heading_alignment=" + alignment]
            for floor in args.floors_m:
                for vel in args.vel_floors_mps:
                    nees, ends, rms, heading_s = row(
                        chosen + [P + "fix_sigma_floor_m=%g" % floor, P + "vel_sigma_floor_mps=%g" % vel], Path(tmp))
                    ok = all(1.0 <= q <= 2.5 for q in nees)
                    print("| %s | %g | %g | %s | %.2f / %.2f | %.2f / %.2f | %s | %s | %s | %.3f |" % (
                        alignment or "(scenario's)", floor, vel, "never" if heading_s is None else "%.2f" % heading_s,
                        *nees, "yes" if ok else "no", ", ".join("%.2f" % e for e in ends[5.0]),
                        ", ".join("%.2f" % e for e in ends[10.0]), rms), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
