"""The one pipeline: IMU samples and GNSS fixes in, one pushed at a time or whole logs; solution rows out to sinks.

Every source feeds it (log files, the simulator, serial devices, ROS bags: they all give
:class:`~hybridnav.sensors.records.ImuSample` / :class:`~hybridnav.sensors.records.GnssFix`
records or blocks of IMU rows) and every sink reads it (the run folder, a recorder, a
dashboard): a sink is any object with ``write(solution_name, rows)`` taking solution rows of
:mod:`hybridnav.core.stream` (:func:`hybridnav.fusion.rows.solution_columns` turns them into the
solution CSV's columns).  Conventions in :mod:`hybridnav`; what each filter does per sample is
the module docstring of its compiled loop (:mod:`hybridnav.core.engine_ahrs9`,
:mod:`hybridnav.core.engine_ins15`).

For each IMU of the :class:`hybridnav.fusion.config.PipelineConfig` and each of its filters the
pipeline runs one runner (:mod:`hybridnav.fusion.runners`), whose solution is named
``"<imu>-<model>"`` (:func:`solution_name`; the smoothed strapdown solution
``"<imu>-ins15_smoothed"``).  Filters of different IMUs never interact.

Pushing
    :meth:`Pipeline.push` takes one record in arrival order (a live source): an ImuSample (its
    ``device`` names the IMU) runs through that IMU's filters at once and their rows go to the
    sinks; a GnssFix is judged and put in each filter's fix table.  :meth:`Pipeline.push_imu_rows`
    takes a block of IMU rows (a chunk of a log) and :meth:`Pipeline.add_fixes` every fix of a
    log at once (then no fix is ever late).
GNSS latency (``gnss_delay_s``), one mechanism for every filter
    A fix's measurement time is ``fix.t_s - gnss_delay_s``.  It is applied at the first IMU
    sample at or after its measurement time.  A fix that arrives after the filter has passed
    that time (pushed records: it arrives ``gnss_delay_s`` after it was measured) is applied
    there by rewinding the filter (:mod:`hybridnav.fusion.runners`): the state afterwards is the
    one of the run with every fix known from the start; the rows emitted before the fix arrived
    were predictions, and the next row carries the update flag.
Fix qualities, switches, outages (:func:`hybridnav.fusion.fixes.judge_fix`)
    Each filter's ``update_qualities`` decides which fixes it uses, with the switches in force at
    the fix's measurement time: GNSS updates off (the seed's dead-reckoning switch: the fix may
    still initialise a filter, not update it) and force fix; fixes measured in an outage window
    are withheld.  Switches change by scheduled :class:`hybridnav.fusion.config.ControlEvent` s
    (seconds from the run start, for every IMU or one) and live through :attr:`Pipeline.controls`
    (a dashboard, from another thread).  A live switch acts on the fixes judged after it: push
    fixes as they arrive (:meth:`Pipeline.push_fix`) for it to act on the fixes measured after it.
Run-time parameters (:data:`PARAMETERS`, :meth:`Controls.set_parameter`)
    The GNSS delay (the one in force at a fix's stamp gives its measurement time) and the seed's
    Pcov / Vcov / Hcov as factors on the configured values, which each runner applies from the
    samples after the change (:mod:`hybridnav.fusion.runners`); the strapdown filter's fix
    sigmas are scaled here, with the factors in force at the fix's measurement time.
Splits (:meth:`Pipeline.split_imu`)
    A log cut at a hole (``[imu.data_quality] gap_action = "split"``): every filter of the IMU starts
    again from its next samples, as at the first sample of a log (the seed's convergence wait and
    levelling, the strapdown alignment, initialisation from the next fix allowed to), with the same
    fix table (:meth:`hybridnav.fusion.runners.Runner.restart`).  The rows already given to the
    sinks stay; each solution goes on in the same sink, its rows numbered by segment
    (``ROW_SEGMENT``); the smoothed solution of the segment that ends goes to the sinks at the
    split (the RTS pass never crosses one).  Other IMUs are not touched.
Calibration
    An IMU's accelerometer calibration (:func:`hybridnav.sensors.calibration.apply`: the seed's
    ``true = (measured - offset) / (1 + scale)``, or the least-squares affine model) is applied
    to its samples before any of its filters sees them, whatever their source (a log, the
    simulator, a live device: every sample comes through :meth:`Pipeline.push_imu_rows`).  The
    calibration is of the sensor's axes and the samples arrive in vehicle axes, so it is applied
    between the mounting rotation's inverse and the rotation (``ImuConfig.C_vehicle_imu``).
"""

