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
at the row that completes the window. Everything runs on the host (numpy), not on a board.

The defaults come from the drive of ``drive_0708`` (benchmarks/drive_wheel_vibration.py): the
weights from its order analysis; 4 s windows (3 s gave a third of the estimates, 6 s more but
with a 3 s delay and 17 % of them beyond 3 sigma); the temperature 0.5 and the no-line level
1.75 from a sweep as the setting with the most estimates whose errors stay mostly within 3 sigma
(127 estimates, 6 % beyond; level 2: 93, 3 %; level 1.5: 168, 11 %; temperature 0.4: 170, 15 %;
0.7: 69, 1 %); on the synthetic drive of the tests 96 % of them are within 2 sigma. The drive's wheel
line is seen in about 14 % of the windows above 3 m/s. What it gets wrong: another line that
scales with the speed (an engine order in a gear: 0.9, 1.14, 1.3 or 5/3 of the wheel's on the
drive) can hold the tracker for a second or two with a small sigma; the filter's innovation gate
is the backstop.
"""

from dataclasses import dataclass

import numpy as np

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
        self.temperature = float(temperature)
        self.null_score = float(null_score)
        self.switch_probability = float(switch_probability)
        self.moving_level_gap = float(moving_level_gap)
        self.max_gap_s = 5.0 / self.rate_hz if max_gap_s is None else float(max_gap_s)
        self.speed_grid_mps = np.arange(min_speed_mps, max_speed_mps + 0.5 * speed_step_mps, speed_step_mps)
        self._speed_step_mps = float(speed_step_mps)
        self._hann = np.hanning(self.window_n)
        self._nfft = int(nfft)
        freq_hz = np.fft.rfftfreq(self._nfft, 1.0 / self.rate_hz)
        self._level_band = (freq_hz >= level_band_hz[0]) & (freq_hz <= level_band_hz[1])
        self.whitening_step = float(whitening_step)
        self.whitening_quantile = float(whitening_quantile)
        self.whitening_warmup = int(whitening_warmup)
        self._freq_hz = freq_hz
        per_block = max(int(round(trend_block_hz / (freq_hz[1] - freq_hz[0]))), 1)
        first = int(np.searchsorted(freq_hz, band_hz[0]))
        n_blocks = max((int(np.searchsorted(freq_hz, band_hz[1], side="right")) - first) // per_block, 1)
        self._trend_bins = first + np.arange(n_blocks * per_block).reshape(n_blocks, per_block)
        self._trend_centres_hz = freq_hz[self._trend_bins].mean(axis=1)
        self._harmonic_sum = HarmonicSum(freq_hz, self.speed_grid_mps, self.circumference_m, weights, band_hz)
        self._transition_kernel = _gaussian_kernel(accel_sigma_mps2 * self.hop_n / self.rate_hz, speed_step_mps)
        n_grid = len(self.speed_grid_mps)
        self._posterior = np.r_[np.zeros(n_grid), 1.0]  # start in "no line"
        self._background = None
        self._n_harmonics = weights.shape[1]
        self._n_windows_whitened = 0
        self._quietest_level = np.inf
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
        self._posterior = np.r_[np.zeros(len(self.speed_grid_mps)), 1.0]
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
        out = []
        while self._k_window_end < self._k_next:
            a = self._k_window_end - self.window_n + 1 - self._k_buffer0
            window = self._buffer[a:a + self.window_n]
            t_end_s = self._t_uniform0_s + self._k_window_end / self.rate_hz
            t_available_s = float(t_all[np.searchsorted(t_all, t_end_s - 1e-9)])
            t_centre_s = t_end_s - self.delay_s
            est = self._window(window, t_available_s, t_centre_s)
            if est is not None:
                out.append(est)
            self._k_window_end += self.hop_n
        drop = self._k_window_end - self.window_n + 1 - self._k_buffer0
        if drop > 0:
            self._buffer = self._buffer[drop:]
            self._k_buffer0 += drop
        return out

    def _window(self, window, t_available_s, t_centre_s):
        """Steps 2 to 6 for one window; the estimate row or None."""
        self.n_windows += 1
        x = (window - window.mean(axis=0)) * self._hann[:, None]
        # step 2: L_c(f) = ln |X_c(f)|^2 (a floor keeps a silent channel finite)
        log_power = np.log(np.abs(np.fft.rfft(x, self._nfft, axis=0)) ** 2 + 1e-30).T
        # step 5: the road noise over the level band, against the quietest window so far
        level = float(np.mean(np.median(log_power[:3, self._level_band], axis=1)))
        self._quietest_level = min(self._quietest_level, level)
        moving = level > self._quietest_level + self.moving_level_gap
        # step 3: W_c(f) = L_c(f) - m_c(f), m_c the running mean of the previous windows
        whitened = self._whiten(log_power)
        # step 4: S(v) = sum_ch w_ch W_c(h v / C) / sqrt(sum_ch w_ch^2)
        score = self._harmonic_sum.score(whitened)
        # step 6: the HMM forward step
        quality, speed, sigma = self._track(score, moving)
        self._learn_background(log_power)
        self.n_moving += int(moving)
        self.n_line += int(quality >= self.min_quality)
        given = moving and quality >= self.min_quality and sigma <= self.max_sigma_mps
        if self._trace is not None:
            self._trace.append((t_available_s, t_centre_s, speed, sigma, quality, float(moving), float(given)))
        if not given:
            return None
        self.n_estimates += 1
        return t_available_s, t_centre_s, speed, sigma, quality

    def _whiten(self, log_power):
        """Step 3: ``W = L - b - t``: ``b`` the per-bin background of the previous windows
        (:meth:`_learn_background`), ``t`` the window's own trend over frequency (the medians of
        ``trend_block_hz`` blocks, interpolated)."""
        if self._background is None:
            self._background = log_power.copy()
        whitened = log_power - self._background
        block_medians = np.median(whitened[:, self._trend_bins], axis=2)
        trend = np.stack([np.interp(self._freq_hz, self._trend_centres_hz, m) for m in block_medians])
        return whitened - trend

    def _learn_background(self, log_power):
        """The background after this window: the plain mean of the first ``whitening_warmup``
        windows, then a running lower quantile (``whitening_quantile``): in each bin a step of
        ``whitening_step * q`` up when the window is above it, ``whitening_step * (1 - q)`` down
        when below. It settles where the bin is above it a fraction ``q`` of the time: a fixed
        line (the engine's, the body's) is learnt, a speed held for a while much more slowly."""
        self._n_windows_whitened += 1
        if self._n_windows_whitened <= self.whitening_warmup:
            self._background += (log_power - self._background) / self._n_windows_whitened
            return
        q = self.whitening_quantile
        above = log_power > self._background
        self._background += self.whitening_step * np.where(above, q, q - 1.0)

    def _track(self, score, moving):
        """One forward step: predict through the transition, weigh by the emission, normalise."""
        p_line = self._posterior[:-1]
        p_none = self._posterior[-1]
        s = self.switch_probability
        n_grid = len(p_line)
        # predict: p(v_k) = (1 - s) sum_j K(v_k - v_j) p(v_j) + s p(none) / n;  p(none) = s P(line) + (1 - s) p(none)
        pred_line = (1.0 - s) * np.convolve(p_line, self._transition_kernel, mode="same") + s * p_none / n_grid
        pred_none = s * p_line.sum() + (1.0 - s) * p_none
        # emission: exp(S(v) / T) for a speed, exp(S0 / T) for no line; a standstill has no line
        if moving:
            log_e = np.r_[score, self.null_score] / self.temperature
            log_e -= log_e.max()
            post = np.r_[pred_line, pred_none] * np.exp(log_e)
        else:
            post = np.r_[np.zeros(n_grid), 1.0]
        total = post.sum()
        post = post / total if total > 0 else np.r_[np.zeros(n_grid), 1.0]
        self._posterior = post
        quality = 1.0 - post[-1]
        if quality <= 0.0:
            return 0.0, np.nan, np.nan
        p = post[:-1] / quality
        speed = float(p @ self.speed_grid_mps)
        var = float(p @ (self.speed_grid_mps - speed) ** 2)
        # the spread the posterior does not hold (the smeared line of a changing speed, the grid)
        sigma = float(np.sqrt(var + self.sigma_floor_mps ** 2))
        return float(quality), speed, sigma


class HarmonicSum:
    """Step 4 as a table: for every (channel, harmonic) term and grid speed, the two spectrum bins
    around ``h v / C`` and their linear-interpolation weights times ``w_ch / sqrt(sum w^2)`` (terms
    outside the band weigh 0)."""

    def __init__(self, freq_hz, speed_grid_mps, circumference_m, weights, band_hz):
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
        self.index = np.array(index)
        weight = np.array(weight)
        # the terms' weights w_ch (each split over two bins): sum w^2 from the pairs' sums
        w_term = weight[0::2] + weight[1::2]
        norm = np.sqrt((w_term ** 2).sum(axis=0))
        self.weight = weight / np.where(norm > 0, norm, 1.0)

    def score(self, whitened):
        """``S(v)`` for the ``(channels, bins)`` whitened log spectra."""
        return (whitened.ravel()[self.index] * self.weight).sum(axis=0)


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
