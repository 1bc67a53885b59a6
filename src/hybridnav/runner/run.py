"""A scenario end to end: sources -> the one pipeline -> sinks (the run folder) -> evaluation.

:func:`run_scenario` is what ``hybridnav run`` (and the demo) does; :func:`simulate_scenario`
what ``hybridnav sim`` does.  Conventions in :mod:`hybridnav`; file formats in docs/formats.md.

Sources (:mod:`hybridnav.runner.sources`)
    A scenario with a ``[trajectory]`` is simulated in-process (:func:`hybridnav.sim.simulate`);
    the simulated receiver's NMEA text is decoded by our own reader, so a simulated run takes the
    data path a real receiver's log takes.  Without one the scenario names log files (generic IMU
    CSVs in the user's units, raw IMU CSVs with a TIMETAG, ROS bags; NMEA logs, GNSS CSVs, RTKLIB
    ``.pos``, ROS bags).
Pipeline (:mod:`hybridnav.fusion.pipeline`)
    One pipeline for every IMU and filter of the scenario (:func:`hybridnav.scenario.pipeline_config`,
    the one translator): every fix of the log first, then each IMU's samples block by block.  Scenario
    times (outages, events) are seconds from the run start, the first sample of any IMU.
Sinks (:mod:`hybridnav.runner.sinks`)
    Every solution streams into the run folder (the solution CSV chunk by chunk, the evaluation
    sampling it at the reference epochs), so the working set does not grow with the log.
    GNSS-rate data (the fixes, the reference, the errors at its epochs) is held whole.
Dead-reckoning windows
    The ``[[outage]]`` windows (and those of ``[outage_schedule]``, placed on the GNSS log's own
    epochs) plus the spans from an all-IMU ``updates_off`` event to the next all-IMU ``updates_on``
    (or the end of the run), in time order (the same rule as :mod:`hybridnav.report.run_data`).
Reference
    ``evaluation.reference = "sim"``: the simulator's truth, sampled at the fastest IMU's rate;
    ``"gnss"``: the decoded fixes at their measurement time (``t_s - gnss_delay_s``);
    ``"gnss_rtk_fixed"``: only the RTK-fixed ones; else a reference CSV.  The simulator puts every
    IMU and the antenna at the vehicle reference point, so IMU lever arms are applied by the
    evaluation only for logs.
Run folder (docs/formats.md, "Run folder" and "run.json")
    ``scenario.toml`` (the file as given; with ``--set`` overrides the effective document),
    ``gnss.csv``, ``reference.csv``, ``solution_<imu>-<model>.csv``, ``metrics.json``,
    ``imu_<name>.csv`` for simulated IMUs, and ``run.json``: run start, windows, solution names,
    and every counted rejection.

Errors: :class:`hybridnav.runner.sources.RunError` (a ``ValueError``) for inputs that cannot be
used, naming the file (and line); :class:`hybridnav.scenario.ScenarioError` for scenario problems
found only at run time (an outage outside the run, a bad ``--set``).
"""

import math
import shutil
import time
from pathlib import Path

import numpy as np

from hybridnav.evaluation import BEFORE_UPDATE_LEGEND, BEFORE_UPDATE_MARK, metrics_dict, numbered_window_label
from hybridnav.core._jit import enabled as jit_enabled, mark_warm
from hybridnav.core.stream import FX_SIZE, FX_T, FX_USE, IM_T, USE_INIT
from hybridnav.fusion.pipeline import Pipeline, PipelineError
from hybridnav.io.csv_formats import (
    IMU_CSV,
    FormatError,
    read_reference_csv,
    write_atomic_text,
    write_gnss_csv,
    write_imu_csv,
    write_reference_csv,
)
from hybridnav.io.json_formats import write_json, write_metrics
from hybridnav.io.run_folder import (
    GNSS_FILE,
    RunFolderTransaction,
    file_digest,
    METRICS_FILE,
    NMEA_FILE,
    REFERENCE_FILE,
    reference_file,
    RUN_INFO_FILE,
    RUN_INFO_FORMAT,
    SCENARIO_FILE,
    imu_file_name,
    solution_file,
)
from hybridnav.runner.pacing import Pacer
from hybridnav.runner.prefetch import Prefetched, usable_cpus
from hybridnav.runner.sinks import RunFolderSink, SolutionFile
from hybridnav.runner.sources import RunError, imu_source, read_gnss
from hybridnav.scenario import Outage, ScenarioError, pipeline_config, simulated_inputs
from hybridnav.sim.trajectory import reference_arrays, sample

#: Above this bound on the RTS smoother's history, a run keeps it in memory-mapped files.
SMOOTHER_MEMORY_LIMIT_BYTES = 512 * 2 ** 20


