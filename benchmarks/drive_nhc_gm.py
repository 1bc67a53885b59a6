"""The NHC's violation on the real car drive as Gauss-Markov states: their figures from the data, then the drive.

1. **The statistics** (what ``nhc_gm_sigma_mps`` and ``nhc_correlation_s`` are chosen from, not
   the outage errors): ``scenarios/car-drive-60s.toml`` with GNSS throughout (its
   ``[outage_schedule]`` left out), the NHC off and the RTS smoother on with an epoch every 0.1 s
   (the NHC's rate; the default 0.25 s grid hides the fast part); the smoothed state's
   vehicle-frame velocity of the NHC point, ``C_bn v_n`` (the log's samples are rotated into
   vehicle axes by the source, so ``C_vb = I``; the bundled ``nhc_lever_arm_b_m`` is 0, the point
   is the IMU, and the script refuses another arm), resampled at 10 Hz over the moving part of
   the drive (speed above 2 m/s): per axis (lateral, vertical) the mean, the RMS, the standard
   deviation about the mean and the lag where the autocorrelation of the mean-removed series (over
   the pairs of moving samples) first falls to ``1/e`` (a first-order Gauss-Markov process's
   correlation time); then the same split in two: the slow part (the 1 s centred moving mean),
   its std and 1/e lag, and the fast rest, its std, integral correlation time and the white noise
   of the same low-frequency power at 10 Hz (``std sqrt(2 tau / 0.1 s)``, at least the std).
2. **The drive**: the row of ``benchmarks/drive_tuning.py`` (15 s outages' median and max at
   15 s, the 60 s outages' median and max at 60 s, the mean horizontal NEES forward and smoothed
   on the 15 s schedule and forward on the 60 s one) and the first 60 s outage's along- and
   cross-track error every 15 s, for the scenarios as bundled, with the Gauss-Markov states of
   the std and 1/e lag (the NHC's white sigmas as bundled), and with those of the slow part and
   the fast rest's white equivalent as the NHC's white sigmas (or the states of ``--gm`` alone).

Usage: ``.venv/bin/python benchmarks/drive_nhc_gm.py [--set KEY=VALUE ...] [--gm LAT_S VERT_S LAT_MPS VERT_MPS]
[--stats-only]`` (``--set``: overrides for every run; ``--gm``: the correlation times and
sigmas instead of part 1's).
"""

import argparse
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

from hybridnav.core import ins15 as k
from hybridnav.core.rotation import dcm_from_quat
from hybridnav.fusion import ins as ins_module

from drive_outage_split import _capturing_smooth, run  # noqa: E402  (the smoother history captured)
from drive_tuning import P, end_errors_m, run_once  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "car-drive-60s.toml"
STEP_S = 0.1  # the NHC's constraint_interval_s; the smoother's epochs are taken at it too
MIN_SPEED_MPS = 2.0
SLOW_S = 1.0  # the slow part: the centred moving mean over this long


def nhc_point_velocity_v(history):
    """``(t_s, v_v)``: the smoothed vehicle-frame velocity of the NHC point (module docstring) at each epoch."""
    noms = history["smoothed"]
    v_v = np.array([np.array(dcm_from_quat(tuple(x[k.NOM_Q:k.NOM_Q + 4]))).reshape(3, 3).T @ x[k.NOM_VEL:k.NOM_VEL + 3]
                    for x in noms])
    return history["t_s"], v_v


def one_over_e_lag_s(x, moving, step_s):
    """The first lag [s] where the autocorrelation of ``x`` over the pairs of moving samples falls to
    ``1/e`` (linear between the lags either side)."""
    s2 = np.mean(x[moving] ** 2)
    prev = 1.0
    for lag in range(1, len(x)):
        both = moving[:-lag] & moving[lag:]
        r = np.mean(x[:-lag][both] * x[lag:][both]) / s2
        if r <= np.exp(-1.0):
            return step_s * (lag - 1 + (prev - np.exp(-1.0)) / (prev - r))
        prev = r
    return float("inf")


