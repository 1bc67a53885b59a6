"""One filter of one IMU in the pipeline: its fix table, its compiled loop, its rewind history.

A runner (:class:`Ahrs9Runner`, :class:`Ins15Runner`) owns a filter (:mod:`hybridnav.fusion.filters`,
:mod:`hybridnav.fusion.ins`), the runtime state of the compiled loop
(:mod:`hybridnav.core.engine_ahrs9`, :mod:`hybridnav.core.engine_ins15`) and the table of the
fixes that filter may use (rows of :mod:`hybridnav.core.stream`).  :meth:`Runner.run` takes IMU
sample rows (a whole chunk of a log, or one live sample) and returns the solution rows; the
loop comes back to Python only for the World Magnetic Model declination of the initialising
fix and to grow a full smoother history.

Late fixes (:meth:`Runner.add_fix`): a fix whose measurement time the filter has already passed
is applied at its measurement time by rewinding: with ``history_s`` > 0 the runner keeps the
sample rows of the last ``history_s`` seconds (:class:`RewindHistory`) and a snapshot of the
whole state before every :data:`SNAPSHOT_EVERY_ROWS`-th of them; it restores the last snapshot
at or before the first row at or after the fix's time, puts the fix in the table and runs the
rows from there again through the compiled loop, a block from one snapshot to the next (each
snapshot after the fix's row taken again on the way).  The rows before the fix's row do not
reach the fix (the loop applies a fix at the first sample at or after its time), so the state
is then exactly the one the run with the fix known from the start has (the same loop over the
same rows and table, and any cutting of the rows into blocks gives the same state); rows
already emitted are not revised, and the next row emitted carries the update flag of any
update the replay applied from the fix's row on.  A fix older than the history is counted
``too_late``.  Why snapshots every few rows rather than before each: a snapshot per row cost a
copy of every state buffer per sample and a compiled-loop call per row replayed, on every fix
for every filter (the tail of the live latency, docs/performance.md); now a sample costs a
tenth of a snapshot and a rewind a handful of calls, for at most ``SNAPSHOT_EVERY_ROWS - 1``
rows replayed more.

Run-time parameters (:class:`hybridnav.fusion.pipeline.Controls`, :data:`~hybridnav.fusion.pipeline.PARAMETERS`):
once a parameter of the runner's IMU has changed, :meth:`Runner.run` cuts the rows at the change
times and sets the filter's settings in force before each piece (:meth:`Runner.apply_parameters`),
so every sample, and every sample a rewind runs again, sees the values of the changes made before
its time.
While none has changed the settings are never touched (the run is bit for bit the one without
controls).

Restarts (:meth:`Runner.restart`, a split of the IMU's log: ``[imu.data_quality] gap_action =
"split"``): the filter and the loop's runtime state start again as at the first sample of a log
(the seed's convergence wait and levelling, the strapdown detector and alignment, initialisation
from the next fix allowed to), from the next fix of the same table.  What carries across: the
fix table, the counters (summed over the segments), the rows already emitted; the smoother
history is smoothed at the restart (RTS over each segment alone: never across a restart) and
its storage reused.  Every solution row carries its segment (``ROW_SEGMENT``: 0, then + 1 at
each restart); a late fix for a time before the restart is counted ``too_late``.
"""

import math

import numpy as np

from hybridnav.core import engine_ahrs9 as ea
from hybridnav.core import engine_ins15 as ei
from hybridnav.core import ins15 as k15
from hybridnav.core import ins15_filter as f
from hybridnav.core.constants import deg_to_rad
from hybridnav.core.rotation import EULER_CODES
from hybridnav.core.status import STATUS_NAMES
from hybridnav.core.stream import (
    EVENT_DECLINATION,
    EVENT_DONE,
    EVENT_HISTORY_FULL,
    FX_ALT,
    FX_DECL,
    FX_LAT,
    FX_LON,
    FX_SIG,
    FX_SIZE,
    FX_T,
    IM_SIZE,
    IM_T,
    ROW_SEGMENT,
    ROW_SIZE,
    ROW_UPDATE,
)
from hybridnav.fusion.declination import DeclinationError, declination_at_deg
from hybridnav.fusion.filters import Ahrs9Filter
from hybridnav.fusion.ins import Ins15Filter

_NO_ROWS = np.zeros((0, ROW_SIZE))
#: Rows of the rewind history between two snapshots of a runner's state (module docstring): at
#: 100 Hz one snapshot each 0.1 s, and a rewind runs at most 9 rows more than the fix needs.
SNAPSHOT_EVERY_ROWS = 10


