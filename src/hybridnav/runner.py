"""Run a scenario end to end: sources -> pipeline -> run folder -> evaluation (layer 5).

:func:`run_scenario` is what ``hybridnav run`` (and the demo) does; :func:`simulate_scenario`
what ``hybridnav sim`` does.  Conventions in :mod:`hybridnav`; file formats in docs/formats.md.

Sources
    A scenario with a ``[trajectory]`` is simulated in-process (:func:`hybridnav.sim.simulate`).
    The simulated receiver's fixes are not handed to the filters as records: its NMEA text is
    decoded by our own reader (:func:`hybridnav.sensors.nmea.decode_bytes`), so a simulated run
    takes the data path a real receiver's log takes (rounding of the NMEA fields included).
    Without a trajectory the scenario names log files: a generic IMU CSV per AHRS IMU
    (:func:`hybridnav.io.csv_formats.iter_csv`, ``imu.time_offset_s`` added) or a raw IMU log
    with its TIMETAG (:func:`hybridnav.sensors.imu_log.iter_imu_log`), and the GNSS as an NMEA
    log (:class:`hybridnav.sensors.sources.NmeaFileSource`), a generic GNSS CSV or an RTKLIB
    ``.pos``.
Streaming
    IMU logs are read in chunks and every solution streams into a sink (:class:`_SolutionSink`:
    the solution CSV written chunk by chunk, the evaluation sampling it at the reference epochs
    as it goes), so the working set does not grow with the log.  GNSS-rate data (the fixes, the
    reference, the errors at its epochs) is held whole.  A log's first time comes from its first
    chunk and its last from the file's tail (the TIMETAG for a raw log), so the outage windows
    are checked against the run's span before the run; ``RunResult.t_end_s`` is then the last
    sample's time.
Pipeline
    One :class:`hybridnav.fusion.pipeline.Pipeline` per IMU, each running that IMU's filter
    models.  The filters of different IMUs never interact, so this is the same as one pipeline
    with every IMU, and it lets a scheduled ``[[event]]`` name one IMU (``event.imu``).  Scenario
    times are seconds from the run start, the first sample of any IMU; each IMU's pipeline
    counts from its own first sample, so its event and outage times are shifted by the
    difference.
Dead-reckoning windows
    The windows evaluated at the checkpoints are the ``[[outage]]`` windows plus the spans from
    an all-IMU ``updates_off`` event to the next all-IMU ``updates_on`` (or the end of the run),
    in time order (the same rule as :mod:`hybridnav.report.run_data` applies without run.json).
Reference
    ``evaluation.reference = "sim"``: the simulator's truth, sampled at the fastest IMU's rate
    (every IMU sample time has a truth epoch); ``"gnss"``: the decoded fixes at their
    measurement time (``t_s - gnss_delay_s``); else a reference CSV.  The simulator puts every
    IMU and the antenna at the vehicle reference point, so IMU lever arms are applied by the
    evaluation only for IMU logs.
Run folder (docs/formats.md, "Run folder" and "run.json")
    ``scenario.toml`` (the file as given; with ``--set`` overrides, the effective document
    written back as TOML), ``gnss.csv`` (the decoded fixes), ``reference.csv``,
    ``solution_<imu>-<model>.csv``, ``metrics.json``, ``imu_<name>.csv`` for simulated IMUs (the
    report plots the device's AHRS angles), and ``run.json``: run start, windows, solution
    names, and every counted rejection (``stats``: CSV read reports, NMEA reader counts,
    pipeline counts).

Errors: :class:`RunError` (a ``ValueError``) for input files that cannot be used, naming the file
(and line where known); :class:`hybridnav.scenario.ScenarioError` for scenario problems found
only at run time (an outage outside the run, a bad ``--set``).
"""

import contextlib
import math
import shutil
import time
import tomllib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from hybridnav.evaluation import SolutionSampler, errors_from_columns, metrics_dict
from hybridnav.fusion.ins_pipeline import GnssColumns, InsPipelineError, InsRun, outage_schedule
from hybridnav.fusion.pipeline import (
    ControlEvent,
    FilterSettings,
    GnssSettings,
    ImuSettings,
    Pipeline,
    PipelineError,
)
from hybridnav.io.csv_formats import (
    IMU_CSV,
    SOLUTION_CSV,
    CsvWriter,
    FormatError,
    iter_csv,
    last_row_t_s,
    read_gnss_csv,
    read_reference_csv,
    read_solution_csv,
    write_atomic_text,
    write_gnss_csv,
    write_imu_csv,
    write_reference_csv,
    write_solution_csv,
)
from hybridnav.io.json_formats import write_json, write_metrics
from hybridnav.io.records_columns import (
    gnss_columns_from_fixes,
    gnss_columns_from_pos,
    gnss_fixes_from_columns,
    imu_samples_from_columns,
    solution_columns_from_records,
)
from hybridnav.io.run_folder import (
    GNSS_FILE,
    METRICS_FILE,
    NMEA_FILE,
    REFERENCE_FILE,
    RUN_INFO_FILE,
    SCENARIO_FILE,
    imu_file_name,
    solution_file,
    solution_name,
)
from hybridnav.scenario import Outage, ScenarioError, scenario_from_dict
from hybridnav.sensors.imu_log import ImuLogError, iter_imu_log, mounting_angles_deg, read_imu_log
from hybridnav.sensors.rtklib import RtklibFormatError, gpst_to_utc, pos_to_fixes, read_pos
from hybridnav.sensors.time_offset import TimeOffsetError, estimate_time_offset
from hybridnav.sensors.calibration import CalibrationError
from hybridnav.sensors.nmea import NmeaError, decode_bytes
from hybridnav.sensors.sources import NmeaFileSource, SourceError
from hybridnav.sim.gnss import GnssErrorModel
from hybridnav.sim.simulate import IMU_COLUMNS, imu_samples, simulate
from hybridnav.sim.trajectory import TrajectoryError, reference_arrays, sample

RUN_INFO_FORMAT = "hybridnav-run"


class RunError(ValueError):
    """An input of a run cannot be used; the message names the file (and line) and why."""


# ---------------------------------------------------------------------------- scenario + --set

def _parse_value(text):
    """A ``--set`` value as TOML (``off`` and other bare words are strings)."""
    try:
        return tomllib.loads("v = " + text)["v"]
    except tomllib.TOMLDecodeError:
        return text