import math
import threading
import time
from bisect import insort

import numpy as np

from hybridnav.core.stream import FX_SIZE, FX_T, IM_ACC, IM_SIZE, IM_T, USE_INIT, USE_UPDATE
from hybridnav.fusion.config import Ahrs9Config, Ins15Config, PipelineError, solution_name
from hybridnav.fusion.fixes import REASONS, finite, fix_row, judge_fix
from hybridnav.fusion.rows import imu_rows_from_samples
from hybridnav.fusion.runners import Ahrs9Runner, Ins15Runner, RunnerError
from hybridnav.sensors.calibration import apply as apply_calibration
from hybridnav.sensors.records import GnssFix, ImuSample

#: The run-time parameters :class:`Controls` can change, ``name: (lowest, highest, per_imu)``: the
#: GNSS stamps' lag behind the measurement [s] (every IMU), and the seed's Pcov, Vcov (per IMU)
#: and Hcov (shared) as factors on the configured values (1: as configured).  What each factor
#: scales, for each filter: :meth:`hybridnav.fusion.runners.Runner.apply_parameters`.
PARAMETERS = {
    "gnss_delay_s": (0.0, 5.0, False),
    "pcov_scale": (1e-4, 1e4, True),
    "vcov_scale": (1e-4, 1e4, True),
    "hcov_scale": (1e-4, 1e4, False),
}
SWITCHES = ("updates_enabled", "force_fix")


class ControlError(ValueError):
    """A control change that cannot be made (the message names the control and the value)."""


