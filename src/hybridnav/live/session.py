"""A live session: the devices of a scenario through the one pipeline into a session folder, and its replay.

:class:`LiveSession` is what ``hybridnav live`` runs; :func:`replay_session` what ``hybridnav
replay`` runs.  Both push their records through the same :class:`SessionOutput` (the pipeline of
:func:`hybridnav.scenario.pipeline_config`, the run folder's sinks, the status read-outs), so a
session and its replay write the same solution files, byte for byte.

The session folder (docs/formats.md, "Live session folder") is a run folder (solutions,
``gnss.csv`` of the fixes received, ``run.json``, ``metrics.json`` against those fixes) written
whole by a :class:`hybridnav.io.run_folder.RunFolderTransaction` and moved into place at the end,
plus ``raw/`` with the recordings (:mod:`hybridnav.live.recording`), ``raw/session.json`` and
``scenario.toml``, written into the transaction's folder from the start.  After ``kill -9`` that
hidden folder (``.<name>.hybridnav-tmp-<pid>``) holds every recording up to the last second; the
next run into the same target moves it aside to ``<name>-interrupted-<pid>`` rather than
removing it (:meth:`~hybridnav.io.run_folder.RunFolderTransaction.open`), and ``hybridnav
replay`` reads either.

Controls.  :class:`SessionControls` is the pipeline's :class:`~hybridnav.fusion.pipeline.Controls`
whose live changes (a key, the dashboard) are numbered in the devices' sequence
(:meth:`hybridnav.live.devices.DeviceHub.control`) and applied by the consumer between the records
they fall between, each recorded (``raw/controls.hnraw``) with the data time it took effect at, so
a replay applies it at the same place.
"""

import json
import math
import queue
import threading
import time
from pathlib import Path

import numpy as np

from hybridnav.core.frames import geodetic_to_ned
from hybridnav.core.constants import deg_to_rad
from hybridnav.core.stream import ROW_SIZE, ROW_T, ROW_UPDATE
from hybridnav.evaluation import SolutionSampler, metrics_dict
from hybridnav.fusion.pipeline import Controls, Pipeline
from hybridnav.fusion.rows import imu_rows_from_samples, solution_columns
from hybridnav.io.csv_formats import format_rows, read_solution_csv, write_atomic_text, write_gnss_csv
from hybridnav.io.json_formats import write_json, write_metrics
from hybridnav.io.records_columns import gnss_columns_from_fixes
from hybridnav.io.run_folder import (GNSS_FILE, METRICS_FILE, RUN_INFO_FILE, RUN_INFO_FORMAT, SCENARIO_FILE,
                                     RunFolderTransaction, file_digest, solution_file)
from hybridnav.live.devices import DeviceDecoder, DeviceHub, DeviceReader, device_specs
from hybridnav.live.recording import (CONTROLS_NAME, KIND_CONTROL, KIND_DATA, KIND_EVENT, RecordingWriter,
                                      merged, read_recording, recording_file)
from hybridnav.runner.run import dead_reckoning_windows, usable_fix_times
from hybridnav.runner.sinks import RunFolderSink
from hybridnav.scenario import load_scenario, pipeline_config
from hybridnav.sensors.records import GnssFix

RAW_DIR = "raw"
SESSION_FILE = "session.json"
SESSION_FORMAT = "hybridnav-live-session"
#: Longest the raw recordings go without an fsync [s] (the loss bound of ``kill -9``).
SYNC_INTERVAL_S = 0.5
#: How often an idle consumer writes the solution rows it holds to the run folder's files [s].
FLUSH_INTERVAL_S = 0.25


class SessionError(ValueError):
    """A session folder that cannot be replayed, or a session that cannot start (names the folder or key)."""