def outage_schedule(first_epoch_s, last_epoch_s, first_start_after_first_epoch_s, period_s, length_s, end_margin_s):
    """Outage windows ``[(start, end), ...]`` (POSIX): the first ``first_start_after`` s after the first
    GNSS epoch, one every ``period_s``, each ``length_s`` long, none ending later than
    ``end_margin_s`` before the last epoch (the GNSS_IMU upstream schedule with 40, 45, 15, 30)."""
    for name, v in (("period_s", period_s), ("length_s", length_s)):
        if not v > 0:
            raise ValueError("outage schedule: %s must be > 0, got %r" % (name, v))
    out = []
    start = first_epoch_s + first_start_after_first_epoch_s
    while start + length_s <= last_epoch_s - end_margin_s + 1e-9:
        out.append((float(start), float(start + length_s)))
        start += period_s
    return out


def _reference_from_sim(sim, scenario):
    """The truth at the fastest IMU's rate (a divisor of the truth rate, checked by the schema)."""
    rate = max(imu.nominal_rate_hz for imu in scenario.imus)
    return reference_arrays(sample(sim.truth, rate))


def _imu_columns_for_csv(cols):
    names = IMU_CSV.required + tuple(c for c in IMU_CSV.optional if c in cols) + ("counter",)
    return {name: cols[name] for name in names}


def usable_fix_times(columns):
    """Times [s] of the usable fixes of a GNSS CSV's columns: a finite position, fix quality > 0."""
    t = np.asarray(columns["t_s"], dtype=float)
    ok = np.isfinite(t) & np.isfinite(columns["lat_deg"]) & np.isfinite(columns["lon_deg"])
    quality = columns.get("fix_quality")
    if quality is not None:
        quality = np.asarray(quality, dtype=float)
        ok &= ~(quality <= 0)  # a missing quality (NaN) counts as usable: the position is there
    return np.sort(t[ok])


def gnss_gap_windows(fix_t_s, t_end_s, min_gap_s):
    """The spans ``(start_s, end_s)`` of a GNSS log without a usable fix longer than ``min_gap_s``:
    from a fix to the next one, and from the last fix to the run end ``t_end_s``.  The span before
    the first fix is not one (no filter has started).  ``min_gap_s`` 0: none."""
    t = np.asarray(fix_t_s, dtype=float)
    if min_gap_s <= 0 or len(t) == 0:
        return []
    ends = np.append(t[1:], max(t_end_s, t[-1]))
    gaps = np.flatnonzero(ends - t > min_gap_s)
    return [(float(t[k]), float(ends[k])) for k in gaps]


def dead_reckoning_windows(scenario, t0_s, t_end_s, fix_t_s=()):
    """GNSS-denied windows ``(start_s, end_s, kind)`` in POSIX seconds, in time order.

    The ``[[outage]]`` windows (``"outage"``), each span from an all-IMU ``updates_off`` event to
    the next all-IMU ``updates_on`` or the end of the run (``"updates off"``), and each span of the
    GNSS log without a usable fix (at measurement times ``fix_t_s``) longer than
    ``evaluation.gnss_gap_s`` that overlaps none of those (``"gnss gap"``: a tunnel, a receiver that
    lost its fix).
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
    for a, b in gnss_gap_windows(fix_t_s, t_end_s, scenario.evaluation.gnss_gap_s):
        if not any(a < end and start < b for start, end, _ in out):
            out.append((a, b, "gnss gap"))
    return sorted(out)


def _with_outage_schedule(scenario, gnss_t_s, t0_s):
    """The scenario with ``[outage_schedule]`` windows added to its outages (seconds from ``t0_s``).

    The schedule is placed on the GNSS log's first and last epochs (:func:`outage_schedule`).  Each
    window is closed at its end (the end is moved 1 ms later): the fix at the end epoch is withheld
    too, so the checkpoint at ``length_s`` into the outage is a dead-reckoned position, not the
    first fix after it.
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


