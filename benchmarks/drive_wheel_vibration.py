"""The wheel-vibration speedometer on the real car drive: order analysis, accuracy, drive rows.

1. **Order analysis** (the data behind :data:`hybridnav.sensors.wheel_vibration.DEFAULT_WEIGHTS`):
   the IMU rows as a run makes them (``scenarios/car-drive-15s.toml``: vehicle axes, the logging
   delay applied), interpolated onto 100 Hz, log power spectra of 4 s Hann windows every 0.5 s,
   whitened per frequency by their median over the drive, read at ``f = q * v`` (``v`` the RTK GNSS
   speed at the window's centre, ``q`` in Hz per m/s) and averaged over the windows above 4 m/s.
   Printed: per channel the five highest local peaks in ``q``; the wheel order ``q0`` fitted as
   the ``q`` in 0.4-0.7 maximising the sum over channels and harmonics 1-5 (the circumference
   ``1 / q0``); the line height of each channel and harmonic (peak within +-0.03 of ``h q0``
   minus the channel's median over ``q``), the table the default weights come from.
2. **Accuracy** of the causal estimator (scenario defaults: 4 s windows every 0.5 s), with the
   fitted circumference (so the scale is not what is measured), against the RTK GNSS speed at
   each window's centre: availability (of all windows and of those above 3 m/s), the median,
   p68 and p95 of |error|, the median error, the share of estimates more than 3 of their sigmas
   off, and the error's autocorrelation time (the first lag, over pairs of estimates both given,
   where the correlation falls below 1/e).
3. **Drive rows**: ``benchmarks/drive_tuning.py``'s machinery (15 s schedule with the smoother, 60 s
   schedule forward) with ``[imu.odometer] source = "vibration"`` and ``odometer = true`` at a few
   ``odometer_sigma_mps``, with a nominal circumference (1.90 m, the brief's "e.g. 1.9 m": a
   family car's tyre; 0.9 % above the fitted one) and with the fitted 1 / q0 (an upper bound: the
   filter has no odometer scale state in these rows); each with both ``vibration_stamp``s:
   ``available`` (causal: the estimate on the row that completes its window, half a window, 1.995
   s, after the time it describes; the filter not told the delay in these rows) and ``centre``
   (the rows held back half a window, the estimate on the row it describes: the filter reads the
   IMU 2 s ahead). Settings are judged by the NEES (the adoption rule: the three drive NEES in
   1.0-2.5), never by the outage errors alone.
4. **Drive rows with the odometer scale state and the delay** (``--delayed``: only these, beside the
   bundled row): the nominal circumference with ``odometer_scale_sigma = 0.02`` at odometer sigma 0.1 /
   0.2 / 0.3, causal (``available``, the filter told ``odometer_delay_s`` = the estimator's delay, its
   speed then predicted from the filter's own history) and centre-stamped; with the scale estimate
   and the odometer updates the filter refused for want of history.

Usage: ``.venv/bin/python benchmarks/drive_wheel_vibration.py [--no-drive] [--delayed]``
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hybridnav.core.stream import IM_ACC, IM_GYRO, IM_T
from hybridnav.runner import load_scenario_for_run
from hybridnav.runner.sources import imu_source
from hybridnav.sensors.rtklib import read_pos
from hybridnav.sensors.wheel_vibration import CHANNELS, WheelVibrationEstimator

sys.path.insert(0, str(Path(__file__).resolve().parent))
from drive_tuning import P, SCENARIOS, measure  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "gnss_imu" / "drive_0708"
NOMINAL_CIRCUMFERENCE_M = 1.90
RATE_HZ = 100.0
WINDOW_N, HOP_N, NFFT = 400, 50, 4096
HARMONICS = 5


def drive_rows():
    """The drive's IMU rows as a run makes them (vehicle axes) and the GNSS (t_s, horizontal speed)."""
    scenario, _ = load_scenario_for_run(SCENARIOS["15s"], data_dir=DATA)
    rows = np.concatenate(list(imu_source(scenario, 0, scenario.imus[0], None).blocks()))
    pos = read_pos(DATA / "gnss_1934_sf.pos")
    return rows, pos["t_s"], np.hypot(pos["vel_north_mps"], pos["vel_east_mps"])


