"""The figure of docs/results.md "The wheels in the IMU's vibration": the drive's lateral specific force
as a spectrogram, with the wheel order and its second harmonic drawn from the RTK GNSS speed.

The IMU rows as a run makes them (``benchmarks/drive_wheel_vibration.py`` ``drive_rows``: vehicle axes, the
logging delay applied), interpolated onto 100 Hz; log power of 4 s Hann windows every 0.25 s, whitened per
frequency by its median over the drive (the engine's and the body's fixed lines fall out); over it the
lines ``h q0 v`` for h = 1, 2 with ``q0`` the order analysis's 0.531 Hz per m/s and ``v`` the GNSS speed,
and the estimates of the causal speedometer (scenario defaults, the fitted circumference) as
``q0 v_estimate``, with the 15 s schedule's GNSS-denied windows marked along the bottom.

Usage: ``.venv/bin/python benchmarks/drive_wheel_order_figure.py [--out docs/images/drive_wheel_order.png]``
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from drive_wheel_vibration import RATE_HZ, drive_rows, order_analysis, print_order_analysis  # noqa: E402

from hybridnav.core.stream import IM_ACC, IM_T  # noqa: E402
from hybridnav.sensors.wheel_vibration import WheelVibrationEstimator  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
WINDOW_N, HOP_N, NFFT = 400, 25, 2048
#: the 15 s schedule of scenarios/car-drive-15s.toml: 15 s withheld from 40 s after the first fix, every 45 s
OUTAGES_S = [(40.0 + 45.0 * k, 55.0 + 45.0 * k) for k in range(11)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "images" / "drive_wheel_order.png"))
    args = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, t_gnss_s, speed_mps = drive_rows()
    q, curves, n = order_analysis(rows, t_gnss_s, speed_mps)
    q0 = print_order_analysis(q, curves, n)
    t0 = t_gnss_s[0]
    t = rows[:, IM_T]
    t_u = np.arange(t[0], t[-1], 1.0 / RATE_HZ)
    x = np.interp(t_u, t, rows[:, IM_ACC + 1])
    starts = np.arange(0, len(t_u) - WINDOW_N, HOP_N)
    seg = np.stack([x[s:s + WINDOW_N] for s in starts])
    seg = (seg - seg.mean(axis=1, keepdims=True)) * np.hanning(WINDOW_N)
    log_power = 10.0 * np.log10(np.abs(np.fft.rfft(seg, NFFT, axis=1)) ** 2 + 1e-30)
    log_power -= np.median(log_power, axis=0, keepdims=True)
    freq_hz = np.fft.rfftfreq(NFFT, 1.0 / RATE_HZ)
    t_c = t_u[starts + WINDOW_N // 2] - t0
    keep = freq_hz <= 16.0

    est = WheelVibrationEstimator(1.0 / q0, RATE_HZ).push(rows)

    fig, ax = plt.subplots(figsize=(13, 5.2))
    mesh = ax.pcolormesh(t_c, freq_hz[keep], log_power[:, keep].T, shading="auto", cmap="magma", vmin=0.0,
                         vmax=14.0, rasterized=True)
    fig.colorbar(mesh, ax=ax, label="lateral specific force: log power above its median [dB]")
    for k, (a, b) in enumerate(OUTAGES_S):
        ax.axvspan(a, b, ymin=0.0, ymax=0.025, color="orange", lw=0,
                   label="GNSS withheld (the 15 s schedule)" if k == 0 else None)
    for h, style in ((1, "-"), (2, "--")):
        ax.plot(t_gnss_s - t0, h * q0 * speed_mps, style, color="cyan", lw=0.7, alpha=0.8,
                label="%d x wheel rotation from the GNSS speed (%.3f Hz per m/s)" % (h, h * q0))
    ax.plot(est.t_centre_s - t0, q0 * est.speed_mps, "o", ms=3, mfc="none", color="lime",
            label="the speedometer's estimates (%d), as wheel rotation" % len(est))
    ax.set_xlim(0, t_c[-1])
    ax.set_ylim(0, 16)
    ax.set_xlabel("time from the first GNSS epoch [s]")
    ax.set_ylabel("frequency [Hz]")
    ax.set_title("Real car drive (drive_0708): the wheels' rotation in the IMU's lateral specific force")
    ax.legend(loc="upper left", fontsize=8, framealpha=0.85)
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print("wrote", args.out)


if __name__ == "__main__":
    main()
