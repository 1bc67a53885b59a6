"""The wheel lines of the real drive as a simulator needs them: each line's C/N0, and how its level wanders.

Measured on ``../shared/data/gnss_imu/drive_0708`` (the IMU rows as a run makes them, vehicle axes, stale
rows left out): each of the six channels (specific force x, y, z, rate x, y, z) is resampled to a uniform
100 Hz clock and demodulated at each harmonic ``h`` of the wheel's rotation, ``x(t) exp(-i h phi(t))``
with ``phi = 2 pi (integral of v / C)``, ``v`` the RTK GNSS speed and ``C`` the tyre's circumference
(1.8825 m, the order analysis of benchmarks/drive_wheel_vibration.py). Over each 4 s Hann window every
0.5 s (the speedometer's) its weighted mean ``m`` holds the line's complex amplitude over two plus the
noise; the same at two off-line orders (0.78 and 1.22 h: clear of the engine orders the order analysis
found, 0.9, 1.14, 1.3 and 5/3 of the wheel's) gives the noise alone. Over the windows above
``--min-speed-mps`` (5 m/s):

- **C/N0** [dB-Hz]: the line's power ``A^2 / 2`` over the noise's one-sided density,
  ``(E|m|^2 / E|m_off|^2 - 1) ENBW`` (ENBW the window's equivalent noise bandwidth, 0.375 Hz), the off-line
  power the geometric mean of the two orders'; floored at -20 dB-Hz (no line);
- **the level's fluctuation** [dB]: the spread of the line's power from window to window beyond what the
  noise gives (``Var |m|^2 = N^2 + 2 P N + Var P`` for a line of power ``P`` in complex noise of power
  ``N``), read as a log-normal, ``(10 / ln 10) sqrt(ln(1 + Var P / P^2))``; over the lines with a C/N0 of
  0 dB-Hz and more;
- **its correlation time** [s]: where the line power's autocorrelation (windows 4 s and more apart: the
  noise of overlapping windows left out) falls to ``1 / e``, from the lags 4-12 s.

Printed: the C/N0 table (the rows of :data:`hybridnav.sim.vibration.CAR_ROOF_WHEEL_LINES_CN0_DBHZ`), the
fluctuation and the correlation time.

Usage: ``.venv/bin/python benchmarks/drive_wheel_lines.py [--min-speed-mps 5] [--harmonics 5]``
"""

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from hybridnav.core.stream import IM_STALE, IM_T
from hybridnav.sensors.wheel_vibration import CHANNELS, _COLUMNS

sys.path.insert(0, str(Path(__file__).resolve().parent))
from drive_wheel_vibration import drive_rows  # noqa: E402

CIRCUMFERENCE_M = 1.8825
RATE_HZ = 100.0
WINDOW_N, HOP_N = 400, 50
OFF_LINE_ORDERS = (0.78, 1.22)
FLOOR_DBHZ = -20.0
#: The lines are at their full level above this speed (the drive: flat from 9 to 16 m/s, falling below) [m/s].
FULL_SPEED_MPS = 9.0
#: Bands below it where the lines' fall is measured [m/s].
SLOPE_BANDS_MPS = ((5.0, 7.0), (7.0, 9.0))


def window_means(x, phase, orders, starts, hann):
    """The Hann-weighted mean of ``x exp(-i q phase)`` over each window, per order ``q``: (orders, windows)."""
    weights = hann / hann.sum()
    out = np.empty((len(orders), len(starts)), dtype=complex)
    for i, q in enumerate(orders):
        z = x * np.exp(-1j * q * phase)
        segments = z[starts[:, None] + np.arange(len(hann))]
        out[i] = segments @ weights
    return out


def line_figures(power_line, power_off, enbw_hz):
    """(C/N0 [dB-Hz], fluctuation [dB] or NaN) of one line from its windows' powers and the noise's."""
    noise = float(np.mean(power_off))
    mean_line = float(np.mean(power_line))
    ratio = mean_line / noise - 1.0
    cn0 = 10.0 * math.log10(ratio * enbw_hz) if ratio * enbw_hz > 10 ** (FLOOR_DBHZ / 10) else FLOOR_DBHZ
    signal = mean_line - noise
    var_signal = float(np.var(power_line)) - noise ** 2 - 2.0 * signal * noise
    fluctuation = (10.0 / math.log(10.0)) * math.sqrt(math.log1p(var_signal / signal ** 2)) \
        if signal > 0 and var_signal > 0 else math.nan
    return cn0, fluctuation


def correlation_time_s(power, selected, hop_s, lags_s=(4.0, 6.0, 8.0, 10.0, 12.0)):
    """The line power's autocorrelation over pairs of selected windows ``lag`` apart, fitted as
    ``exp(-lag / tau)`` through the lags (least squares on the logarithm of the positive values)."""
    p = power - power[selected].mean()
    var = float(np.mean(p[selected] ** 2))
    lags, logs = [], []
    for lag_s in lags_s:
        k = int(round(lag_s / hop_s))
        both = selected[:-k] & selected[k:]
        if both.sum() < 20:
            continue
        rho = float(np.mean(p[:-k][both] * p[k:][both])) / var
        if rho > 0:
            lags.append(lag_s)
            logs.append(math.log(rho))
    if len(lags) < 2:
        return math.nan
    slope = np.polyfit(lags, logs, 1)[0]
    return -1.0 / slope if slope < 0 else math.inf