class RewindHistory:
    """The sample rows a runner ran for late fixes, with a snapshot of its state before every
    ``every``-th row: what a rewind restores and runs again (module docstring).

    Rows are numbered from the first ever appended (``start <= live <= end``): rows from ``live``
    on are inside the history window; the older ones from ``start`` are kept only as far back as
    the snapshot that comes before ``live`` (a rewind to ``live`` starts there).  The rows sit in
    one array, so any span of them is one contiguous block for the compiled loop.
    """

    def __init__(self, every=SNAPSHOT_EVERY_ROWS):
        self.every = int(every)
        self._rows = np.zeros((256, IM_SIZE))
        self._t = np.zeros(256)  # each row's time, -inf for a NaN time (never a fix's row)
        self._base = 0  # the number of the row at array position 0
        self.start = 0
        self.live = 0
        self.end = 0
        self._snapshots = []  # [row number, snapshot before that row], ascending; the first at ``start``
        self.t_evicted = -math.inf  # the latest time of a row that has left the window

    @property
    def empty(self):
        """No row inside the window."""
        return self.live == self.end

    def append(self, rows):
        """Keep ``rows`` ``(N, IM_SIZE)`` (copied) as the next rows."""
        n = len(rows)
        if self.end + n - self._base > len(self._t):
            self._make_room(n)
        i = self.end - self._base
        self._rows[i:i + n] = rows
        t = rows[:, IM_T]
        self._t[i:i + n] = np.where(np.isfinite(t), t, -math.inf)
        self.end += n

    def _make_room(self, n):
        kept = self.end - self.start
        cap = len(self._t)
        if kept + n > cap // 2:  # more than half full once moved down: double
            cap = 2 * max(cap, kept + n)
        rows = np.zeros((cap, IM_SIZE))
        t = np.zeros(cap)
        i = self.start - self._base
        rows[:kept] = self._rows[i:i + kept]
        t[:kept] = self._t[i:i + kept]
        self._rows, self._t, self._base = rows, t, self.start

    def rows_between(self, a, b):
        """Rows ``a <= k < b`` as one C-contiguous block (a view: valid until the next :meth:`append`)."""
        return self._rows[a - self._base:b - self._base]

    def snapshots_due(self, first):
        """The row numbers from ``first`` to :attr:`end` before which a snapshot is due."""
        due = self._snapshots[-1][0] + self.every if self._snapshots else first
        return range(max(due, first), self.end, self.every)

    def add_snapshot(self, k, snapshot):
        """The runner's state before row ``k`` (after every snapshot kept)."""
        self._snapshots.append([k, snapshot])

    def evict(self, t_horizon):
        """Rows before the first one not older than ``t_horizon`` leave the window; rows and snapshots
        before the last snapshot at or before the window's first row go."""
        i = self.live - self._base
        j = self.end - self._base
        while i < j and self._t[i] < t_horizon:
            self.t_evicted = max(self.t_evicted, float(self._t[i]))
            i += 1
        self.live = i + self._base
        drop = 0
        while drop + 1 < len(self._snapshots) and self._snapshots[drop + 1][0] <= self.live:
            drop += 1
        if drop:
            del self._snapshots[:drop]
        if self._snapshots:
            self.start = self._snapshots[0][0]

    def clear(self, t_last):
        """Forget every row (they can no longer be run again): fixes until ``t_last`` are too late."""
        self.t_evicted = max(self.t_evicted, t_last)
        self._snapshots = []
        self.start = self.live = self._base = self.end

    def first_at_or_after(self, t):
        """Number of the first row in the window at or after time ``t`` (None: none is)."""
        i = self.live - self._base
        hits = np.flatnonzero(self._t[i:self.end - self._base] >= t)
        return int(hits[0]) + self.live if len(hits) else None

    def snapshot_at_or_before(self, k):
        """``(row number, snapshot)`` of the last snapshot before a row at or before row ``k``."""
        for entry in reversed(self._snapshots):
            if entry[0] <= k:
                return entry[0], entry[1]
        raise RunnerError("rewind history: no snapshot before row %d (first row %d)" % (k, self.start))

    def blocks(self, begin, cut):
        """The rows from ``begin`` (a snapshot's row) to :attr:`end` as ``(a, b, snapshot slot)``
        blocks, cut at every later snapshot and at row ``cut``; the slot (``[row number,
        snapshot]``, to be filled with the state before row ``a``) is None where none is kept."""
        later = [entry for entry in self._snapshots if begin < entry[0] < self.end]
        edges = sorted({begin, self.end, *(e[0] for e in later), *([cut] if begin < cut < self.end else [])})
        slots = {e[0]: e for e in later}
        return [(a, b, slots.get(a)) for a, b in zip(edges[:-1], edges[1:])]


class RunnerError(ValueError):
    """A filter cannot go on (the message names the solution and why)."""