class Controls:
    """The run-time switches and parameters, per IMU or for all, time-stamped.

    Switches: GNSS updates on/off (dead reckoning) and force fix.  Parameters
    (:data:`PARAMETERS`): the GNSS delay and the Pcov / Vcov / Hcov factors.  The state at a time
    is the initial one changed by every change at or before it, in time order: the scheduled
    events (:meth:`schedule`) and the live changes a dashboard makes from any thread
    (:meth:`set_updates_enabled`, :meth:`set_force_fix`, :meth:`set_parameter`, stamped with the
    data time given, or the pipeline's latest sample time).  :attr:`log` lists every change, so
    replaying it (the same calls with the same times) reproduces the run.
    """

    def __init__(self, updates_enabled=True, force_fix=False):
        self._lock = threading.Lock()
        self._initial = {"updates_enabled": bool(updates_enabled), "force_fix": bool(force_fix)}
        # gnss_delay_s None: the pipeline configuration's
        self._initial_parameters = {"gnss_delay_s": None, "pcov_scale": 1.0, "vcov_scale": 1.0, "hcov_scale": 1.0}
        self._changes = []  # (t_s, order, name, value, imu, live)
        self._order = 0
        self._n_parameter_changes = 0
        self.now_s = None  # the latest data time (set by the pipeline)

    def schedule(self, t_s, action, imu=None):
        """Add a change at data time ``t_s`` (POSIX) from a :data:`hybridnav.fusion.config.CONTROL_ACTIONS` name."""
        switch, value = {"updates_off": ("updates_enabled", False), "updates_on": ("updates_enabled", True),
                         "force_fix_on": ("force_fix", True), "force_fix_off": ("force_fix", False)}[action]
        self._add(t_s, switch, value, imu, live=False)

    def _add(self, t_s, name, value, imu, live=True):
        if t_s is None:
            t_s = self.now_s if self.now_s is not None else time.time()
        with self._lock:
            self._order += 1
            insort(self._changes, (float(t_s), self._order, name, value, imu, live))
            if name in PARAMETERS:
                self._n_parameter_changes += 1
        return float(t_s)

    def set_updates_enabled(self, enabled, t_s=None, imu=None):
        """Switch GNSS updates on (True) or off (False, dead reckoning) from data time ``t_s``; returns the time."""
        return self._add(t_s, "updates_enabled", bool(enabled), imu)

    def set_force_fix(self, on, t_s=None, imu=None):
        """Switch force fix on or off from data time ``t_s``; returns the time."""
        return self._add(t_s, "force_fix", bool(on), imu)

    def set_parameter(self, name, value, t_s=None, imu=None):
        """Set parameter ``name`` (:data:`PARAMETERS`) to ``value`` from data time ``t_s`` (None: now),
        for ``imu`` (None: every IMU; a shared parameter takes only None); returns the time.

        Raises :class:`ControlError` naming the parameter for an unknown name, a value that is not
        a finite number within its range, or an IMU given for a shared parameter."""
        self.check_parameter(name, value, imu)
        return self._add(t_s, name, float(value), imu)

    @staticmethod
    def check_parameter(name, value, imu=None):
        """Raise :class:`ControlError` when :meth:`set_parameter` would refuse ``name = value`` for ``imu``."""
        if name not in PARAMETERS:
            raise ControlError("parameter %r: expected one of %s" % (name, ", ".join(PARAMETERS)))
        low, high, per_imu = PARAMETERS[name]
        if isinstance(value, bool) or not finite(value):
            raise ControlError("parameter %s: expected a finite number, got %r" % (name, value))
        if not low <= float(value) <= high:
            raise ControlError("parameter %s: %r is out of range [%g, %g]" % (name, value, low, high))
        if imu is not None and not per_imu:
            raise ControlError("parameter %s is shared by every IMU: no imu (got %r)" % (name, imu))

    def _state(self, t_s, imu, names, initial):
        state = dict(initial)
        with self._lock:
            changes = list(self._changes)
        for t, _order, name, value, target, _live in changes:
            if t > t_s:
                break
            if name in names and (target is None or target == imu):
                state[name] = value
        return state

    def state_at(self, t_s, imu=None):
        """``{"updates_enabled": bool, "force_fix": bool}`` in force at data time ``t_s`` for ``imu``."""
        return self._state(t_s, imu, SWITCHES, self._initial)

    def parameters_at(self, t_s, imu=None):
        """Every parameter of :data:`PARAMETERS` in force at data time ``t_s`` for ``imu`` (``gnss_delay_s``
        None until changed: the pipeline configuration's)."""
        return self._state(t_s, imu, PARAMETERS, self._initial_parameters)

    def parameter_changes(self, imu=None):
        """Times ``t_s`` (sorted, unique) at which a parameter of ``imu`` changes; empty when none ever did
        (then the runners leave their settings untouched)."""
        if not self._n_parameter_changes:
            return []
        with self._lock:
            return sorted({t for t, _o, name, _v, target, _live in self._changes
                           if name in PARAMETERS and (target is None or target == imu)})

    @property
    def updates_enabled(self):
        """The updates switch now (at the latest data time), for every IMU."""
        return self.state_at(math.inf if self.now_s is None else self.now_s)["updates_enabled"]

    @property
    def force_fix(self):
        return self.state_at(math.inf if self.now_s is None else self.now_s)["force_fix"]

    @property
    def log(self):
        """Every change: ``(t_s, name, value, imu)`` in time order (switches' values bool, parameters' float)."""
        with self._lock:
            return [(t, s, v, i) for t, _o, s, v, i, _live in self._changes]

    @property
    def live_log(self):
        """The changes made by the ``set_*`` methods (not the scheduled ones), as :attr:`log`."""
        with self._lock:
            return [(t, s, v, i) for t, _o, s, v, i, live in self._changes if live]