class SessionControls(Controls):
    """The pipeline's switches, changed live through the devices' sequence (module docstring).

    Without a hub (a replay, or before the devices start) a change applies at once."""

    def __init__(self, hub=None, recorder=None, **initial):
        super().__init__(**initial)
        self.hub = hub
        self.recorder = recorder  # raw/controls.hnraw (None: not recorded)
        #: The switches for every IMU as last asked for (applied a moment later by the consumer).
        self.requested = {"updates_enabled": self.updates_enabled, "force_fix": self.force_fix}

    def set_updates_enabled(self, enabled, t_s=None, imu=None):
        return self._request({"switch": "updates_enabled", "value": bool(enabled), "imu": imu, "t_s": t_s})

    def set_force_fix(self, on, t_s=None, imu=None):
        return self._request({"switch": "force_fix", "value": bool(on), "imu": imu, "t_s": t_s})

    def set_parameter(self, name, value, t_s=None, imu=None):
        """A run-time parameter (:data:`hybridnav.fusion.pipeline.PARAMETERS`: the dashboard's GNSS delay,
        Pcov, Vcov, Hcov), checked now (:class:`~hybridnav.fusion.pipeline.ControlError`), applied and
        recorded in the devices' sequence like a switch."""
        Controls.check_parameter(name, value, imu)
        return self._request({"parameter": name, "value": float(value), "imu": imu, "t_s": t_s})

    def toggle(self, switch):
        """Flip ``"updates_enabled"`` or ``"force_fix"`` for every IMU from its last requested value (a key)."""
        self._request({"switch": switch, "value": not self.requested[switch], "imu": None, "t_s": None})

    def _request(self, change):
        """Hand a change to the consumer (or apply it now without a hub); returns the data time it is
        expected at (the latest sample's: the consumer stamps it when it applies it)."""
        if change["imu"] is None and "switch" in change:
            self.requested[change["switch"]] = change["value"]
        if self.hub is None:
            return self.apply(change)["t_s"]
        self.hub.control(change)
        return self.now_s if self.now_s is not None else time.time()

    def apply(self, change, seq=0):
        """Apply one change now (the consumer's turn): its data time is the one given, else the
        latest sample time, else the wall clock; recorded with ``seq``.  Returns the change applied."""
        t_s = change.get("t_s")
        if t_s is None:
            t_s = self.now_s if self.now_s is not None else time.time()
        done = dict(change, t_s=float(t_s))
        if "parameter" in done:
            Controls.set_parameter(self, done["parameter"], done["value"], done["t_s"], done["imu"])
        else:
            setter = Controls.set_updates_enabled if done["switch"] == "updates_enabled" else Controls.set_force_fix
            setter(self, done["value"], done["t_s"], done["imu"])
        if self.recorder is not None:
            self.recorder.append_json(KIND_CONTROL, seq, time.time(), done)
        return done


class _LatestRows:
    """A sink keeping each solution's latest row and the time of its latest update row."""

    def __init__(self):
        self.last = {}
        self.update_t_s = {}
        self.count = {}

    def write(self, name, rows):
        rows = np.asarray(rows).reshape(-1, ROW_SIZE)
        self.last[name] = rows[-1].copy()
        updated = np.flatnonzero(rows[:, ROW_UPDATE] == 1.0)
        if len(updated):
            self.update_t_s[name] = float(rows[updated[-1], ROW_T])
        self.count[name] = self.count.get(name, 0) + len(rows)

    def row(self, name):
        """The latest row of ``name`` as solution CSV values (None before its first)."""
        last = self.last.get(name)
        return None if last is None else {k: float(v[0]) for k, v in solution_columns(last).items()}


class _Batched:
    """Holds a sink's rows until :meth:`flush` (an idle consumer flushes every :data:`FLUSH_INTERVAL_S`): the run
    folder's CSV files are written a block at a time, off the per-sample path (the bytes are the
    same: each row is formatted on its own)."""

    def __init__(self, sink, max_rows=500):
        self.sink = sink
        self.max_rows = max_rows
        self.blocks = {}
        self.rows = 0

    def write(self, name, rows):
        self.blocks.setdefault(name, []).append(np.array(rows))
        self.rows += len(rows)
        if self.rows >= self.max_rows:
            self.flush()

    def flush(self):
        blocks, self.blocks, self.rows = self.blocks, {}, 0
        for name, parts in blocks.items():
            self.sink.write(name, np.concatenate(parts))