class Runner:
    """What both runners share: the fix table, the rewind history, the event loop around the engine."""

    kind = None

    def __init__(self, name, imu_name, history_s):
        self.name = name
        self.imu_name = imu_name
        self.history_s = float(history_s)
        self.fix = np.zeros(64 * FX_SIZE)
        self.nfix = 0
        self.counts = {}  # fixes not used, by reason (judged by the pipeline), and too_late / late_rewound
        self._history = RewindHistory()
        self._t_last = -math.inf  # the last finite sample time run
        self._pending_update = False
        self.controls = None  # the pipeline's Controls (run-time parameters), set by the pipeline
        self.segment = 0  # + 1 at each restart (ROW_SEGMENT of the rows)
        self._ist_done = None  # the loop's integer counters summed over the segments before this one
        self._initialised_before = False  # a segment before this one initialised

    def state_buffers(self):
        """The runtime buffers a rewind restores besides the filter's own (the loop's ``st``, ``ist``, ...)."""
        return (self.st, self.ist)

    def snapshot(self):
        return (self.filter.snapshot(), tuple(b.copy() for b in self.state_buffers()))

    def restore(self, snap):
        self.filter.restore(snap[0])
        for buffer, saved in zip(self.state_buffers(), snap[1]):
            buffer[:] = saved

    @property
    def initialised(self):
        """The filter has started, in this segment or an earlier one."""
        return self._initialised_before or self.filter.initialised

    @property
    def segment_initialised(self):
        """The filter has started in the current segment (after the last restart)."""
        return self.filter.initialised

    def counters(self):
        """The loop's integer runtime (``ist``) with its counters summed over every segment (its flags and
        indices summed too: only the counters are to be read from it)."""
        return self.ist if self._ist_done is None else self.ist + self._ist_done

    def restart(self):
        """Start the filter again as at the first sample of a log (module docstring, "Restarts");
        returns :meth:`finish` of the segment that ends (its smoothed solution)."""
        ended = self.finish()
        self._initialised_before = self.initialised
        self._ist_done = self.counters().copy()
        self._segment_ended()
        next_fix = self.next_fix()
        self._new_segment()
        self._set_next_fix(next_fix)
        self._history.clear(self._t_last)  # a fix from before the restart is too late
        self._pending_update = False
        self.segment += 1
        return ended

    def _segment_ended(self):
        """Keep what the counters of a segment do not hold (before its state is replaced)."""

    def _new_segment(self):
        """A fresh filter and runtime state (the loop's ``st``, ``ist`` ...)."""
        raise NotImplementedError

    def _set_next_fix(self, j):
        raise NotImplementedError

    # ------------------------------------------------------------------ the fix table
    def count(self, reason, n=1):
        self.counts[reason] = self.counts.get(reason, 0) + n

    def _grow_fix(self, need):
        if need * FX_SIZE > len(self.fix):
            cap = max(2 * len(self.fix), need * FX_SIZE)
            new = np.zeros(cap)
            new[:self.nfix * FX_SIZE] = self.fix[:self.nfix * FX_SIZE]
            self.fix = new

    def next_fix(self):
        """Index of the first fix the loop has not consumed yet."""
        raise NotImplementedError

    def add_fix(self, row):
        """Put one fix row (``FX_SIZE`` floats) in the table at its time; rewind when the filter is past it."""
        t = row[FX_T]
        if t > self._t_last:
            self._insert(row)
            return
        history = self._history
        if t <= history.t_evicted or history.empty:
            self.count("too_late")
            return
        at = history.first_at_or_after(t)
        if at is None:
            self._insert(row)
            return
        begin, snap = history.snapshot_at_or_before(at)
        self.restore(snap)
        self._insert(row)
        self.count("late_rewound")
        updated = False
        # the rows again from the snapshot: a block to each later snapshot (taken again before it),
        # cut at the fix's row too, whose block and those after it say whether an update was applied
        for a, b, snapshot_slot in history.blocks(begin, at):
            if snapshot_slot is not None:
                snapshot_slot[1] = self.snapshot()
            out = self._run(history.rows_between(a, b))
            if a >= at and len(out) and np.any(out[:, ROW_UPDATE] == 1.0):
                updated = True
        self._pending_update = self._pending_update or updated

    def _insert(self, row):
        self._grow_fix(self.nfix + 1)
        tab = self.fix.reshape(-1, FX_SIZE)
        lo = self.next_fix()
        pos = lo + int(np.searchsorted(tab[lo:self.nfix, FX_T], row[FX_T], side="right"))
        tab[pos + 1:self.nfix + 1] = tab[pos:self.nfix].copy()
        tab[pos] = row
        self.nfix += 1

    def add_fixes(self, rows):
        """Append fix rows already in time order and later than the table's (a whole log's)."""
        rows = np.asarray(rows, dtype=float).reshape(-1, FX_SIZE)
        if not len(rows):
            return
        if self.nfix and rows[0, FX_T] < self.fix[(self.nfix - 1) * FX_SIZE + FX_T]:
            raise RunnerError("%s: add_fixes needs fixes after the table's last one" % self.name)
        self._grow_fix(self.nfix + len(rows))
        self.fix[self.nfix * FX_SIZE:(self.nfix + len(rows)) * FX_SIZE] = rows.ravel()
        self.nfix += len(rows)

    # ------------------------------------------------------------------ running
    def run(self, imu_rows, keep_history=False):
        """Run IMU sample rows ``(N, IM_SIZE)``; returns the solution rows ``(M, ROW_SIZE)``.

        ``keep_history``: keep the rows, and a snapshot every :data:`SNAPSHOT_EVERY_ROWS` rows, for
        late fixes (a live source).  Rows run without it cannot be run again, so the history kept
        so far is dropped (a fix before them counts ``too_late``).
        """
        rows = np.ascontiguousarray(imu_rows, dtype=float).reshape(-1, IM_SIZE)
        if keep_history and self.history_s > 0.0:
            history = self._history
            first = history.end
            history.append(rows)
            outs = []
            a = first
            for due in history.snapshots_due(first):
                if due > a:
                    outs.append(self._run(history.rows_between(a, due)))
                history.add_snapshot(due, self.snapshot())
                a = due
            if a < history.end:
                outs.append(self._run(history.rows_between(a, history.end)))
            history.evict(self._t_last - self.history_s)
            out = np.concatenate(outs) if len(outs) > 1 else (outs[0] if outs else _NO_ROWS)
        else:
            out = self._run(rows)
            if len(rows) and self._history.end > self._history.start:
                self._history.clear(self._t_last)
        if self._pending_update and len(out):
            out[0, ROW_UPDATE] = 1.0
            self._pending_update = False
        return out

    def _run(self, rows):
        changes = [] if self.controls is None else self.controls.parameter_changes(self.imu_name)
        if not changes:
            return self._run_engine(rows)
        t = rows[:, IM_T]
        # a row sees the changes made before its time (a live change stamped with the latest sample's
        # time acts from the next sample on, in the live run and in its replay alike)
        piece = np.searchsorted(np.asarray(changes), np.where(np.isfinite(t), t, -math.inf), side="left")
        piece = np.maximum.accumulate(piece)  # a row out of time order stays in the piece before it
        cuts = list(np.flatnonzero(np.diff(piece)) + 1)
        outs = []
        for a, b in zip([0] + cuts, cuts + [len(rows)]):
            j = int(piece[a])
            t_in_force = changes[j - 1] if j else -math.inf
            self.apply_parameters(self.controls.parameters_at(t_in_force, self.imu_name))
            outs.append(self._run_engine(rows[a:b]))
        return np.concatenate(outs) if outs else _NO_ROWS

    def apply_parameters(self, parameters):
        """Set the filter's settings from the run-time ``parameters`` (``{"pcov_scale": ..., ...}``)."""
        raise NotImplementedError

    def scale_fix_noise(self, row, parameters):
        """Scale the GNSS noise of one fix row (``FX_*``) by the ``parameters`` in force at its time (the
        filters whose Pcov / Hcov factors act on the fix table; the others leave it)."""

    def _run_engine(self, rows):
        n = len(rows)
        out = np.zeros((n, ROW_SIZE))
        flat = rows.ravel()
        k = 0
        nr = 0
        while True:
            ev, k, got = self._engine(flat, k, n, out[nr:].ravel())
            nr += got
            if ev == EVENT_DONE:
                break
            if ev == EVENT_DECLINATION:
                self._declination(self._event_fix())
            elif ev == EVENT_HISTORY_FULL:
                self._grow_history()
            else:
                raise RunnerError("%s: the compiled loop returned event %d" % (self.name, ev))
        finite_t = rows[:, IM_T][np.isfinite(rows[:, IM_T])]
        if len(finite_t):
            self._t_last = max(self._t_last, float(finite_t.max()))
        out[:nr, ROW_SEGMENT] = self.segment
        return out[:nr]

    def _declination(self, j):
        o = j * FX_SIZE
        lat, lon, alt, t = self.fix[o + FX_LAT], self.fix[o + FX_LON], self.fix[o + FX_ALT], self.fix[o + FX_T]
        try:
            self.fix[o + FX_DECL] = deg_to_rad(declination_at_deg(float(lat), float(lon), float(alt), float(t)))
        except DeclinationError as exc:
            raise RunnerError("%s: no World Magnetic Model declination at the initialising fix (t_s=%r): %s; set "
                              "declination_deg instead" % (self.name, float(t), exc)) from exc

    def _grow_history(self):
        raise RunnerError("%s: no smoother history" % self.name)

    def finish(self):
        """End of the stream: ``{solution name: rows}`` of the extra solutions (the smoothed one)."""
        return {}

    @staticmethod
    def _failures(ist, base):
        return {STATUS_NAMES[c]: int(ist[base + c]) for c in range(1, len(STATUS_NAMES)) if ist[base + c]}