def _parse_key(key):
    """``imu[1].filter.levelling`` -> [("imu", 1), ("filter", None), ("levelling", None)]."""
    parts = []
    for raw in key.split("."):
        name, index = raw, None
        if raw.endswith("]") and "[" in raw:
            name, _, idx = raw[:-1].partition("[")
            try:
                index = int(idx)
            except ValueError:
                return None
        if not name:
            return None
        parts.append((name, index))
    return parts


def apply_overrides(document, overrides, path="<scenario>"):
    """Set ``key.path=value`` items in a parsed scenario document (in place; returns it).

    A list of tables (``imu``, ``outage``, ``event``) without an index sets every element
    (``imu.filter.levelling=off`` turns levelling off for every IMU); ``imu[1].filter.x=...``
    sets one.  Missing intermediate tables are created, so a key the schema does not know is
    refused by the validation as an unknown key.  Values are read as TOML (``10``, ``true``,
    ``"wmm"``, ``[1, 2]``); anything that is not a TOML value is a string (``off``).

    Raises
    ------
    ScenarioError
        A malformed item, or an index beyond a list.
    """
    for item in overrides:
        key, sep, value_text = item.partition("=")
        key = key.strip()
        parts = _parse_key(key) if sep else None
        if not parts:
            raise ScenarioError(path, [("--set %s" % item, "expected KEY=VALUE with a dotted key, e.g. "
                                        "imu.filter.levelling=off or imu[0].filter.levelling_s=5")])
        value = _parse_value(value_text.strip())
        targets = [document]
        for depth, (name, index) in enumerate(parts):
            last = depth == len(parts) - 1
            nxt = []
            for target in targets:
                if not isinstance(target, dict):
                    raise ScenarioError(path, [(key, "--set: %r is not a table" % name)])
                if last and index is None:
                    target[name] = value
                    continue
                child = target.setdefault(name, [] if index is not None else {})
                if isinstance(child, list):
                    if index is None:
                        nxt += child
                    elif index >= len(child):
                        raise ScenarioError(path, [(key, "--set: %s has %d entries, no index %d"
                                                    % (name, len(child), index))])
                    elif last:
                        child[index] = value
                    else:
                        nxt.append(child[index])
                else:
                    if index is not None:
                        raise ScenarioError(path, [(key, "--set: %s is not a list of tables" % name)])
                    nxt.append(child)
            targets = nxt
    return document


def load_scenario_for_run(path, data_dir=None, overrides=()):
    """Read a scenario file, apply ``--set`` overrides, validate; see :func:`hybridnav.scenario.load_scenario`.

    Returns
    -------
    (Scenario, str)
        The scenario and the TOML text to keep in the run folder: the file as given, or with
        overrides the effective document written back as TOML (comments are not kept; a header
        names the source file and the overrides).
    """
    import tomli_w  # only needed here

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(path, [(None, "no such scenario file")]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(path, [(None, "cannot read: %s" % exc)]) from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, [(None, "TOML syntax error: %s" % exc)]) from None
    overrides = list(overrides)
    if overrides:
        apply_overrides(document, overrides, path)
    scenario = scenario_from_dict(document, path, data_dir)
    if overrides:
        header = "# Effective scenario: %s with --set %s\n" % (path.name, " --set ".join(overrides))
        text = header + tomli_w.dumps(document)
    return scenario, text


# ---------------------------------------------------------------------------- sources

def _sim_inputs(scenario):
    """Simulate the scenario: SimResult."""
    traj = scenario.trajectory
    start = traj.start.model_dump()
    imus = {imu.name: (imu.preset, imu.rate_hz) for imu in scenario.imus}
    try:
        gnss_model = GnssErrorModel(**scenario.gnss.sim_model_values())
        return simulate(start, traj.segment_dicts(), imus, gnss_model, seed=scenario.run.seed,
                        t0_s=scenario.run.t0_posix_s, rate_hz=traj.rate_hz)
    except TrajectoryError as exc:
        n_body = len(traj.segments) - (1 if traj.segments[0].kind == "wait" else 0)
        raise ScenarioError(scenario.path or "<scenario>", [("trajectory.segments", "%s (the list expanded "
                            "for %d lap(s) of %d segments)" % (exc, traj.laps, n_body))]) from None


def _reference_from_sim(sim, scenario):
    """The truth at the fastest IMU's rate (a divisor of the truth rate, checked by the schema)."""
    rate = max(imu.rate_hz for imu in scenario.imus)
    return reference_arrays(sample(sim.truth, rate))


def _imu_columns_for_csv(cols):
    return {name: cols[name] for name in IMU_COLUMNS}


#: Rows per chunk of a generic IMU CSV read by a run (each row becomes an ImuSample record).
CSV_CHUNK_ROWS = 8192


class _ImuSamples:
    """The IMU samples of one AHRS IMU for the seed's pipeline: ``samples()`` (ImuSample records in
    time order), ``t_first_s``, ``t_last_s``.  From a list (the simulator) or streamed from a generic
    IMU CSV (:class:`_CsvImuStream`)."""

    def __init__(self, samples):
        self._list = samples
        self.t_first_s = samples[0].t_s
        self.t_last_s = samples[-1].t_s
        self.n_samples = len(samples)

    def samples(self):
        return iter(self._list)


