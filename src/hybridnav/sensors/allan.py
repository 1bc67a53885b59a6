"""Allan deviation of a static IMU log and the noise figures of the strapdown filter.

Conventions in :mod:`hybridnav`.  The overlapping Allan deviation of each gyro and accelerometer
axis (allantools' ``oadev`` of the rate / specific-force samples as "frequency" data, IEEE Std
952-1997 annex C) at about ten cluster times per decade, from one sample to a quarter of the log.

The noise model fitted to each curve (Allan variances add):

``sigma^2(tau) = N^2 / tau  +  sigma_b^2 f(tau / T_c)  +  K^2 tau / 3``

- ``N``: white noise (angle / velocity random walk), the slope -1/2 (IEEE 952 C.1, ``N`` read at
  ``tau = 1 s``) [rad/s/sqrt(Hz), m/s^2/sqrt(Hz)];
- ``sigma_b, T_c``: a first-order Gauss-Markov bias of steady-state sigma ``sigma_b`` and
  correlation time ``T_c``, the filter's bias model (``bias_tau_s``), whose Allan variance is
  ``f(x) = (2/x) (1 - (3 - 4 e^-x + e^-2x) / (2x))`` (IEEE 952 C.7 integrated for an exponential
  autocorrelation); slope +1/2 below ``T_c``, 0 at its top ``0.6174 sigma_b`` at ``tau = 1.893 T_c``,
  -1/2 above;
- ``K``: rate random walk, the slope +1/2 (IEEE 952 C.3) [rad/s/sqrt(s), m/s^2/sqrt(s)].

``N^2``, ``sigma_b^2`` and ``K^2`` are non-negative least squares on a grid of ``T_c`` (the best
``T_c`` kept), each point weighted by the inverse of its variance's relative uncertainty (about
``sqrt(2 m / n)`` for cluster size ``m`` of ``n`` samples).

Bias instability, two readings of one curve (docs/formats.md, "Allan deviation"):

- IEEE 952 (C.2) reads the flat part of the curve (flicker noise: its minimum, slope 0) as
  ``0.664 B``: ``B = sigma_flat / 0.664`` (``bias_instability_ieee952``, read on the fitted curve
  at the top of its Gauss-Markov hump when it has one, else at its flattest point), the
  datasheet figure;
- the filter's ``gyro_bias_instability_degph`` / ``accel_bias_instability_ug`` key is the sigma of a
  Gauss-Markov bias with ``bias_tau_s``: the fitted ``sigma_b``.  A Gauss-Markov bias's curve is
  flat at its top, ``0.6174 sigma_b``, so its IEEE 952 ``B = 0.6174 / 0.664 sigma_b = 0.930 sigma_b``:
  the datasheet ``B`` is 7 % below the Gauss-Markov sigma it stands for.

Host side (numpy, allantools).
"""

import csv
import json
import math
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path

import numpy as np

from hybridnav.core.constants import degph_to_radps, degps_to_radps, g_to_mps2
from hybridnav.sensors.imu_log import mounting_dcm

#: The axes of a curve set, in file order.
AXES = ("gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z")
#: IEEE Std 952-1997 C.2: the flat part of the Allan deviation of flicker noise is 0.664 B.
IEEE952_FLICKER_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
#: The top of a first-order Gauss-Markov's Allan deviation: ``GM_PEAK_FACTOR sigma_b`` at ``GM_PEAK_TAU_FACTOR T_c``.
GM_PEAK_FACTOR = 0.6174
GM_PEAK_TAU_FACTOR = 1.893
#: The longest Gauss-Markov correlation time fitted: the longest cluster time over this.
GM_TAU_MAX_FRACTION = 30.0
#: A Gauss-Markov term is fitted only when it divides the weighted cost of the fit without it by
#: this, and dominates the curve at its top (1.893 T_c): a hump of its own.
GM_COST_RATIO = 4.0
#: A curve is flat where its log-log slope is within this of 0 (the IEEE 952 bias-instability reading).
FLAT_SLOPE_MAX = 0.1
#: Cluster times per decade.
TAUS_PER_DECADE = 10


class AllanError(ValueError):
    """A log too short or not finite for an Allan deviation (the message says which axis and why)."""


def gauss_markov_avar(tau_s, sigma, tau_c_s):
    """Allan variance of a first-order Gauss-Markov process of steady-state ``sigma`` and correlation
    time ``tau_c_s`` at cluster times ``tau_s`` (module docstring)."""
    x = np.asarray(tau_s, dtype=float) / tau_c_s
    return sigma * sigma * _gm_shape(x)