class _Channel:
    """One IMU: its calibration and its runners."""

    def __init__(self, imu, history_s, smoother_storage):
        self.imu = imu
        self.runners = []
        for cfg in imu.filters:
            name = solution_name(imu.name, cfg.model)
            if isinstance(cfg, Ahrs9Config):
                self.runners.append(Ahrs9Runner(name, imu.name, cfg, imu.euler_convention, history_s))
            elif isinstance(cfg, Ins15Config):
                capacity, path = smoother_storage.get(imu.name, (8192, None))
                self.runners.append(Ins15Runner(name, imu.name, cfg, imu.euler_convention, imu.rate_hz, history_s,
                                                smoother_capacity=capacity, smoother_path=path))
            else:
                raise PipelineError("imu %s: unknown filter configuration %r" % (imu.name, cfg))
        self.samples = 0

    def calibrated(self, rows):
        """The rows with the calibrated specific force (a copy; the rows themselves when there is
        no calibration)."""
        cal = self.imu.calibration
        if cal is None:
            return rows
        out = rows.copy()
        c = None if self.imu.C_vehicle_imu is None else np.array(self.imu.C_vehicle_imu, dtype=float).reshape(3, 3)
        a = out[:, IM_ACC:IM_ACC + 3]
        a_imu = a if c is None else a @ c  # rows of C^T a_vehicle: back to the sensor's axes
        fixed = np.column_stack(apply_calibration(cal, a_imu[:, 0], a_imu[:, 1], a_imu[:, 2]))
        out[:, IM_ACC:IM_ACC + 3] = fixed if c is None else fixed @ c.T
        return out