class _CsvImuStream:
    """A generic IMU CSV (``imu.file``) read in chunks of :data:`CSV_CHUNK_ROWS` rows
    (:func:`hybridnav.io.csv_formats.iter_csv`), ``imu.time_offset_s`` added.

    The first chunk is read at once (the AHRS columns are checked there, and ``t_first_s`` is the
    first accepted row's time); ``t_last_s`` is the last well-formed row's time from the file's
    tail (:func:`last_row_t_s`) until :meth:`samples` has run, then the last sample's.  The read
    report goes into ``stats["imu_csv"]`` when the file has been read.
    """

    def __init__(self, scenario, k, imu, stats, chunk_rows):
        self.k = k
        self.imu = imu
        self.stats = stats
        self.path = path = scenario.resolve_path(imu.file)
        self.offset_s = float(imu.time_offset_s)
        self.n_samples = None
        try:
            self._chunks = iter_csv(path, IMU_CSV, chunk_rows=chunk_rows)
            missing = [c for c in ("roll_rad", "pitch_rad", "yaw_rad") if c not in self._chunks.names]
            if missing:
                raise RunError("imu[%d].file: %s: no %s column(s): the seed's filter takes the device's AHRS "
                               "angles (docs/formats.md, generic IMU CSV)" % (k, path, ", ".join(missing)))
            self._first = next((c for c in self._chunks if len(c)), None)
            last = last_row_t_s(path, IMU_CSV)
        except FormatError as exc:
            raise RunError("imu[%d].file: %s" % (k, exc)) from None
        if self._first is None:
            self._record_stats()
            raise RunError("imu[%d].file: %s: no usable IMU rows (%s)" % (k, path, self._chunks.report.summary()))
        self.t_first_s = float(self._first["t_s"][0]) + self.offset_s
        self.t_last_s = (float(last) if last is not None else float(self._first["t_s"][-1])) + self.offset_s

    def _record_stats(self):
        report = self._chunks.report
        self.stats["imu_csv"][self.imu.name] = {
            "file": str(self.path), "rows": report.n_rows, "accepted": report.n_accepted,
            "rejected": {r: n for r, n in report.counts.items() if n},
            "first_rejected": [{"line": r.line, "reason": r.reason, "detail": r.detail}
                               for r in report.rejected[:20]],
            "summary": report.summary(),
        }

    def samples(self):
        """ImuSample records, chunk by chunk."""
        n = 0
        last = None
        try:
            chunk, self._first = self._first, None
            while chunk is not None:
                if len(chunk):
                    columns = dict(chunk.columns)
                    columns["t_s"] = columns["t_s"] + self.offset_s
                    last = float(columns["t_s"][-1])
                    n += len(chunk)
                    yield from imu_samples_from_columns(columns, device=self.imu.name)
                chunk = next(self._chunks, None)
        except FormatError as exc:
            raise RunError("imu[%d].file: %s" % (self.k, exc)) from None
        self.t_last_s = last
        self.n_samples = n
        self._record_stats()


#: Rows per chunk of a raw IMU log read by a run (about 1 MB of input and 1 MB of output arrays a chunk).
STREAM_CHUNK_ROWS = 8192
#: Largest |clock scale - 1| a run accepts between a raw log's counters and its TIMETAG (1 %).
MAX_CLOCK_SCALE_ERROR = 0.01
#: Above this bound on the RTS smoother's history, a run keeps it in memory-mapped files.
SMOOTHER_MEMORY_LIMIT_BYTES = 512 * 2 ** 20


class _RawImuStream:
    """A raw IMU CSV + TIMETAG (``format = "raw_timetag"``) as mounted chunks, time offset applied.

    The log is read in chunks of :data:`STREAM_CHUNK_ROWS` rows (:func:`iter_imu_log`); the first
    chunk is read at once, so ``t_first_s`` is the first sample's time, and ``t_last_s`` is the
    last valid row's time from the TIMETAG (that row maps onto the tag's end, module docstring of
    :mod:`hybridnav.sensors.imu_log`) until :meth:`chunks` has run, then the last sample's.
    ``time_offset_s = "estimate"`` (:func:`hybridnav.sensors.time_offset.estimate_time_offset`,
    yaw rate against the course rate of ``gnss``, a :class:`GnssColumns`) needs the whole log: it
    is read at once and handed on as one chunk.
    """

    def __init__(self, scenario, k, imu, gnss, chunk_rows):
        self.k = k
        self.imu = imu
        self.path = scenario.resolve_path(imu.file)
        tag = None if imu.tag_file is None else scenario.resolve_path(imu.tag_file)
        self.angles = mounting_angles_deg(imu.mounting_deg, imu.misalignment_deg)
        self.estimate = None
        try:
            if imu.time_offset_s == "estimate":
                log = read_imu_log(self.path, tag, time_offset_s=0.0)
                try:
                    est = estimate_time_offset(log.t_s, log.mounted(*self.angles).gyro_radps[:, 2], gnss.t_s,
                                               gnss.vel_ned_mps[:, 0], gnss.vel_ned_mps[:, 1], imu_valid=~log.stale)
                except TimeOffsetError as exc:
                    raise RunError("imu[%d].time_offset_s = 'estimate': %s" % (k, exc)) from None
                log.t_s = log.t_s + est.offset_s
                self.estimate = est
                self.offset_s = est.offset_s
                self._first, self._rest = log, iter(())
                self.max_rows = len(log)
                self.report = log.report
                self.t_last_s = float(log.t_s[-1])
            else:
                self.offset_s = float(imu.time_offset_s)
                chunks = iter_imu_log(self.path, tag, time_offset_s=self.offset_s, chunk_rows=chunk_rows)
                self.report = chunks.report
                self._first = next(chunks)
                self._rest = chunks
                # counters are integer ms and increase: at most one row per ms of the counter's span
                self.max_rows = int(chunks.ms_end - self._first.counter_ms[0]) + 1
                self.t_last_s = float(gpst_to_utc(self.report.tag_end_gpst_s)) + self.offset_s
        except ImuLogError as exc:
            raise RunError("imu[%d].file: %s" % (k, exc)) from None
        scale = self.report.clock_scale
        if not abs(scale - 1.0) <= MAX_CLOCK_SCALE_ERROR:
            # two clocks differ by ppm (the drive: 257 ppm); a large stretch means the CSV was cut
            # short or the tag is another log's, and every time of the run would be wrong
            raise RunError("imu[%d].file: %s: the CSV's counters and the TIMETAG %s disagree about the "
                           "log's length (clock scale %.6f, more than %g %% from 1): the CSV is cut short "
                           "or the tag belongs to another log"
                           % (k, self.path, self.report.tag_path, scale, 100 * MAX_CLOCK_SCALE_ERROR))
        self.t_first_s = float(self._first.t_s[0])

    def chunks(self):
        """The log in vehicle axes, chunk by chunk (:class:`hybridnav.sensors.imu_log.ImuLog`)."""
        try:
            first, self._first = self._first, None
            last = first
            yield first.mounted(*self.angles)
            for log in self._rest:
                last = log
                yield log.mounted(*self.angles)
        except ImuLogError as exc:
            raise RunError("imu[%d].file: %s" % (self.k, exc)) from None
        self.t_last_s = float(last.t_s[-1])

    def stats_entry(self):
        """The run.json ``stats.imu_log`` entry (totals once :meth:`chunks` has run)."""
        rep = self.report
        entry = {
            "file": str(self.path), "tag_file": str(rep.tag_path), "lines": rep.lines, "rows": rep.rows,
            "bad_lines": len(rep.bad_lines),
            "first_bad_lines": [{"line": b.line, "reason": b.reason} for b in rep.bad_lines[:20]],
            "stale_rows": rep.stale_count, "time_jumps": len(rep.time_jumps),
            "first_time_jumps": [{"line": ln, "dt_s": dt} for ln, dt in rep.time_jumps[:20]],
            "median_dt_s": rep.median_dt_s, "clock_scale": rep.clock_scale,
        }
        if self.estimate is not None:
            est = self.estimate
            entry["time_offset_estimate"] = {"offset_s": est.offset_s, "r": est.r, "windows": est.n_samples}
        entry["time_offset_s"] = self.offset_s
        return entry