def order_analysis(rows, t_gnss_s, speed_mps):
    """Per channel the mean whitened log power at ``q * v`` over the windows above 4 m/s: (q, curves)."""
    t = rows[:, IM_T]
    t_u = np.arange(t[0], t[-1], 1.0 / RATE_HZ)
    starts = np.arange(0, len(t_u) - WINDOW_N, HOP_N)
    freq_hz = np.fft.rfftfreq(NFFT, 1.0 / RATE_HZ)
    v = np.interp(t_u[starts + WINDOW_N // 2], t_gnss_s, speed_mps)
    moving = v > 4.0
    q = np.linspace(0.2, 3.0, 561)
    hann = np.hanning(WINDOW_N)
    curves = []
    for col in (IM_ACC, IM_ACC + 1, IM_ACC + 2, IM_GYRO, IM_GYRO + 1, IM_GYRO + 2):
        x = np.interp(t_u, t, rows[:, col])
        seg = np.stack([x[s:s + WINDOW_N] for s in starts])
        seg = (seg - seg.mean(axis=1, keepdims=True)) * hann
        log_power = np.log(np.abs(np.fft.rfft(seg, NFFT, axis=1)) ** 2 + 1e-30)
        log_power -= np.median(log_power, axis=0, keepdims=True)
        curves.append(np.mean([np.interp(q * v[j], freq_hz, log_power[j]) for j in np.flatnonzero(moving)],
                              axis=0))
    return q, np.array(curves), int(moving.sum())


def print_order_analysis(q, curves, n_windows):
    print("## Order analysis (%d windows of 4 s above 4 m/s; whitened log power at q x GNSS speed)" % n_windows)
    for name, c in zip(CHANNELS, curves):
        peaks = np.flatnonzero((c[1:-1] > c[:-2]) & (c[1:-1] >= c[2:])) + 1
        top = peaks[np.argsort(c[peaks])[::-1][:5]]
        print("  %-7s peaks at q = %s Hz per m/s (heights %s; median %.2f)" % (
            name, ", ".join("%.3f" % x for x in q[top]), ", ".join("%.2f" % x for x in c[top]), np.median(c)))
    fine = np.linspace(0.4, 0.7, 3001)
    total = [sum(np.interp(h * f, q, c) for c in curves for h in range(1, HARMONICS + 1)) for f in fine]
    q0 = float(fine[int(np.argmax(total))])
    print("  wheel order q0 = %.4f Hz per m/s: circumference %.4f m" % (q0, 1.0 / q0))
    print("  line heights (peak within +-0.03 of h q0 minus the channel's median), harmonics 1-%d:" % HARMONICS)
    for name, c in zip(CHANNELS, curves):
        heights = [c[np.abs(q - h * q0) < 0.03].max() - np.median(c) for h in range(1, HARMONICS + 1)]
        print("  %-7s %s" % (name, "  ".join("%.2f" % x for x in heights)))
    return q0


def autocorrelation_time_s(err, given, hop_s):
    """The first lag where the correlation of the error over pairs of given windows falls below 1/e."""
    e = np.where(given, err - np.mean(err[given]), np.nan)
    var = np.nanmean(e ** 2)
    for lag in range(1, 200):
        prod = e[:-lag] * e[lag:]
        ok = np.isfinite(prod)
        if ok.sum() < 10:
            return None
        if np.mean(prod[ok]) / var < np.exp(-1.0):
            return lag * hop_s
    return None


def print_accuracy(rows, t_gnss_s, speed_mps, circumference_m):
    est = WheelVibrationEstimator(circumference_m, RATE_HZ, keep_trace=True)
    t0 = time.perf_counter()
    est.push(rows)
    seconds = time.perf_counter() - t0
    tr = est.trace()
    truth = np.interp(tr.t_centre_s, t_gnss_s, speed_mps)
    g = tr.given
    err = tr.speed_mps - truth
    abs_err = np.abs(err[g])
    print("\n## Accuracy against the RTK GNSS speed (circumference %.4f m, 4 s windows every 0.5 s)" % circumference_m)
    print("  windows %d, moving %d, with a line %d, estimates %d; %.1f s for %.0f s of data" % (
        est.n_windows, est.n_moving, est.n_line, est.n_estimates, seconds, rows[-1, IM_T] - rows[0, IM_T]))
    print("  availability: %.1f %% of the windows, %.1f %% of those above 3 m/s; estimates below 2 m/s: %d" % (
        100 * g.mean(), 100 * g[truth > 3.0].mean(), int((g & (truth < 2.0)).sum())))
    print("  |error| median %.3f, p68 %.3f, p95 %.3f m/s; median error %+.3f m/s; sigma median %.3f m/s" % (
        np.median(abs_err), np.percentile(abs_err, 68), np.percentile(abs_err, 95), np.median(err[g]),
        np.median(tr.sigma_mps[g])))
    print("  beyond 3 sigma: %.1f %% (%d); error autocorrelation time: %s s; delay %.3f s" % (
        100 * np.mean(abs_err > 3 * tr.sigma_mps[g]), int(np.sum(abs_err > 3 * tr.sigma_mps[g])),
        autocorrelation_time_s(err, g, 0.5), est.delay_s))
    return est


def print_drive_rows(rows, q0, work, delay_s, delayed_only=False):
    print("\n## Drive rows (benchmarks/drive_tuning.py: 15 s schedule smoothed, 60 s forward)")
    print("| setting | 15 s median | 15 s max | 60 s median | 60 s max | NEES forward | NEES smoothed | "
          "NEES forward (60 s sched.) | odometer updates | no history | scale (15 s run) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    steps = [("bundled (no odometer)", [])]
    if not delayed_only:
        steps += _circumference_steps(q0)
    steps += _delayed_steps(delay_s)
    for i, (name, sets) in enumerate(steps):
        r = measure(sets, work / str(i))
        st = _ins15_stats(work / str(i) / "15s" / "run.json")
        scale = ("%+.4f +- %.4f" % (st["odometer_scale"], st["odometer_scale_sigma"]) if "odometer_scale" in st
                 else "")
        print("| %s | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %s | %s | %s |" % (
            name, np.median(r["15s"]), r["15s"].max(), np.median(r["60s"]), r["60s"].max(), r["nees_forward"],
            r["nees_smoothed"], r["nees_forward_60s"], st.get("odometer_updates"), st.get("odometer_no_history"),
            scale), flush=True)


def _delayed_steps(delay_s):
    """The nominal circumference with the odometer scale state, causal with the delay told and centre-stamped."""
    steps = []
    base = ["imu.odometer.source=vibration", "imu.odometer.wheel_circumference_m=%.5f" % NOMINAL_CIRCUMFERENCE_M,
            P + "odometer=true", P + "odometer_scale_sigma=0.02"]
    for sigma in ("0.1", "0.2", "0.3"):
        steps.append(("vibration, causal, delay %.3f s, scale state 0.02, sigma %s" % (delay_s, sigma),
                      base + ["imu.odometer.vibration_stamp=available", P + "odometer_delay_s=%.6f" % delay_s,
                              P + "odometer_sigma_mps=" + sigma]))
    for sigma in ("0.1", "0.2", "0.3"):
        steps.append(("vibration, centre stamp, scale state 0.02, sigma %s" % sigma,
                      base + ["imu.odometer.vibration_stamp=centre", P + "odometer_sigma_mps=" + sigma]))
    return steps


def _circumference_steps(q0):
    steps = []
    for label, c in (("nominal %.2f m" % NOMINAL_CIRCUMFERENCE_M, NOMINAL_CIRCUMFERENCE_M),
                     ("fitted %.4f m" % (1.0 / q0), 1.0 / q0)):
        for sigma in ("0.1", "0.2", "0.3"):
            steps.append(("vibration, %s, sigma %s" % (label, sigma),
                          ["imu.odometer.source=vibration", "imu.odometer.wheel_circumference_m=%.5f" % c,
                           P + "odometer=true", P + "odometer_sigma_mps=" + sigma]))
        for sigma in ("0.1", "0.2", "0.3"):
            steps.append(("vibration, centre stamp, %s, sigma %s" % (label, sigma),
                          ["imu.odometer.source=vibration", "imu.odometer.wheel_circumference_m=%.5f" % c,
                           "imu.odometer.vibration_stamp=centre", P + "odometer=true",
                           P + "odometer_sigma_mps=" + sigma]))
    return steps


def _ins15_stats(run_json):
    import json
    return json.loads(Path(run_json).read_text())["stats"]["ins15"]["imu"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-drive", action="store_true", help="only the order analysis and the accuracy")
    ap.add_argument("--delayed", action="store_true",
                    help="of the drive rows only the bundled one and those with the scale state and the delay")
    args = ap.parse_args(argv)
    rows, t_gnss_s, speed_mps = drive_rows()
    q, curves, n = order_analysis(rows, t_gnss_s, speed_mps)
    q0 = print_order_analysis(q, curves, n)
    est = print_accuracy(rows, t_gnss_s, speed_mps, 1.0 / q0)
    if not args.no_drive:
        with tempfile.TemporaryDirectory() as tmp:
            print_drive_rows(rows, q0, Path(tmp), est.delay_s, delayed_only=args.delayed)


if __name__ == "__main__":
    main()
