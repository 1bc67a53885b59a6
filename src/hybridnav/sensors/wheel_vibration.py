"""A speedometer from the IMU's wheel vibration: a causal, streaming tracker of the wheel rotation.

A rolling wheel shakes the car at its rotation frequency ``f_wheel = v / C`` (``C`` the tyre's
rolling circumference) and at its harmonics ``h f_wheel`` (an out-of-round or unbalanced tyre,
the tread); on the real drive of ``drive_0708`` (docs/results.md, benchmarks/drive_wheel_vibration.py)
the order analysis shows harmonics 1 to 5 of ``0.531 Hz per m/s`` (``C = 1.88 m``), strongest in
the lateral specific force and the roll rate. :class:`WheelVibrationEstimator` turns blocks of
IMU rows (``IM_*`` of :mod:`hybridnav.core.stream`, vehicle axes) into speed estimates:

1. **Uniform samples**: the rows' six channels (specific force, rates) are interpolated linearly
   onto a uniform clock of ``rate_hz`` (the log's steps jitter by a few ms); a step longer than
   ``max_gap_s`` starts the window buffer again (no window spans a gap).
2. **Windows**: ``window_s`` of uniform samples every ``hop_s``, mean removed, Hann-weighted,
   zero-padded to ``nfft`` points: the log power spectrum ``L_c(f)`` of each channel ``c``.
3. **Whitening**: ``L_c(f) - b_c(f) - t_c(f)``: ``b_c`` the background of the *previous*
   windows per frequency bin (their plain mean over the first ``whitening_warmup`` windows, then a
   running lower quantile ``whitening_quantile`` by fixed steps, :meth:`_learn_background`, so a
   speed held for a while is learnt far more slowly than a line that is always there): the engine's
   and the body's fixed lines cancel; ``t_c`` the window's own trend over frequency (medians of
   ``trend_block_hz`` blocks): the road's broadband level and the body's wide resonances. A line
   that moves with the speed stands out.
4. **Harmonic sum** on a speed grid ``v`` (``min_speed_mps`` to ``max_speed_mps``):
   ``S(v) = sum_ch w_ch W_c(h v / C) / sqrt(sum_ch w_ch^2)`` over the channels and harmonics whose
   frequency lies in ``band_hz``; the weights ``w_ch`` are the order analysis's line heights
   (:data:`DEFAULT_WEIGHTS`); the normalisation keeps the noise of ``S`` alike at every speed.
5. **Moving gate**: the median log power of the specific force over ``level_band_hz`` (the road
   noise) against the quietest window so far; a window less than ``moving_level_gap`` (natural
   log units) above it is a standstill or a crawl: the tracker is told there is no line.
6. **Tracker**: an HMM forward filter over the speed grid plus one "no line" state. Transition:
   the speed a random walk of ``accel_sigma_mps2 * hop_s`` per window (a Gaussian kernel, cut
   at 4 sigma), the line lost or found with probability ``switch_probability`` per window (found
   anywhere on the grid). Emission: ``exp(S(v) / temperature)`` for a speed, ``exp(null_score /
   temperature)`` for no line. Per window: ``quality`` = P(line | windows so far), the estimate
   the posterior mean of the speed given a line, ``sigma`` its posterior deviation with
   ``sigma_floor_mps`` added in quadrature (what the posterior does not hold: the line smeared by
   a changing speed over the window, the grid). An estimate is given when ``quality >= min_quality`` and ``sigma <=
   max_sigma_mps``; else none.

The estimate describes the window's centre: it is available ``delay_s`` later (half a window),
at the row that completes the window. Everything runs on the host, not on a board: the spectra
of a block's windows in one numpy FFT, steps 3 to 6 window by window in a numba kernel
(:func:`_windows_kernel`; numpy per window when numba is off, the same estimates).

The defaults come from the drive of ``drive_0708`` (benchmarks/drive_wheel_vibration.py): the
weights from its order analysis; 4 s windows (3 s gave a third of the estimates, 6 s more but
with a 3 s delay and 17 % of them beyond 3 sigma); the temperature 0.5 and the no-line level
1.75 from a sweep as the setting with the most estimates whose errors stay mostly within 3 sigma
(127 estimates, 6 % beyond; level 2: 93, 3 %; level 1.5: 168, 11 %; temperature 0.4: 170, 15 %;
0.7: 69, 1 %); on the synthetic drive of the tests 96 % of them are within 2 sigma. The drive's wheel
line is seen in about 14 % of the windows above 3 m/s. What it gets wrong: another line that
scales with the speed (an engine order in a gear: 0.9, 1.14, 1.3 or 5/3 of the wheel's on the
drive) can hold the tracker for a second or two with a small sigma; the filter's innovation gate
is the backstop. A simulated IMU carries the line with ``[imu.vibration] profile = "car_roof_wheels"``
(:mod:`hybridnav.sim.vibration`: the drive's lines at their measured C/N0), so the tracker and the filter's use
of it can be checked against a truth (docs/results.md, "The wheel lines in the simulator").
"""

import math
from dataclasses import dataclass

import numpy as np

from hybridnav.core._jit import ENABLED as JIT_ENABLED, jit
from hybridnav.core.stream import IM_ACC, IM_GYRO, IM_STALE, IM_T