class _GnssInput:
    """The GNSS log of a run: ``columns`` (the GNSS CSV columns of ``gnss.csv``), ``t_s`` (fix times
    for the outage schedule), ``fixes()`` (GnssFix records, for the seed's pipeline) and
    ``ins_columns()`` (:class:`GnssColumns`, for the strapdown runs), each made once on demand."""

    def __init__(self, fixes=None, pos=None):
        self._fixes = fixes
        self._pos = pos
        self._ins = None
        if pos is not None:
            self.columns = gnss_columns_from_pos(pos)
            self.skipped = 0
            self.n_fixes = len(pos)
            self.t_s = pos.columns["t_s"]
        else:
            self.columns, self.skipped = gnss_columns_from_fixes(fixes)
            self.n_fixes = len(fixes)
            self.t_s = [f.t_s for f in fixes if f.t_s is not None]

    def fixes(self):
        if self._fixes is None:
            self._fixes = pos_to_fixes(self._pos)
        return self._fixes

    def release(self, ins_columns=False):
        """Drop the parsed ``.pos`` once the forms the run uses were made (it is the largest), and
        with ``ins_columns`` the :class:`GnssColumns` too (after the last strapdown run took its fixes)."""
        if self._ins is not None or self._fixes is not None:
            self._pos = None
        if ins_columns:
            self._ins = None

    def ins_columns(self):
        if self._ins is None:
            self._ins = GnssColumns.from_pos(self._pos) if self._pos is not None else GnssColumns.from_fixes(self._fixes)
        return self._ins


def _read_gnss_log(scenario, stats):
    path = scenario.resolve_path(scenario.gnss.file)
    if scenario.gnss.file_kind == "pos":
        try:
            pos = read_pos(path)
        except (RtklibFormatError, OSError) as exc:
            raise RunError("gnss.file: %s" % exc) from None
        stats["rtklib_pos"] = {"file": str(path), "epochs": len(pos), "bad_lines": len(pos.bad_lines),
                               "first_bad_lines": [{"line": b.line, "reason": b.reason} for b in pos.bad_lines[:20]]}
        return _GnssInput(pos=pos)
    if scenario.gnss.file_kind == "csv":
        try:
            table = read_gnss_csv(path)
        except FormatError as exc:
            raise RunError("gnss.file: %s" % exc) from None
        report = table.report
        stats["gnss_csv"] = {
            "file": str(path), "rows": report.n_rows, "accepted": report.n_accepted,
            "rejected": {r: n for r, n in report.counts.items() if n},
            "first_rejected": [{"line": r.line, "reason": r.reason, "detail": r.detail}
                               for r in report.rejected[:20]],
            "summary": report.summary(),
        }
        return _GnssInput(fixes=gnss_fixes_from_columns(table.columns))
    try:
        source = NmeaFileSource(path)
        with source:
            fixes = list(source)
    except (SourceError, NmeaError) as exc:
        raise RunError("gnss.file: %s" % exc) from None
    stats["nmea"] = dict(source.stats.as_dict(), file=str(path))
    return _GnssInput(fixes=fixes)


# ---------------------------------------------------------------------------- pipeline

def _filter_settings(scenario, k, imu):
    fs = imu.filter
    calibration = None
    if fs.calibration is not None:
        calibration = scenario.resolve_path(fs.calibration)
    try:
        return FilterSettings(
            models=tuple(fs.models), convergence_s=fs.convergence_s, levelling=fs.levelling,
            levelling_s=fs.levelling_s, update_qualities=fs.update_qualities, pcov_rad2=fs.pcov_rad2,
            vcov_m2ps2=fs.vcov_m2ps2, vd_var_m2ps2=fs.vd_var_m2ps2, q_vel_var=fs.q_vel_var,
            q_bias_var=fs.q_bias_var, declination_deg=fs.declination_deg, calibration=calibration)
    except (CalibrationError, FormatError, PipelineError) as exc:
        raise RunError("imu[%d].filter.calibration: %s" % (k, exc)) from None


def dead_reckoning_windows(scenario, t0_s, t_end_s):
    """GNSS-denied windows ``(start_s, end_s, kind)`` in POSIX seconds, in time order.

    The ``[[outage]]`` windows, and each span from an all-IMU ``updates_off`` event to the next
    all-IMU ``updates_on`` (or the end of the run).
    """
    out = [(t0_s + o.start_s, t0_s + o.end_s, "outage") for o in scenario.outages]
    off = None
    for event in sorted(scenario.events, key=lambda e: e.t_s):
        if event.imu is not None:
            continue
        if event.action == "updates_off" and off is None:
            off = t0_s + event.t_s
        elif event.action == "updates_on" and off is not None:
            out.append((off, t0_s + event.t_s, "updates off"))
            off = None
    if off is not None and t_end_s > off:
        out.append((off, t_end_s, "updates off"))
    return sorted(out)


def _counting(samples, progress, counter):
    """Yield the samples, reporting ``progress(done, total)`` every 500 and at the end."""
    for s in samples:
        counter[0] += 1
        if progress is not None and counter[0] % 500 == 0:
            progress(counter[0], counter[1])
        yield s
    if progress is not None:
        progress(counter[0], counter[1])