class RunResult:
    """What :func:`run_scenario` did.

    Attributes
    ----------
    scenario : Scenario
    out_dir : Path
    solutions : dict
        Solution name -> solution CSV columns (read from the run folder on first use).
    metrics : dict or None
        The ``metrics.json`` document (None without a reference or with ``output.metrics`` off).
    windows : list of (start_s, end_s, kind)
        Dead-reckoning windows (POSIX), the outages of ``metrics.json`` (index from 0).
    t0_s, t_end_s : float
        Run start (first IMU sample) and end (last IMU sample), POSIX.
    stats : dict
        Counted rejections: the sources' read reports (``imu_csv``, ``imu_log``, ``gnss_csv``,
        ``nmea``, ``rtklib_pos`` ...), ``pipeline`` (per IMU), ``ins15`` (per strapdown IMU),
        ``gnss_csv_written``.
    elapsed_s : float
        Wall-clock time of the run.
    files : list of Path
        Everything written to the run folder.
    warnings : list of str
        Data-quality findings above their thresholds and filters never initialised, one sentence
        each (run.json ``warnings``; ``hybridnav run`` exits 3 when there is one).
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
        self.warnings = []

    def data_quality_lines(self):
        """Every data-quality rule that met a sample, one line each (``stats.data_quality``, for the command line)."""
        lines = []
        what = {"first_lines": "lines", "first_samples": "samples"}
        for imu, dq in self.stats.get("data_quality", {}).items():
            for rule, entry in dq["rules"].items():
                if entry["count"]:
                    key = "first_lines" if "first_lines" in entry else "first_samples"
                    lines.append("imu %s: %s: %d sample(s), action %s (first %s %s)"
                                 % (imu, rule, entry["count"], entry["action"], what[key],
                                    ", ".join(str(i) for i in entry[key])))
            if dq.get("splits"):
                splits = [g for g in dq["gaps"] if g["action"] == "split"]
                lines.append("imu %s: log split at %d gap(s): %s" % (imu, dq["splits"], "; ".join(
                    "segment %d from %+.3f s (%s %d)" % (k, g["end_s"] - self.t0_s, "line" if "line" in g else "sample",
                                                         g.get("line", g.get("sample"))) for k, g in enumerate(splits, 1))))
        return lines

    def moved_to(self, target):
        """The run folder moved from ``out_dir`` to ``target``: every path follows."""
        target = Path(target)
        old = self.out_dir
        self.files = [target / Path(p).relative_to(old) for p in self.files]
        self.solutions = {name: SolutionFile(target / Path(sol.path).relative_to(old))
                          for name, sol in self.solutions.items()}
        self.out_dir = target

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
            lines.append("gnss %s: NMEA lines rejected: %s" % (nmea.get("file") or "(simulated)", detail))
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
                    lines.append("%s: fixes/steps rejected: %s"
                                 % (sol, ", ".join("%s %d" % kv for kv in sorted(bad.items()))))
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


def _run_info(result, overrides, scenario_path, euler, ahrs_computed, inputs):
    scenario = result.scenario
    return {
        "format": RUN_INFO_FORMAT, "version": 2,
        "t0_s": result.t0_s, "t_end_s": result.t_end_s,
        "outages": [{"start_s": a, "end_s": b, "kind": kind} for a, b, kind in result.windows],
        "solutions": [n for n in result.solutions if solution_file(result.out_dir, n) in result.files],
        "imu_files": {imu.name: imu_file_name(imu.name, scenario.output.compress) for imu in scenario.imus
                      if result.out_dir / imu_file_name(imu.name, scenario.output.compress) in result.files},
        "settings": {
            "scenario_file": None if scenario_path is None else str(scenario_path),
            "data_dir": str(scenario.base_dir), "overrides": list(overrides), "simulated": scenario.simulated,
            "reference": scenario.evaluation.reference, "gnss_delay_s": scenario.gnss.gnss_delay_s,
            "euler_conventions": euler, "ahrs_computed": ahrs_computed,
        },
        "inputs": inputs,
        "files": {Path(p).relative_to(result.out_dir).as_posix(): file_digest(p) for p in result.files},
        "stats": result.stats,
        "warnings": result.warnings,
        "notes": result.notes,
        "elapsed_s": result.elapsed_s,
    }


def smoother_epochs_bound(imu, source, n_fixes):
    """A bound on the smoother epochs of an IMU's strapdown filter: one at the start, at most one per
    event sample (a fix due, a constraint-grid or AHRS-grid sample: updates at one time share an
    epoch, and the interval epochs open only at event samples), so the fixes plus the grids' ticks
    over the IMU's span; plus one per reset that follows an update at its time (it opens an epoch
    of its own: a re-acquisition, after ``reacquire_after`` rejected fixes of its kind, or the
    heading's initialisation), and a margin of 3."""
    st = imu.filter.ins15
    span = max(source.t_last_s - source.t_first_s, 0.0) + 1.0
    n = n_fixes + int(span / st.constraint_interval_s) + 2 + 1 + 3
    if st.reacquire_after > 0:
        n += 2 * n_fixes // st.reacquire_after
    if st.ahrs_aiding != "off":
        n += int(span / st.ahrs_interval_s) + 2
    return n


def smoother_bytes(epochs, n_state):
    """Bytes of ``epochs`` smoother epochs: time, nominal state, three n x n matrices and n floats each."""
    from hybridnav.core.ins15 import NOM_SIZE

    return epochs * 8 * (1 + NOM_SIZE + 3 * n_state * n_state + n_state)


def _smoother_storage(scenario, sources, n_fixes, stats, tmpdirs, out_dir):
    """Per IMU with a smoothed strapdown filter: ``(capacity, path)`` sized from the bound; memory-mapped
    files in a temporary folder inside the (temporary) run folder ``out_dir`` above
    :data:`SMOOTHER_MEMORY_LIMIT_BYTES` (a killed run's go with its folder)."""
    import tempfile

    from hybridnav.core.ins15 import state_count

    out = {}
    for imu, source in zip(scenario.imus, sources):
        if "ins15" not in imu.filter.models or not imu.filter.ins15.smooth:
            continue
        epochs = smoother_epochs_bound(imu, source, n_fixes)
        st = imu.filter.ins15
        n = state_count(st.scale_factors, st.nhc_correlation_s is not None,
                        st.mount_misalignment_sigma_deg is not None, st.time_offset_sigma_s is not None,
                        st.odometer_scale_sigma is not None, st.gyro_coupling_sigma_rad is not None)
        need = smoother_bytes(epochs, n)
        path = None
        if need > SMOOTHER_MEMORY_LIMIT_BYTES:
            tmp = tempfile.TemporaryDirectory(prefix=".smoother-", dir=out_dir)
            tmpdirs.append(tmp)
            path = str(Path(tmp.name) / imu.name)
        out[imu.name] = (max(epochs, 8), path)
        stats[imu.name] = need
    return out