#: The constructor's settings a scenario sets (``[imu.odometer] vibration_<name>``, docs/formats.md).
TUNABLE_PARAMETERS = ("window_s", "hop_s", "min_quality", "max_sigma_mps", "sigma_floor_mps", "min_speed_mps",
                      "max_speed_mps", "speed_step_mps", "accel_sigma_mps2", "switch_probability", "temperature",
                      "null_score", "whitening_step", "whitening_quantile", "whitening_warmup", "trend_block_hz",
                      "moving_level_gap", "weights", "band_hz", "level_band_hz", "max_gap_s", "nfft")

#: Channels of the rows used, in this order: specific force x, y, z, angular rate x, y, z (vehicle axes).
CHANNELS = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")
_COLUMNS = (IM_ACC, IM_ACC + 1, IM_ACC + 2, IM_GYRO, IM_GYRO + 1, IM_GYRO + 2)

#: Weight of each (channel, harmonic 1..5): the drive_0708 order analysis's line heights (whitened
#: log power at ``h * 0.531 Hz per m/s`` minus the off-line median, windows above 4 m/s, vehicle
#: axes): lateral force and roll rate carry the first harmonic, the yaw rate the first two, the
#: forward and vertical force the third (benchmarks/drive_wheel_vibration.py prints the table).
DEFAULT_WEIGHTS = np.array([
    [0.56, 0.51, 0.54, 0.33, 0.05],  # acc_x
    [0.96, 0.73, 0.42, 0.23, 0.25],  # acc_y
    [0.33, 0.37, 0.50, 0.37, 0.28],  # acc_z
    [0.87, 0.53, 0.29, 0.25, 0.18],  # gyro_x
    [0.20, 0.23, 0.41, 0.27, 0.39],  # gyro_y
    [1.11, 0.89, 0.14, 0.17, 0.15],  # gyro_z
])


def estimate_delay_s(window_s, rate_hz):
    """How long after the time it describes (its window's centre) an estimate of ``window_s`` windows of
    samples at ``rate_hz`` is available [s]: half the window, between its first and last sample."""
    return 0.5 * (int(round(window_s * rate_hz)) - 1) / rate_hz


class WheelVibrationError(ValueError):
    """A setting the estimator cannot work with (names it and what was expected); ``parameter`` is the
    constructor argument at fault."""

    def __init__(self, message, parameter=None):
        super().__init__(message)
        self.parameter = parameter


@dataclass(frozen=True)
class SpeedEstimates:
    """Estimates of one :meth:`WheelVibrationEstimator.push`, one entry per estimate given.

    ``t_available_s``: the row that completed the window (its time); ``t_centre_s``: the window's
    centre, the time the speed describes; ``speed_mps``, ``sigma_mps``; ``quality`` P(line)."""

    t_available_s: np.ndarray
    t_centre_s: np.ndarray
    speed_mps: np.ndarray
    sigma_mps: np.ndarray
    quality: np.ndarray

    def __len__(self):
        return len(self.t_available_s)


@dataclass(frozen=True)
class WindowTrace:
    """Every window's tracker output (kept with ``keep_trace=True``): the arrays of
    :class:`SpeedEstimates` for every window, estimate given or not, and ``given`` (bool)."""

    t_available_s: np.ndarray
    t_centre_s: np.ndarray
    speed_mps: np.ndarray
    sigma_mps: np.ndarray
    quality: np.ndarray
    moving: np.ndarray
    given: np.ndarray


