"""The report's figures (matplotlib, Agg backend): one function per figure, each returning a Figure.

Every figure uses the run's colours (:meth:`hybridnav.report.run_data.RunData.color`: one per
solution, black reference, grey GNSS), seconds from the run start on time axes, units on every
axis, and shades every dead-reckoning window (``run.json`` ``outages``, one shade per kind:
outage, updates off, gnss gap, named in the legend) so dead reckoning is visible at a glance.
The figures draw the rows :func:`hybridnav.report.run_data.load_run` keeps (each column's
extremes per time bucket, the track's vertices within 0.5 m), so a spike shows as it would at
full rate; the reference is named for what it is (:func:`reference_label`: "GNSS" for a run
compared with its own fixes, never "truth").
The seed's program showed the lat/lon paths, north/east velocity and acceleration and each
IMU's distance from the GPS fix (THESIS.md section 5); the report adds attitude, errors against
the reference with the filter's 1- and 3-sigma bounds, and the drift at the outage checkpoints.
"""

import io
import math

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from hybridnav.core.constants import rad_to_deg
from hybridnav.core.rotation import EULER_CODES, euler_series_to_ned
from hybridnav.evaluation import BEFORE_UPDATE_LEGEND, BEFORE_UPDATE_MARK, ned_offsets, numbered_window_label
from hybridnav.report.run_data import OUTAGE_COLOR, WINDOW_COLORS, gnss_delay_s
from hybridnav.sim.imu_errors import get_model

DPI = 110
TIME_LABEL = "time from run start [s]"
#: The report's matplotlib style, applied only while a figure is built and saved (the global
#: rcParams and pyplot's state are left alone: no pyplot, figures drawn on the Agg canvas).
STYLE = {
    "axes.grid": True, "grid.alpha": 0.3, "axes.titlesize": 11, "axes.labelsize": 10,
    "legend.fontsize": 8, "xtick.labelsize": 9, "ytick.labelsize": 9, "figure.dpi": DPI,
}


def _subplots(nrows=1, ncols=1, figsize=(9.5, 4.0), **kwargs):
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def png_bytes(fig):
    """Render a figure to PNG bytes (no software metadata, so the bytes depend only on the figure)."""
    buf = io.BytesIO()
    with matplotlib.rc_context(STYLE):
        fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def render(builder, run):
    """Build one figure with the report's style and return its PNG bytes."""
    with matplotlib.rc_context(STYLE):
        return png_bytes(builder(run))


def window_color(kind):
    """The shade of a dead-reckoning window of this kind (``run.json`` ``outages[].kind``)."""
    return WINDOW_COLORS.get(kind, OUTAGE_COLOR)


def window_label(kind):
    """The legend text of a dead-reckoning window: its kind named."""
    return "dead reckoning: %s" % kind


def reference_label(run):
    """What the reference is called in the figures and the page: never "truth" unless it is one.

    ``run.json`` ``settings.reference`` or ``metrics.json`` ``reference``: ``"gnss"`` -> "GNSS",
    ``"gnss_rtk_fixed"`` -> "GNSS (RTK fixed)", ``"sim"`` -> "reference (truth)"; a reference
    file -> "reference"; else the simulated scenario's truth, or "reference".
    """
    kind = reference_kind(run)
    return {"gnss": "GNSS", "gnss_rtk_fixed": "GNSS (RTK fixed)", "sim": "reference (truth)"}.get(kind, "reference")


def reference_kind(run):
    """``"sim"``, ``"gnss"``, ``"gnss_rtk_fixed"``, ``"file"`` or None (not recorded)."""
    settings = (run.run_info or {}).get("settings", {})
    for value in (settings.get("reference"), (run.metrics or {}).get("reference")):
        if isinstance(value, str) and value:
            return value if value in ("sim", "gnss", "gnss_rtk_fixed") else "file"
    if run.scenario is not None:
        return run.scenario.evaluation.reference_kind
    return None


def _shade_windows(ax, run, label=True):
    seen = set()
    for start, end, kind in run.windows:
        ax.axvspan(start - run.t0_s, end - run.t0_s, color=window_color(kind), alpha=0.18, lw=0,
                   label=window_label(kind) if (label and kind not in seen) else None)
        seen.add(kind)


def _legend_below(fig, axes):
    """One legend for the whole figure, below the axes (never over the data)."""
    handles, labels = [], []
    for ax in np.ravel(axes):
        for h, label in zip(*ax.get_legend_handles_labels()):
            if label not in labels:
                handles.append(h)
                labels.append(label)
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=min(4, len(handles)), frameon=False)