class _SolutionSink:
    """One solution of a run, streamed: each chunk of rows goes to ``solution_<name>.csv``
    (:class:`CsvWriter`, when the scenario writes solutions) and to the evaluation
    (:class:`SolutionSampler`, when there is a reference), so no solution is held whole.

    ``push(columns)`` a chunk of solution CSV columns; ``push_record(sol)`` one
    :class:`NavSolution` (buffered, converted :data:`RECORD_BLOCK` at a time); :meth:`close` ends
    the file and hands the solution (:class:`_SolutionFile`) and its errors to the run.
    """

    RECORD_BLOCK = 8192

    def __init__(self, name, scenario, out_dir, reference, lever_arm_b_m):
        self.name = name
        self.path = solution_file(out_dir, name)
        self.writer = CsvWriter(self.path, SOLUTION_CSV, SOLUTION_CSV.required) if scenario.output.solutions else None
        self.sampler = None if reference is None else SolutionSampler(reference, lever_arm_b_m=lever_arm_b_m)
        self.n_rows = 0
        self._records = []

    def push(self, columns):
        if self.writer is not None:
            self.writer.write(columns)
        if self.sampler is not None:
            self.sampler.push(columns)
        self.n_rows += len(columns["t_s"])

    def push_record(self, sol):
        self._records.append(sol)
        if len(self._records) >= self.RECORD_BLOCK:
            self._flush()

    def _flush(self):
        if self._records:
            self.push(solution_columns_from_records(self._records))
            self._records = []

    def close(self, result, errors):
        """Finish the file (a solution with no row leaves none) and record it in ``result`` / ``errors``."""
        self._flush()
        if self.writer is not None:
            if self.n_rows:
                self.writer.close()
                result.solutions[self.name] = _SolutionFile(self.path)
                result.files.append(self.path)
            else:
                self.writer.abort()
        if self.sampler is not None and self.sampler.n_samples:
            errors[self.name] = self.sampler.errors()

    def abort(self):
        if self.writer is not None:
            self.writer.abort()


def _run_pipelines(scenario, streams, euler, fixes, t0_s, progress, sinks):
    """Run one pipeline per IMU, each solution into its sink (``sinks[name]``); returns {imu: stats}."""
    stats = {}
    counter = [0, None if any(s.n_samples is None for s in streams.values()) else
               sum(s.n_samples for s in streams.values())]
    gnss = GnssSettings(gnss_delay_s=scenario.gnss.gnss_delay_s, hcov_m2=scenario.gnss.hcov_m2)
    for k, imu in enumerate(scenario.imus):
        if imu.filter.kind != "ahrs9":
            continue  # strapdown IMUs run in _run_ins_streamed
        stream = streams[imu.name]
        shift = stream.t_first_s - t0_s
        events = [ControlEvent(e.t_s - shift, e.action) for e in scenario.events if e.imu in (None, imu.name)]
        outages = [(o.start_s - shift, o.end_s - shift) for o in scenario.outages]
        settings = ImuSettings(imu.name, euler_convention=euler[imu.name], filter=_filter_settings(scenario, k, imu))
        pipe = Pipeline([settings], gnss, events=events, outages=outages)
        try:
            for name, sol in pipe.run({imu.name: _counting(stream.samples(), progress, counter)}, fixes):
                sinks[name].push_record(sol)
        except PipelineError as exc:
            raise RunError("imu[%d] (%s): %s" % (k, imu.name, exc)) from None
        stats[imu.name] = pipe.stats.as_dict()
    return stats


def _with_outage_schedule(scenario, gnss_t_s, t0_s):
    """The scenario with ``[outage_schedule]`` windows added to its outages (seconds from ``t0_s``).

    The schedule is placed on the GNSS log's first and last epochs
    (:func:`hybridnav.fusion.ins_pipeline.outage_schedule`).  Each window is closed at its end
    (the end is moved 1 ms later): the fix at the end epoch is withheld too, so the checkpoint at
    ``length_s`` into the outage is a dead-reckoned position, not the first fix after it.
    """
    sch = scenario.outage_schedule
    if sch is None or len(gnss_t_s) == 0:
        return scenario
    windows = outage_schedule(float(gnss_t_s[0]), float(gnss_t_s[-1]), sch.first_start_after_first_epoch_s,
                              sch.period_s, sch.length_s, sch.end_margin_s)
    added = [Outage(start_s=a - t0_s, end_s=b + 1e-3 - t0_s) for a, b in windows if a >= t0_s]
    outages = sorted(list(scenario.outages) + added, key=lambda o: o.start_s)
    for k in range(1, len(outages)):
        if outages[k].start_s < outages[k - 1].end_s:
            raise ScenarioError(scenario.path or "<scenario>", [("outage_schedule", "a scheduled outage at %.3f s "
                                "overlaps an [[outage]] window ending at %.3f s" % (outages[k].start_s,
                                                                                    outages[k - 1].end_s))])
    return scenario.model_copy(update={"outages": outages})


def _log_reference(scenario, gnss_cols, stats):
    """The reference of a log run: the GNSS fixes (``"gnss"``, ``"gnss_rtk_fixed"``) or a reference CSV."""
    kind = scenario.evaluation.reference_kind
    if kind in ("gnss", "gnss_rtk_fixed"):
        ok = np.isfinite(gnss_cols["alt_hae_m"])
        if kind == "gnss_rtk_fixed":
            ok &= gnss_cols["fix_quality"] == 4  # GGA 4: RTK fixed (RTKLIB Q = 1)
        names = ("t_s", "lat_deg", "lon_deg", "alt_hae_m", "vel_north_mps", "vel_east_mps", "vel_down_mps")
        reference = {name: gnss_cols[name][ok] for name in names if name in gnss_cols}
        reference["t_s"] = reference["t_s"] - scenario.gnss.gnss_delay_s
        return reference
    if kind == "file":
        path = scenario.resolve_path(scenario.evaluation.reference)
        try:
            table = read_reference_csv(path)
        except FormatError as exc:
            raise RunError("evaluation.reference: %s" % exc) from None
        if table.report.rejected:
            stats["reference_csv"] = {"file": str(path), "summary": table.report.summary(),
                                      "rejected": {r: n for r, n in table.report.counts.items() if n}}
        return dict(table.columns)
    return None