def _never_initialised(runner, source, t0_s, gnss_t_s):
    """Why the filter of ``runner`` never started: which filter, what it waited for, when the fixes and the IMU were."""
    table = runner.fix.reshape(-1, FX_SIZE)[:runner.nfix]
    usable = table[(table[:, FX_USE].astype(int) & USE_INIT) != 0, FX_T]
    wait_s = getattr(runner.config, "convergence_s", 0.0)
    waited = ("after the %g s convergence wait (imu.filter.convergence_s)" % wait_s if wait_s
              else "at or after its first sample")
    span = "the IMU samples run from %+.3f to %+.3f s" % (source.t_first_s - t0_s, source.t_last_s - t0_s)
    if not len(gnss_t_s):
        return "%s: never initialised: the GNSS log has no fix with a time" % runner.name
    if not len(usable):
        rejected = ", ".join("%s %d" % kv for kv in sorted(runner.counts.items()) if kv[1]) or "none counted"
        return ("%s: never initialised: no usable GNSS fix among the %d in the log (not used: %s); the fixes run from "
                "%+.3f to %+.3f s, %s (times from the run start)" % (runner.name, len(gnss_t_s), rejected,
                                                                      gnss_t_s[0] - t0_s, gnss_t_s[-1] - t0_s, span))
    return ("%s: never initialised: no usable GNSS fix %s: the usable fixes run from %+.3f to %+.3f s, %s "
            "(times from the run start)" % (runner.name, waited, usable[0] - t0_s, usable[-1] - t0_s, span))


def _named_blocks(source):
    """``(imu name, rows, segment)`` for each block of an IMU source (the segment of its log: 0, then + 1
    at each split, :meth:`hybridnav.runner.sources.ImuSource.segments`)."""
    for rows, segment in source.segments():
        yield source.name, rows, segment


def _counting(blocks, progress, counter):
    """Yield ``(name, rows, segment)`` blocks, reporting ``progress(done, total)`` after each."""
    for name, rows, segment in blocks:
        yield name, rows, segment
        counter[0] += len(rows)
        if progress is not None:
            progress(counter[0], counter[1])


def run_inputs(scenario):
    """``(label, absolute Path)`` of every file a run of ``scenario`` reads: the scenario file and the
    inputs it names (:meth:`hybridnav.scenario.Scenario.input_files`)."""
    out = [] if scenario.path is None else [("the scenario file", Path(scenario.path).resolve())]
    return out + [(key, scenario.resolve_path(raw)) for key, raw in scenario.input_files()]