def integral_time_s(x, moving, step_s):
    """The integral correlation time [s] of ``x`` over the pairs of moving samples: the autocorrelation
    summed until it first falls below zero (the trapezoid from lag 0)."""
    s2 = np.mean(x[moving] ** 2)
    acf = [1.0]
    for lag in range(1, len(x)):
        both = moving[:-lag] & moving[lag:]
        r = np.mean(x[:-lag][both] * x[lag:][both]) / s2
        if r < 0.0:
            break
        acf.append(r)
    return step_s * (sum(acf) - 0.5)


def axis_statistics(x, moving):
    """One axis (mean removed): its std and 1/e lag; the slow part (the ``SLOW_S`` centred moving mean)
    with its std and 1/e lag; the fast rest with its std, integral time and white equivalent at the
    grid's rate (``std sqrt(2 tau / dt)``, at least the std)."""
    k = int(round(SLOW_S / STEP_S))
    slow = np.convolve(x, np.ones(k) / k, mode="same")
    fast = x - slow
    tau_fast_s = integral_time_s(fast, moving, STEP_S)
    std_fast = fast[moving].std()
    return {"std_mps": x[moving].std(), "tau_s": one_over_e_lag_s(x, moving, STEP_S),
            "slow_std_mps": slow[moving].std(), "slow_tau_s": one_over_e_lag_s(slow, moving, STEP_S),
            "fast_std_mps": std_fast, "fast_tau_s": tau_fast_s,
            "fast_white_mps": std_fast * max(1.0, np.sqrt(2.0 * tau_fast_s / STEP_S))}


def statistics(history):
    """Per axis (lateral, vertical): mean, RMS and :func:`axis_statistics` over the moving part."""
    t_s, v_v = nhc_point_velocity_v(history)
    t = np.arange(t_s[0], t_s[-1], STEP_S)
    v = np.array([np.interp(t, t_s, v_v[:, i]) for i in range(3)]).T
    moving = np.hypot(v[:, 0], v[:, 1]) > MIN_SPEED_MPS
    out = {"moving_s": moving.sum() * STEP_S}
    for axis, name in ((1, "lateral"), (2, "vertical")):
        mean = v[moving, axis].mean()
        out[name] = dict(axis_statistics(v[:, axis] - mean, moving), mean_mps=mean,
                         rms_mps=np.sqrt(np.mean(v[moving, axis] ** 2)))
    return out


def data_statistics(overrides, work):
    """Part 1: the GNSS-on, NHC-off smoothed run and its statistics."""
    ins_module.Ins15Filter.smooth = _capturing_smooth(ins_module.Ins15Filter.smooth)
    text = SCENARIO.read_text()
    data_dir = (SCENARIO.resolve().parent / re.search(r'^data_dir = "(.*)"', text, re.M).group(1)).resolve()
    gnss_on = re.sub(r"^\[outage_schedule\][^\[]*", "", text, flags=re.M)
    history, _result, scenario = run(gnss_on, data_dir, list(overrides) + [P + "nhc=false",
                                     P + "smoother_interval_s=%g" % STEP_S], work / "gnss_on_no_nhc")
    if any(scenario.imus[0].filter.ins15.nhc_lever_arm_b_m):
        raise SystemExit("drive_nhc_gm.py: the statistics are of the IMU's velocity; nhc_lever_arm_b_m must be 0")
    return statistics(history)


def first_outage(metrics):
    """The first 60 s outage's (t into it, along-track, cross-track, horizontal) [s, m] of the forward filter."""
    return [(c["t_into_outage_s"], c["along_track_m"], c["cross_track_m"], c["horizontal_m"])
            for c in metrics["checkpoints"] if c["imu"] == "imu-ins15" and c["outage_index"] == 0]