def _evaluation_lever_arm(scenario, imu):
    """IMU position relative to the reference point (body axes) for the evaluation, or None.

    A GNSS reference is at the antenna: the lever arm is then IMU - antenna.  The simulator puts
    every IMU at the reference point (None).
    """
    if scenario.simulated:
        return None
    kind = scenario.evaluation.reference_kind
    antenna = (np.asarray(scenario.gnss.antenna_lever_arm_b_m, dtype=float)
               if kind in ("gnss", "gnss_rtk_fixed") else np.zeros(3))
    return tuple(np.asarray(imu.lever_arm_b_m) - antenna)


class _SolutionFile(Mapping):
    """The columns of a solution CSV in the run folder, read on first use.

    A streamed solution (the ``ins15`` runs) is written chunk by chunk and not kept in memory;
    :attr:`RunResult.solutions` gives it through this mapping.
    """

    def __init__(self, path):
        self.path = Path(path)
        self._columns = None

    def _load(self):
        if self._columns is None:
            self._columns = read_solution_csv(self.path).columns
        return self._columns

    def __getitem__(self, name):
        return self._load()[name]

    def __iter__(self):
        return iter(self._load())

    def __len__(self):
        return len(self._load())


def _run_ins_streamed(scenario, source, gnss_input, last, windows, out_dir, reference, result, errors, progress,
                      smooth):
    """One ``kind = "ins15"`` IMU through :class:`InsRun`, chunk by chunk: each chunk's solution rows go
    to the solution CSV (:class:`CsvWriter`) and to the evaluation (:class:`SolutionSampler`), so the
    working set does not grow with the log.  Fills ``result`` (files, solutions, stats) and ``errors``."""
    k, imu = source.k, source.imu
    name = solution_name(imu.name, "ins15")
    antenna = np.asarray(scenario.gnss.antenna_lever_arm_b_m, dtype=float)
    lever = antenna - np.asarray(imu.lever_arm_b_m, dtype=float)  # IMU -> antenna, body axes
    options = imu.filter.ins15.options(lever, scenario.gnss.gnss_delay_s, smooth=smooth, name=name)
    eval_lever = _evaluation_lever_arm(scenario, imu)
    sink = _SolutionSink(name, scenario, out_dir, reference, eval_lever)
    done = 0
    try:
        # the smoother's history is sized from a bound on the rows; above the limit it goes to
        # memory-mapped files in a temporary folder (InsRun.smoother_bytes_needed)
        run = InsRun(gnss_input.ins_columns(), options, windows, n_samples=source.max_rows if options.smooth else None,
                     smoother_memory_limit_bytes=SMOOTHER_MEMORY_LIMIT_BYTES)
        if last:
            gnss_input.release(ins_columns=True)  # InsRun keeps the fixes it uses
        for log in source.chunks():
            sink.push(run.push(log.t_s, log.gyro_radps, log.acc_mps2, stale=log.stale))
            done += len(log)
            if progress is not None:
                progress(done, None)
        res = run.finish()
    except InsPipelineError as exc:
        sink.abort()
        raise RunError("imu[%d] (%s): %s" % (k, imu.name, exc)) from None
    except BaseException:
        sink.abort()
        raise
    sink.close(result, errors)
    result.stats.setdefault("imu_log", {})[imu.name] = source.stats_entry()
    result.stats.setdefault("ins15", {})[imu.name] = res.stats.as_dict()
    if options.smooth:
        result.stats["ins15"][imu.name]["smoother_bytes_bound"] = run.smoother_bytes_needed
    if res.smoothed is not None:
        sname = solution_name(imu.name, "ins15_smoothed")
        result.solutions[sname] = res.smoothed
        if scenario.output.solutions:
            write_solution_csv(solution_file(out_dir, sname), res.smoothed)
            result.files.append(solution_file(out_dir, sname))
        if reference is not None and len(res.smoothed["t_s"]):
            errors[sname] = errors_from_columns(res.smoothed, reference, lever_arm_b_m=eval_lever)


# ---------------------------------------------------------------------------- results

class RunResult:
    """What :func:`run_scenario` did.

    Attributes
    ----------
    scenario : Scenario
    out_dir : Path
    solutions : dict
        Solution name -> solution CSV columns (dict of numpy arrays).
    metrics : dict or None
        The ``metrics.json`` document (None without a reference or with ``output.metrics`` off).
    windows : list of (start_s, end_s, kind)
        Dead-reckoning windows (POSIX), the outages of ``metrics.json`` (index from 0).
    t0_s, t_end_s : float
        Run start (first IMU sample) and end (last IMU sample), POSIX.
    stats : dict
        Counted rejections: ``imu_csv`` / ``gnss_csv`` (read reports), ``nmea`` (reader counts),
        ``pipeline`` (per IMU: :class:`hybridnav.fusion.pipeline.PipelineStats`), ``gnss_csv_written``.
    elapsed_s : float
        Wall-clock time of the run.
    files : list of Path
        Everything written to the run folder.
    """

    def __init__(self, scenario, out_dir):
        self.scenario = scenario
        self.out_dir = Path(out_dir)
        self.solutions = {}
        self.metrics = None
        self.windows = []
        self.t0_s = None
        self.t_end_s = None
        self.stats = {"imu_csv": {}, "pipeline": {}}
        self.elapsed_s = None
        self.files = []
        self.notes = []

    def rejection_lines(self):
        """Every non-zero rejection count as one readable line each (for the command line)."""
        lines = []
        for name, rep in self.stats.get("imu_csv", {}).items():
            if rep["rejected"]:
                lines.append("imu %s: %s" % (name, rep["summary"]))
        if "gnss_csv" in self.stats and self.stats["gnss_csv"]["rejected"]:
            lines.append("gnss: %s" % self.stats["gnss_csv"]["summary"])
        nmea = self.stats.get("nmea")
        if nmea and nmea["rejected"]:
            detail = ", ".join("%s %d" % kv for kv in sorted(nmea["rejected"].items()))
            lines.append("gnss %s: NMEA lines rejected: %s" % (nmea.get("file", "(simulated)"), detail))
        for imu, pst in self.stats.get("pipeline", {}).items():
            counts = pst["imu"].get(imu, {})
            bad = {k: v for k, v in counts.items() if k.startswith("rejected") and v}
            if bad:
                lines.append("imu %s: samples rejected by the pipeline: %s"
                             % (imu, ", ".join("%s %d" % kv for kv in sorted(bad.items()))))
            for sol, c in pst["solutions"].items():
                bad = {k: v for k, v in c.items()
                       if k in ("rejected_by_filter", "predict_rejected", "invalid", "no_height", "too_late") and v}
                if bad:
                    lines.append("%s: fixes/steps rejected: %s" % (sol, ", ".join("%s %d" % kv for kv in sorted(bad.items()))))
        for imu, rep in self.stats.get("imu_log", {}).items():
            if rep["bad_lines"] or rep["stale_rows"] or rep["time_jumps"]:
                lines.append("imu %s: %d bad lines, %d stale rows (not used as measurements), %d time jumps"
                             % (imu, rep["bad_lines"], rep["stale_rows"], rep["time_jumps"]))
        for imu, st in self.stats.get("ins15", {}).items():
            if st["gate_rejections"] or st["resets"] or st["time_not_increasing"]:
                lines.append("imu %s (ins15): %d GNSS updates rejected by the gate, %d re-acquisition resets, "
                             "%d samples with non-increasing time" % (imu, st["gate_rejections"], st["resets"],
                                                                      st["time_not_increasing"]))
        return lines