def run_scenario(scenario, out_dir, progress=None, scenario_text=None, overrides=(), smooth=None, overwrite=False,
                 finish=None, sinks=(), realtime_speed=None, controls=None, fixes_on_arrival=False,
                 source_thread=True):
    """Run a scenario and write its run folder, whole or not at all.

    The run writes into a temporary folder beside ``out_dir`` and moves it into place when
    complete (:class:`hybridnav.io.run_folder.RunFolderTransaction`): an interrupted run leaves the
    previous run folder as it was, and the next run into the same target removes what it left.

    Parameters
    ----------
    scenario : Scenario
        From :func:`hybridnav.runner.load_scenario_for_run` or :func:`hybridnav.scenario.load_scenario`.
    out_dir : str or Path
        The run folder: new, empty, or (``overwrite``) replaced whole.  Never a folder holding an
        input of the run.
    progress : callable, optional
        ``progress(done, total)`` with IMU samples processed so far and in all: called with 0
        before the first block, then after each; ``total`` is the sources' ``max_rows`` (a bound:
        rejected lines are counted in it), None when a source cannot tell.
    scenario_text : str, optional
        The TOML kept as ``scenario.toml`` (default: the scenario file's text, copied).
    overrides : sequence of str
        The ``--set`` items applied (recorded in run.json).
    smooth : bool, optional
        Force the RTS smoother of the ``ins15`` filters on (``--smooth``) or off; None: as the scenario says.
    overwrite : bool
        Replace an existing non-empty ``out_dir`` (refused otherwise).
    finish : callable, optional
        ``finish(result)`` before the folder is moved into place, with ``result.out_dir`` the
        temporary folder: what it writes there (the report, exports) is part of the run folder.
    sinks : sequence
        More sinks of the pipeline beside the run folder (``write(solution_name, rows)``; a live
        output such as :class:`hybridnav.live.nmea_out.NmeaOut`).  One with an ``add_fixes(fixes)``
        method is given every GNSS fix of the run before the first IMU block.  The caller closes them.
    realtime_speed : float, optional
        Pace the IMU blocks against the wall clock, ``realtime_speed`` data seconds per second
        (:class:`hybridnav.runner.pacing.Pacer`, one wall clock for the run); None: as fast as it goes.
    controls : hybridnav.fusion.pipeline.Controls, optional
        The pipeline's switches and parameters, shared with whoever changes them during the run (a
        dashboard); a fresh one by default.
    fixes_on_arrival : bool
        Give the pipeline each GNSS fix when the data time reaches its stamp, as a live receiver
        would (``Pipeline.push_fix``, late ones by rewinding), instead of every fix before the first
        IMU block: a switch changed during the run then acts on the fixes after it.  The IMU rows
        keep their rewind history.  A sink with ``fix_arrived(fix)`` is told of each fix, one with
        ``imu_arrived(imu_name, rows)`` of each IMU block before the pipeline gets it, one with
        ``started(pipeline)`` of the pipeline before the first block.
    source_thread : bool
        Make each IMU source's next block in a worker thread while the filters run the current one
        (:class:`hybridnav.runner.prefetch.Prefetched`; the same run folder either way): True, the
        default, for a run that has the machine to itself; False where runs already go side by side
        on every core (a sweep's workers), where a second thread per run only competes. Not used for
        a paced or an interpreted run, nor by a process allowed one CPU (one thread).

    Returns
    -------
    RunResult
        ``out_dir`` and ``files`` name the run folder in place.

    Raises
    ------
    RunError, ScenarioError
    RunFolderError
        ``out_dir`` is not empty (without ``overwrite``), holds an input, or another run is writing it.
    """
    if scenario.devices:
        raise ScenarioError(scenario.path or "<scenario>", [("imu", "a device scenario (source = 'serial' | 'tcp'): "
                                                             "its devices are read live: use `hybridnav live`")])
    with RunFolderTransaction(out_dir, overwrite=overwrite, inputs=run_inputs(scenario)) as tx:
        result = _run_into(scenario, tx.path, progress, scenario_text, overrides, smooth, sinks, realtime_speed,
                           controls, fixes_on_arrival, source_thread)
        tx.mark_complete()
        if finish is not None:
            finish(result)
        tx.commit()
    result.moved_to(tx.target)
    return result


class _FixArrivals:
    """The fixes of a log given to the pipeline one by one as the data time reaches their stamps."""

    def __init__(self, fixes, pipe, sinks):
        self.fixes = sorted((f for f in fixes if f.t_s is not None and math.isfinite(f.t_s)), key=lambda f: f.t_s)
        self.pipe = pipe
        self.sinks = sinks
        self.next = 0
        for fix in fixes:
            if fix.t_s is None or not math.isfinite(fix.t_s):
                pipe.push_fix(fix)  # counted no_time

    def until(self, t_s):
        """Push every fix stamped at or before data time ``t_s``."""
        while self.next < len(self.fixes) and self.fixes[self.next].t_s <= t_s:
            fix = self.fixes[self.next]
            self.next += 1
            self.pipe.push_fix(fix)
            for sink in self.sinks:
                sink.fix_arrived(fix)