def drive(name, overrides, work):
    m15, s15, _split = run_once("15s", overrides, work / "15s", smooth=True)
    m60, s60, _split60 = run_once("60s", overrides, work / "60s", smooth=False)
    e15 = end_errors_m(m15, "imu-ins15", 15.0)
    e60 = end_errors_m(m60, "imu-ins15", 60.0)
    print("| %s | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f |" % (
        name, np.median(e15), e15.max(), np.median(e60), e60.max(),
        m15["summary"]["imu-ins15"]["nees_horizontal_mean"],
        m15["summary"]["imu-ins15_smoothed"]["nees_horizontal_mean"],
        m60["summary"]["imu-ins15"]["nees_horizontal_mean"]), flush=True)
    print("    first 60 s outage (along / cross / horizontal [m]): %s" % "; ".join(
        "%.0f s %+.2f / %+.2f / %.2f" % row for row in first_outage(m60)), flush=True)
    print("    15 s: %s; 60 s: %s  (%s; %.1f s)" % (
        " ".join("%.2f" % e for e in e15), " ".join("%.2f" % e for e in e60), ", ".join(overrides) or "no overrides",
        s15 + s60), file=sys.stderr, flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[], help="KEY=VALUE overrides for every run")
    ap.add_argument("--gm", nargs=4, type=float, metavar=("LAT_S", "VERT_S", "LAT_MPS", "VERT_MPS"),
                    help="correlation times and sigmas instead of the statistics'")
    ap.add_argument("--stats-only", action="store_true", help="part 1 alone")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if args.gm is None or args.stats_only:
            st = data_statistics(args.set, work)
            print("GNSS on, NHC off, smoothed, %.0f s above %.0f m/s at %.0f Hz: vehicle-frame velocity of the "
                  "NHC point" % (st["moving_s"], MIN_SPEED_MPS, 1.0 / STEP_S))
            for name in ("lateral", "vertical"):
                s = st[name]
                print("    %s: mean %+.3f m/s, RMS %.3f m/s, std %.3f m/s, autocorrelation 1/e at %.2f s; slow part "
                      "(%.0f s mean) std %.3f m/s, 1/e at %.2f s; fast rest std %.3f m/s, integral time %.2f s, "
                      "white equivalent at %.0f Hz %.3f m/s" % (
                          name, s["mean_mps"], s["rms_mps"], s["std_mps"], s["tau_s"], SLOW_S, s["slow_std_mps"],
                          s["slow_tau_s"], s["fast_std_mps"], s["fast_tau_s"], 1.0 / STEP_S, s["fast_white_mps"]),
                      flush=True)
            lat, ver = st["lateral"], st["vertical"]
            gm = (lat["tau_s"], ver["tau_s"], lat["std_mps"], ver["std_mps"])
            split = (lat["slow_tau_s"], ver["slow_tau_s"], lat["slow_std_mps"], ver["slow_std_mps"],
                     lat["fast_white_mps"], ver["fast_white_mps"])
        else:
            gm, split = args.gm, None
        if args.stats_only:
            return
        print("| step | 15 s median | 15 s max | 60 s median | 60 s max | NEES forward | NEES smoothed | "
              "NEES forward (60 s sched.) |")
        print("|---|---|---|---|---|---|---|---|")
        drive("bundled", args.set, work / "bundled")
        drive("+ NHC Gauss-Markov states (tau %.3g / %.3g s, sigma %.3g / %.3g m/s)" % tuple(gm),
              args.set + gm_overrides(gm), work / "gm")
        if split is not None:
            drive("+ NHC Gauss-Markov states of the slow part (tau %.3g / %.3g s, sigma %.3g / %.3g m/s), white "
                  "part the fast rest's (%.3g / %.3g m/s)" % split, args.set + gm_overrides(split), work / "split")


def gm_overrides(gm):
    """``--set`` overrides of (tau lateral, vertical, sigma lateral, vertical[, white lateral, vertical])."""
    sets = [P + "nhc_correlation_s=[%.3g, %.3g]" % tuple(gm[0:2]), P + "nhc_gm_sigma_mps=[%.3g, %.3g]" % tuple(gm[2:4])]
    if len(gm) == 6:
        sets += [P + "nhc_sigma_mps=%.3g" % gm[4], P + "nhc_vertical_sigma_mps=%.3g" % gm[5]]
    return sets


if __name__ == "__main__":
    main()
