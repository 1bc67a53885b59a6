"""What explains the NHC's violation on the real car drive: the NHC point's lateral and vertical velocity against
quantities the filter has in real time (what an adaptive NHC sigma may be built on).

The series is ``benchmarks/drive_nhc_gm.py``'s part 1: ``scenarios/car-drive-60s.toml`` with GNSS throughout,
the NHC off, RTS smoothed with an epoch every 0.1 s, the vehicle-frame velocity of the NHC point (the IMU),
over the epochs above 2 m/s.  The regressors are taken from the same smoothed state, each as the filter
would have it causally: the speed ``v`` (horizontal), the body rates (the attitude's change over one 0.1 s
epoch: the corrected gyro's mean over it), the forward acceleration ``a_x`` (the NED velocity's change along
the body x axis) and the vertical (down) acceleration ``a_d``; each also through a causal 1 s moving mean
(the stationary detector's window, what the engine holds without a new buffer: suffix ``[1 s]``).

Per target and regressor: the linear fit ``y = c0 + c1 x`` (R^2, the coefficients, the residual std), then
the RMS of ``y`` in quantile bins of ``|x|`` and the fit ``rms^2 = s0^2 + (k |x|)^2`` over the bins (what an
adaptive sigma ``sigma^2 = s0^2 + (k x)^2`` would take), and the 1/e lag of the residual's autocorrelation
(the violation left is still correlated: the white equivalent at 10 Hz is ``std sqrt(2 tau / 0.1 s)``).

Part 2 (``--drive``): the rows of ``benchmarks/drive_tuning.py`` and the first 60 s outage's along / cross-track
error every 15 s (``drive_nhc_gm.py``'s), for the scenarios as bundled and with the adaptive NHC sigma of the
coefficients part 1 prints (``nhc_rate_sigma_m``, ``nhc_accel_sigma_s``), each term alone and together.
Part 1 ends with the first 60 s outage's last 12 s (its crest) in 1 s means: the violation, the regressors and
the vertical sigma the adaptive NHC would give there.

Usage: ``.venv/bin/python benchmarks/drive_nhc_regressors.py [--set KEY=VALUE ...] [--drive K_YAW_M K_PITCH_M K_ACCEL_S]
[--drive-only]``
"""

import argparse
import re
import tempfile
from pathlib import Path

import numpy as np

from hybridnav.core import ins15 as k
from hybridnav.core.rotation import dcm_from_quat
from hybridnav.fusion import ins as ins_module

from drive_nhc_gm import MIN_SPEED_MPS, SCENARIO, STEP_S, drive, one_over_e_lag_s  # noqa: E402
from drive_outage_split import _capturing_smooth, run  # noqa: E402
from drive_tuning import P  # noqa: E402
from hybridnav.runner import load_scenario_for_run, run_scenario

MEAN_S = 1.0  # the causal moving mean (the detector window of the drive: 100 samples at 100 Hz)
BINS = 8