class Ahrs9Runner(Runner):
    """The seed's filter (one model) of one IMU through :func:`hybridnav.core.engine_ahrs9.ahrs9_run`."""

    kind = "ahrs9"

    def __init__(self, name, imu_name, config, euler_convention, history_s):
        super().__init__(name, imu_name, history_s)
        self.config = config
        self.euler_convention = euler_convention
        self._reanchors_before = 0  # the filter's own counts of the segments before this one
        self._resets_before = 0
        self._new_segment()

    def _new_segment(self):
        self.filter = Ahrs9Filter(self.config, self.name)
        self.filter.icfg[ea.AC_EULER] = EULER_CODES[self.euler_convention]
        self.st = np.zeros(ea.AS_SIZE)
        self.ist = np.zeros(ea.AI_SIZE, dtype=np.int64)

    def _segment_ended(self):
        self._reanchors_before += self.filter.n_reanchors
        self._resets_before += self.filter.n_resets

    def next_fix(self):
        return int(self.ist[ea.AI_NEXT_FIX])

    def _set_next_fix(self, j):
        self.ist[ea.AI_NEXT_FIX] = j

    def apply_parameters(self, parameters):
        """The seed's R (THESIS.md section 4): Pcov (latitude/longitude), Vcov (north/east velocity) and
        Hcov (height) variances are the configured ones times their factors; they apply to the fixes
        that give no sigmas of their own (``update_qualities = "thesis"``: every fix)."""
        cfg = self.filter.cfg
        cfg[ea.AF_PCOV] = self.config.pcov_rad2 * parameters["pcov_scale"]
        cfg[ea.AF_VCOV] = self.config.vcov_m2ps2 * parameters["vcov_scale"]
        cfg[ea.AF_HCOV] = self.config.hcov_m2 * parameters["hcov_scale"]

    def _event_fix(self):
        return int(self.ist[ea.AI_EVENT_FIX])

    def _engine(self, flat, k, n, out):
        b = self.filter.engine_buffers()
        return ea.ahrs9_run(b[0], b[1], self.st, self.ist, b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9], b[10],
                            flat, k, n, self.fix, self.nfix, out)

    def phase(self):
        """``(phase, remaining_s)`` of the seed's runtime at the last sample: ``"no samples"``,
        ``"converging"`` (the "waiting sensor convergence" wait, seconds left), ``"levelling"``
        (seconds left of the window), ``"waiting for a fix"`` or ``"running"``."""
        if not self.ist[ea.AI_HAVE_FIRST]:
            return "no samples", None
        t = self._t_last
        conv_end = float(self.st[ea.AS_CONV_END])
        if t < conv_end:
            return "converging", conv_end - t
        lev_end = conv_end + self.config.levelling_s
        if self.config.levelling != "off" and t < lev_end:
            return "levelling", lev_end - t
        if not self.filter.initialised:
            return "waiting for a fix", None
        return "running", None

    def levelled_angles(self):
        """The held ``(roll, pitch)`` [rad, NED] once the levelling window has closed, else None."""
        return (float(self.st[ea.AS_HELD]), float(self.st[ea.AS_HELD + 1])) if self.ist[ea.AI_HELD] else None

    def declination_deg(self):
        """The declination [deg] the filter uses (None before it starts)."""
        return float(np.degrees(self.filter.declination_rad)) if self.filter.initialised else None

    def imu_stats(self):
        """The IMU's sample counts (the same for every filter of the IMU)."""
        i = self.counters()
        return {"samples": int(i[ea.AI_SAMPLES]), "rejected_nonfinite": int(i[ea.AI_NONFINITE]),
                "rejected_time_backwards": int(i[ea.AI_BACKWARDS]), "rejected_duplicate_time": int(i[ea.AI_DUPLICATE]),
                "stale_skipped": int(i[ea.AI_STALE]), "dropped_convergence": int(i[ea.AI_CONVERGENCE]),
                "dropped_before_init": int(i[ea.AI_BEFORE_INIT]), "processed": int(i[ea.AI_PROCESSED])}

    def stats(self):
        i = self.counters()
        out = dict(self.counts)
        out.update({"used_init": int(i[ea.AI_USED_INIT]), "used_update": int(i[ea.AI_USED_UPDATE]),
                    "before_init": int(i[ea.AI_FIX_BEFORE_INIT])})
        for key, base in (("rejected_by_filter", ea.AI_UPDATE_REJECTED), ("predict_rejected", ea.AI_PREDICT_REJECTED)):
            reasons = self._failures(i, base)
            if reasons:  # the total and one count per kernel status (run.json counts are integers)
                out[key] = sum(reasons.values())
                out.update({"%s_%s" % (key, name.lower()): c for name, c in reasons.items()})
        out["reanchors"] = self._reanchors_before + self.filter.n_reanchors
        out["reacquired"] = self._resets_before + self.filter.n_resets
        if self.segment:
            out["segments"] = self.segment + 1
        return out