def _demodulated(harmonics):
    """The drive's windows: ``(centre speeds, ENBW, per channel and harmonic the powers (line, off-line))``."""
    rows, t_gnss_s, speed_mps = drive_rows()
    rows = rows[rows[:, IM_STALE] != 1.0]
    t = rows[:, IM_T]
    t_u = np.arange(t[0], t[-1], 1.0 / RATE_HZ)
    v = np.interp(t_u, t_gnss_s, speed_mps)
    phase = 2.0 * np.pi * np.cumsum(v / RATE_HZ) / CIRCUMFERENCE_M
    starts = np.arange(0, len(t_u) - WINDOW_N, HOP_N)
    hann = np.hanning(WINDOW_N)
    enbw_hz = RATE_HZ * float(np.sum(hann ** 2)) / float(np.sum(hann)) ** 2
    powers = {}
    for c, col in enumerate(_COLUMNS):
        x = np.interp(t_u, t, rows[:, col])
        for h in range(1, harmonics + 1):
            m = window_means(x, phase, [h] + [q * h for q in OFF_LINE_ORDERS], starts, hann)
            power = np.abs(m) ** 2
            powers[c, h] = (power[0], np.sqrt(power[1] * power[2]))  # off-line: the two orders' geometric mean
    return v[starts + WINDOW_N // 2], enbw_hz, powers


def measure(min_speed_mps=FULL_SPEED_MPS, harmonics=5, bands_mps=SLOPE_BANDS_MPS):
    """The drive's lines: a dict of ``cn0`` (6, harmonics) [dB-Hz] over the windows above ``min_speed_mps``,
    ``fluctuations`` [dB] and ``taus`` [s] (over the lines of 0 dB-Hz and more there), ``windows`` (used),
    ``slopes`` [dB per decade of speed]: for those lines, in each band of ``bands_mps`` below the full speed
    where the line is still seen (above -20 dB-Hz), its fall from the full level over ``log10(v / v_full)``,
    ``v`` the band's mean speed."""
    speed, enbw_hz, powers = _demodulated(harmonics)
    selected = speed > min_speed_mps
    cn0 = np.full((len(CHANNELS), harmonics), FLOOR_DBHZ)
    fluctuations, taus, slopes = [], [], []
    for (c, h), (line, off) in powers.items():
        cn0[c, h - 1], fluctuation = line_figures(line[selected], off[selected], enbw_hz)
        if cn0[c, h - 1] < 0.0:
            continue
        fluctuations.append(fluctuation)
        taus.append(correlation_time_s(line, selected, HOP_N / RATE_HZ))
        for lo, hi in bands_mps:
            band = (speed >= lo) & (speed < hi)
            low, _ = line_figures(line[band], off[band], enbw_hz)
            if low > FLOOR_DBHZ:
                slopes.append((cn0[c, h - 1] - low) / math.log10(min_speed_mps / float(speed[band].mean())))
    return {"cn0": cn0, "fluctuations": fluctuations, "taus": taus, "windows": int(selected.sum()), "slopes": slopes}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--min-speed-mps", type=float, default=FULL_SPEED_MPS,
                    help="the full level's windows: centre speed above [m/s]")
    ap.add_argument("--harmonics", type=int, default=5)
    a = ap.parse_args(argv)
    got = measure(a.min_speed_mps, a.harmonics)
    cn0 = got["cn0"]
    print("wheel lines of drive_0708: C = %.4f m, %d windows of %.0f s above %g m/s"
          % (CIRCUMFERENCE_M, got["windows"], WINDOW_N / RATE_HZ, a.min_speed_mps))
    print("| channel | " + " | ".join("h%d [dB-Hz]" % h for h in range(1, a.harmonics + 1)) + " |")
    print("|---|" + "---|" * a.harmonics)
    for c, name in enumerate(CHANNELS):
        print("| %s | %s |" % (name, " | ".join("%.1f" % x for x in cn0[c])))
    fl = np.array([f for f in got["fluctuations"] if math.isfinite(f)])
    tu = np.array([x for x in got["taus"] if math.isfinite(x)])
    print("lines at 0 dB-Hz or more: %d; level fluctuation median %.1f dB (%s); correlation time median %.1f s (%s)"
          % (len(got["fluctuations"]), np.median(fl) if len(fl) else math.nan, ", ".join("%.1f" % f for f in fl),
             np.median(tu) if len(tu) else math.nan, ", ".join("%.1f" % x for x in tu)))
    sl = np.array(got["slopes"])
    print("below %g m/s (bands %s m/s): the fall %s dB per decade of speed, median %.0f (%d of them)"
          % (a.min_speed_mps, ", ".join("%g-%g" % b for b in SLOPE_BANDS_MPS), ", ".join("%.0f" % x for x in sl),
             np.median(sl) if len(sl) else math.nan, len(sl)))
    print("as a Python table: [%s]" % ", ".join("[%s]" % ", ".join("%.1f" % x for x in row) for row in cn0))


if __name__ == "__main__":
    main()