def _run_into(scenario, out_dir, progress, scenario_text, overrides, smooth, sinks=(), realtime_speed=None,
              controls=None, fixes_on_arrival=False, source_thread=True):
    """:func:`run_scenario` into the (temporary, empty) folder ``out_dir``."""
    started = time.perf_counter()
    out_dir = Path(out_dir)
    if smooth is not None:
        imus = [imu.model_copy(update={"filter": imu.filter.model_copy(update={
            "ins15": imu.filter.ins15.model_copy(update={"smooth": bool(smooth)})})}) for imu in scenario.imus]
        scenario = scenario.model_copy(update={"imus": imus})
    result = RunResult(scenario, out_dir)
    stats = result.stats
    sim = None
    if scenario.simulated:
        sim = simulated_inputs(scenario)
        scenario.validate_against_duration(float(sim.truth.t_s[-1]))
    gnss = read_gnss(scenario, sim)
    for key, entry in gnss.stats:
        stats[key] = entry
    sources = [imu_source(scenario, k, imu, gnss.fixes, sim) for k, imu in enumerate(scenario.imus)]
    result.t0_s = float(min(s.t_first_s for s in sources))
    result.t_end_s = float(max(s.t_last_s for s in sources))
    if len(gnss.t_s):
        for k, source in enumerate(sources):
            if source.t_last_s < gnss.t_s[0] or source.t_first_s > gnss.t_s[-1]:
                raise RunError("imu[%d].file: its samples (%.6f to %.6f s) and the GNSS fixes (%.6f to %.6f s) do "
                               "not overlap in time: is the IMU time in another unit (imu.units time = s|ms|us) or "
                               "on another clock (imu.time_offset_s)?" % (k, source.t_first_s, source.t_last_s,
                                                                         gnss.t_s[0], gnss.t_s[-1]))
    scenario = _with_outage_schedule(scenario, gnss.t_s, result.t0_s)
    result.scenario = scenario
    scenario.validate_against_duration(result.t_end_s - result.t0_s)
    for source in sources:
        result.notes += source.notes()
    if sim is not None:
        for imu in scenario.imus:
            cols = sim.imu[imu.name]
            path = out_dir / imu_file_name(imu.name, scenario.output.compress)
            write_imu_csv(path, _imu_columns_for_csv(cols))
            result.files.append(path)
            if imu.euler_convention != cols["euler_convention"] and "euler_convention" in imu.model_fields_set:
                result.notes.append("imu %s: the %s preset reports in %s; euler_convention = %r ignored"
                                    % (imu.name, imu.preset, cols["euler_convention"], imu.euler_convention))
        if any(any(v != 0.0 for v in imu.lever_arm_b_m) for imu in scenario.imus):
            result.notes.append("the simulator puts every IMU at the reference point: lever_arm_b_m not used")
        if scenario.gnss.latency_s != scenario.gnss.gnss_delay_s:
            result.notes.append("gnss.latency_s = %g s but gnss.gnss_delay_s = %g s: the filters apply each "
                                "simulated fix %g s away from its measurement time"
                                % (scenario.gnss.latency_s, scenario.gnss.gnss_delay_s,
                                   abs(scenario.gnss.latency_s - scenario.gnss.gnss_delay_s)))
    stats["gnss_csv_written"] = {"fixes": len(gnss.fixes) - gnss.skipped, "skipped_no_time_or_position": gnss.skipped}
    write_gnss_csv(out_dir / GNSS_FILE, gnss.columns)
    result.files.append(out_dir / GNSS_FILE)
    reference = _reference_from_sim(sim, scenario) if scenario.evaluation.reference_kind == "sim" else None
    if reference is None:
        reference = _log_reference(scenario, gnss.columns, stats)
    if reference is not None and len(reference["t_s"]):
        write_reference_csv(reference_file(out_dir, scenario.output.compress), reference)
        result.files.append(reference_file(out_dir, scenario.output.compress))
    else:
        reference = None
    usable_fix_t_s = usable_fix_times(gnss.columns) - scenario.gnss.gnss_delay_s
    gnss.columns = None  # written; the reference holds its own copy

    facts = {s.name: {"rate_hz": s.rate_hz, "euler_convention": s.euler_convention} for s in sources}
    config = pipeline_config(scenario, result.t0_s, facts)
    levers = {imu.name: _evaluation_lever_arm(scenario, imu) for imu in scenario.imus}
    split = [imu.name for imu in scenario.imus if imu.data_quality.gap_action == "split"]
    folder = RunFolderSink(out_dir, scenario.output.solutions, reference, levers, scenario.output.compress, split)
    tmpdirs = []
    bounds = {}
    storage = _smoother_storage(scenario, sources, len(gnss.fixes), bounds, tmpdirs, out_dir)
    pipe = Pipeline(config, [folder, *sinks], controls=controls, smoother_storage=storage)
    total = None if any(s.max_rows is None for s in sources) else sum(s.max_rows for s in sources)
    counter = [0, total]
    pacer = None if realtime_speed is None else Pacer(result.t0_s, realtime_speed)
    prefetching = []
    if progress is not None:
        progress(0, total)  # the total before the first block
    try:
        for sink in sinks:
            if hasattr(sink, "add_fixes"):
                sink.add_fixes(gnss.fixes)
            if hasattr(sink, "started"):
                sink.started(pipe)
        arriving = None
        if fixes_on_arrival:
            arriving = _FixArrivals(gnss.fixes, pipe, [s for s in sinks if hasattr(s, "fix_arrived")])
        else:
            pipe.add_fixes(gnss.fixes)
        gnss.fixes = None  # in the filters' fix tables now (a .pos log's columns go with its records)
        if pacer is not None:  # the IMUs side by side on the wall clock, as live devices
            every = [pacer.interleaved([_named_blocks(source) for source in sources])]
        elif source_thread and jit_enabled() and usable_cpus() >= 2:  # the next block made while the filters run
            every = prefetching = [Prefetched(_named_blocks(source)) for source in sources]
        else:  # asked for, one CPU, or interpreted (numba off, a cold cache's first run: the GIL would serialise)
            every = [_named_blocks(source) for source in sources]
        watchers = [s for s in sinks if hasattr(s, "imu_arrived")]
        segment_of = {source.name: 0 for source in sources}
        for blocks in every:
            for name, rows, segment in _counting(blocks, progress, counter):
                if arriving is not None:
                    arriving.until(rows[0, IM_T])
                while segment_of[name] < segment:  # a split of the log: the IMU's filters start again
                    pipe.split_imu(name)
                    segment_of[name] += 1
                for sink in watchers:
                    sink.imu_arrived(name, rows)
                pipe.push_imu_rows(name, rows, keep_history=arriving is not None)
        if arriving is not None:
            arriving.until(math.inf)
        pstats = pipe.finish()
    except PipelineError as exc:
        folder.abort()
        raise RunError(str(exc)) from None
    except BaseException:
        folder.abort()
        raise
    finally:
        for worker in prefetching:
            worker.close()
        for tmp in tmpdirs:
            tmp.cleanup()
    for kind in {r.kind for r in pipe.runners()}:
        mark_warm(kind)  # the loop is in numba's cache now (hybridnav.runner.warm)
    quality_warnings = [w for source in sources for w in source.quality.warnings(source.name)]
    stats["data_quality"] = {source.name: source.quality.summary() for source in sources}
    by_name = {s.name: s for s in sources}
    never = [_never_initialised(r, by_name[r.imu_name], result.t0_s, gnss.t_s)
             for r in pipe.runners() if not r.initialised]
    if never and len(never) == len(pipe.runners()):
        folder.abort()
        raise RunError("no filter of the run was ever initialised (nothing to write): "
                       + "; ".join(never + quality_warnings))
    result.warnings += never + quality_warnings
    for runner in pipe.runners():
        if runner.initialised and not runner.segment_initialised:
            source = by_name[runner.imu_name]
            splits = [g for g in source.quality.gaps if g["action"] == "split"]
            start = ("from %+.3f s " % (splits[runner.segment - 1]["end_s"] - result.t0_s)
                     if runner.segment <= len(splits) else "")
            result.warnings.append("%s: never initialised again after the split of its log: segment %d %shas no "
                                   "solution (no usable GNSS fix after its convergence wait before the log ends at "
                                   "%+.3f s)" % (runner.name, runner.segment, start, source.t_last_s - result.t0_s))
    stats["pipeline"] = pstats["pipeline"]
    live_changes = pipe.controls.live_log
    if live_changes:  # the changes made while the run went (a dashboard): a replay of them reproduces it
        stats["controls"] = [{"t_s": t, "name": name, "value": value, "imu": imu}
                             for t, name, value, imu in live_changes]
    if pstats["ins15"]:
        stats["ins15"] = pstats["ins15"]
        for name, need in bounds.items():
            stats["ins15"][name]["smoother_bytes_bound"] = need
        for imu, source in zip(scenario.imus, sources):
            st = stats["ins15"].get(imu.name, {})
            if "time_offset_residual_s" in st:
                # the IMU time offset the filter estimates: the one the run applied plus the residual state
                applied = getattr(source, "offset_s", imu.time_offset_s)
                st["time_offset_applied_s"] = float(applied)
                st["time_offset_estimate_s"] = float(applied) + st["time_offset_residual_s"]
        for name, st in pstats["ins15"].items():
            if st["init_t_s"] is not None and st["heading_init_t_s"] is None:
                result.warnings.append(
                    "%s-ins15: NEVER ALIGNED: the heading was never known, so its solution is only the GNSS "
                    "fixes (positions reset to each fix, no constraint applied, dead reckoning meaningless): no "
                    "GNSS velocity or course of the fixes (fitted over imu.filter.ins15.heading_window_s) was "
                    "faster than heading_speed_mps and heading_sigmas times its own noise, and no AHRS yaw "
                    "(ahrs_aiding) was given" % name)
            mount = st.get("mount_misalignment")
            if mount is not None:
                result.notes.append(
                    "%s-ins15: mount misalignment estimated (the IMU's further rotation in the vehicle's axes "
                    "beyond the given mount): pitch %+.3f +- %.3f deg, yaw %+.3f +- %.3f deg" % (
                        name, mount["pitch_deg"], mount["pitch_sigma_deg"], mount["yaw_deg"], mount["yaw_sigma_deg"]))
            if "time_offset_estimate_s" in st:
                result.notes.append(
                    "%s-ins15: IMU time offset estimated: %+.4f s (applied %+.4f s, residual %+.4f +- %.4f s)" % (
                        name, st["time_offset_estimate_s"], st["time_offset_applied_s"],
                        st["time_offset_residual_s"], st["time_offset_sigma_s"]))
            if "odometer_scale" in st:
                result.notes.append(
                    "%s-ins15: odometer scale factor estimated: %+.4f +- %.4f (the odometer reads %.2f %% %s the "
                    "forward speed)" % (name, st["odometer_scale"], st["odometer_scale_sigma"],
                                        abs(st["odometer_scale"]) * 100.0,
                                        "above" if st["odometer_scale"] >= 0.0 else "below"))
            if "scale_factors" in st:
                sf = st["scale_factors"]
                result.notes.append(
                    "%s-ins15: scale factors estimated [%%]: gyro x %s, y %s, z %s; accelerometer x %s, y %s, z %s "
                    "(each sensor reads 1 + s times the true value)" % ((name,) + tuple(
                        "%+.3f +- %.3f" % (100.0 * v, 100.0 * e)
                        for v, e in zip(sf["gyro"] + sf["accel"], sf["gyro_sigma"] + sf["accel_sigma"]))))
            if "gyro_coupling_rad" in st:
                zc = st["gyro_coupling_rad"]
                result.notes.append(
                    "%s-ins15: gyro coupling to the z rate estimated: x %+.5f +- %.5f rad, y %+.5f +- %.5f rad "
                    "(the x and y gyros read these shares of the z rate)" % (
                        name, zc["xz"], zc["xz_sigma"], zc["yz"], zc["yz_sigma"]))
    for source in sources:
        key, entry = source.stats()
        if key is not None:
            stats.setdefault(key, {})[source.name] = entry
        wheel = source.wheel_vibration_stats()
        if wheel is not None:
            stats.setdefault("wheel_vibration", {})[source.name] = wheel
    errors = {}
    for name in pipe.solution_names:
        sink = folder.sinks.get(name)
        if sink is None:
            continue  # its filter never initialised: a warning above
        path, err = sink.close()
        if path is not None:
            result.solutions[name] = SolutionFile(path)
            result.files.append(path)
        if err is not None:
            errors[name] = err
    if not scenario.simulated:
        result.t_end_s = float(max(s.t_last_s for s in sources))

    result.windows = dead_reckoning_windows(scenario, result.t0_s, result.t_end_s, usable_fix_t_s)
    if errors and scenario.evaluation.reference_kind in ("gnss", "gnss_rtk_fixed"):
        result.notes.append("evaluation.reference = %r: the solutions are compared with the GNSS fixes they were "
                            "updated with; outside the dead-reckoning windows the errors measure agreement with "
                            "the filters' own input, not accuracy" % scenario.evaluation.reference)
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
    euler = {s.name: s.device_euler_convention or s.euler_convention for s in sources}  # of the angles in the logs
    computed = {s.name: s.ahrs_computed for s in sources}
    inputs = [dict(file_digest(path), role=label, path=str(path)) for label, path in run_inputs(scenario)]
    write_json(out_dir / RUN_INFO_FILE, _run_info(result, overrides, scenario.path, euler, computed, inputs))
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
    sim = simulated_inputs(scenario)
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