def _metres_from(row, fix):
    """Horizontal distance [m] of a solution row's position from a fix's (local NED)."""
    if fix is None or fix.lat_deg is None or not math.isfinite(row.get("lat_deg", math.nan)):
        return None
    alt = fix.alt_hae_m if fix.alt_hae_m is not None else row["alt_hae_m"]
    n, e, _d = geodetic_to_ned(deg_to_rad(row["lat_deg"]), deg_to_rad(row["lon_deg"]), row["alt_hae_m"],
                               deg_to_rad(fix.lat_deg), deg_to_rad(fix.lon_deg), alt)
    return float(math.hypot(n, e))


class SessionOutput:
    """The pipeline of a device scenario with the run folder's sinks and the status read-outs; shared by
    a live session and its replay (so both write the same files)."""

    def __init__(self, scenario, out_dir, sinks=(), controls=None):
        if any(not imu.enabled for imu in scenario.imus):  # a disabled device has no filters, no solutions
            scenario = scenario.model_copy(update={"imus": [imu for imu in scenario.imus if imu.enabled]})
        self.scenario = scenario
        self.out_dir = Path(out_dir)
        self.config = pipeline_config(scenario)  # t0: the first IMU sample
        self.folder = RunFolderSink(self.out_dir, scenario.output.solutions, None, {})
        self.batched = _Batched(self.folder)
        self.latest = _LatestRows()
        self.controls = controls if controls is not None else SessionControls()
        self.pipeline = Pipeline(self.config, [self.batched, self.latest, *sinks], controls=self.controls)
        # sinks told of each fix and IMU sample as it arrives (the dashboard's feed: fix_arrived, imu_arrived)
        self._fix_hooks = [s.fix_arrived for s in sinks if hasattr(s, "fix_arrived")]
        self._imu_hooks = [s.imu_arrived for s in sinks if hasattr(s, "imu_arrived")]
        self.fixes = []
        self.samples = {imu.name: 0 for imu in self.config.imus}
        self.last_fix = None
        self.t_first_s = None
        self.t_last_s = None

    def load_compiled(self):
        """Load the compiled filter loops and the CSV formatter from numba's cache before the first
        record: loaded on first use they held up the rows of the first seconds (30-60 ms for the
        formatter alone at the first write of the solution files, docs/performance.md)."""
        self.pipeline.load_compiled()
        format_rows(np.zeros((1, 1)), ["%.3f"])

    def push(self, record):
        if isinstance(record, GnssFix):
            self.fixes.append(record)
            self.last_fix = record
            for hook in self._fix_hooks:
                hook(record)
        else:
            if record.device not in self.samples:
                return  # an IMU left out of the pipeline (not in the scenario): never configured
            self.samples[record.device] += 1
            if record.t_s is not None:
                self.t_first_s = record.t_s if self.t_first_s is None else self.t_first_s
                self.t_last_s = record.t_s
            if self._imu_hooks:
                rows = imu_rows_from_samples([record])
                for hook in self._imu_hooks:
                    hook(record.device, rows)
        self.pipeline.push(record)

    # -- read-outs -------------------------------------------------------------------------

    def solutions_status(self):
        """Per solution: the latest position, velocity, speed, attitude and sigmas, metres from the
        latest fix, the seed's convergence countdown and levelling, dead-reckoning time."""
        out = {}
        now = self.controls.now_s
        t0 = self.pipeline.t0_s
        for runner in self.pipeline.runners():
            name = runner.name
            row = self.latest.row(name)
            entry = {"initialised": bool(runner.initialised), "rows": self.latest.count.get(name, 0)}
            cfg = runner.config
            conv = float(getattr(cfg, "convergence_s", 0.0) or 0.0)
            lev = float(getattr(cfg, "levelling_s", 0.0) or 0.0)
            elapsed = None if (now is None or t0 is None) else now - t0
            if elapsed is None or elapsed < conv:
                left = conv if elapsed is None else conv - elapsed
                entry["phase"] = "waiting sensor convergence (%d s)" % math.ceil(left)
                entry["convergence_left_s"] = left
            elif elapsed < conv + lev:
                entry["phase"] = "levelling (%d s)" % math.ceil(conv + lev - elapsed)
            elif not runner.initialised:
                entry["phase"] = "waiting for a GNSS fix"
            else:
                entry["phase"] = "navigating"
            if row is not None:
                entry.update({k: row[k] for k in ("t_s", "lat_deg", "lon_deg", "alt_hae_m", "vel_north_mps",
                                                   "vel_east_mps", "vel_down_mps", "roll_deg", "pitch_deg",
                                                   "yaw_deg", "sigma_north_m", "sigma_east_m", "sigma_down_m")})
                entry["speed_mps"] = math.hypot(row["vel_north_mps"], row["vel_east_mps"])
                entry["metres_from_fix"] = _metres_from(row, self.last_fix)
                last_update = self.latest.update_t_s.get(name)
                entry["last_update_t_s"] = last_update
                entry["dead_reckoning_s"] = None if last_update is None else row["t_s"] - last_update
            out[name] = entry
        return out

    def gnss_status(self, now_s):
        fix = self.last_fix
        if fix is None:
            return {"fixes": 0}
        return {"fixes": len(self.fixes), "fix_quality": fix.fix_quality, "valid": fix.valid,
                "num_sats": fix.num_sats, "hdop": fix.hdop, "lat_deg": fix.lat_deg, "lon_deg": fix.lon_deg,
                "t_s": fix.t_s, "age_s": None if fix.t_rx_s is None else now_s - fix.t_rx_s,
                "clock_offset_s": None if (fix.t_s is None or fix.t_rx_s is None) else fix.t_rx_s - fix.t_s}

    # -- the end ---------------------------------------------------------------------------

    def finish(self, extra_info, files_before=()):
        """Finish the run folder in ``out_dir``: the smoothed solutions, the solution files, ``gnss.csv``,
        ``metrics.json`` (the solutions against the fixes received), ``run.json``.  Returns run.json's dict."""
        started = time.perf_counter()
        pstats = self.pipeline.finish()
        self.batched.flush()
        out = self.out_dir
        files = [Path(p) for p in files_before]
        solutions = []
        for name in self.pipeline.solution_names:
            sink = self.folder.sinks.get(name)
            if sink is None:
                continue
            path, _err = sink.close()
            if path is not None:
                solutions.append(name)
                files.append(path)
        columns, skipped = gnss_columns_from_fixes(self.fixes)
        write_gnss_csv(out / GNSS_FILE, columns)
        files.append(out / GNSS_FILE)
        t0 = self.pipeline.t0_s
        t_end = self.t_last_s
        delay = self.scenario.gnss.gnss_delay_s
        usable = usable_fix_times(columns) - delay if len(columns["t_s"]) else np.zeros(0)
        windows = [] if t0 is None else dead_reckoning_windows(self.scenario, t0, t_end, usable)
        metrics = self._metrics(columns, solutions, windows)
        if metrics is not None and self.scenario.output.metrics:
            write_metrics(out / METRICS_FILE, metrics)
            files.append(out / METRICS_FILE)
        warnings = ["%s: never initialised (no usable GNSS fix after its convergence wait)" % r.name
                    for r in self.pipeline.runners() if not r.initialised]
        info = {
            "format": RUN_INFO_FORMAT, "version": 2,
            "t0_s": t0 if t0 is not None else float("nan"), "t_end_s": t_end if t_end is not None else float("nan"),
            "outages": [{"start_s": a, "end_s": b, "kind": kind} for a, b, kind in windows],
            "solutions": solutions, "imu_files": {},
            "settings": {"scenario_file": SCENARIO_FILE, "data_dir": str(self.scenario.base_dir), "overrides": [],
                         "simulated": False, "reference": "gnss", "gnss_delay_s": delay,
                         "euler_conventions": {i.name: i.euler_convention for i in self.config.imus},
                         "ahrs_computed": {i.name: False for i in self.config.imus}},
            "inputs": [],
            "stats": {"pipeline": pstats["pipeline"], **({"ins15": pstats["ins15"]} if pstats["ins15"] else {}),
                      "gnss_csv_written": {"fixes": len(self.fixes) - skipped, "skipped_no_time_or_position": skipped}},
            "warnings": warnings,
            "notes": ["a live session: the solutions are compared with the GNSS fixes received (no truth); outside "
                      "the dead-reckoning windows the errors measure agreement with the filters' own input"],
            "elapsed_s": time.perf_counter() - started,
        }
        info.update(extra_info)
        info["files"] = {Path(p).relative_to(out).as_posix(): file_digest(p) for p in files}
        write_json(out / RUN_INFO_FILE, _json_safe(info))
        return info

    def _metrics(self, columns, solutions, windows):
        ok = np.isfinite(columns["alt_hae_m"]) if len(columns["t_s"]) else np.zeros(0, bool)
        if not ok.any() or not solutions:
            return None
        names = ("t_s", "lat_deg", "lon_deg", "alt_hae_m", "vel_north_mps", "vel_east_mps", "vel_down_mps")
        reference = {n: np.asarray(columns[n])[ok] for n in names if n in columns}
        reference["t_s"] = reference["t_s"] - self.scenario.gnss.gnss_delay_s
        keep = np.concatenate([[True], np.diff(reference["t_s"]) > 0])
        reference = {n: v[keep] for n, v in reference.items()}
        errors = {}
        for name in solutions:
            sampler = SolutionSampler(reference)
            sampler.push(read_solution_csv(solution_file(self.out_dir, name)).columns)
            if sampler.n_samples:
                errors[name] = sampler.errors()
        if not errors:
            return None
        ev = self.scenario.evaluation
        return metrics_dict(errors, [(a, b) for a, b, _ in windows], ev.checkpoints_s,
                            self.scenario.checkpoint_tolerance_s, reference="gnss")


