"""The data-quality policy of an IMU stream (``[imu.data_quality]``, docs/formats.md), stated and enforced.

One place for every IMU source kind (:mod:`hybridnav.runner.sources`): the rows a reader gives,
in file order, pass through a :class:`StreamQuality` before any mounting, AHRS or filter sees
them.  It carries its state across blocks and holds back the last ``outlier_lookahead`` rows
of a block until the next one arrives, so a block boundary changes nothing.

The rules, per sample, in this order (``action`` from the scenario):

``unreadable``
    The reader could not make a sample of the line (wrong column count, a non-numeric field, a
    raw log's cut line): always dropped (counted by the reader, named here).
``nonfinite``
    A non-finite or empty time, rate or specific force (the reader's own non-finite rejections
    included), or a non-finite AHRS angle when the filters use the device's angles: ``drop`` or
    ``stop``.
``out_of_range``
    A specific-force component beyond ``accel_range_mps2`` or a rate beyond ``gyro_range_dps``
    (in the sensor's axes, SI once read): ``drop`` or ``stop``.
``time_backward``
    A time not later than the last sample kept: ``drop`` or ``stop``.
``time_outlier``
    A time more than ``max_gap_periods`` periods ahead of the last sample kept, when most of the
    ``outlier_lookahead`` samples after it are earlier than it (a lone bad timestamp, not a new
    clock): ``drop`` or ``stop``.  So one line stamped 1e5 s in the future costs one sample.  The
    stream's first sample is also one when the samples after it follow each other but not it
    (a first line stamped in the past).
``gap``
    The same jump ahead when the samples after it carry on from it (the log really has a hole):
    ``bridge`` (kept; the filters propagate across it as one long step, unaided; each gap is a
    warning), ``split`` (kept; the stream is cut there into segments, :meth:`StreamQuality.segments`,
    and the IMU's filters start again at the first sample after the gap as at the start of a log:
    :meth:`hybridnav.fusion.pipeline.Pipeline.split_imu`; each split is a warning) or ``stop``.
``stale``
    A sample whose six values (rates and specific force) equal the last kept sample's, under a
    new time (a repeated reading, :func:`hybridnav.sensors.imu_log.stale_mask`; a raw log's
    reader flags them too): ``flag`` (kept with ``IM_STALE``: the filters do not use it as a
    measurement, the next fresh sample spans its interval), ``drop`` or ``stop``.

``stop`` raises :class:`DataQualityError` naming the line and the key that asked for it; the
source turns it into a :class:`~hybridnav.runner.sources.RunError` (exit 2).  Lines are the
source file's 1-based line numbers where it has lines (``first_lines``), else 0-based sample
indices of the source's stream (``first_samples``: a simulated IMU, a ROS bag topic).

:meth:`StreamQuality.summary` is run.json's ``stats.data_quality[imu]``;
:meth:`StreamQuality.warnings` the findings above the threshold (samples dropped beyond
``warn_fraction`` of the rows in, every gap bridged), one sentence each.
"""

import math

import numpy as np

from hybridnav.core.constants import degps_to_radps
from hybridnav.core.stream import IM_ACC, IM_EULER, IM_GYRO, IM_STALE, IM_T
from hybridnav.sensors.imu_log import stale_mask

#: The rules, in the order they are applied (module docstring).
RULES = ("unreadable", "nonfinite", "out_of_range", "time_backward", "time_outlier", "gap", "stale")
#: Line numbers (or sample indices) kept per rule and gaps listed in run.json.
MAX_FIRST = 10


class DataQualityError(ValueError):
    """A rule whose action is ``stop`` met a sample; the message names the line and the key."""


def _action_key(rule):
    return {"nonfinite": "nonfinite_action", "out_of_range": "out_of_range_action",
            "time_backward": "time_backward_action", "time_outlier": "time_outlier_action",
            "gap": "gap_action", "stale": "stale_action"}.get(rule)


def _outlier_ahead(t_s, ahead):
    """A jump to ``t_s`` is a lone bad timestamp: most of the samples after it are earlier."""
    return bool(ahead) and 2 * sum(1 for x in ahead if x < t_s) > len(ahead)


def _outlier_first(t_s, ahead, gap_s):
    """The stream's first sample is a lone bad timestamp: the step from it to the next one is out of
    bounds while the samples after it follow each other within bounds (a first line stamped in the
    past, say 0 before a POSIX clock)."""
    if len(ahead) < 2 or 0.0 < ahead[0] - t_s <= gap_s:
        return False
    return all(0.0 < b - a <= gap_s for a, b in zip(ahead, ahead[1:]))