def _run_info(result, overrides, scenario_path):
    scenario = result.scenario
    return {
        "format": RUN_INFO_FORMAT, "version": 1,
        "t0_s": result.t0_s, "t_end_s": result.t_end_s,
        "outages": [{"start_s": a, "end_s": b, "kind": kind} for a, b, kind in result.windows],
        "solutions": [n for n in result.solutions if solution_file(result.out_dir, n) in result.files],
        "imu_files": {imu.name: imu_file_name(imu.name) for imu in scenario.imus
                      if result.out_dir / imu_file_name(imu.name) in result.files},
        "settings": {
            "scenario_file": None if scenario_path is None else str(scenario_path),
            "data_dir": str(scenario.base_dir), "overrides": list(overrides), "simulated": scenario.simulated,
            "reference": scenario.evaluation.reference, "gnss_delay_s": scenario.gnss.gnss_delay_s,
        },
        "stats": result.stats,
        "notes": result.notes,
        "elapsed_s": result.elapsed_s,
    }


def run_scenario(scenario, out_dir, progress=None, scenario_text=None, overrides=(), smooth=None):
    """Run a scenario and write its run folder.

    Parameters
    ----------
    scenario : Scenario
        From :func:`load_scenario_for_run` or :func:`hybridnav.scenario.load_scenario`.
    out_dir : str or Path
        The run folder (created; existing files of the same names are replaced).
    progress : callable, optional
        ``progress(done, total)`` with IMU samples processed so far and in all.
    scenario_text : str, optional
        The TOML kept as ``scenario.toml`` (default: the scenario file's text, copied).
    overrides : sequence of str
        The ``--set`` items applied (recorded in run.json).
    smooth : bool, optional
        Force the RTS smoother of the ``ins15`` filters on (``--smooth``) or off; None: as the
        scenario says.

    Returns
    -------
    RunResult

    Raises
    ------
    RunError, ScenarioError
    """
    started = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result = RunResult(scenario, out_dir)
    stats = result.stats
    euler = {imu.name: imu.euler_convention for imu in scenario.imus}
    reference = None
    raw_logs = {}
    if scenario.simulated:
        sim = _sim_inputs(scenario)
        result.t0_s = float(sim.truth.t0_s)
        result.t_end_s = float(sim.truth.t0_s + sim.truth.t_s[-1])
        scenario.validate_against_duration(float(sim.truth.t_s[-1]))
        streams = {}
        for imu in scenario.imus:
            cols = sim.imu[imu.name]
            euler[imu.name] = cols["euler_convention"]  # the simulated device's own convention
            streams[imu.name] = _ImuSamples(imu_samples(cols))
            write_imu_csv(out_dir / imu_file_name(imu.name), _imu_columns_for_csv(cols))
            result.files.append(out_dir / imu_file_name(imu.name))
            if imu.euler_convention != cols["euler_convention"] and "euler_convention" in imu.model_fields_set:
                result.notes.append("imu %s: the %s preset reports in %s; euler_convention = %r ignored"
                                    % (imu.name, imu.preset, cols["euler_convention"], imu.euler_convention))
        if any(any(v != 0.0 for v in imu.lever_arm_b_m) for imu in scenario.imus):
            result.notes.append("the simulator puts every IMU at the reference point: lever_arm_b_m not used")
        if scenario.gnss.source == "sim" and scenario.gnss.latency_s != scenario.gnss.gnss_delay_s:
            result.notes.append("gnss.latency_s = %g s but gnss.gnss_delay_s = %g s: the filters apply each "
                                "simulated fix %g s away from its measurement time"
                                % (scenario.gnss.latency_s, scenario.gnss.gnss_delay_s,
                                   abs(scenario.gnss.latency_s - scenario.gnss.gnss_delay_s)))
        fixes, nmea_stats = decode_bytes(sim.nmea.encode("ascii"))
        stats["nmea"] = dict(nmea_stats.as_dict(), file=None)
        if scenario.evaluation.reference_kind == "sim":
            reference = _reference_from_sim(sim, scenario)
    else:
        streams = {imu.name: _CsvImuStream(scenario, k, imu, stats, CSV_CHUNK_ROWS)
                   for k, imu in enumerate(scenario.imus) if imu.filter.kind == "ahrs9"}
        gnss_input = _read_gnss_log(scenario, stats)
        fixes = gnss_input.fixes() if streams else None
        raw_logs = {imu.name: _RawImuStream(scenario, k, imu, gnss_input.ins_columns(), STREAM_CHUNK_ROWS)
                    for k, imu in enumerate(scenario.imus) if imu.filter.kind == "ins15"}
        gnss_input.release()
        times = [t for stream in streams.values() for t in (stream.t_first_s, stream.t_last_s)]
        times += [t for log in raw_logs.values() for t in (log.t_first_s, log.t_last_s)]
        result.t0_s = float(min(times))
        result.t_end_s = float(max(times))
        scenario = _with_outage_schedule(scenario, gnss_input.t_s, result.t0_s)
        result.scenario = scenario
        scenario.validate_against_duration(result.t_end_s - result.t0_s)
    if scenario.simulated:
        gnss_cols, skipped = gnss_columns_from_fixes(fixes)
        n_fixes = len(fixes)
    else:
        gnss_cols, skipped, n_fixes = gnss_input.columns, gnss_input.skipped, gnss_input.n_fixes
    stats["gnss_csv_written"] = {"fixes": n_fixes - skipped, "skipped_no_time_or_position": skipped}
    write_gnss_csv(out_dir / GNSS_FILE, gnss_cols)
    result.files.append(out_dir / GNSS_FILE)
    if reference is None:
        reference = _log_reference(scenario, gnss_cols, stats)
    if reference is not None and len(reference["t_s"]):
        write_reference_csv(out_dir / REFERENCE_FILE, reference)
        result.files.append(out_dir / REFERENCE_FILE)
    else:
        reference = None
    if not scenario.simulated:
        gnss_input.columns = gnss_cols = None  # written; the reference holds its own copy

    errors = {}
    sinks = {name: _SolutionSink(name, scenario, out_dir, reference, _evaluation_lever_arm(scenario, imu))
             for imu in scenario.imus if imu.filter.kind == "ahrs9" for name in imu.solution_names()}
    try:
        stats["pipeline"] = _run_pipelines(scenario, streams, euler, fixes, result.t0_s, progress, sinks)
    except BaseException:
        for sink in sinks.values():
            sink.abort()
        raise
    for name, sink in sinks.items():
        sink.close(result, errors)
        if not sink.n_rows:
            result.notes.append("%s: no solution (the filter was never initialised: no usable fix after "
                                "the convergence wait)" % name)

    if raw_logs:
        windows = [(result.t0_s + o.start_s, result.t0_s + o.end_s) for o in scenario.outages]
        for i, log in enumerate(raw_logs.values()):
            _run_ins_streamed(scenario, log, gnss_input, i == len(raw_logs) - 1, windows, out_dir, reference,
                              result, errors, progress, smooth)
    if not scenario.simulated:
        # the last sample's time, now that the logs were read (the file tails' before)
        result.t_end_s = float(max(log.t_last_s for log in list(streams.values()) + list(raw_logs.values())))

    result.windows = dead_reckoning_windows(scenario, result.t0_s, result.t_end_s)
    if errors:
        result.metrics = metrics_dict(errors, [(a, b) for a, b, _ in result.windows],
                                      scenario.evaluation.checkpoints_s, scenario.checkpoint_tolerance_s,
                                      reference=scenario.evaluation.reference)
        if scenario.output.metrics:
            write_metrics(out_dir / METRICS_FILE, result.metrics)
            result.files.append(out_dir / METRICS_FILE)

    copy = out_dir / SCENARIO_FILE
    if scenario_text is not None:
        write_atomic_text(copy, scenario_text)
    elif scenario.path is not None and Path(scenario.path).resolve() != copy.resolve():
        shutil.copyfile(scenario.path, copy)
    result.files.append(copy)
    result.elapsed_s = time.perf_counter() - started
    write_json(out_dir / RUN_INFO_FILE, _run_info(result, overrides, scenario.path))
    result.files.append(out_dir / RUN_INFO_FILE)
    return result