class WheelVibrationEstimator:
    """The causal streaming speed tracker of the module docstring.

    Parameters
    ----------
    wheel_circumference_m : the tyre's rolling circumference [m]: speed = rotation frequency * it.
    rate_hz : the uniform clock the rows are interpolated onto [Hz] (the IMU's rate).
    window_s, hop_s : window length and step [s] (step 2).
    min_quality : the least P(line) for an estimate (step 6).
    max_sigma_mps : the largest sigma for an estimate [m/s].
    sigma_floor_mps : added in quadrature to the posterior deviation [m/s] (step 6).
    min_speed_mps, max_speed_mps, speed_step_mps : the speed grid [m/s].
    accel_sigma_mps2 : the random walk's acceleration 1-sigma [m/s^2].
    switch_probability : P(line lost) = P(line found) per window.
    temperature, null_score : the emission's temperature and the "no line" level, in units of
        the harmonic sum (step 6).
    whitening_step, whitening_quantile, whitening_warmup, trend_block_hz : the background's
        running-quantile step [ln power per window] and quantile, its plain-mean warm-up [windows],
        the frequency trend's blocks [Hz] (step 3).
    moving_level_gap : the road noise's excess over the quietest window for "moving" [ln power].
    weights : (6, H) weights of channel x harmonic 1..H (:data:`DEFAULT_WEIGHTS`).
    band_hz, level_band_hz : (low, high) frequency bands of steps 3-4 and 5 [Hz].
    max_gap_s : a longer step of the rows starts the window buffer again [s] (default 5 periods).
    nfft : FFT length (zero padding).
    keep_trace : keep every window's output (:meth:`trace`).

    A scenario sets each of :data:`TUNABLE_PARAMETERS` as ``[imu.odometer] vibration_<name>``. A setting
    the estimator cannot work with raises :class:`WheelVibrationError` naming it (``parameter``).
    """

    def __init__(self, wheel_circumference_m, rate_hz, window_s=4.0, hop_s=0.5, min_quality=0.95,
                 max_sigma_mps=0.5, sigma_floor_mps=0.05, min_speed_mps=3.0, max_speed_mps=40.0,
                 speed_step_mps=0.05, accel_sigma_mps2=1.0, switch_probability=0.02, temperature=0.5,
                 null_score=1.75, whitening_step=0.04, whitening_quantile=0.25, whitening_warmup=20,
                 trend_block_hz=1.0, moving_level_gap=3.0, weights=DEFAULT_WEIGHTS, band_hz=(0.5, 45.0),
                 level_band_hz=(15.0, 45.0), max_gap_s=None, nfft=4096, keep_trace=False):
        positive = [("wheel_circumference_m", wheel_circumference_m), ("rate_hz", rate_hz), ("window_s", window_s),
                    ("hop_s", hop_s), ("speed_step_mps", speed_step_mps), ("accel_sigma_mps2", accel_sigma_mps2),
                    ("temperature", temperature), ("whitening_step", whitening_step),
                    ("trend_block_hz", trend_block_hz)]
        if max_gap_s is not None:
            positive.append(("max_gap_s", max_gap_s))
        for name, value in positive:
            _check(name, value, _is_number(value) and value > 0, "a number > 0")
        _check("max_sigma_mps", max_sigma_mps, _is_number(max_sigma_mps, allow_inf=True) and max_sigma_mps > 0,
               "a number > 0 (inf: no limit)")
        _check("sigma_floor_mps", sigma_floor_mps, _is_number(sigma_floor_mps) and sigma_floor_mps >= 0,
               "a number >= 0")
        _check("null_score", null_score, _is_number(null_score), "a finite number")
        _check("moving_level_gap", moving_level_gap, _is_number(moving_level_gap), "a finite number")
        _check("min_quality", min_quality, _is_number(min_quality) and 0.0 <= min_quality <= 1.0,
               "a probability in [0, 1]")
        _check("switch_probability", switch_probability,
               _is_number(switch_probability) and 0.0 < switch_probability < 1.0, "a probability in (0, 1)")
        _check("whitening_quantile", whitening_quantile,
               _is_number(whitening_quantile) and 0.0 < whitening_quantile < 1.0, "a quantile in (0, 1)")
        _check("whitening_warmup", whitening_warmup,
               isinstance(whitening_warmup, (int, np.integer)) and not isinstance(whitening_warmup, bool)
               and whitening_warmup >= 1, "a whole number of windows >= 1")
        self.circumference_m = float(wheel_circumference_m)
        self.rate_hz = float(rate_hz)
        self.window_n = int(round(window_s * rate_hz))
        self.hop_n = int(round(hop_s * rate_hz))
        if self.window_n < 16 or self.hop_n < 1:
            raise WheelVibrationError("window_s = %g s and hop_s = %g s at %g Hz: expected at least 16 samples per "
                                      "window and 1 per hop" % (window_s, hop_s, rate_hz), "window_s")
        _check("nfft", nfft, isinstance(nfft, (int, np.integer)) and not isinstance(nfft, bool)
               and nfft >= self.window_n, "a whole number of points >= the window's %d samples (%g s at %g Hz)"
               % (self.window_n, window_s, rate_hz))
        _check("min_speed_mps", min_speed_mps, _is_number(min_speed_mps) and _is_number(max_speed_mps)
               and 0.0 < min_speed_mps < max_speed_mps - speed_step_mps,
               "0 < min_speed_mps < max_speed_mps (%r m/s) by more than one speed_step_mps (%r m/s)"
               % (max_speed_mps, speed_step_mps))
        nyquist_hz = 0.5 * self.rate_hz
        for name, band in (("band_hz", band_hz), ("level_band_hz", level_band_hz)):
            ok = (np.shape(band) == (2,) and all(_is_number(b) for b in band)
                  and 0.0 <= band[0] < band[1] <= nyquist_hz)
            _check(name, band, ok, "(low, high) with 0 <= low < high <= %g Hz (half the rate)" % nyquist_hz)
        _check("trend_block_hz", trend_block_hz, trend_block_hz <= band_hz[1] - band_hz[0],
               "at most the width of band_hz (%g Hz)" % (band_hz[1] - band_hz[0]))
        try:
            weights = np.asarray(weights, dtype=float)
            got = "shape %s" % (weights.shape,)
        except (TypeError, ValueError):
            weights, got = np.zeros(0), "rows of different lengths or not numbers"
        if (weights.ndim != 2 or weights.shape[0] != len(CHANNELS) or weights.shape[1] < 1
                or not np.all(np.isfinite(weights)) or np.any(weights < 0) or not weights.any()):
            raise WheelVibrationError("weights: expected a (6, harmonics) array of finite weights >= 0, not all 0 "
                                      "(rows %s, columns harmonics 1, 2, ...); got %s"
                                      % (", ".join(CHANNELS), got), "weights")
        self.min_quality = float(min_quality)
        self.max_sigma_mps = float(max_sigma_mps)
        self.sigma_floor_mps = float(sigma_floor_mps)
        self.max_gap_s = 5.0 / self.rate_hz if max_gap_s is None else float(max_gap_s)
        self.speed_grid_mps = np.arange(min_speed_mps, max_speed_mps + 0.5 * speed_step_mps, speed_step_mps)
        self._hann = np.hanning(self.window_n)
        self._nfft = int(nfft)
        freq_hz = np.fft.rfftfreq(self._nfft, 1.0 / self.rate_hz)
        self._level_bins = np.flatnonzero((freq_hz >= level_band_hz[0]) & (freq_hz <= level_band_hz[1]))
        self._freq_hz = freq_hz
        per_block = max(int(round(trend_block_hz / (freq_hz[1] - freq_hz[0]))), 1)
        first = int(np.searchsorted(freq_hz, band_hz[0]))
        n_blocks = max((int(np.searchsorted(freq_hz, band_hz[1], side="right")) - first) // per_block, 1)
        trend_bins = first + np.arange(n_blocks * per_block).reshape(n_blocks, per_block)
        self._trend_first, self._trend_blocks, self._trend_per_block = first, n_blocks, per_block
        self._trend_centres_hz = freq_hz[trend_bins].mean(axis=1)
        self._score_index, self._score_weight = harmonic_sum_table(freq_hz, self.speed_grid_mps, self.circumference_m,
                                                                   weights, band_hz)
        nonzero = self._score_weight != 0.0
        self._score_span = np.array([[np.argmax(row), len(row) - np.argmax(row[::-1])] if row.any() else [0, 0]
                                     for row in nonzero], dtype=np.int64)
        self._transition_kernel = _gaussian_kernel(accel_sigma_mps2 * self.hop_n / self.rate_hz, speed_step_mps)
        self._settings = np.array([moving_level_gap, whitening_step, whitening_quantile, whitening_warmup,
                                   switch_probability, temperature, null_score, sigma_floor_mps], dtype=float)
        n_grid = len(self.speed_grid_mps)
        # the tracker's state, updated in place by _windows_steps: the posterior over the grid and
        # "no line" (last), the per-bin background, [background started, windows whitened, quietest level]
        self._posterior = np.r_[np.zeros(n_grid), 1.0]  # start in "no line"
        self._background = np.zeros((len(CHANNELS), len(freq_hz)))
        self._counters = np.array([0.0, 0.0, np.inf])
        # the uniform clock and the buffer of uniform samples
        self._t_uniform0_s = None
        self._k_next = 0  # index of the next uniform sample to make
        self._k_buffer0 = 0  # index of the buffer's first sample
        self._buffer = np.zeros((0, len(CHANNELS)))
        self._k_window_end = None  # index of the next window's last sample
        self._last_row = None  # (t, six values) of the last row seen
        self.n_windows = 0
        self.n_moving = 0
        self.n_line = 0
        self.n_estimates = 0
        self.n_restarts = 0
        self._trace = [] if keep_trace else None

    @property
    def delay_s(self):
        """How long after the time it describes (the window's centre) an estimate is available [s]."""
        return estimate_delay_s(self.window_n / self.rate_hz, self.rate_hz)

    def stats(self):
        """The counts for run.json: windows, moving, with a line, estimates, restarts at gaps."""
        share = self.n_line / self.n_windows if self.n_windows else None
        return {"windows": self.n_windows, "windows_moving": self.n_moving, "windows_with_line": self.n_line,
                "share_with_line": share, "estimates": self.n_estimates, "restarts_at_gaps": self.n_restarts,
                "delay_s": self.delay_s, "window_s": self.window_n / self.rate_hz, "hop_s": self.hop_n / self.rate_hz,
                "wheel_circumference_m": self.circumference_m}

    def trace(self):
        """Every window's output so far (:class:`WindowTrace`); needs ``keep_trace=True``."""
        if self._trace is None:
            raise WheelVibrationError("trace(): the estimator was made without keep_trace=True", "keep_trace")
        cols = np.array(self._trace, dtype=float).reshape(-1, 7)
        return WindowTrace(*(cols[:, i] for i in range(5)), moving=cols[:, 5] == 1.0, given=cols[:, 6] == 1.0)

    def restart(self):
        """Forget the samples (a gap, a split of the log) and the line: the tracker starts in "no
        line" (the speed after a hole is unknown); the background and the quiet level stay."""
        if self._t_uniform0_s is None:
            return  # nothing since the last start
        self._t_uniform0_s = None
        self._last_row = None
        self._buffer = np.zeros((0, len(CHANNELS)))
        self._posterior[:] = 0.0
        self._posterior[-1] = 1.0
        self.n_restarts += 1

    def push(self, rows):
        """Feed a block of rows (time order, ``IM_*`` columns); returns the :class:`SpeedEstimates` of
        the windows the block completes. Blocks of any size give the same estimates. Stale rows
        (``IM_STALE``: a repeated reading) are left out of the uniform samples."""
        out = []
        fresh = rows[:, IM_STALE] != 1.0
        t = np.asarray(rows[fresh, IM_T], dtype=float)
        values = np.asarray(rows[fresh][:, list(_COLUMNS)], dtype=float)
        previous_t_s = t[0] if self._last_row is None or not len(t) else self._last_row[0]
        cuts = np.flatnonzero(np.diff(t, prepend=previous_t_s) > self.max_gap_s)
        start = 0
        for cut in list(cuts) + [len(t)]:
            if cut > start:
                out += self._push_piece(t[start:cut], values[start:cut])
            if cut < len(t):
                self.restart()
            start = cut
        if not out:
            empty = np.zeros(0)
            return SpeedEstimates(empty, empty, empty, empty, empty)
        cols = np.array(out, dtype=float)
        return SpeedEstimates(cols[:, 0], cols[:, 1], cols[:, 2], cols[:, 3], cols[:, 4])

    def _push_piece(self, t, values):
        """Rows without a gap: extend the uniform samples (step 1), run every window they complete."""
        if self._t_uniform0_s is None:
            self._t_uniform0_s = float(t[0])
            self._k_next = 0
            self._k_buffer0 = 0
            self._k_window_end = self.window_n - 1
        if self._last_row is not None:
            t_all = np.r_[self._last_row[0], t]
            v_all = np.vstack([self._last_row[1][None, :], values])
        else:
            t_all, v_all = t, values
        k_last = int(np.floor((t_all[-1] - self._t_uniform0_s) * self.rate_hz + 1e-9))
        ks = np.arange(self._k_next, k_last + 1)
        t_u = self._t_uniform0_s + ks / self.rate_hz
        new = np.column_stack([np.interp(t_u, t_all, v_all[:, c]) for c in range(len(CHANNELS))])
        self._buffer = np.vstack([self._buffer, new])
        self._k_next = k_last + 1
        self._last_row = (float(t_all[-1]), v_all[-1].copy())
        ends = np.arange(self._k_window_end, self._k_next, self.hop_n)
        out = []
        for a in range(0, len(ends), _WINDOWS_PER_CALL):
            out += self._windows(ends[a:a + _WINDOWS_PER_CALL], t_all)
        if len(ends):
            self._k_window_end = int(ends[-1]) + self.hop_n
        drop = self._k_window_end - self.window_n + 1 - self._k_buffer0
        if drop > 0:
            self._buffer = self._buffer[drop:]
            self._k_buffer0 += drop
        return out

    def _windows(self, ends, t_all):
        """Steps 2 to 6 for the windows ending at uniform samples ``ends``: their spectra in one
        batch (step 2), the tracker window by window (:func:`_windows_kernel`); the estimate rows."""
        first = ends - self.window_n + 1 - self._k_buffer0
        x = np.empty((len(ends), len(CHANNELS), self.window_n))  # (windows, channels, samples)
        _weighted_windows(self._buffer, first, self._hann, x)
        # step 2: L_c(f) = ln |X_c(f)|^2 (a floor keeps a silent channel finite), (windows, channels, bins)
        log_power = np.abs(np.fft.rfft(x, self._nfft, axis=2))
        log_power *= log_power
        log_power += 1e-30
        np.log(log_power, out=log_power)
        result = np.empty((len(ends), 4))
        _windows_steps(log_power, self._background, self._counters, self._posterior, self._level_bins,
                       self._trend_first, self._trend_blocks, self._trend_per_block, self._trend_centres_hz,
                       self._freq_hz, self._score_index, self._score_weight, self._score_span,
                       self._transition_kernel, self.speed_grid_mps, self._settings, result)
        t_end_s = self._t_uniform0_s + ends / self.rate_hz
        t_available_s = t_all[np.searchsorted(t_all, t_end_s - 1e-9)]
        t_centre_s = t_end_s - self.delay_s
        quality, speed, sigma, moving = result.T
        moving = moving == 1.0
        given = moving & (quality >= self.min_quality) & (sigma <= self.max_sigma_mps)
        self.n_windows += len(ends)
        self.n_moving += int(moving.sum())
        self.n_line += int((quality >= self.min_quality).sum())
        self.n_estimates += int(given.sum())
        if self._trace is not None:
            self._trace += zip(t_available_s, t_centre_s, speed, sigma, quality, moving.astype(float),
                               given.astype(float))
        return list(zip(t_available_s[given], t_centre_s[given], speed[given], sigma[given], quality[given]))


@jit
def _weighted_windows_kernel(buffer, first, hann, out):
    """Step 2's input: ``out[w, c, k] = (buffer[first[w] + k, c] - mean) * hann[k]``, the mean over
    the window's samples summed in their order (as numpy's mean over a window's rows: the same
    bits as :func:`_weighted_windows_numpy`, tests/sensors/test_wheel_vibration.py)."""
    n = len(hann)
    for w in range(len(first)):
        for c in range(buffer.shape[1]):
            total = 0.0
            for k in range(n):
                total += buffer[first[w] + k, c]
            mean = total / n
            for k in range(n):
                out[w, c, k] = (buffer[first[w] + k, c] - mean) * hann[k]


def _weighted_windows_numpy(buffer, first, hann, out):
    """:func:`_weighted_windows_kernel` in numpy (numba off)."""
    windows = buffer[first[:, None] + np.arange(len(hann))]  # (windows, samples, channels)
    out[:] = ((windows - windows.mean(axis=1, keepdims=True)) * hann[None, :, None]).transpose(0, 2, 1)


#: The windows' demeaned, Hann-weighted samples as this process makes them.
_weighted_windows = _weighted_windows_kernel if JIT_ENABLED else _weighted_windows_numpy


#: Windows whose spectra are made in one batch (bounds the memory of a long block: about 300 kB a
#: window with the default 4,096-point FFT).
_WINDOWS_PER_CALL = 16


@jit
def _windows_kernel(log_power, background, counters, posterior, level_bins, trend_first, n_blocks, per_block,
                    trend_centres_hz, freq_hz, score_index, score_weight, score_span, transition_kernel,
                    speed_grid_mps, settings, result):
    """Steps 3 to 6 for a batch of windows, in order (each window's background is the previous
    windows', the tracker carries its posterior). ``score_span`` (terms, 2): the grid indices
    [first, end) where each row of ``score_weight`` is not 0 (outside them it adds nothing).

    ``log_power`` (windows, channels, bins): the windows' log spectra (step 2). Updated in place:
    ``background`` (channels, bins) (:func:`_learn_background`), ``counters`` [background started,
    windows whitened, quietest level], ``posterior`` (grid + "no line"). ``settings``:
    [moving_level_gap, whitening_step, whitening_quantile, whitening_warmup, switch_probability,
    temperature, null_score, sigma_floor_mps]. ``result`` (windows, 4): quality, speed, sigma, moving
    (1.0 or 0.0) of each window."""
    n_channels, n_bins = log_power.shape[1], log_power.shape[2]
    scratch = np.empty(max(len(level_bins), per_block))
    medians = np.empty(n_blocks)
    slopes = np.empty(max(n_blocks - 1, 1))
    whitened = np.empty(n_bins)
    score = np.empty(score_index.shape[1])
    spread = np.empty(len(speed_grid_mps) + len(transition_kernel) - 1)
    for w in range(log_power.shape[0]):
        lp = log_power[w]
        # step 5: the road noise over the level band, against the quietest window so far
        level = 0.0
        for c in range(3):
            for i in range(len(level_bins)):
                scratch[i] = lp[c, level_bins[i]]
            level += _median(scratch, len(level_bins))
        level = level / 3.0
        counters[2] = min(counters[2], level)
        moving = level > counters[2] + settings[0]
        # step 3: W = L - b - t: b the background of the previous windows, t the window's own
        # trend over frequency (the medians of trend_block_hz blocks, interpolated)
        if counters[0] == 0.0:
            background[:, :] = lp
            counters[0] = 1.0
        # step 4 as it goes: S(v) = sum_ch w_ch W_c(h v / C) / sqrt(sum_ch w_ch^2), terms in channel order
        score[:] = 0.0
        terms_per_channel = score_index.shape[0] // n_channels
        for c in range(n_channels):
            for i in range(n_bins):
                whitened[i] = lp[c, i] - background[c, i]
            for b in range(n_blocks):
                start = trend_first + b * per_block
                for i in range(per_block):
                    scratch[i] = whitened[start + i]
                medians[b] = _median(scratch, per_block)
            _subtract_interpolated(whitened, freq_hz, trend_centres_hz, medians, slopes)
            offset = c * n_bins
            for k in range(c * terms_per_channel, (c + 1) * terms_per_channel):
                for v in range(score_span[k, 0], score_span[k, 1]):
                    score[v] += whitened[score_index[k, v] - offset] * score_weight[k, v]
        # step 6: the HMM forward step
        quality, speed, sigma = _track(posterior, score, moving, transition_kernel, speed_grid_mps, settings[4],
                                       settings[5], settings[6], settings[7], spread)
        _learn_background(background, counters, lp, settings[1], settings[2], settings[3])
        result[w, 0] = quality
        result[w, 1] = speed
        result[w, 2] = sigma
        result[w, 3] = 1.0 if moving else 0.0


@jit
def _median(values, n):
    """The median of ``values[:n]`` (as ``np.median``), reordering them: by rank for a few values
    (the trend's blocks: no branch to mispredict), else a quickselect."""
    half = n // 2
    if n <= _RANK_MEDIAN_MAX:
        upper = _kth_by_rank(values, n, half)
        return upper if n % 2 == 1 else (_kth_by_rank(values, n, half - 1) + upper) / 2.0
    upper = _select(values, n, half)
    if n % 2 == 1:
        return upper
    lower = values[0]
    for i in range(1, half):  # after the select, values[:half] hold the half below
        lower = max(lower, values[i])
    return (lower + upper) / 2.0


#: Up to this many values :func:`_median` counts ranks (n^2 comparisons) rather than selects.
_RANK_MEDIAN_MAX = 64


@jit
def _kth_by_rank(values, n, k):
    """The ``k``-th smallest of ``values[:n]`` (0-based): the value with ``k`` values below it (or,
    among ties, the one whose run of equal values covers ``k``)."""
    for i in range(n):
        below = 0
        for j in range(n):
            below += values[j] < values[i]
        if below == k:
            return values[i]
    for i in range(n):  # ties at the k-th: no value has exactly k below it
        below, not_above = 0, 0
        for j in range(n):
            below += values[j] < values[i]
            not_above += values[j] <= values[i]
        if below <= k < not_above:
            return values[i]
    return np.nan


@jit
def _select(values, n, k):
    """The ``k``-th smallest of ``values[:n]`` (0-based), moved to ``values[k]`` with none larger
    before it: a quickselect with Hoare's partition about the middle element."""
    lo, hi = 0, n - 1
    while lo < hi:
        pivot = values[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while values[i] < pivot:
                i += 1
            while pivot < values[j]:
                j -= 1
            if i <= j:
                values[i], values[j] = values[j], values[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:  # values[j + 1:i] all equal the pivot
            return values[k]
    return values[k]


@jit
def _subtract_interpolated(y, x, xp, fp, slopes):
    """``y -= np.interp(x, xp, fp)`` for ascending ``x`` and ``xp``, with numpy's formula (each
    interval's slope, computed once, times the distance from its left end, plus its left value; the
    end values outside), so the same bits. ``slopes``: scratch of ``len(xp) - 1``."""
    n_p = len(xp)
    for j in range(n_p - 1):
        slopes[j] = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    j = 0
    for i in range(len(x)):
        xi = x[i]
        if xi < xp[0]:
            value = fp[0]
        elif xi >= xp[n_p - 1]:
            value = fp[n_p - 1]
        else:
            while xp[j + 1] <= xi:
                j += 1
            if xi == xp[j]:
                value = fp[j]
            else:
                value = slopes[j] * (xi - xp[j]) + fp[j]
        y[i] -= value


@jit
def _learn_background(background, counters, log_power, step, q, warmup):
    """The background after this window: the plain mean of the first ``warmup`` windows, then a
    running lower quantile ``q``: in each bin a step of ``step * q`` up when the window is above it,
    ``step * (1 - q)`` down when below. It settles where the bin is above it a fraction ``q`` of the
    time: a fixed line (the engine's, the body's) is learnt, a speed held for a while much more slowly."""
    counters[1] += 1.0
    warming = counters[1] <= warmup
    for c in range(background.shape[0]):
        for i in range(background.shape[1]):
            if warming:
                background[c, i] += (log_power[c, i] - background[c, i]) / counters[1]
            elif log_power[c, i] > background[c, i]:
                background[c, i] += step * q
            else:
                background[c, i] += step * (q - 1.0)


@jit
def _track(posterior, score, moving, transition_kernel, speed_grid_mps, s, temperature, null_score, sigma_floor_mps,
           spread):
    """One forward step of the tracker (``posterior`` updated in place; ``spread`` scratch of the
    grid's and the kernel's length less 1): predict through the transition, weigh by the emission,
    normalise; (quality, speed, sigma)."""
    n_grid = len(speed_grid_mps)
    n_kernel = len(transition_kernel)
    half = (n_kernel - 1) // 2
    total = 0.0
    if moving:  # (a standstill has no line: its posterior is "no line", whatever the prediction)
        # predict: p(v_k) = (1 - s) sum_j K(v_k - v_j) p(v_j) + s p(none) / n;  p(none) = s P(line) + (1 - s) p(none)
        p_none = posterior[n_grid]
        spread[:] = 0.0
        p_line = 0.0
        for j in range(n_grid):  # each p(v_j) spread over its neighbours, spread[half + k] the grid's v_k
            p_line += posterior[j]
            for i in range(n_kernel):
                spread[j + i] += posterior[j] * transition_kernel[i]  # (the kernel is even)
        found = s * p_none / n_grid
        for k in range(n_grid):
            posterior[k] = (1.0 - s) * spread[half + k] + found
        posterior[n_grid] = s * p_line + (1.0 - s) * p_none
        # emission: exp(S(v) / T) for a speed, exp(S0 / T) for no line
        top = null_score
        for k in range(n_grid):
            top = max(top, score[k])
        top = top / temperature
        for k in range(n_grid):
            posterior[k] *= math.exp(score[k] / temperature - top)
            total += posterior[k]
        posterior[n_grid] *= math.exp(null_score / temperature - top)
        total += posterior[n_grid]
    if total > 0.0:
        for k in range(n_grid + 1):
            posterior[k] /= total
    else:
        posterior[:] = 0.0
        posterior[n_grid] = 1.0
    quality = 1.0 - posterior[n_grid]
    if quality <= 0.0:
        return 0.0, np.nan, np.nan
    speed = 0.0
    for k in range(n_grid):
        speed += posterior[k] / quality * speed_grid_mps[k]
    var = 0.0
    for k in range(n_grid):
        var += posterior[k] / quality * (speed_grid_mps[k] - speed) ** 2
    # the spread the posterior does not hold (the smeared line of a changing speed, the grid)
    return quality, speed, math.sqrt(var + sigma_floor_mps ** 2)


def _windows_interpreted(log_power, background, counters, posterior, level_bins, trend_first, n_blocks, per_block,
                         trend_centres_hz, freq_hz, score_index, score_weight, score_span, transition_kernel,
                         speed_grid_mps, settings, result):
    """:func:`_windows_kernel` for an interpreter without numba (``HYBRIDNAV_NO_JIT``, or a first run
    on a cold cache that runs interpreted, :mod:`hybridnav.runner.warm`): the same steps, each
    window's in numpy (about 0.6 ms a window on the drive, where the kernel takes 0.13 ms compiled
    and 65 ms interpreted; docs/performance.md), every sum in the kernel's order (``np.cumsum``,
    the spread kernel tap by tap) and ``math.exp``: the same bits as the compiled kernel, so an
    interpreted run writes the same files (``tests/sensors/test_wheel_vibration.py``).
    ``score_span`` is not needed (the weights outside it are 0, the spectra finite)."""
    gap, step, q, warmup, s, temperature, null_score, sigma_floor_mps = settings
    n_channels, n_grid = log_power.shape[1], len(speed_grid_mps)
    n_kernel = len(transition_kernel)
    half = (n_kernel - 1) // 2
    trend = slice(trend_first, trend_first + n_blocks * per_block)
    spread = np.zeros(n_grid + n_kernel - 1)
    for w, lp in enumerate(log_power):
        # step 5
        m = np.median(lp[:3, level_bins], axis=1)
        level = (m[0] + m[1] + m[2]) / 3.0
        counters[2] = min(counters[2], level)
        moving = level > counters[2] + gap
        # step 3
        if counters[0] == 0.0:
            background[:] = lp
            counters[0] = 1.0
        whitened = lp - background
        medians = np.median(whitened[:, trend].reshape(n_channels, n_blocks, per_block), axis=2)
        whitened -= np.stack([np.interp(freq_hz, trend_centres_hz, m) for m in medians])
        # step 4
        score = np.cumsum(whitened.ravel()[score_index] * score_weight, axis=0)[-1]
        # step 6
        total = 0.0
        if moving:
            p_none = posterior[n_grid]
            spread[:] = 0.0
            for i in range(n_kernel - 1, -1, -1):  # each output's terms in the order of the grid, as the kernel
                spread[i:i + n_grid] += posterior[:n_grid] * transition_kernel[i]
            p_line = np.cumsum(posterior[:n_grid])[-1]
            posterior[:n_grid] = (1.0 - s) * spread[half:half + n_grid] + s * p_none / n_grid
            posterior[n_grid] = s * p_line + (1.0 - s) * p_none
            top = max(score.max(), null_score) / temperature
            posterior[:n_grid] *= [math.exp(x) for x in score / temperature - top]
            posterior[n_grid] *= math.exp(null_score / temperature - top)
            total = np.cumsum(posterior)[-1]
        if total > 0.0:
            posterior /= total
        else:
            posterior[:] = 0.0
            posterior[n_grid] = 1.0
        quality = 1.0 - posterior[n_grid]
        if quality <= 0.0:
            result[w, :3] = 0.0, np.nan, np.nan
        else:
            speed = np.cumsum(posterior[:n_grid] / quality * speed_grid_mps)[-1]
            var = np.cumsum(posterior[:n_grid] / quality * (speed_grid_mps - speed) ** 2)[-1]
            result[w, :3] = quality, speed, math.sqrt(var + sigma_floor_mps ** 2)
        result[w, 3] = 1.0 if moving else 0.0
        # the background after this window (_learn_background)
        counters[1] += 1.0
        if counters[1] <= warmup:
            background += (lp - background) / counters[1]
        else:
            background += step * np.where(lp > background, q, q - 1.0)


#: Steps 3 to 6 as this process runs them: the compiled kernel, or numpy when numba is off.
_windows_steps = _windows_kernel if JIT_ENABLED else _windows_interpreted


def harmonic_sum_table(freq_hz, speed_grid_mps, circumference_m, weights, band_hz):
    """Step 4 as a table: for every (channel, harmonic) term and grid speed, the two spectrum bins
    around ``h v / C`` (``index`` into the channels' spectra laid end to end) and their
    linear-interpolation weights times ``w_ch / sqrt(sum w^2)`` (``weight``; terms outside the band
    weigh 0), both (2 * terms, grid): ``S(v) = sum over rows of W.ravel()[index] * weight``."""
    n_channels, n_harmonics = weights.shape
    n_bins = len(freq_hz)
    df = freq_hz[1] - freq_hz[0]
    index, weight = [], []
    for c in range(n_channels):
        for h in range(1, n_harmonics + 1):
            f = h * speed_grid_mps / circumference_m
            inside = (f >= band_hz[0]) & (f <= band_hz[1])
            i0 = np.minimum(np.floor(f / df).astype(int), n_bins - 2)
            frac = f / df - i0
            w = weights[c, h - 1] * inside
            index += [c * n_bins + i0, c * n_bins + i0 + 1]
            weight += [w * (1.0 - frac), w * frac]
    weight = np.array(weight)
    # the terms' weights w_ch (each split over two bins): sum w^2 from the pairs' sums
    w_term = weight[0::2] + weight[1::2]
    norm = np.sqrt((w_term ** 2).sum(axis=0))
    return np.array(index, dtype=np.int64), weight / np.where(norm > 0, norm, 1.0)


def _gaussian_kernel(sigma_mps, step_mps):
    """The random walk's transition over one window: a normalised Gaussian over grid steps, cut at 4 sigma."""
    half = max(int(np.ceil(4.0 * sigma_mps / step_mps)), 1)
    k = np.arange(-half, half + 1) * step_mps
    kernel = np.exp(-0.5 * (k / max(sigma_mps, 1e-9)) ** 2)
    return kernel / kernel.sum()


def _is_number(value, allow_inf=False):
    """A real number (not a bool), finite unless ``allow_inf`` (never NaN)."""
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, bool):
        return False
    return bool(np.isfinite(value)) or (allow_inf and not np.isnan(value))


def _check(name, value, ok, expected):
    if not ok:
        raise WheelVibrationError("%s = %r: expected %s" % (name, value, expected), name)