def _json_safe(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def _write_manifest(folder, scenario, specs, started_s):
    write_atomic_text(Path(folder) / RAW_DIR / SESSION_FILE, json.dumps({
        "format": SESSION_FORMAT, "version": 1, "started_s": started_s,
        "data_dir": str(scenario.base_dir), "scenario": SCENARIO_FILE,
        "devices": [dict(s.as_dict(), file=recording_file("", s.name).name) for s in specs],
        "controls": recording_file("", CONTROLS_NAME).name,
    }, indent=2, sort_keys=True) + "\n")


class LiveSession:
    """The devices of a device scenario, read live into the one pipeline and a session folder.

    Parameters
    ----------
    scenario : Scenario
        A device scenario (:attr:`hybridnav.scenario.Scenario.devices`).
    out_dir : str or Path
        The session folder (new or empty; ``overwrite`` replaces a run folder whole).
    duration_s : float, optional
        End the session after this many seconds (default: at :meth:`stop`).
    sinks : sequence
        More sinks of the pipeline (``write(solution_name, rows)``: NMEA out, a dashboard).
    scenario_text : str, optional
        The TOML kept as ``scenario.toml`` (default: the scenario file's text).
    queue_size : int, optional
        The records queue's bound (:data:`hybridnav.live.devices.QUEUE_SIZE`).
    overwrite : bool

    Use :meth:`run` (blocks until the duration, :meth:`stop`, or Ctrl-C) or :meth:`start` /
    :meth:`stop` / :meth:`close`; :meth:`status` and :attr:`controls` from any thread.
    """

    def __init__(self, scenario, out_dir, duration_s=None, sinks=(), scenario_text=None, queue_size=None,
                 overwrite=False):
        if duration_s is not None and not duration_s > 0:
            raise SessionError("duration %r: expected a positive number of seconds" % (duration_s,))
        self.scenario = scenario
        self.duration_s = duration_s
        self.specs = device_specs(scenario)
        self.extra_sinks = list(sinks)
        self._text = scenario_text
        self._queue_size = queue_size
        self._tx = RunFolderTransaction(out_dir, overwrite=overwrite)
        self.target = self._tx.target
        self.path = None  # the session folder while it runs (the transaction's)
        self._stop = threading.Event()  # the session's end was asked for (duration, stop(), a signal)
        self._readers_stop = threading.Event()  # the readers and the flusher end
        self._drain = threading.Event()  # the readers have ended: the consumer empties the queue and ends
        self._threads = []
        self.started_s = None
        self.result = None
        self.hub = None
        self.output = None

    @property
    def controls(self):
        """The pipeline's switches (:class:`SessionControls`): ``set_updates_enabled``, ``set_force_fix``."""
        return self.output.controls

    def start(self):
        """Open the session folder, write the manifest, start the readers, the consumer and the flusher."""
        self._tx.open()
        try:
            self.path = Path(self._tx.path)
            raw = self.path / RAW_DIR
            raw.mkdir()
            if self._text is not None:
                write_atomic_text(self.path / SCENARIO_FILE, self._text)
            elif self.scenario.path is not None:
                write_atomic_text(self.path / SCENARIO_FILE, Path(self.scenario.path).read_text(encoding="utf-8"))
            self.started_s = time.time()
            _write_manifest(self.path, self.scenario, self.specs, self.started_s)
            self._writers = {s.name: RecordingWriter(recording_file(raw, s.name)) for s in self.specs}
            self._controls_writer = RecordingWriter(recording_file(raw, CONTROLS_NAME))
            kw = {} if self._queue_size is None else {"queue_size": self._queue_size}
            self.hub = DeviceHub(self.specs, self._writers, **kw)
            controls = SessionControls(hub=self.hub, recorder=self._controls_writer)
            self.output = SessionOutput(self.scenario, self.path, self.extra_sinks, controls)
            self.output.load_compiled()
        except BaseException:
            self._tx.abort()
            raise
        self._consumer_error = None
        self._threads = [DeviceReader(s, self.hub, self._readers_stop) for s in self.specs]
        self._threads.append(threading.Thread(target=self._flusher, name="hybridnav-flusher", daemon=True))
        self._consumer = threading.Thread(target=self._consume, name="hybridnav-consumer", daemon=True)
        for t in self._threads:
            t.start()
        self._consumer.start()
        return self

    # -- the threads -----------------------------------------------------------------------

    def _flusher(self):
        writers = list(self._writers.values()) + [self._controls_writer]
        while not self._readers_stop.wait(SYNC_INTERVAL_S):
            for w in writers:
                w.sync()

    def _apply_controls(self, before_seq):
        for seq, change in self.hub.take_controls(before_seq):
            self.output.controls.apply(change, seq)

    def _consume(self):
        q = self.hub.queue
        flushed = time.monotonic()
        try:
            while True:
                try:
                    seq, _name, records = q.get(timeout=0.05)
                except queue.Empty:
                    if time.monotonic() - flushed > FLUSH_INTERVAL_S:
                        self.output.batched.flush()  # idle: the solution files catch up
                        flushed = time.monotonic()
                    self._apply_controls(None)
                    if self._drain.is_set() and q.empty():
                        break
                    continue
                self._apply_controls(seq)
                for record in records:
                    self.output.push(record)
        except BaseException as exc:  # noqa: BLE001  (reported by close(): the session ends)
            self._consumer_error = exc
            self._stop.set()

    # -- running and stopping --------------------------------------------------------------

    def wait(self, timeout_s=None):
        """Block until the duration is over or :meth:`stop` (True) or ``timeout_s`` passed (False)."""
        end = None if self.duration_s is None else self.started_s + self.duration_s
        limit = None if timeout_s is None else time.time() + timeout_s
        while not self._stop.is_set():
            now = time.time()
            if end is not None and now >= end:
                return True
            if limit is not None and now >= limit:
                return False
            self._stop.wait(0.05 if end is None else min(0.05, max(end - now, 0.0)))
        return True

    def stop(self):
        """Ask every thread to end (any thread, a signal handler too)."""
        self._stop.set()

    @property
    def stopping(self):
        return self._stop.is_set()

    def close(self, finish=None):
        """Stop, drain the queue, finish the session folder and move it into place; returns run.json's
        dict (``self.result``).  ``finish(session)`` runs before the move (a report)."""
        self._stop.set()
        self._readers_stop.set()
        for t in self._threads:
            t.join(timeout=5.0)
        self._drain.set()  # no reader adds to the queue any more: every recorded chunk gets pushed
        self._consumer.join(timeout=60.0)
        failed = self._consumer_error is not None or self._consumer.is_alive()
        if not failed:
            self._apply_controls(None)  # changes asked for after the last record (recorded, as replay sees them)
        for w in list(self._writers.values()) + [self._controls_writer]:
            w.close()
        if failed:
            # the recordings stay in the session's folder, as after a kill: replay reads them
            self._tx.release_keeping()
            raise SessionError("%s: the session stopped: %s (its recordings replay: hybridnav replay %s)"
                               % (self.path, self._consumer_error or "the pipeline did not finish", self.path))
        raw = self.path / RAW_DIR
        files = sorted(p for p in raw.iterdir() if p.is_file()) + [self.path / SCENARIO_FILE]
        extra = {"live": {"started_s": self.started_s, "ended_s": time.time(),
                          "devices": {n: st.as_dict() for n, st in self.hub.status.items()},
                          "controls": [list(c) for c in self.output.controls.log]}}
        self.result = self.output.finish(extra, [f for f in files if f.exists()])
        self._tx.mark_complete()
        if finish is not None:
            finish(self)
        self._tx.commit()
        self.path = self.target
        return self.result

    def run(self, finish=None):
        """:meth:`start`, wait for the duration or :meth:`stop` (Ctrl-C stops too), :meth:`close`."""
        self.start()
        try:
            self.wait()
        except KeyboardInterrupt:
            pass
        return self.close(finish)

    # -- status ----------------------------------------------------------------------------

    def status(self):
        """Everything a terminal or a web page shows, as a plain JSON-able dict (module docstring)."""
        now = time.time()
        out = self.output
        devices = {n: st.as_dict() for n, st in self.hub.status.items()} if self.hub is not None else {}
        for d in devices.values():
            d["age_s"] = None if d["last_arrival_s"] is None else now - d["last_arrival_s"]
        doc = {
            "t_s": now, "started_s": self.started_s, "elapsed_s": None if self.started_s is None else now - self.started_s,
            "duration_s": self.duration_s, "folder": None if self.path is None else str(self.path),
            "devices": devices,
            "queue": {"size": self.hub.queue.qsize() if self.hub else 0,
                      "bound": self.hub.queue.maxsize if self.hub else 0},
            "gnss": out.gnss_status(now) if out else {},
            "updates_enabled": out.controls.updates_enabled if out else True,
            "force_fix": out.controls.force_fix if out else False,
            "solutions": out.solutions_status() if out else {},
            "data_t_s": out.controls.now_s if out else None,
        }
        return _json_safe(doc)


# -- replay ------------------------------------------------------------------------------------


def read_session(folder):
    """The manifest and recordings of a session folder (finished, or a killed session's hidden or
    moved-aside folder): ``(manifest dict, {device: [RawRecord]}, [control RawRecord], {file: info})``."""
    folder = Path(folder)
    manifest_path = folder / RAW_DIR / SESSION_FILE
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SessionError("%s: not a live session folder (no %s/%s)" % (folder, RAW_DIR, SESSION_FILE)) from None
    except ValueError as exc:
        raise SessionError("%s: %s" % (manifest_path, exc)) from None
    if manifest.get("format") != SESSION_FORMAT:
        raise SessionError("%s: format %r, expected %r" % (manifest_path, manifest.get("format"), SESSION_FORMAT))
    recordings, infos = {}, {}
    for dev in manifest["devices"]:
        path = folder / RAW_DIR / dev["file"]
        recs, info = read_recording(path, dev["name"]) if path.exists() else ([], None)
        recordings[dev["name"]] = recs
        if info is not None:
            infos[path.name] = info.as_dict()
    cpath = folder / RAW_DIR / manifest["controls"]
    controls, info = read_recording(cpath) if cpath.exists() else ([], None)
    if info is not None:
        infos[cpath.name] = info.as_dict()
    return manifest, recordings, controls, infos


def replay_session(folder, out_dir, speed=None, overwrite=False, sinks=(), data_dir=None, finish=None, controls=None):
    """Feed a session's recordings through the same pipeline: the run folder ``out_dir``.

    The chunks are decoded by the same :class:`~hybridnav.live.devices.DeviceDecoder` s (reset at each
    recorded connection), their records pushed in sequence order with the recorded stamps, the
    chunks the session dropped (queue overflow) dropped again, the control changes applied where the
    session applied them: the solution files are the session's, byte for byte.

    Parameters
    ----------
    folder : str or Path
        The session folder (or a killed session's folder: its recordings up to the torn tail).
    out_dir : str or Path
        The replay's run folder.
    speed : float, optional
        Pace the records against the wall clock, ``speed`` recorded seconds per second; None: as fast
        as it goes.
    data_dir : str or Path, optional
        Where the scenario's relative paths (calibration files) resolve (default: the session's).
    controls : SessionControls, optional
        The replay's controls (default: a fresh one): a dashboard's, which may change them too (then
        the solutions are the session's with those changes; ``run.json`` ``replay.control_log`` lists
        every change applied, the recorded ones and the page's).

    The sinks may have the hooks of a dashboard (:class:`hybridnav.live.dashboard.provider.ReplayProvider`):
    ``started(pipeline)`` before the first record (it may wait: the pacing starts after it),
    ``control_replayed(change)`` for each recorded control change as it is applied and
    ``device_event(device, t_rx_s, event)`` for each recorded ``connected`` / ``lost`` event.

    Returns
    -------
    dict
        The replay's run.json.
    """
    folder = Path(folder)
    manifest, recordings, recorded_controls, infos = read_session(folder)
    scenario = load_scenario(folder / manifest["scenario"], data_dir=data_dir or manifest.get("data_dir"),
                             check_files=True)
    specs = {s.name: s for s in device_specs(scenario)}
    decoders = {}
    for dev in manifest["devices"]:
        if dev["name"] not in specs:
            raise SessionError("%s: device %r is not in the session's scenario" % (folder, dev["name"]))
        decoders[dev["name"]] = DeviceDecoder(specs[dev["name"]])
    control_by_seq = sorted(recorded_controls, key=lambda r: r.seq)
    with RunFolderTransaction(out_dir, overwrite=overwrite, inputs=[("the session folder", folder)]) as tx:
        write_atomic_text(Path(tx.path) / SCENARIO_FILE, (folder / manifest["scenario"]).read_text(encoding="utf-8"))
        output = SessionOutput(scenario, tx.path, sinks, controls if controls is not None else SessionControls())
        events = merged(dict(recordings, **{CONTROLS_NAME: control_by_seq}))
        for sink in sinks:
            if hasattr(sink, "started"):
                sink.started(output.pipeline)
        control_hooks = [s.control_replayed for s in sinks if hasattr(s, "control_replayed")]
        event_hooks = [s.device_event for s in sinks if hasattr(s, "device_event")]
        wall0 = time.monotonic()
        t_first = next((r.t_rx_s for r in events if r.kind == KIND_DATA), None)
        counts = {"chunks": 0, "dropped_chunks": 0, "connections": 0, "controls": 0}
        for rec in events:
            if rec.kind == KIND_CONTROL:
                done = output.controls.apply(rec.json())
                counts["controls"] += 1
                for hook in control_hooks:
                    hook(done)
                continue
            decoder = decoders[rec.device]
            if rec.kind == KIND_EVENT:
                event = rec.json()
                if event.get("event") == "connected":
                    decoder.reset()
                    counts["connections"] += 1
                for hook in event_hooks:
                    hook(rec.device, rec.t_rx_s, event)
                continue
            if speed is not None and t_first is not None:
                delay = (rec.t_rx_s - t_first) / speed - (time.monotonic() - wall0)
                if delay > 0:
                    time.sleep(delay)
            records = decoder.feed(rec.t_rx_s, rec.payload)
            counts["chunks"] += 1
            if rec.dropped:
                counts["dropped_chunks"] += 1
                continue
            for record in records:
                output.push(record)
        extra = {"replay": {"session": str(folder), "speed": speed, "recordings": infos, **counts,
                            "control_log": [list(c) for c in output.controls.log]}}
        info = output.finish(extra, [Path(tx.path) / SCENARIO_FILE])
        tx.mark_complete()
        if finish is not None:
            finish(tx.path)
        tx.commit()
    return info