def _gm_shape(x):
    small = x < 1e-3
    xs = np.where(small, 1.0, x)
    f = (2.0 / xs) * (1.0 - (3.0 - 4.0 * np.exp(-xs) + np.exp(-2.0 * xs)) / (2.0 * xs))
    return np.where(small, 2.0 * x / 3.0, f)  # the series' first term: f(x) -> 2x/3 as x -> 0


def cluster_sizes(n_samples, per_decade=TAUS_PER_DECADE):
    """Cluster sizes ``m`` from 1 to a quarter of the log, about ``per_decade`` a decade."""
    m_max = max(1, (n_samples - 1) // 4)
    m = np.unique(np.round(np.logspace(0.0, math.log10(m_max), int(per_decade * math.log10(m_max)) + 1)))
    return m.astype(int) if m_max > 1 else np.array([1])


def overlapping_adev(x, rate_hz, sizes=None):
    """Overlapping Allan deviation of samples ``x`` (rates or specific force) at ``rate_hz``.

    Returns
    -------
    (tau_s, adev, n_terms) : arrays
        Cluster times [s], the deviation in the unit of ``x``, and how many differences each
        estimate averages.
    """
    import allantools

    x = np.asarray(x, dtype=float)
    if len(x) < 16:
        raise AllanError("%d samples: an Allan deviation needs at least 16" % len(x))
    if not np.all(np.isfinite(x)):
        raise AllanError("%d samples are not finite" % int(np.sum(~np.isfinite(x))))
    sizes = cluster_sizes(len(x)) if sizes is None else np.asarray(sizes)
    tau_s, adev, _err, n = allantools.oadev(x, rate=rate_hz, data_type="freq", taus=sizes / rate_hz)
    return np.asarray(tau_s), np.asarray(adev), np.asarray(n)


@dataclass(frozen=True)
class NoiseFit:
    """The fitted noise of one axis (SI: rad/s or m/s^2 based; module docstring).

    ``white`` N [unit/sqrt(Hz)], ``gm_sigma`` sigma_b [unit] and ``gm_tau_s`` T_c [s] (None when the
    fit finds no Gauss-Markov part), ``rrw`` K [unit/sqrt(s)]; ``bias_instability_ieee952`` B
    [unit]: the fitted curve at its flattest point ``tau_flat_s`` over 0.664, ``flat`` whether its
    slope there is within :data:`FLAT_SLOPE_MAX` of 0 (else the curve has no flat part in the
    log's range and B is only a bound); ``rms_log_error`` the fit's RMS of ``ln(model / measured)``.
    """

    white: float
    gm_sigma: float
    gm_tau_s: float
    rrw: float
    bias_instability_ieee952: float
    tau_flat_s: float
    flat: bool
    rms_log_error: float

    def model_adev(self, tau_s):
        """The fitted deviation at ``tau_s``."""
        tau = np.asarray(tau_s, dtype=float)
        var = self.white ** 2 / tau + self.rrw ** 2 * tau / 3.0
        if self.gm_sigma is not None:
            var = var + gauss_markov_avar(tau, self.gm_sigma, self.gm_tau_s)
        return np.sqrt(var)


def _nnls_small(a, b):
    """Non-negative least squares for a few columns: the best unconstrained solution over every
    subset of columns whose coefficients are all >= 0 (exact for 3 columns: 7 subsets)."""
    scale = np.linalg.norm(a, axis=0)  # columns of unit norm: 1/tau and tau differ by decades
    scale[scale == 0.0] = 1.0
    a = a / scale
    best, best_cost = np.zeros(a.shape[1]), float(b @ b)
    for size in range(1, a.shape[1] + 1):
        for cols in combinations(range(a.shape[1]), size):
            x, *_ = np.linalg.lstsq(a[:, cols], b, rcond=None)
            if np.all(x >= 0.0):
                cost = float(np.sum((a[:, cols] @ x - b) ** 2))
                if cost < best_cost:
                    best_cost = cost
                    best = np.zeros(a.shape[1])
                    best[list(cols)] = x
    return best / scale, best_cost


def fit_noise(tau_s, adev, n_terms):
    """Fit ``N``, ``sigma_b, T_c`` and ``K`` to one Allan deviation curve (module docstring).

    Parameters
    ----------
    tau_s, adev, n_terms : arrays
        As :func:`overlapping_adev` returns them.

    Returns
    -------
    NoiseFit
    """
    tau = np.asarray(tau_s, dtype=float)
    avar = np.asarray(adev, dtype=float) ** 2
    keep = avar > 0.0
    tau, avar, n = tau[keep], avar[keep], np.asarray(n_terms, dtype=float)[keep]
    if len(tau) < 3:
        raise AllanError("%d usable cluster times: a fit needs at least 3 (a longer log)" % len(tau))
    # 1 / the variance's standard error: relative sigma about 1 / sqrt(n_clusters / 2), with
    # n_clusters = n_samples / m independent clusters of m samples (n_samples ~ n_terms + 2m)
    m = tau / tau[0]
    weight = np.sqrt((n + 2.0 * m) / (2.0 * m)) / avar
    best = None
    # T_c from the shortest cluster time to a quarter of the longest: a Gauss-Markov whose top
    # (1.893 T_c) lies past the curve is a random walk there (f(x) -> 2x/3), the K term's job
    tau_grid = np.logspace(math.log10(tau[0]), math.log10(max(tau[0], tau[-1] / GM_TAU_MAX_FRACTION)), 60)
    for tau_c in [None] + list(tau_grid):
        cols = [1.0 / tau, tau / 3.0] + ([] if tau_c is None else [_gm_shape(tau / tau_c)])
        a = np.column_stack(cols) * weight[:, None]
        coef, cost = _nnls_small(a, avar * weight)
        if tau_c is not None and coef[2] > 0.0:
            top = GM_PEAK_TAU_FACTOR * tau_c
            if coef[2] * _gm_shape(GM_PEAK_TAU_FACTOR) < coef[0] / top + coef[1] * top / 3.0:
                continue  # no hump of its own: white noise or a random walk fitted twice
        if best is None:
            best = no_gm = (cost, coef, tau_c)
        elif cost < best[0] and cost < no_gm[0] / GM_COST_RATIO:
            # two more parameters: kept only when they explain clearly more (the points of a curve
            # are correlated, so a chi-square test of the cost would take chance for a bias)
            best = (cost, coef, tau_c)
    _cost, coef, tau_c = best
    gm = tau_c is not None and coef[2] > 0.0
    fit = NoiseFit(white=math.sqrt(coef[0]), gm_sigma=math.sqrt(coef[2]) if gm else None,
                   gm_tau_s=float(tau_c) if gm else None, rrw=math.sqrt(coef[1]),
                   bias_instability_ieee952=0.0, tau_flat_s=0.0, flat=False, rms_log_error=0.0)
    # the flat part of the fitted curve (slope d ln sigma / d ln tau = 0): a Gauss-Markov's top
    # when it has one (white noise below it makes a minimum too), else its flattest point
    tau_fine = np.logspace(math.log10(tau[0]), math.log10(tau[-1]), 400)
    model_fine = fit.model_adev(tau_fine)
    slope = np.gradient(np.log(model_fine), np.log(tau_fine))
    tops = np.flatnonzero((slope[:-1] > 0.0) & (slope[1:] <= 0.0))  # a Gauss-Markov's top
    i_flat = int(tops[0]) if len(tops) else int(np.argmin(np.abs(slope)))
    model = fit.model_adev(tau)
    return NoiseFit(white=fit.white, gm_sigma=fit.gm_sigma, gm_tau_s=fit.gm_tau_s, rrw=fit.rrw,
                    bias_instability_ieee952=float(model_fine[i_flat] / IEEE952_FLICKER_FACTOR),
                    tau_flat_s=float(tau_fine[i_flat]), flat=bool(abs(slope[i_flat]) <= FLAT_SLOPE_MAX),
                    rms_log_error=float(np.sqrt(np.mean(np.log(model / np.sqrt(avar)) ** 2))))


@dataclass(frozen=True)
class AllanResult:
    """The curves and fits of the six axes of one log: ``tau_s`` (shared), ``adev`` and ``fits``
    (axis name of :data:`AXES` -> array / :class:`NoiseFit`), ``n_terms``, ``rate_hz``,
    ``n_samples``, ``source``."""

    tau_s: np.ndarray
    adev: dict
    n_terms: np.ndarray
    fits: dict
    rate_hz: float
    n_samples: int
    source: str


def allan_analysis(acc_mps2, gyro_radps, rate_hz, source="log", progress=None):
    """Allan deviation and noise fit of each gyro and accelerometer axis of a static log.

    Parameters
    ----------
    acc_mps2, gyro_radps : (N, 3) arrays
        Specific force [m/s^2] and rates [rad/s], evenly sampled at ``rate_hz``.
    rate_hz : float
    source : str
        The log's name (kept in the outputs).
    progress : callable, optional
        ``progress(done, total)`` after each axis.

    Returns
    -------
    AllanResult

    Raises
    ------
    AllanError
        Too few samples or non-finite ones (naming the axis).
    """
    data = np.column_stack([np.asarray(gyro_radps, dtype=float), np.asarray(acc_mps2, dtype=float)])
    sizes = cluster_sizes(len(data))
    adev, fits = {}, {}
    tau = n = None
    for k, axis in enumerate(AXES):
        try:
            tau, adev[axis], n = overlapping_adev(data[:, k], rate_hz, sizes)
            fits[axis] = fit_noise(tau, adev[axis], n)
        except AllanError as exc:
            raise AllanError("%s: %s: %s" % (source, axis, exc)) from None
        if progress is not None:
            progress(k + 1, len(AXES))
    return AllanResult(tau_s=tau, adev=adev, n_terms=n, fits=fits, rate_hz=float(rate_hz),
                       n_samples=len(data), source=str(source))


def _rms(values):
    values = [v for v in values if v is not None]
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else None


def gyro_white_per_vehicle_axis(result, mounting_deg=(0.0, 0.0, 0.0)):
    """The gyro white-noise density of each vehicle axis [rad/s/sqrt(Hz)] (None when an axis has
    none resolved): the log's axes turned by ``mounting_deg`` (the scenario's ``imu.mounting_deg``
    plus ``misalignment_deg``, :func:`hybridnav.sensors.imu_log.mounting_dcm`).  Independent
    axes of variances ``q_s`` give vehicle axis ``i`` the variance ``sum_j C_ij^2 q_s,j``, the
    diagonal of ``C diag(q_s) C^T`` (the cross terms a per-axis key cannot hold are left out)."""
    white = [result.fits[a].white for a in AXES[:3]]
    if any(not (w is not None and w > 0.0) for w in white):
        return None
    c = mounting_dcm(*mounting_deg)
    return tuple(float(v) for v in np.sqrt((c * c) @ np.square(white)))


def ins15_noise_keys(result, mounting_deg=(0.0, 0.0, 0.0)):
    """The ``[imu.filter.ins15]`` noise keys (scenario units) of an :class:`AllanResult`, and the
    comment lines of what has no key or was not resolved.

    ``gyro_arw_degps_rthz`` is per vehicle axis, ``[x, y, z]``
    (:func:`gyro_white_per_vehicle_axis`: the log's axes turned by ``mounting_deg``), when all
    three axes have a white noise, else the RMS of those that do; the other keys are the RMS over
    the sensor's three axes: ``accel_vrw_ug_rthz`` the white noise, ``gyro_bias_instability_degph``
    and ``accel_bias_instability_ug`` the Gauss-Markov sigma, ``bias_tau_s`` the median
    correlation time of the axes that have one; rate random walk (no scenario key) and the IEEE
    952 bias instability as comments.
    """
    per_degps = degps_to_radps(1.0)
    per_degph = degph_to_radps(1.0)
    per_ug = g_to_mps2(1e-6)
    f = result.fits
    gyro = [f[a] for a in AXES[:3]]
    acc = [f[a] for a in AXES[3:]]
    keys, comments = {}, []
    for name, fits, unit in (("gyro_arw_degps_rthz", gyro, per_degps), ("accel_vrw_ug_rthz", acc, per_ug)):
        value = _rms([x.white if x.white > 0 else None for x in fits])
        if value is None:
            comments.append("%s: no white noise resolved" % name)
        else:
            keys[name] = value / unit
    axes = gyro_white_per_vehicle_axis(result, mounting_deg)
    if axes is not None:
        turned = any(float(a) != 0.0 for a in mounting_deg)
        comments.append("gyro_arw_degps_rthz: x, y, z of %s; one figure for every axis: %.6g (their RMS)" % (
            "the vehicle's axes (the log's turned by the mounting %s deg)" % ", ".join("%g" % a for a in mounting_deg)
            if turned else "the log's axes (the vehicle's when the IMU has no mounting_deg)",
            keys["gyro_arw_degps_rthz"]))
        keys["gyro_arw_degps_rthz"] = [v / per_degps for v in axes]
    for name, fits, unit in (("gyro_bias_instability_degph", gyro, per_degph),
                             ("accel_bias_instability_ug", acc, per_ug)):
        value = _rms([x.gm_sigma for x in fits])
        if value is None:
            comments.append("%s: no Gauss-Markov bias resolved (the log is too short or the bias too small)" % name)
        else:
            keys[name] = value / unit
    taus = [x.gm_tau_s for x in gyro + acc if x.gm_tau_s is not None]
    if taus:
        keys["bias_tau_s"] = float(np.median(taus))
    comments.append("gyro rate random walk %.4g deg/s/sqrt(s), accelerometer %.4g ug/sqrt(s) (no scenario key)" % (
        _rms([x.rrw for x in gyro]) / per_degps, _rms([x.rrw for x in acc]) / per_ug))
    comments.append("IEEE 952 bias instability (flat part / 0.664): gyro %.4g deg/h, accelerometer %.4g ug%s" % (
        _rms([x.bias_instability_ieee952 for x in gyro]) / per_degph,
        _rms([x.bias_instability_ieee952 for x in acc]) / per_ug,
        "" if all(x.flat for x in gyro + acc) else " (a bound: some curves have no flat part in the log's range)"))
    return keys, comments


def key_text(value):
    """A key's value as TOML: a number, or a list of numbers, 6 significant digits."""
    return "[%s]" % ", ".join("%.6g" % v for v in value) if isinstance(value, list) else "%.6g" % value


def imu_noise_toml(result, mounting_deg=(0.0, 0.0, 0.0)):
    """``imu_noise.toml``: an ``[imu.filter.ins15]`` table of :func:`ins15_noise_keys`, ready to paste."""
    keys, comments = ins15_noise_keys(result, mounting_deg)
    lines = ["# IMU noise measured by hybridnav allan from %s (%d samples at %.6g Hz, %.1f s), as measured:"
             % (result.source, result.n_samples, result.rate_hz, result.n_samples / result.rate_hz),
             "# not inflated for vehicle vibration. Paste under the [[imu]] it belongs to.",
             "[imu.filter.ins15]"]
    lines += ["%s = %s" % (k, key_text(v)) for k, v in keys.items()]
    lines += ["# " + c for c in comments]
    return "\n".join(lines) + "\n"


def _fit_doc(fit):
    return {"white": fit.white, "gm_sigma": fit.gm_sigma, "gm_tau_s": fit.gm_tau_s, "rrw": fit.rrw,
            "bias_instability_ieee952": fit.bias_instability_ieee952, "tau_flat_s": fit.tau_flat_s,
            "flat": fit.flat, "rms_log_error": fit.rms_log_error}


def write_allan_files(result, out_dir, mounting_deg=(0.0, 0.0, 0.0)):
    """Write ``imu_noise.toml``, ``allan.csv`` (the curves) and ``allan.json`` (curves and fits) into
    ``out_dir`` (created); returns their paths.  ``mounting_deg``: :func:`ins15_noise_keys`.
    Formats: docs/formats.md, "Allan deviation"."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    toml_path, csv_path, json_path = out / "imu_noise.toml", out / "allan.csv", out / "allan.json"
    toml_path.write_text(imu_noise_toml(result, mounting_deg), encoding="utf-8")
    units = {a: ("radps" if a.startswith("gyro") else "mps2") for a in AXES}
    with open(csv_path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["tau_s", "n_terms"] + ["%s_%s" % (a, units[a]) for a in AXES])
        for i, tau in enumerate(result.tau_s):
            w.writerow(["%.9g" % tau, int(result.n_terms[i])] + ["%.9g" % result.adev[a][i] for a in AXES])
    keys, comments = ins15_noise_keys(result, mounting_deg)
    doc = {"format": "hybridnav-allan", "version": 1, "source": result.source, "rate_hz": result.rate_hz,
           "samples": result.n_samples, "tau_s": list(map(float, result.tau_s)),
           "n_terms": list(map(int, result.n_terms)),
           "axes": {a: {"unit": "rad/s" if a.startswith("gyro") else "m/s^2",
                        "adev": list(map(float, result.adev[a])), "fit": _fit_doc(result.fits[a])} for a in AXES},
           "ins15": keys, "notes": comments}
    json_path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return [toml_path, csv_path, json_path]