def smoothed_series(overrides, work):
    """The GNSS-on, NHC-off smoothed run resampled at ``STEP_S``: dict of time, vehicle velocity and regressors."""
    ins_module.Ins15Filter.smooth = _capturing_smooth(ins_module.Ins15Filter.smooth)
    text = SCENARIO.read_text()
    data_dir = (SCENARIO.resolve().parent / re.search(r'^data_dir = "(.*)"', text, re.M).group(1)).resolve()
    gnss_on = re.sub(r"^\[outage_schedule\][^\[]*", "", text, flags=re.M)
    history, _result, scenario = run(gnss_on, data_dir, list(overrides) + [P + "nhc=false",
                                     P + "smoother_interval_s=%g" % STEP_S], work / "gnss_on_no_nhc")
    if any(scenario.imus[0].filter.ins15.nhc_lever_arm_b_m):
        raise SystemExit("drive_nhc_regressors.py: the series is the IMU's velocity; nhc_lever_arm_b_m must be 0")
    t_s = history["t_s"]
    noms = history["smoothed"]
    c_nb = np.array([np.array(dcm_from_quat(tuple(x[k.NOM_Q:k.NOM_Q + 4]))).reshape(3, 3) for x in noms])
    v_n = noms[:, k.NOM_VEL:k.NOM_VEL + 3]
    # the smoother's epochs (0.1 s apart, with the GNSS updates' between) resampled on a 0.1 s grid: the
    # velocity linearly, the attitude by its matrix elements (then re-orthonormalised)
    t_grid = np.arange(t_s[0], t_s[-1], STEP_S)
    v_n = np.array([np.interp(t_grid, t_s, v_n[:, i]) for i in range(3)]).T
    c_flat = np.array([np.interp(t_grid, t_s, c_nb[:, i // 3, i % 3]) for i in range(9)]).T.reshape(-1, 3, 3)
    u, _s, vt = np.linalg.svd(c_flat)
    c_nb = u @ vt
    t_s = t_grid
    v_v = np.einsum("kji,kj->ki", c_nb, v_n)
    dt = np.diff(t_s)
    # body rates over each epoch: C_b(k) b(k+1) = C_nb(k)^T C_nb(k+1) = I + [omega x] dt
    d = np.einsum("kji,kjl->kil", c_nb[:-1], c_nb[1:])
    omega = np.stack([d[:, 2, 1] - d[:, 1, 2], d[:, 0, 2] - d[:, 2, 0], d[:, 1, 0] - d[:, 0, 1]], axis=1) / (
        2.0 * dt[:, None])
    acc_n = np.diff(v_n, axis=0) / dt[:, None]
    a_x = np.einsum("ki,ki->k", acc_n, c_nb[1:, :, 0])
    out = {"t_s": t_s[1:], "lateral": v_v[1:, 1], "vertical": v_v[1:, 2],
           "speed": np.hypot(v_n[1:, 0], v_n[1:, 1])}
    v = out["speed"]
    raw = {"yaw rate [rad/s]": omega[:, 2], "pitch rate [rad/s]": omega[:, 1], "forward acceleration [m/s^2]": a_x,
           "down acceleration [m/s^2]": acc_n[:, 2]}
    m = int(round(MEAN_S / STEP_S))
    regressors = {}
    for name, x in raw.items():
        regressors[name] = x
        regressors[name + " [1 s]"] = causal_mean(x, m)
    regressors["speed [m/s]"] = v
    for tag in ("", " [1 s]"):
        regressors["lateral acceleration v * yaw rate [m/s^2]" + tag] = v * regressors["yaw rate [rad/s]" + tag]
        regressors["v^2 * yaw rate [m^2/s^3]" + tag] = v * v * regressors["yaw rate [rad/s]" + tag]
        regressors["v * forward acceleration [m^2/s^3]" + tag] = v * regressors["forward acceleration [m/s^2]" + tag]
        regressors["v * pitch rate [m/s^2]" + tag] = v * regressors["pitch rate [rad/s]" + tag]
    out["regressors"] = regressors
    return out


def causal_mean(x, m):
    """The mean of the last ``m`` samples (fewer at the start)."""
    c = np.cumsum(np.concatenate([[0.0], x]))
    i = np.arange(1, len(x) + 1)
    lo = np.maximum(0, i - m)
    return (c[i] - c[lo]) / (i - lo)


def linear_fit(x, y):
    """``(c0, c1, R^2, residual std, residual)`` of the least-squares line ``y = c0 + c1 x``."""
    a = np.stack([np.ones_like(x), x], axis=1)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    res = y - a @ coef
    r2 = 1.0 - res.var() / y.var()
    return coef[0], coef[1], r2, res.std(), res


def binned_rms(x, y):
    """Quantile bins of ``|x|``: (bin centres (mean |x|), RMS of y, count) and the least-squares
    ``rms^2 = s0^2 + k^2 x^2`` over the bins (weighted by count): ``(s0, k)``."""
    ax = np.abs(x)
    edges = np.quantile(ax, np.linspace(0.0, 1.0, BINS + 1))
    idx = np.clip(np.searchsorted(edges, ax, side="right") - 1, 0, BINS - 1)
    centres, rms, counts = [], [], []
    for b in range(BINS):
        sel = idx == b
        centres.append(ax[sel].mean())
        rms.append(np.sqrt(np.mean(y[sel] ** 2)))
        counts.append(int(sel.sum()))
    centres, rms, counts = np.array(centres), np.array(rms), np.array(counts)
    a = np.stack([np.ones_like(centres), centres ** 2], axis=1) * np.sqrt(counts)[:, None]
    coef, *_ = np.linalg.lstsq(a, rms ** 2 * np.sqrt(counts), rcond=None)
    s0 = np.sqrt(max(coef[0], 0.0))
    kk = np.sqrt(max(coef[1], 0.0))
    return centres, rms, counts, s0, kk


def lag_s(x, moving):
    """The 1/e lag [s] of ``x`` (its moving part's mean removed) over the pairs of moving epochs."""
    return one_over_e_lag_s(np.where(moving, x - x[moving].mean(), 0.0), moving, STEP_S)


def white_equivalent(std, tau_s):
    """The white sigma at the update rate with the low-frequency power of a process of ``std`` correlated
    over ``tau_s`` (``std sqrt(2 tau / dt)``, at least ``std``)."""
    return std * max(1.0, np.sqrt(2.0 * tau_s / STEP_S))


def report(series):
    """The tables of the module docstring; returns {target: {regressor: row}}."""
    moving = series["speed"] > MIN_SPEED_MPS
    print("GNSS on, NHC off, smoothed: %d epochs of %.1f s above %.0f m/s (%.0f s)" % (
        moving.sum(), STEP_S, MIN_SPEED_MPS, moving.sum() * STEP_S))
    table = {}
    for target in ("lateral", "vertical"):
        y_all = series[target]
        y = y_all[moving]
        print("\n## %s velocity of the NHC point: mean %+.4f m/s, std %.4f m/s, RMS %.4f m/s, 1/e %.2f s" % (
            target, y.mean(), y.std(), np.sqrt(np.mean(y ** 2)), lag_s(y_all, moving)))
        print("| regressor x | x's 1/e [s] | R^2 | c0 [m/s] | c1 | residual std [m/s] | residual 1/e [s] | "
              "bins: s0 [m/s], k |")
        print("|---|---|---|---|---|---|---|---|")
        rows = {}
        for name, x_all in series["regressors"].items():
            x = x_all[moving]
            c0, c1, r2, rstd, res = linear_fit(x, y)
            res_all = np.zeros_like(y_all)
            res_all[moving] = res
            _c, _r, _n, s0, kk = binned_rms(x, y)
            rows[name] = (lag_s(x_all, moving), r2, c0, c1, rstd, lag_s(res_all, moving), s0, kk)
            print("| %s | %.2f | %.3f | %+.4f | %+.4g | %.4f | %.2f | %.4f, %.4g |" % ((name,) + rows[name]))
        table[target] = rows
    return table


def pair_fit(series, target, names):
    """The least-squares plane of ``target`` on two regressors: ``(coefficients, R^2, residual)`` (printed)."""
    moving = series["speed"] > MIN_SPEED_MPS
    y = series[target][moving]
    a = np.stack([np.ones(moving.sum())] + [series["regressors"][n][moving] for n in names], axis=1)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    res = np.zeros_like(series[target])
    res[moving] = y - a @ coef
    r2 = 1.0 - res[moving].var() / y.var()
    print("    %s on %s: R^2 %.3f, coefficients %s, residual std %.4f m/s, 1/e %.2f s" % (
        target, " + ".join(names), r2, ", ".join("%+.4g" % c for c in coef), res[moving].std(),
        lag_s(res, moving)))
    return coef, r2, res


def bins_of(series, target, name):
    """The binned RMS line of one target against one regressor (for the text)."""
    moving = series["speed"] > MIN_SPEED_MPS
    x = series["regressors"][name][moving]
    y = series[target][moving]
    centres, rms, counts, s0, kk = binned_rms(x, y)
    print("    RMS of the %s velocity in bins of |%s|: %s; fit s0 %.4f m/s, k %.4g" % (
        target, name, ", ".join("%.3g: %.4f" % t for t in zip(centres, rms)), s0, kk))


def drive_rows(overrides, k_yaw_m, k_pitch_m, k_accel_s, work):
    """Part 2: the drive with each adaptive term alone and all together."""
    rate = P + "nhc_rate_sigma_m=[%g, %g]"
    accel = P + "nhc_accel_sigma_s=%g"
    print("| step | 15 s median | 15 s max | 60 s median | 60 s max | NEES forward | NEES smoothed | "
          "NEES forward (60 s sched.) |")
    print("|---|---|---|---|---|---|---|---|")
    for i, (name, sets) in enumerate((
            ("bundled", []),
            ("+ lateral per yaw rate %g m" % k_yaw_m, [rate % (k_yaw_m, 0.0)]),
            ("+ vertical per pitch rate %g m" % k_pitch_m, [rate % (0.0, k_pitch_m)]),
            ("+ vertical per forward acceleration %g s" % k_accel_s, [accel % k_accel_s]),
            ("+ all three", [rate % (k_yaw_m, k_pitch_m), accel % k_accel_s]))):
        drive(name, list(overrides) + sets, work / ("drive%d" % i))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[], help="KEY=VALUE overrides for the run")
    ap.add_argument("--drive", nargs=3, type=float, metavar=("K_YAW_M", "K_PITCH_M", "K_ACCEL_S"),
                    help="part 2 with these coefficients (part 1 prints them)")
    ap.add_argument("--drive-only", action="store_true", help="part 2 alone")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        if args.drive_only:
            drive_rows(args.set, *args.drive, Path(tmp))
            return
        series = smoothed_series(args.set, Path(tmp))
        k_pitch_m, k_accel_s = part_1(series)
        crest_view(series, first_outage_s(args.set, Path(tmp)), k_pitch_m, k_accel_s)
        if args.drive:
            print()
            drive_rows(args.set, *args.drive, Path(tmp))


def first_outage_s(overrides, work):
    """``(start, end)`` of the first outage of ``car-drive-60s.toml`` in the runs' time [s]."""
    scenario, text = load_scenario_for_run(SCENARIO, overrides=list(overrides))
    result = run_scenario(scenario, work / "windows", scenario_text=text, overrides=list(overrides), smooth=False,
                          overwrite=True)
    a, b, _kind = result.windows[0]
    return a, b


def crest_view(series, window, k_pitch_m, k_accel_s, base_mps=0.5, last_s=12.0):
    """The last ``last_s`` of the first 60 s outage (its crest, docs/results.md "What the first 60 s outage's
    22 m is now"), 1 s means of the GNSS-on smoothed series: the vertical violation, the pitch rate, the
    forward and the down acceleration, and the vertical sigma the adaptive NHC would give there."""
    t = series["t_s"]
    reg = series["regressors"]
    q, a_x, a_d = reg["pitch rate [rad/s]"], reg["forward acceleration [m/s^2]"], reg["down acceleration [m/s^2]"]
    sigma = np.sqrt(base_mps ** 2 + (k_pitch_m * q) ** 2 + (k_accel_s * a_x) ** 2)
    a, b = window
    print("\nthe first 60 s outage's last %.0f s (1 s means; t into the outage): vertical violation [m/s], "
          "|pitch rate| [rad/s], |forward acceleration| [m/s^2], down acceleration [m/s^2], adaptive vertical "
          "sigma [m/s] (base %.2f, k %.3g m, %.3g s)" % (last_s, base_mps, k_pitch_m, k_accel_s))
    for t0 in np.arange(b - a - last_s, b - a, 1.0):
        sel = (t >= a + t0) & (t < a + t0 + 1.0)
        print("    %.0f-%.0f s: %+.3f, %.4f, %.3f, %+.3f, %.3f" % (
            t0, t0 + 1.0, series["vertical"][sel].mean(), np.abs(q[sel]).mean(), np.abs(a_x[sel]).mean(),
            a_d[sel].mean(), sigma[sel].mean()))


def part_1(series):
    """The regression tables, the pair fits, the bins and the coefficients (module docstring)."""
    table = report(series)
    print()
    pair_fit(series, "lateral", ("yaw rate [rad/s]", "lateral acceleration v * yaw rate [m/s^2]"))
    vert_pair = ("pitch rate [rad/s]", "forward acceleration [m/s^2]")
    coef_v, r2_v, res_v = pair_fit(series, "vertical", vert_pair)
    pair_fit(series, "vertical", ("pitch rate [rad/s]", "speed [m/s]"))
    for target, names in (("lateral", ("yaw rate [rad/s]", "lateral acceleration v * yaw rate [m/s^2]",
                                       "lateral acceleration v * yaw rate [m/s^2] [1 s]")),
                          ("vertical", ("pitch rate [rad/s]", "forward acceleration [m/s^2]",
                                        "forward acceleration [m/s^2] [1 s]", "pitch rate [rad/s] [1 s]",
                                        "speed [m/s]", "down acceleration [m/s^2] [1 s]"))):
        for name in names:
            bins_of(series, target, name)
    # the adaptive sigma's coefficients (module docstring of hybridnav.core.engine_ins15, _nhc_sigmas): the
    # slope of the violation on the body rate, as a white sigma at the NHC's rate (the explained part is
    # correlated as the rate is), and the residual's white equivalent
    print("\nthe adaptive NHC sigma from the data (sigma^2 = s0^2 + (k x)^2 at %.0f Hz; k the slope as a white sigma "
          "at that rate: the explained part is correlated as its regressor):" % (1.0 / STEP_S))
    moving = series["speed"] > MIN_SPEED_MPS
    tau_x, r2, _c0, c1, rstd, tau_res, _s0, _kk = table["lateral"]["yaw rate [rad/s]"]
    print("    lateral on the yaw rate: slope %.3f m (R^2 %.3f, the rate's 1/e %.2f s): k = %.3f m; the residual "
          "%.4f m/s over 1/e %.2f s: white equivalent %.3f m/s" % (
              abs(c1), r2, tau_x, white_equivalent(abs(c1), tau_x), rstd, tau_res, white_equivalent(rstd, tau_res)))
    for name, c in zip(vert_pair, coef_v[1:]):
        tau_x = table["vertical"][name][0]
        print("    vertical on %s (with the other, R^2 %.3f): slope %.4g, the regressor's 1/e %.2f s: k = %.4g" % (
            name, r2_v, abs(c), tau_x, white_equivalent(abs(c), tau_x)))
    tau_res = lag_s(res_v, moving)
    print("    vertical residual %.4f m/s over 1/e %.2f s: white equivalent %.3f m/s" % (
        res_v[moving].std(), tau_res, white_equivalent(res_v[moving].std(), tau_res)))
    return (white_equivalent(abs(coef_v[1]), table["vertical"][vert_pair[0]][0]),
            white_equivalent(abs(coef_v[2]), table["vertical"][vert_pair[1]][0]))


if __name__ == "__main__":
    main()