class Ins15Runner(Runner):
    """The strapdown INS of one IMU through :func:`hybridnav.core.engine_ins15.ins15_run`."""

    kind = "ins15"

    def __init__(self, name, imu_name, config, euler_convention, rate_hz, history_s, smoother_capacity=8192,
                 smoother_path=None):
        super().__init__(name, imu_name, history_s)
        self.config = config
        self.rate_hz = float(rate_hz)
        self.filter = Ins15Filter(config, name, smoother_capacity=smoother_capacity, smoother_path=smoother_path)
        self.cfg, self.icfg = ins15_runtime_settings(config, euler_convention, rate_hz)
        self._new_runtime()
        self.c_vb = np.eye(3).ravel()
        self._segments_before = []  # per segment before this one: its times and the filter's own counts

    def _new_runtime(self):
        self.st = np.zeros(ei.ES_SIZE)
        self.st[ei.ES_T_HEADING] = math.nan
        self.st[ei.ES_GNSS_SPEED] = math.nan
        self.st[ei.ES_T_INIT] = math.nan
        self.st[ei.ES_T_FIRST] = math.nan
        self.ist = np.zeros(ei.EI_SIZE, dtype=np.int64)
        self.ring = np.zeros(int(self.icfg[ei.IC_WINDOW]) * ei.RING_COLS)

    def _new_segment(self):
        self.filter = self.filter.restarted()
        self._new_runtime()

    def _segment_ended(self):
        self._segments_before.append(self._segment_facts())

    def _segment_facts(self):
        st = self.st

        def t(x):
            return None if not math.isfinite(x) else float(x)

        return {"first_t_s": t(st[ei.ES_T_FIRST]), "init_t_s": t(st[ei.ES_T_INIT]),
                "heading_init_t_s": t(st[ei.ES_T_HEADING]), "max_step_s": float(st[ei.ES_MAX_STEP]),
                "reanchors": self.filter.n_reanchors,
                "smoother_epochs": int(self.filter.fs[f.FS_HIST_COUNT]) if self.config.smooth else 0}

    def next_fix(self):
        return int(self.ist[ei.EI_NEXT_FIX])

    def _set_next_fix(self, j):
        self.ist[ei.EI_NEXT_FIX] = j

    def apply_parameters(self, parameters):
        """Vcov's factor scales the velocity process noise: the accelerometer white-noise density
        (VRW) times the square root of the factor (its variance times the factor), in the propagation
        and in the levelling's own noise."""
        vrw = self.config.noise.accel_vrw_mps2_rthz * math.sqrt(parameters["vcov_scale"])
        self.filter.prm[k15.PRM_ACC_VRW] = vrw
        self.filter.fcfg[f.FC_VRW] = vrw

    def scale_fix_noise(self, row, parameters):
        """Pcov's and Hcov's factors scale the GNSS position noise: the horizontal and the vertical
        variance of the fix (the receiver's, or the filter's default sigmas when it gives none) times
        the factor, before the filter's floor."""
        c = self.config
        horizontal = math.sqrt(parameters["pcov_scale"])
        vertical = math.sqrt(parameters["hcov_scale"])
        for i, default, scale in ((FX_SIG, c.sigma_horizontal_default_m, horizontal),
                                  (FX_SIG + 1, c.sigma_horizontal_default_m, horizontal),
                                  (FX_SIG + 2, c.sigma_down_default_m, vertical)):
            sigma = row[i] if math.isfinite(row[i]) else default
            row[i] = sigma * scale

    def _event_fix(self):
        return int(self.ist[ei.EI_EVENT_FIX])

    def _engine(self, flat, k, n, out):
        fcfg, fs, nom, P, nn, prm, work, phi, scr, gate, rq = self.filter.engine_buffers()
        return ei.ins15_run(self.cfg, self.icfg, self.st, self.ist, self.ring, fcfg, fs, nom, P, nn, prm, work, phi, scr,
                            gate, rq, self.c_vb, self.filter.history_buffers(), flat, k, n, self.fix, self.nfix, out)

    def _grow_history(self):
        self.filter.grow_history()

    def state_buffers(self):
        return (self.st, self.ist, self.ring)

    def phase(self):
        """``(phase, None)``: ``"no samples"``, ``"waiting for a fix"``, ``"aligning heading"`` (started,
        heading not known yet) or ``"running"``."""
        if not self.ist[ei.EI_KEPT]:
            return "no samples", None
        if not self.filter.initialised:
            return "waiting for a fix", None
        if not math.isfinite(self.st[ei.ES_T_HEADING]):
            return "aligning heading", None
        return "running", None

    def declination_deg(self):
        """The declination [deg] of the AHRS aiding (None before the filter starts)."""
        return float(np.degrees(self.filter.fs[f.FS_DECL])) if self.filter.initialised else None

    def imu_stats(self):
        i = self.counters()
        return {"samples": int(i[ei.EI_RAW]), "rejected_nonfinite": int(i[ei.EI_NONFINITE]),
                "rejected_time_backwards": int(i[ei.EI_BACKWARDS]), "stale_skipped": int(i[ei.EI_STALE]),
                "time_jumps": int(i[ei.EI_JUMPS]), "kept": int(i[ei.EI_KEPT])}

    def stats(self):
        """The run.json ``stats.ins15.<imu>`` counts (docs/formats.md); after restarts the counts of every
        segment summed, the times the first segment's that has them, and ``segments`` each segment's."""
        i = self.counters()
        segments = self._segments_before + [self._segment_facts()]

        def first(key):
            return next((seg[key] for seg in segments if seg[key] is not None), None)

        out = {
            "imu_samples": int(i[ei.EI_RAW]), "stale_skipped": int(i[ei.EI_STALE]),
            "time_not_increasing": int(i[ei.EI_BACKWARDS]), "time_jumps": int(i[ei.EI_JUMPS]),
            "max_step_s": max(seg["max_step_s"] for seg in segments), "median_step_s": 1.0 / self.rate_hz,
            "fixes": self.nfix + sum(self.counts.get(r, 0) for r in ("invalid", "quality", "no_height", "no_time",
                                                                     "outage")),
            "fixes_in_outages": self.counts.get("outage", 0),
            "fixes_unusable": sum(self.counts.get(r, 0) for r in ("invalid", "quality", "no_height", "no_time")),
            "fixes_before_start": int(i[ei.EI_FIXES_BEFORE_START]),
            "position_updates": int(i[ei.EI_POS_UPDATES]), "velocity_updates": int(i[ei.EI_VEL_UPDATES]),
            "gate_rejections": int(i[ei.EI_GATE_REJECTIONS]), "resets": int(i[ei.EI_RESETS]),
            "heading_init_t_s": first("heading_init_t_s"), "nhc_updates": int(i[ei.EI_NHC]),
            "zupt_updates": int(i[ei.EI_ZUPT]), "zaru_updates": int(i[ei.EI_ZARU]),
            "odometer_updates": int(i[ei.EI_ODOMETER]),
            "odometer_no_history": int(i[ei.EI_ODOMETER_NO_HISTORY]), "attitude_updates": int(i[ei.EI_ATTITUDE]),
            "ahrs_unsteady_skipped": int(i[ei.EI_AHRS_UNSTEADY]),
            "constraint_rejections": int(i[ei.EI_CONSTRAINT_REJECTIONS]),
            "static_alignments": int(i[ei.EI_STATIC_ALIGNMENTS]), "static_yaw_breaks": int(i[ei.EI_YAW_BREAKS]),
            "static_acc_breaks": int(i[ei.EI_ACC_BREAKS]),
            "smoother_epochs": sum(seg["smoother_epochs"] for seg in segments),
            "init_t_s": first("init_t_s"), "reanchors": sum(seg["reanchors"] for seg in segments),
            "rejected_by_reason": self._failures(i, ei.EI_FAIL),
        }
        mount = self.filter.mount_misalignment()
        if mount is not None:
            out["mount_misalignment"] = mount
        prop = self._failures(i, ei.EI_PROPAGATE_FAIL)
        if prop:
            out["propagation_failures"] = prop
        est = self.filter.time_offset_estimate() if self.filter.initialised else None
        if est is not None:  # the residual IMU time-offset state (the last segment's)
            out["time_offset_residual_s"], out["time_offset_sigma_s"] = est
        est = self.filter.odometer_scale_estimate() if self.filter.initialised else None
        if est is not None:  # the odometer scale-factor state (the last segment's)
            out["odometer_scale"], out["odometer_scale_sigma"] = est
        est = self.filter.scale_factor_estimate() if self.filter.initialised else None
        if est is not None:  # the scale-factor states (the last segment's)
            out["scale_factors"] = {"gyro": est[0], "accel": est[1], "gyro_sigma": est[2], "accel_sigma": est[3]}
        est = self.filter.gyro_coupling_estimate() if self.filter.initialised else None
        if est is not None:  # the gyro coupling states (the last segment's)
            out["gyro_coupling_rad"] = {"xz": est[0], "yz": est[1], "xz_sigma": est[2], "yz_sigma": est[3]}
        for reason in ("updates_off", "too_late", "late_rewound"):
            if self.counts.get(reason):
                out[reason] = self.counts[reason]
        if len(segments) > 1:
            out["segments"] = [{key: seg[key] for key in ("first_t_s", "init_t_s", "heading_init_t_s")}
                               for seg in segments]
        return out

    def finish(self):
        """The smoothed solution of the current segment (``<name>_smoothed``), when smoothing."""
        if not (self.config.smooth and self.filter.initialised):
            return {}
        from hybridnav.fusion.smoothed import smoothed_rows

        return {self.name + "_smoothed": smoothed_rows(self.filter.smooth(), self.segment)}