def simulate_scenario(scenario, out_dir):
    """Write a simulated scenario's logs: ``imu_<name>.csv``, ``gnss.nmea``, ``reference.csv``.

    The reference is the truth at the fastest IMU's rate, as :func:`run_scenario` uses it.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ScenarioError
        The scenario has no ``[trajectory]`` (nothing to simulate) or a route that cannot be built.
    """
    if not scenario.simulated:
        raise ScenarioError(scenario.path or "<scenario>", [("trajectory", "nothing to simulate: the scenario "
                                                             "has no [trajectory] table (its sources are log files)")])
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sim = _sim_inputs(scenario)
    scenario.validate_against_duration(float(sim.truth.t_s[-1]))
    files = []
    for imu in scenario.imus:
        path = out_dir / imu_file_name(imu.name)
        write_imu_csv(path, _imu_columns_for_csv(sim.imu[imu.name]))
        files.append(path)
    write_atomic_text(out_dir / NMEA_FILE, sim.nmea)
    files.append(out_dir / NMEA_FILE)
    write_reference_csv(out_dir / REFERENCE_FILE, _reference_from_sim(sim, scenario))
    files.append(out_dir / REFERENCE_FILE)
    return files


# ---------------------------------------------------------------------------- drift table

def drift_table(result):
    """The drift table as plain strings: ``(header, rows)``.

    One row per solution and dead-reckoning window: the solution, the window (index, start and
    length in seconds from the run start), then at each checkpoint ``along / cross / horizontal``
    error [m] (``-`` when skipped: see ``metrics.json`` ``skipped_checkpoints``), then the
    solution's horizontal RMS and max over the whole run.  Without windows, one row per
    solution with the RMS and max only.
    """
    scenario = result.scenario
    checkpoints = list(scenario.evaluation.checkpoints_s)
    header = ["solution", "dead reckoning"] + ["+%g s along/cross/horiz [m]" % c for c in checkpoints]
    header += ["RMS [m]", "max [m]"]
    rows = []
    if result.metrics is None:
        return header, rows
    found = {(c["imu"], c["outage_index"], c["t_into_outage_s"]): c for c in result.metrics["checkpoints"]}
    for name, summ in result.metrics["summary"].items():
        rms = "-" if summ["horizontal_rms_m"] is None else "%.2f" % summ["horizontal_rms_m"]
        peak = "-" if summ["horizontal_max_m"] is None else "%.2f" % summ["horizontal_max_m"]
        windows = result.windows or [None]
        for k, window in enumerate(windows):
            if window is None:
                rows.append([name, "none"] + ["-"] * len(checkpoints) + [rms, peak])
                continue
            start, end, _kind = window
            label = "#%d at %.1f s for %.1f s" % (k, start - result.t0_s, end - start)
            cells = []
            for c in checkpoints:
                rec = found.get((name, k, float(c)))
                cells.append("-" if rec is None else "%+.2f / %+.2f / %.2f"
                             % (rec["along_track_m"], rec["cross_track_m"], rec["horizontal_m"]))
            rows.append([name, label] + cells + [rms, peak])
    return header, rows