def first_time_s(t_s, lookahead, gap_s):
    """The time of the first sample the time rules keep (a lone bad timestamp skipped: :class:`StreamQuality`),
    among the finite ``t_s``; None when there is none."""
    t = np.asarray(t_s, dtype=float)
    t = t[np.isfinite(t)]
    for i in range(len(t)):
        ti, ahead = float(t[i]), t[i + 1:i + 1 + lookahead].tolist()
        if not (_outlier_ahead(ti, ahead) or _outlier_first(ti, ahead, gap_s)):
            return ti
    return None


class StreamQuality:
    """The policy on one IMU's stream of row blocks (module docstring).

    Parameters
    ----------
    policy : hybridnav.scenario.DataQuality
        The IMU's ``[imu.data_quality]``.
    period_s : float
        The nominal sample period [s] (1 / the IMU's rate).
    where : str
        How messages name the stream, e.g. ``"imu[0].file: data/imu.csv"``.
    key : str
        The scenario key path of the policy, e.g. ``"imu[0].data_quality"``.
    check_angles : bool
        The filters use the rows' AHRS angles (``IM_EULER``): a non-finite one is a ``nonfinite`` sample.
    has_lines : bool
        The indices given with the rows are file lines (else sample indices).
    """

    def __init__(self, policy, period_s, where, key, check_angles, has_lines):
        self.policy = policy
        self.gap_s = float(policy.max_gap_periods) * float(period_s)
        self.where = where
        self.key = key
        self.check_angles = bool(check_angles)
        self.has_lines = bool(has_lines)
        self.rows_in = 0
        self.rows_used = 0
        self.counts = {rule: 0 for rule in RULES}
        self.first = {rule: [] for rule in RULES}
        self.gaps = []
        self.splits = 0  # gaps the stream was split at (gap_action = "split")
        self._split_times_s = []  # times of the first samples after splits not yet handed on by segments()
        self._segment = 0
        self._t_last_s = None  # time of the last sample kept
        self._last_values = None  # its six sensor values (the stale rule)
        self._pending = None  # (rows, indices) held back for the lookahead

    # ------------------------------------------------------------------ bookkeeping
    def action(self, rule):
        key = _action_key(rule)
        return "drop" if key is None else getattr(self.policy, key)

    def _where(self, index):
        return "%s:%d" % (self.where, index) if self.has_lines else "%s: sample %d" % (self.where, index)

    def _count(self, rule, indices, detail, count=None):
        """Count ``indices`` (line numbers; ``count`` of them when only the first are known) under ``rule``;
        raise when its action is ``stop``."""
        indices = [int(i) for i in indices]
        count = len(indices) if count is None else int(count)
        if not count:
            return
        if self.action(rule) == "stop":
            raise DataQualityError("%s: %s (%s = 'stop')" % (self._where(indices[0]) if indices else self.where,
                                                            detail(0), "%s.%s" % (self.key, _action_key(rule))))
        self.counts[rule] += count
        room = MAX_FIRST - len(self.first[rule])
        if room > 0:
            self.first[rule].extend(indices[:room])

    def reader_rejected(self, rejected):
        """Count the reader's rejected lines ``[(line, rule, detail), ...]`` (``nonfinite`` or ``unreadable``)."""
        self.rows_in += len(rejected)
        for line, rule, detail in rejected:
            self._count(rule, [line], lambda _k, d=detail: "%s (the reader rejected the line)" % d)

    def reader_counted(self, rule, count, first, detail):
        """Count ``count`` lines the reader rejected under ``rule``, of which it listed the ``first`` (a reader
        that keeps only its first few)."""
        self.rows_in += int(count)
        self._count(rule, first, lambda _k: "%s (the reader rejected it)" % detail, count)

    # ------------------------------------------------------------------ the stream
    def filter(self, blocks):
        """Rows kept, block by block, from ``blocks``: ``(rows, indices, rejected)`` each (rows ``(N, >= IM_SIZE)``
        in file order, their line numbers or sample indices, the reader's rejections since the last block)."""
        for rows, indices, rejected in blocks:
            self.reader_rejected(rejected)
            out = self._push(rows, np.asarray(indices, dtype=np.int64), final=False)
            if out is not None:
                yield out
        out = self._push(None, None, final=True)
        if out is not None:
            yield out

    def segments(self, blocks):
        """:meth:`filter` with the stream cut at every split (``gap_action = "split"``): ``(rows, segment)``
        pieces, ``segment`` 0 up to the first split, then 1, 2 ...; a piece never spans a split."""
        for rows in self.filter(blocks):
            t_s = rows[:, IM_T]
            a = 0
            while self._split_times_s and self._split_times_s[0] <= t_s[-1]:
                b = int(np.searchsorted(t_s, self._split_times_s.pop(0), side="left"))
                if b > a:
                    yield rows[a:b], self._segment
                    a = b
                self._segment += 1
            yield rows[a:], self._segment

    def _push(self, rows, indices, final):
        if rows is not None and len(rows):
            self.rows_in += len(rows)
            rows, indices = self._value_rules(rows, indices)
            if self._pending is not None:
                rows = np.concatenate((self._pending[0], rows))
                indices = np.concatenate((self._pending[1], indices))
        elif self._pending is not None:
            rows, indices = self._pending
        else:
            return None
        self._pending = None
        n_ready = len(rows) if final else len(rows) - int(self.policy.outlier_lookahead)
        if n_ready <= 0:
            self._pending = (rows, indices)
            return None
        keep = self._time_rules(rows[:, IM_T], indices, n_ready)
        if n_ready < len(rows):
            self._pending = (rows[n_ready:], indices[n_ready:])
        rows = rows[:n_ready][keep]
        indices = indices[:n_ready][keep]
        rows = self._stale_rule(rows, indices)
        if not len(rows):
            return None
        self.rows_used += len(rows)
        return rows

    def _value_rules(self, rows, indices):
        """``nonfinite`` then ``out_of_range``, vectorised: the rows that pass."""
        acc = rows[:, IM_ACC:IM_ACC + 3]
        gyro = rows[:, IM_GYRO:IM_GYRO + 3]
        finite = np.isfinite(rows[:, IM_T]) & np.all(np.isfinite(acc), axis=1) & np.all(np.isfinite(gyro), axis=1)
        if self.check_angles:
            finite &= np.all(np.isfinite(rows[:, IM_EULER:IM_EULER + 3]), axis=1)
        if not finite.all():
            bad = np.flatnonzero(~finite)
            self._count("nonfinite", indices[bad],
                        lambda k: "a non-finite time, rate, specific force%s" % (" or AHRS angle"
                                                                                 if self.check_angles else ""))
            rows, indices = rows[finite], indices[finite]
        gyro_max = degps_to_radps(float(self.policy.gyro_range_dps))
        acc_max = float(self.policy.accel_range_mps2)
        inside = (np.all(np.abs(rows[:, IM_ACC:IM_ACC + 3]) <= acc_max, axis=1)
                  & np.all(np.abs(rows[:, IM_GYRO:IM_GYRO + 3]) <= gyro_max, axis=1))
        if not inside.all():
            bad = np.flatnonzero(~inside)
            out = rows[bad]
            self._count("out_of_range", indices[bad],
                        lambda k: "specific force up to %.6g m/s^2 (range %g), rate up to %.6g deg/s (range %g)"
                        % (np.max(np.abs(out[k, IM_ACC:IM_ACC + 3])), acc_max,
                           math.degrees(np.max(np.abs(out[k, IM_GYRO:IM_GYRO + 3]))), self.policy.gyro_range_dps))
            rows, indices = rows[inside], indices[inside]
        return rows, indices

    def _time_rules(self, t_s, indices, n_ready):
        """Keep-mask of the first ``n_ready`` rows by ``time_backward``, ``time_outlier``, ``gap``; the rows
        after them are the lookahead.  Vectorised when no step is out of bounds, else sample by sample."""
        keep = np.ones(n_ready, dtype=bool)
        t = t_s[:n_ready]
        prev = -math.inf if self._t_last_s is None else self._t_last_s
        step = np.diff(np.concatenate(([prev], t)))
        odd = np.flatnonzero((step <= 0.0) | (step > self.gap_s))
        if not len(odd):
            self._t_last_s = float(t[-1])
            return keep
        start = int(odd[0])
        prev = self._t_last_s if start == 0 else float(t[start - 1])
        t_all = t_s.tolist()
        look = int(self.policy.outlier_lookahead)
        for i in range(start, n_ready):
            ti = t_all[i]
            if prev is not None and 0.0 < ti - prev <= self.gap_s:
                prev = ti
                continue
            if prev is not None and ti <= prev:
                keep[i] = False
                self._count("time_backward", [indices[i]],
                            lambda _k, a=ti, b=prev: "time %.6f s is not later than the last sample kept (%.6f s)"
                            % (a, b))
                continue
            ahead = t_all[i + 1:i + 1 + look]
            if _outlier_ahead(ti, ahead) or (prev is None and _outlier_first(ti, ahead, self.gap_s)):
                keep[i] = False
                self._count("time_outlier", [indices[i]],
                            lambda _k, a=ti, b=prev: "time %.6f s is %s of the clock the samples after it keep: a "
                            "lone bad timestamp" % (a, "out" if b is None else "%.6g s ahead" % (a - b)))
                continue
            if prev is not None:
                self._count("gap", [indices[i]],
                            lambda _k, a=ti, b=prev: "a gap of %.6g s (%.6f to %.6f s), more than "
                            "max_gap_periods = %g sample periods" % (a - b, b, a, self.policy.max_gap_periods))
                if len(self.gaps) < MAX_FIRST:
                    self.gaps.append({"start_s": prev, "end_s": ti, "duration_s": ti - prev,
                                      ("line" if self.has_lines else "sample"): int(indices[i]),
                                      "action": self.action("gap")})
                if self.action("gap") == "split":
                    self.splits += 1
                    self._split_times_s.append(ti)  # a stale first sample dropped: the next one starts it
            prev = ti
        if prev is not None:
            self._t_last_s = float(prev)
        return keep

    def _stale_rule(self, rows, indices):
        if not len(rows):
            return rows
        six = np.concatenate((rows[:, IM_ACC:IM_ACC + 3], rows[:, IM_GYRO:IM_GYRO + 3]), axis=1)
        stale = stale_mask(six, self._last_values) | (rows[:, IM_STALE] == 1.0)
        if stale.any():
            self._count("stale", indices[stale], lambda _k: "a stale sample (its six values repeat the previous one's)")
            if self.action("stale") == "drop":
                rows, six = rows[~stale], six[~stale]
            else:
                rows[:, IM_STALE] = np.where(stale, 1.0, rows[:, IM_STALE])
        if len(six):
            self._last_values = six[-1].copy()
        return rows

    # ------------------------------------------------------------------ read-outs
    def dropped(self):
        """Samples dropped by every rule (the reader's rejections included)."""
        return self.rows_in - self.rows_used

    def summary(self):
        """run.json's ``stats.data_quality[imu]``."""
        first_key = "first_lines" if self.has_lines else "first_samples"
        return {
            "rows_in": self.rows_in, "rows_used": self.rows_used,
            "rules": {rule: {"action": self.action(rule), "count": self.counts[rule], first_key: list(self.first[rule])}
                      for rule in RULES},
            "gaps": list(self.gaps), "gap_threshold_s": self.gap_s, "splits": self.splits,
        }

    def warnings(self, imu_name):
        """The findings above the threshold, one sentence each (module docstring)."""
        out = []
        what = "lines" if self.has_lines else "samples"
        n_gaps = self.counts["gap"]
        if n_gaps:
            g = self.gaps[0]
            done = ("split: the filters start again after each, as at the start of the log (segments 0 to %d)"
                    % n_gaps if self.action("gap") == "split" else "bridged, the filters propagating across unaided")
            out.append("imu %s: %d gap(s) longer than %g sample periods (%.3g s) %s; the first %.3f s long at %s %d "
                       "(%.6f to %.6f s)"
                       % (imu_name, n_gaps, self.policy.max_gap_periods, self.gap_s, done, g["duration_s"], what[:-1],
                          g.get("line", g.get("sample")), g["start_s"], g["end_s"]))
        dropped = self.dropped()
        if self.rows_in and dropped > self.policy.warn_fraction * self.rows_in:
            parts = ["%s %d (first %s %s)" % (rule, self.counts[rule], what,
                                               ", ".join(str(i) for i in self.first[rule][:5]))
                     for rule in RULES if self.counts[rule] and (rule != "stale" or self.action(rule) == "drop")
                     and rule != "gap"]
            out.append("imu %s: %d of %d samples dropped (%.3g %%, above warn_fraction %g): %s"
                       % (imu_name, dropped, self.rows_in, 100.0 * dropped / self.rows_in,
                          self.policy.warn_fraction, "; ".join(parts)))
        return out

    def lines(self, imu_name):
        """Every rule that met a sample, one terminal line each."""
        what = "lines" if self.has_lines else "samples"
        out = []
        for rule in RULES:
            if self.counts[rule]:
                out.append("imu %s: data quality %s: %d sample(s), %s (first %s %s)"
                           % (imu_name, rule, self.counts[rule], self._done(rule), what,
                              ", ".join(str(i) for i in self.first[rule])))
        return out

    def _done(self, rule):
        action = self.action(rule)
        return {"drop": "dropped", "bridge": "bridged", "split": "split (the filters restarted after it)", "flag": "flagged (kept, not used as measurements)"}.get(
            action, action)