def drift_table(result):
    """The dead-reckoning drift table as plain strings: ``(header, rows)``.

    One row per solution and dead-reckoning window: the solution, the window (index, start and
    length in seconds from the run start; named as the report names it, ``"gnss gap 1"``:
    :func:`~hybridnav.evaluation.numbered_window_label`), then at each checkpoint ``along / cross / horizontal``
    error [m] (``-`` when skipped: see ``metrics.json`` ``skipped_checkpoints``), followed by
    :data:`~hybridnav.evaluation.BEFORE_UPDATE_MARK` when the checkpoint was measured before the
    update (``before_update``; :func:`drift_table_legend` says what that means).  No rows
    without a reference or without windows; the whole-run figures are :func:`run_summary_table`'s.
    """
    scenario = result.scenario
    checkpoints = list(scenario.evaluation.checkpoints_s)
    header = ["solution", "dead reckoning"] + ["+%g s along/cross/horiz [m]" % c for c in checkpoints]
    rows = []
    if result.metrics is None:
        return header, rows
    found = {(c["imu"], c["outage_index"], c["t_into_outage_s"]): c for c in result.metrics["checkpoints"]}
    for name in result.metrics["summary"]:
        for k, (start, end, kind) in enumerate(result.windows or ()):
            label = "%s at %.1f s for %.1f s" % (numbered_window_label(result.windows, k), start - result.t0_s, end - start)
            cells = []
            for c in checkpoints:
                rec = found.get((name, k, float(c)))
                cells.append("-" if rec is None else "%+.2f / %+.2f / %.2f%s"
                             % (rec["along_track_m"], rec["cross_track_m"], rec["horizontal_m"],
                                BEFORE_UPDATE_MARK if rec.get("before_update") else ""))
            rows.append([name, label] + cells)
    return header, rows


def drift_table_legend(result):
    """The lines to print under :func:`drift_table`: the meaning of its before-update marker when a
    checkpoint carries it (``metrics.json`` ``before_update``), else none (list of str)."""
    if result.metrics is None or not any(c.get("before_update") for c in result.metrics["checkpoints"]):
        return []
    return [BEFORE_UPDATE_LEGEND]


def run_summary_table(result):
    """The whole-run error of each solution as plain strings: ``(header, rows)``.

    One row per solution: its horizontal RMS and max error [m] over the whole run, GNSS updates
    and dead reckoning alike (``metrics.json`` ``summary``; ``-`` when it has no evaluated sample).
    No rows without a reference.
    """
    header = ["solution", "horizontal RMS [m]", "horizontal max [m]"]
    if result.metrics is None:
        return header, []

    def cell(value):
        return "-" if value is None else "%.2f" % value

    return header, [[name, cell(summ["horizontal_rms_m"]), cell(summ["horizontal_max_m"])]
                    for name, summ in result.metrics["summary"].items()]