def origin(run):
    """The map origin (lat_deg, lon_deg, alt_hae_m): first reference point, else first fix, else first solution row."""
    for table in (run.reference, run.gnss, *run.solutions.values()):
        if table is not None and len(table):
            alt = table["alt_hae_m"][0]
            return float(table["lat_deg"][0]), float(table["lon_deg"][0]), float(alt) if math.isfinite(alt) else 0.0
    return 0.0, 0.0, 0.0


def _north_east(table, org):
    alt = np.where(np.isfinite(table["alt_hae_m"]), table["alt_hae_m"], org[2])
    ned = ned_offsets(table["lat_deg"], table["lon_deg"], alt, org[0], org[1], org[2])
    return ned[:, 0], ned[:, 1]


def track_map(run):
    """Plan view of every solution, the GNSS fixes and the reference, outages shaded, DR starts marked."""
    org = origin(run)
    fig, ax = _subplots(figsize=(8.5, 7.6))
    base = run.reference if run.reference is not None else run.gnss
    if base is not None:
        n, e = _north_east(base, org)
        t = base["t_s"]
        seen = set()
        for start, end, kind in run.windows:
            inside = (t >= start) & (t <= end)
            if inside.any():
                ax.plot(e[inside], n[inside], color=window_color(kind), lw=12, alpha=0.35, solid_capstyle="round",
                        label=window_label(kind) if kind not in seen else None, zorder=1)
                seen.add(kind)
    if run.reference is not None:
        n, e = _north_east(run.reference, org)
        ax.plot(e, n, color=run.color("reference"), lw=1.4, label=reference_label(run), zorder=3)
    if run.gnss is not None:
        n, e = _north_east(run.gnss, org)
        ax.plot(e, n, ".", color=run.color("gnss"), ms=4, label="GNSS fixes", zorder=2)
    for name, table in run.solutions.items():
        n, e = _north_east(table, org)
        ax.plot(e, n, color=run.color(name), lw=1.2, label=name, zorder=4)
    for k, (start, _end, _kind) in enumerate(run.windows):
        pos = run.position_at(start)
        if pos is None:
            continue
        ned = ned_offsets([pos[0]], [pos[1]], [org[2]], org[0], org[1], org[2])[0]
        ax.plot(ned[1], ned[0], marker="*", ms=16, color=OUTAGE_COLOR, mec="black", mew=0.8, ls="none",
                label="dead-reckoning start" if k == 0 else None, zorder=6)
        ax.annotate("DR %d (%.0f s)" % (k + 1, start - run.t0_s), (ned[1], ned[0]), xytext=(8, 8),
                    textcoords="offset points", fontsize=9, zorder=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title("Track map (origin %.6f° N, %.6f° E)" % (org[0], org[1]))
    _legend_below(fig, ax)
    return fig


def _time_series(run, columns, ylabels, title, include_reference=True, include_gnss=True, derive=False):
    """Stacked panels of solution columns vs time, with the reference (and GNSS) where they have the column."""
    fig, axes = _subplots(len(columns), 1, figsize=(9.5, 2.6 * len(columns) + 1.2), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, column, ylabel in zip(axes, columns, ylabels):
        _shade_windows(ax, run, label=ax is axes[0])
        sources = []
        if include_reference and run.reference is not None:
            sources.append(("reference", run.reference, reference_label(run)))
        if include_gnss and run.gnss is not None:
            sources.append(("gnss", run.gnss, "GNSS"))
        for key, table, label in sources:
            values = _column(table, column, derive)
            if values is None:
                continue
            style = dict(color=run.color(key))
            if key == "gnss":
                ax.plot(run.rel(table["t_s"]), values, "o", ms=3.5, mec="white", mew=0.4, zorder=5,
                        label=label + (" (differentiated)" if derive else ""), **style)
            else:
                ax.plot(run.rel(table["t_s"]), values, lw=1.3, label=label + (" (differentiated)" if derive else ""), **style)
        for name, table in run.solutions.items():
            ax.plot(run.rel(table["t_s"]), table[column], color=run.color(name), lw=1.0, label=name)
        ax.set_ylabel(ylabel)
    axes[-1].set_xlabel(TIME_LABEL)
    axes[0].set_title(title)
    _legend_below(fig, axes)
    return fig


def _column(table, column, derive):
    """A table's column, or (``derive``) the time derivative of the velocity it comes from; None if absent."""
    if not derive:
        return table[column] if column in table else None
    vel = column.replace("acc_", "vel_").replace("_mps2", "_mps")
    if vel not in table or len(table) < 3:
        return None
    return np.gradient(table[vel], table["t_s"])


def velocity(run):
    """North and east velocity of every solution, the reference and the GNSS fixes."""
    return _time_series(run, ("vel_north_mps", "vel_east_mps"), ("north velocity [m/s]", "east velocity [m/s]"),
                        "North / east velocity")


def acceleration(run):
    """North and east acceleration of every solution; reference and GNSS differentiated from velocity."""
    return _time_series(run, ("acc_north_mps2", "acc_east_mps2"),
                        ("north acceleration [m/s²]", "east acceleration [m/s²]"),
                        "North / east acceleration", derive=True)


def _wrap_break(deg):
    """Yaw wrapped to (-180, 180], with NaN inserted where it wraps so no vertical line is drawn."""
    wrapped = (np.asarray(deg, dtype=float) + 180.0) % 360.0 - 180.0
    jumps = np.flatnonzero(np.abs(np.diff(wrapped)) > 180.0)
    return np.insert(wrapped, jumps + 1, np.nan), jumps


def _first_solution(run, imu):
    return next(n for n in run.solutions if run.imu_of(n) == imu)


def device_conventions(run):
    """IMU name -> the Euler convention its log's AHRS angles are in ("ned", "nwu" or "enu").

    ``run.json`` ``settings.euler_conventions`` when the run recorded it; else, for a simulated
    IMU, its preset's own convention (what the simulator wrote, whatever the scenario says);
    else the scenario's ``euler_convention``.
    """
    out = {}
    if run.scenario is not None:
        for imu in run.scenario.imus:
            out[imu.name] = get_model(imu.preset).euler_convention if imu.preset is not None else imu.euler_convention
    recorded = (run.run_info or {}).get("settings", {}).get("euler_conventions", {})
    if isinstance(recorded, dict):
        out.update({k: v for k, v in recorded.items() if v in EULER_CODES})
    return out


def _raw_ahrs_deg(run):
    """The device AHRS angles of each saved IMU log, converted to NED ZYX degrees (imu -> (t_s, angles))."""
    out = {}
    conventions = device_conventions(run)
    for imu, table in run.imu_logs.items():
        if imu not in run.imu_names() or not all(k in table for k in ("roll_rad", "pitch_rad", "yaw_rad")):
            continue
        roll, pitch, yaw = table["roll_rad"], table["pitch_rad"], table["yaw_rad"]
        convention = conventions.get(imu, "ned")
        if convention != "ned":
            roll, pitch, yaw = euler_series_to_ned(EULER_CODES[convention], roll, pitch, yaw)
        out[imu] = (table["t_s"], {"roll_deg": rad_to_deg(np.asarray(roll)), "pitch_deg": rad_to_deg(np.asarray(pitch)),
                                   "yaw_deg": rad_to_deg(np.asarray(yaw))})
    return out


def attitude(run):
    """Roll, pitch and yaw used by every solution, the reference, and the devices' raw AHRS output.

    The raw AHRS angles (dotted; from ``imu_<imu>.csv`` when the run saved it) show the turn
    artefact (roll/pitch swinging in turns); the solutions' angles show the levelling.
    """
    fig, axes = _subplots(3, 1, figsize=(9.5, 8.8), sharex=True)
    names = ("roll_deg", "pitch_deg", "yaw_deg")
    labels = ("roll [deg]", "pitch [deg]", "yaw [deg]")
    tables = []
    if run.reference is not None and all(n in run.reference for n in names):
        tables.append(("reference", run.reference, reference_label(run), 1.4))
    tables += [(name, table, name, 1.0) for name, table in run.solutions.items()]
    raw = _raw_ahrs_deg(run)
    for ax, column, label in zip(axes, names, labels):
        _shade_windows(ax, run, label=ax is axes[0])
        for imu, (t_raw, angles) in raw.items():
            y = angles[column]
            t = run.rel(t_raw)
            if column == "yaw_deg":
                y, jumps = _wrap_break(y)
                t = np.insert(t, jumps + 1, np.nan)
            ax.plot(t, y, color=run.color(_first_solution(run, imu)), lw=0.8, ls=":", alpha=0.9,
                    label="%s device AHRS (raw; yaw magnetic)" % imu)
        for key, table, text, lw in tables:
            t = run.rel(table["t_s"])
            y = table[column]
            if column == "yaw_deg":
                y, jumps = _wrap_break(y)
                t = np.insert(t, jumps + 1, np.nan)
            ax.plot(t, y, color=run.color(key), lw=lw, label=text)
        ax.set_ylabel(label)
    axes[2].set_ylim(-185, 185)
    axes[2].set_yticks([-180, -90, 0, 90, 180])
    axes[-1].set_xlabel(TIME_LABEL)
    axes[0].set_title("Attitude (ZYX Euler angles, NED)")
    _legend_below(fig, axes)
    return fig


def solution_errors(run, name, against=None):
    """Errors of one solution (:func:`hybridnav.evaluation.errors_vs_reference`), as evaluated by
    :func:`hybridnav.report.run_data.load_run` while the solution was read.

    ``against`` ``"reference"`` (with the IMU's lever arm; thinned for drawing) or ``"gnss"``
    (every fix, at its measurement time ``t_s - gnss_delay_s``; a fix without a height takes the
    solution's mean height: the horizontal distance is what is shown); default the reference
    when the run has one.  None when not evaluated.
    """
    if against is None:
        against = "reference" if run.reference is not None else "gnss"
    return run.errors.get((name, against))


def position_error(run):
    """North and east error of each solution vs time with the filter's ±1σ band and ±3σ lines."""
    names = [n for n in run.solutions if solution_errors(run, n) is not None]
    against = reference_label(run) if run.reference is not None else "GNSS fixes"
    fig, axes = _subplots(len(names), 2, figsize=(11, 2.5 * len(names) + 1.2), sharex=True, squeeze=False)
    for row, name in enumerate(names):
        err = solution_errors(run, name)
        t = run.rel(err["t_s"])
        for col, (axis, sig) in enumerate((("north_m", "sigma_north_m"), ("east_m", "sigma_east_m"))):
            ax = axes[row, col]
            _shade_windows(ax, run, label=row == 0 and col == 0)
            s = err[sig]
            first = col == 0
            ax.fill_between(t, -s, s, color=run.color(name), alpha=0.18, lw=0,
                            label="%s ±1σ (filter)" % name if first else None)
            ax.plot(t, 3 * s, color=run.color(name), lw=0.8, ls="--", label="%s ±3σ (filter)" % name if first else None)
            ax.plot(t, -3 * s, color=run.color(name), lw=0.8, ls="--")
            ax.plot(t, err[axis], color=run.color(name), lw=1.1, label="%s error" % name if first else None)
            finite = np.isfinite(err[axis]) & np.isfinite(s)
            if finite.any():
                # Scaled to the error (and the typical 3-sigma): the bounds may leave the axes in
                # a long outage, where they grow much faster than the error.
                lim = 1.25 * max(np.nanmax(np.abs(err[axis][finite])), 3 * np.median(s[finite]), 0.5)
                ax.set_ylim(-lim, lim)
            ax.set_ylabel("%s error [m]" % axis[:-2])
            ax.set_title("%s: %s error vs %s" % (name, axis[:-2], against), fontsize=10)
    for ax in axes[-1]:
        ax.set_xlabel(TIME_LABEL)
    _legend_below(fig, axes)
    return fig


def distance_from_gnss(run):
    """Each solution's horizontal distance from the GNSS fix [m] (the seed's per-IMU text box, as a plot).

    Each fix is compared with the solution at its measurement time, ``t_s - gnss_delay_s`` (the
    pipeline's convention), so a late time stamp does not read as a distance.
    """
    fig, ax = _subplots(figsize=(9.5, 4.0))
    _shade_windows(ax, run)
    delay = gnss_delay_s(run)
    for name in run.solutions:
        err = solution_errors(run, name, against="gnss")
        if err is None:
            continue
        ax.plot(run.rel(err["t_s"]), err["horizontal_m"], ".-", ms=3, lw=0.8, color=run.color(name), label=name)
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel("distance from GNSS fix [m]")
    ax.set_title("Horizontal distance of each solution from the GNSS fix (at its measurement time, stamp − %g s)" % delay)
    _legend_below(fig, ax)
    return fig


def checkpoint_rows(run):
    """The metrics checkpoints sorted by outage, time into it and solution order (list of dicts)."""
    if run.metrics is None:
        return []
    order = {name: i for i, name in enumerate(run.solutions)}
    rows = list(run.metrics["checkpoints"])
    rows.sort(key=lambda r: (r["outage_index"], r["t_into_outage_s"], order.get(r["imu"], len(order))))
    return rows


def checkpoint_window_label(run, outage_index):
    """A checkpoint's window as the report's windows table numbers and names it (:func:`~hybridnav.evaluation.numbered_window_label`)."""
    return numbered_window_label(run.windows, outage_index)


def drift_bars(run):
    """Along- and cross-track drift at the outage checkpoints, grouped by checkpoint, one bar per solution.

    A checkpoint measured before the update (``before_update``, for any solution) has the
    footnote marker on its label, and the axis label a second line, its legend.
    """
    rows = checkpoint_rows(run)
    groups = []
    marked = set()
    for r in rows:
        key = (r["outage_index"], r["t_into_outage_s"])
        if key not in groups:
            groups.append(key)
        if r.get("before_update"):
            marked.add(key)
    names = [n for n in run.solutions if any(r["imu"] == n for r in rows)]
    names += sorted({r["imu"] for r in rows} - set(names))
    fig, axes = _subplots(2, 1, figsize=(9.5, 6.8), sharex=True)
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(groups))
    for ax, key, label in zip(axes, ("along_track_m", "cross_track_m"),
                              ("along-track error [m]\n(+ ahead)", "cross-track error [m]\n(+ right)")):
        for j, name in enumerate(names):
            values = np.full(len(groups), np.nan)
            for r in rows:
                if r["imu"] == name:
                    values[groups.index((r["outage_index"], r["t_into_outage_s"]))] = r[key]
            ax.bar(x + (j - (len(names) - 1) / 2) * width, values, width, color=run.color(name), label=name)
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_ylabel(label)
    axes[-1].set_xticks(x)
    axes[-1].set_xticklabels(["%s\n+%g s%s" % (checkpoint_window_label(run, o), t, BEFORE_UPDATE_MARK if (o, t) in marked else "")
                              for o, t in groups])
    axes[-1].set_xlabel("checkpoint (window, time into it)" + ("\n" + BEFORE_UPDATE_LEGEND if marked else ""))
    axes[0].set_title("Dead-reckoning drift at the checkpoints")
    _legend_below(fig, axes[0])
    return fig


#: (file stem, title, builder, caption): every figure of the report, in order.
FIGURES = (
    ("track_map", "Track map", track_map,
     "Plan view (east/north metres from the origin) of every solution, the GNSS fixes and the reference; "
     "every dead-reckoning window is shaded (its kind in the legend) and each dead-reckoning start is marked with a star."),
    ("velocity", "North / east velocity", velocity,
     "North and east velocity of each solution, the reference and the GNSS fixes; GNSS-denied windows shaded."),
    ("acceleration", "North / east acceleration", acceleration,
     "Navigation-frame acceleration of each solution; the reference's and the GNSS's are their velocities differentiated."),
    ("attitude", "Roll / pitch / yaw", attitude,
     "Attitude used by each filter: the AHRS roll/pitch swing in turns and the levelled (held) values after levelling."),
    ("position_error", "Position error with filter bounds", position_error,
     "North and east position error (solution minus reference) with the filter's own ±1σ (band) and ±3σ (dashed) bounds."),
    ("distance_from_gnss", "Distance from the GNSS fix", distance_from_gnss,
     "Horizontal distance of each solution from each GNSS fix (the seed's per-IMU distance read-out)."),
    ("drift", "Drift at the dead-reckoning checkpoints", drift_bars,
     "Along-track (+ ahead) and cross-track (+ right of travel) error at each checkpoint into each outage."),
)


def available_figures(run):
    """The FIGURES entries this run has data for (with the reason for each one left out)."""
    out = []
    missing = []
    for entry in FIGURES:
        stem = entry[0]
        if stem == "distance_from_gnss" and run.gnss is None:
            missing.append((stem, "no gnss.csv"))
        elif stem == "drift" and not checkpoint_rows(run):
            missing.append((stem, "no checkpoints in metrics.json" if run.metrics is not None else "no metrics.json"))
        elif stem == "position_error" and not any(solution_errors(run, n) is not None for n in run.solutions):
            missing.append((stem, "no reference.csv or gnss.csv" if run.reference is None and run.gnss is None
                            else "no solution overlaps the reference"))
        else:
            out.append(entry)
    return out, missing