class Pipeline:
    """Run every IMU of a :class:`hybridnav.fusion.config.PipelineConfig` with its filters (module docstring).

    Parameters
    ----------
    config : PipelineConfig
    sinks : iterable
        Objects with ``write(solution_name, rows)``.
    controls : Controls, optional
        The switches (a fresh one by default); shared with a dashboard.
    smoother_storage : dict, optional
        IMU name -> ``(capacity, path)`` of its strapdown filter's smoother history: epochs to
        allocate at the start (in memory it grows; with a file prefix ``path`` it is the fixed size
        of the memory-mapped files).  Default: 8192 epochs in memory.
    """

    def __init__(self, config, sinks=(), controls=None, smoother_storage=None):
        self.config = config
        self.sinks = list(sinks)
        self.controls = Controls() if controls is None else controls
        storage = smoother_storage or {}
        self._channels = {imu.name: _Channel(imu, config.history_s, storage) for imu in config.imus}
        for runner in self.runners():
            runner.controls = self.controls
        self.t0_s = config.t0_s
        self._scheduled = False
        self.fix_counts = {"received": 0, "no_time": 0, "outage": 0}
        if self.t0_s is not None:
            self._schedule_events()

    # ------------------------------------------------------------------ set-up
    @property
    def solution_names(self):
        """Every solution the pipeline writes (the smoothed ones at :meth:`finish`)."""
        out = []
        for channel in self._channels.values():
            for runner in channel.runners:
                out.append(runner.name)
                if runner.kind == "ins15" and runner.config.smooth:
                    out.append(runner.name + "_smoothed")
        return out

    def runners(self):
        """Every runner, IMU by IMU in configuration order."""
        return [r for c in self._channels.values() for r in c.runners]

    def _schedule_events(self):
        for event in self.config.events:
            self.controls.schedule(self.t0_s + event.t_s, event.action, event.imu)
        self._scheduled = True

    def _start(self, t_s):
        if self.t0_s is None and finite(t_s):
            self.t0_s = float(t_s)
            self._schedule_events()

    def _channel(self, name):
        try:
            return self._channels[name]
        except KeyError:
            raise PipelineError("IMU %r is not configured (configured: %s)"
                                % (name, ", ".join(self._channels))) from None

    # ------------------------------------------------------------------ fixes
    def _in_outage(self, t_meas):
        if self.t0_s is None:
            return False
        rel = t_meas - self.t0_s
        return any(start <= rel < end for start, end in self.config.outages)

    def gnss_delay_s(self, t_s):
        """The GNSS delay [s] in force at data time ``t_s`` (the configuration's until a control changes it)."""
        delay = self.controls.parameters_at(t_s)["gnss_delay_s"]
        return self.config.gnss_delay_s if delay is None else delay

    def _judged_rows(self, fix):
        """``{runner: fix row or None}`` for one fix (None: not used; the reason counted)."""
        self.fix_counts["received"] += 1
        out = {}
        if not finite(fix.t_s):
            self.fix_counts["no_time"] += 1
            return out
        t_meas = float(fix.t_s) - self.gnss_delay_s(float(fix.t_s))
        if self._in_outage(t_meas):
            self.fix_counts["outage"] += 1
            for runner in self.runners():
                runner.count("outage")
            return out
        for channel in self._channels.values():
            state = self.controls.state_at(t_meas, channel.imu.name)
            for runner in channel.runners:
                reason, sigma = judge_fix(fix, runner.config.update_qualities, state["force_fix"])
                if reason is not None:
                    runner.count(reason)
                    continue
                use = USE_INIT
                if state["updates_enabled"]:
                    use |= USE_UPDATE
                else:
                    runner.count("updates_off")
                row = np.zeros(FX_SIZE)
                fix_row(row, 0, fix, t_meas, use, sigma, runner.config.update_qualities != "thesis")
                if self.controls.parameter_changes(channel.imu.name):
                    runner.scale_fix_noise(row, self.controls.parameters_at(t_meas, channel.imu.name))
                out[runner] = row
        return out

    def push_fix(self, fix):
        """One fix in arrival order (module docstring: late ones are applied at their measurement time)."""
        for runner, row in self._judged_rows(fix).items():
            runner.add_fix(row)

    def add_fixes(self, fixes):
        """Every fix of a log at once, in stamp order (before the IMU samples they apply to).

        ``fixes``: any iterable of GnssFix records (with a length, each runner's table is sized
        once); the rows are gathered per runner in one array, not as one object per fix."""
        cap = max(len(fixes), 1) if hasattr(fixes, "__len__") else 1024
        tables = {}
        used = {}
        for fix in fixes:
            for runner, row in self._judged_rows(fix).items():
                table = tables.get(runner)
                i = used.get(runner, 0)
                if table is None or i == len(table):
                    grown = np.empty((cap if table is None else 2 * len(table), FX_SIZE))
                    if table is not None:
                        grown[:i] = table
                    tables[runner] = table = grown
                table[i] = row
                used[runner] = i + 1
        for runner, table in tables.items():
            rows = table[:used[runner]]
            if len(rows) > 1 and np.any(np.diff(rows[:, FX_T]) < 0.0):
                rows = rows[np.argsort(rows[:, FX_T], kind="stable")]
            runner.add_fixes(rows)

    # ------------------------------------------------------------------ IMU samples
    def push(self, record):
        """One record in arrival order: an :class:`ImuSample` (``device`` names its IMU) or a :class:`GnssFix`."""
        if isinstance(record, GnssFix):
            self.push_fix(record)
        elif isinstance(record, ImuSample):
            if record.device is None:
                raise PipelineError("push: the ImuSample has no device (the IMU name)")
            self.push_imu(record.device, record)
        else:
            raise PipelineError("push: expected an ImuSample or a GnssFix, got %r" % (record,))

    def push_imu(self, imu_name, sample):
        """One IMU sample of ``imu_name`` (kept in the rewind history for late fixes)."""
        self.push_imu_rows(imu_name, imu_rows_from_samples([sample]), keep_history=True)

    def push_imu_rows(self, imu_name, rows, keep_history=False):
        """IMU sample rows ``(N, IM_SIZE)`` of ``imu_name`` in time order (a chunk of a log);
        ``keep_history`` keeps them for late fixes (a live source)."""
        channel = self._channel(imu_name)
        rows = np.ascontiguousarray(rows, dtype=float).reshape(-1, IM_SIZE)
        if not len(rows):
            return
        t = rows[:, IM_T]
        good = t[np.isfinite(t)]
        if len(good):
            self._start(good[0])
            self.controls.now_s = float(good[-1]) if self.controls.now_s is None else max(self.controls.now_s,
                                                                                          float(good[-1]))
        channel.samples += len(rows)
        rows = channel.calibrated(rows)
        for runner in channel.runners:
            try:
                out = runner.run(rows, keep_history=keep_history)
            except RunnerError as exc:
                raise PipelineError(str(exc)) from None
            if len(out):
                for sink in self.sinks:
                    sink.write(runner.name, out)

    def split_imu(self, imu_name):
        """Start every filter of ``imu_name`` again from its next samples (module docstring, "Splits"); the
        smoothed solutions of the segment that ends go to the sinks now."""
        channel = self._channel(imu_name)
        for runner in channel.runners:
            for name, rows in runner.restart().items():
                if len(rows):
                    for sink in self.sinks:
                        sink.write(name, rows)

    def load_compiled(self):
        """Run every filter on no rows: numba loads each compiled loop from its cache now rather than
        on the first sample (a live session calls it before its devices start).  Changes no state."""
        for runner in self.runners():
            runner.run(np.zeros((0, IM_SIZE)))

    def run(self, imu_blocks, fixes=()):
        """A whole run: ``fixes`` first (:meth:`add_fixes`), then ``imu_blocks`` (an iterable of
        ``(imu_name, rows)``), then :meth:`finish`; returns its stats."""
        self.add_fixes(fixes)
        for name, rows in imu_blocks:
            self.push_imu_rows(name, rows)
        return self.finish()

    def finish(self):
        """End of the streams: the smoothed solutions to the sinks; returns :meth:`stats`."""
        for runner in self.runners():
            for name, rows in runner.finish().items():
                if len(rows):
                    for sink in self.sinks:
                        sink.write(name, rows)
        return self.stats()

    # ------------------------------------------------------------------ read-outs
    def runner(self, solution):
        """The runner of ``solution`` (:mod:`hybridnav.fusion.runners`); KeyError when there is none."""
        for runner in self.runners():
            if runner.name == solution:
                return runner
        raise KeyError(solution)

    def initialised(self, solution):
        """True once the filter of ``solution`` has started."""
        return self.runner(solution).initialised

    def declination_deg(self, solution):
        """The declination [deg] the filter of ``solution`` uses (None before it starts)."""
        return self.runner(solution).declination_deg()

    def stats(self):
        """Per IMU, what happened to its input (every dropped record has a reason):
        ``{imu: {"imu": {imu: sample counts}, "fixes": {...}, "solutions": {name: counts}, "events": n},
        ...}`` (``stats.pipeline`` of run.json), and the strapdown filters' own counts under
        ``"ins15"`` (``{imu: counts}``)."""
        out = {}
        ins = {}
        n_events = {name: sum(1 for e in self.config.events if e.imu in (None, name)) for name in self._channels}
        for name, channel in self._channels.items():
            first = channel.runners[0]
            entry = {"imu": {name: dict(first.imu_stats(), pushed=channel.samples)},
                     "fixes": dict(self.fix_counts), "solutions": {}, "events": n_events[name]}
            for runner in channel.runners:
                if runner.kind == "ins15":
                    ins[name] = runner.stats()
                    entry["solutions"][runner.name] = {r: runner.counts[r] for r in REASONS + ("too_late", "late_rewound")
                                                       if runner.counts.get(r)}
                    entry["solutions"][runner.name]["used_init"] = 1 if runner.initialised else 0
                else:
                    entry["solutions"][runner.name] = runner.stats()
            out[name] = entry
        return {"pipeline": out, "ins15": ins}