def ins15_runtime_settings(config, euler_convention, rate_hz):
    """The engine's runtime setting buffers ``(cfg, icfg)`` of an :class:`hybridnav.fusion.config.Ins15Config`
    for a device reporting its AHRS angles in ``euler_convention`` (``"ned"``, ``"nwu"``, ``"enu"``),
    at a nominal IMU rate [Hz] (the time-jump limit, the detector hold, the ZARU sigma)."""
    c = config
    noise = c.noise
    rate = float(rate_hz)
    if not (math.isfinite(rate) and rate > 0.0):
        raise RunnerError("ins15: the IMU rate must be > 0 Hz, got %r" % (rate_hz,))
    w = int(c.static_window)
    if not 2 <= w <= ei.RING_MAX:
        raise RunnerError("ins15: static_window must be 2..%d samples, got %r" % (ei.RING_MAX, c.static_window))
    cfg = np.zeros(ei.CF_SIZE)
    cfg[ei.CF_CONSTRAINT_S] = c.constraint_interval_s
    cfg[ei.CF_AHRS_S] = c.ahrs_interval_s
    cfg[ei.CF_STEP_LIMIT_S] = c.jump_factor / rate
    cfg[ei.CF_STATIC_ACC_STD] = c.static_acc_std_mps2
    cfg[ei.CF_STATIC_ACC_TOL] = c.static_acc_tol_mps2
    cfg[ei.CF_GRAVITY] = 9.80665
    cfg[ei.CF_STATIC_GYRO_STD] = c.static_gyro_std_radps
    cfg[ei.CF_STATIC_GYRO_MEAN_MAX] = c.static_gyro_mean_max_radps
    cfg[ei.CF_STATIC_MAX_SPEED] = c.static_max_speed_mps
    cfg[ei.CF_STATIC_YAW_TOL] = 0.0 if c.static_yaw_rate_tol_radps is None else c.static_yaw_rate_tol_radps
    cfg[ei.CF_STATIC_F_TOL] = 0.0 if c.static_acc_change_tol_mps2 is None else c.static_acc_change_tol_mps2
    cfg[ei.CF_LEVEL_DECAY] = (1.0 if c.static_level_tau_s is None  # the run's mean
                              else math.exp(-1.0 / (rate * c.static_level_tau_s)))
    cfg[ei.CF_GYRO_DECAY] = (1.0 if c.static_gyro_tau_s is None else math.exp(-1.0 / (rate * c.static_gyro_tau_s)))
    cfg[ei.CF_NHC_LATERAL] = c.nhc_sigma_mps[0]
    cfg[ei.CF_NHC_VERTICAL] = c.nhc_sigma_mps[1]
    cfg[ei.CF_NHC_LEVER:ei.CF_NHC_LEVER + 3] = c.nhc_lever_arm_b_m
    cfg[ei.CF_NHC_RATE_K:ei.CF_NHC_RATE_K + 2] = c.nhc_rate_sigma_m
    cfg[ei.CF_NHC_ACCEL_K] = c.nhc_accel_sigma_s
    cfg[ei.CF_NHC_INNOV_ALPHA] = (0.0 if c.nhc_innovation_window_s is None
                                  else min(1.0, c.constraint_interval_s / c.nhc_innovation_window_s))
    cfg[ei.CF_ZUPT] = c.zupt_sigma_mps
    step = max(1, int(round(c.constraint_interval_s * rate)))
    # ZARU: the window-mean gyro of successive (overlapping) windows is not independent; one update
    # per constraint interval carries the information of that interval's samples only:
    # sigma = ARW sqrt(rate / step) per axis (the white-noise mean of `step` samples)
    if c.zaru_sigma_radps is None:
        zaru = [density * math.sqrt(rate / step) for density in noise.gyro_arw_per_axis()]
    elif isinstance(c.zaru_sigma_radps, (tuple, list)):
        zaru = list(c.zaru_sigma_radps)
    else:
        zaru = [c.zaru_sigma_radps] * 3
    cfg[ei.CF_ZARU:ei.CF_ZARU + 3] = zaru
    cfg[ei.CF_ODOMETER] = c.odometer_sigma_mps
    cfg[ei.CF_ODOMETER_DELAY_S] = c.odometer_delay_s
    cfg[ei.CF_AHRS_TILT] = deg_to_rad(c.ahrs_tilt_sigma_deg)
    cfg[ei.CF_AHRS_YAW] = deg_to_rad(c.ahrs_yaw_sigma_deg)
    cfg[ei.CF_AHRS_STEADY_S] = c.ahrs_steady_s
    cfg[ei.CF_AHRS_STEADY_RATE] = c.ahrs_steady_rate_radps
    cfg[ei.CF_AHRS_STEADY_ACC] = c.ahrs_steady_acc_mps2
    cfg[ei.CF_DECL] = 0.0 if c.declination_deg is None else deg_to_rad(float(c.declination_deg))
    cfg[ei.CF_SIG_H_DEFAULT] = c.sigma_horizontal_default_m
    cfg[ei.CF_SIG_D_DEFAULT] = c.sigma_down_default_m
    cfg[ei.CF_SIGV_DEFAULT] = c.vel_sigma_default_mps
    cfg[ei.CF_INIT_SIG_POS_MIN] = c.init_sigma_pos_min_m
    cfg[ei.CF_INIT_SIG_VEL] = c.init_sigma_vel_mps
    cfg[ei.CF_INIT_SIG_TILT] = deg_to_rad(c.init_sigma_tilt_deg)
    cfg[ei.CF_INIT_SIG_YAW] = deg_to_rad(c.init_sigma_yaw_deg)
    cfg[ei.CF_BG_SIGMA0] = noise.gyro_bias_sigma0_radps
    cfg[ei.CF_BA_SIGMA0] = noise.accel_turn_on_sigma_mps2()
    cfg[ei.CF_SG_SIGMA0] = noise.gyro_scale_sigma0
    cfg[ei.CF_SA_SIGMA0] = noise.accel_scale_sigma0
    cfg[ei.CF_LEVER:ei.CF_LEVER + 3] = c.lever_arm_b_m
    cfg[ei.CF_RATE_HZ] = rate
    icfg = np.zeros(ei.IC_SIZE, dtype=np.int64)
    icfg[ei.IC_NHC] = 1 if c.nhc else 0
    icfg[ei.IC_ZUPT] = 1 if c.zupt else 0
    icfg[ei.IC_ZARU] = 1 if c.zaru else 0
    icfg[ei.IC_ODOMETER] = 1 if c.odometer else 0
    icfg[ei.IC_USE_VEL] = 1 if c.use_gnss_velocity else 0
    icfg[ei.IC_AHRS] = {"off": ei.AHRS_OFF, "yaw": ei.AHRS_YAW, "attitude": ei.AHRS_ATTITUDE}[c.ahrs_aiding]
    icfg[ei.IC_EULER] = EULER_CODES[euler_convention]
    icfg[ei.IC_DECL_FROM_FIX] = 1 if (c.declination_deg is None and c.ahrs_aiding != "off") else 0
    icfg[ei.IC_WINDOW] = w
    icfg[ei.IC_HOLD] = max(1, int(round(c.static_hold_s * rate)))
    icfg[ei.IC_ZUPT_BEFORE_HEADING] = {"observable": ei.ZUPT_BH_OBSERVABLE, "navigation": ei.ZUPT_BH_NAVIGATION,
                                        "all": ei.ZUPT_BH_ALL}[c.zupt_before_heading]
    return cfg, icfg
