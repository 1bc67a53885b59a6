"""The ``hybridnav`` command line (typer).  Library code raises; only this layer prints and exits.

Exit codes: 0 success; 2 bad input (missing or unreadable file, a folder where a file is
expected, an output folder that cannot be written, an invalid scenario or ``--set``, a
strict-mode decoding error, a usage error, a run whose filters never initialised): one line on
stderr per problem, naming the path or key and what to do, never a traceback; 3 a run that
finished with warnings (data quality above its thresholds, a filter never initialised:
``run.json`` ``warnings``).  Data goes to stdout; summaries and errors to stderr.

Help is click's plain layout (``rich_markup_mode=None``): typer's rich panels print a type
beside every flag (``--help <bool>``) and read ``[trajectory]`` in a help text as markup.
"""

import csv
import enum
import errno
import json
import math
import os
import sys
from importlib import metadata, resources
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from typer.core import TyperGroup

from hybridnav.io.fix_rows import FIX_ROW_KEYS, csv_cell, fix_has_position, fix_row
from hybridnav.sensors.nmea import NmeaError
from hybridnav.sensors.sources import NmeaFileSource, SourceError

EXIT_BAD_INPUT = 2
EXIT_WARNINGS = 3

#: click's UsageError (bad option value, unknown option or command, missing argument): typer
#: exports only its subclass BadParameter (click's, or from typer 0.26 its vendored copy's)
_USAGE_ERROR = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")


class _OneLineUsageErrors(TyperGroup):
    """The ``hybridnav`` group: a usage error is one line on stderr naming the option and the
    help to read (click prints the usage and a hint around it); exit code 2 as click's."""

    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except _USAGE_ERROR as exc:
            _usage_failure(exc)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except _USAGE_ERROR as exc:
            _usage_failure(exc)


def _usage_failure(exc):
    if type(exc).__name__ == "NoArgsIsHelpError":  # a bare group: click prints its help
        raise exc
    message = exc.format_message().replace("Value error, ", "")  # pydantic's prefix on typer's checks
    where = exc.ctx.command_path if exc.ctx is not None else "hybridnav"
    _fail("%s (see %s --help)" % (message[:1].lower() + message[1:].rstrip("."), where))


app = typer.Typer(cls=_OneLineUsageErrors, no_args_is_help=True, add_completion=False, rich_markup_mode=None)
#: True in the ``hybridnav`` command's own process (:func:`main`), where the compile mode may change
_OWN_PROCESS = False
nmea_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="NMEA 0183 tools.")
app.add_typer(nmea_app, name="nmea")


def _print_version(value):
    if not value:
        return
    try:
        version = metadata.version("hybridnav")
    except metadata.PackageNotFoundError:
        _fail("hybridnav is not installed (no package metadata): pip install -e . in the repository")
    sys.stdout.write("hybridnav %s\n" % version)
    raise typer.Exit()


@app.callback()
def _options(
    version: bool = typer.Option(False, "--version", is_eager=True, callback=_print_version,
                                 help="Print the installed hybridnav version and exit."),
):
    """Hybrid inertial/GNSS navigation: IMUs fused with GNSS in Kalman filters."""


class OutputFormat(str, enum.Enum):
    table = "table"
    jsonl = "jsonl"
    csv = "csv"


class Pairing(str, enum.Enum):
    time = "time"
    thesis = "thesis"


def _fail(problem):
    """Print ``problem`` (a message, or an exception: :func:`_error_text`) on stderr and exit with
    EXIT_BAD_INPUT (no traceback)."""
    message = _error_text(problem) if isinstance(problem, BaseException) else problem
    Console(stderr=True, highlight=False, soft_wrap=True).print("[bold red]error:[/] " + escape(message))
    raise typer.Exit(code=EXIT_BAD_INPUT)


#: what to do about an OSError of a path the user gave, by errno
_OS_ERROR_FIXES = {
    errno.ENOENT: "no such file or folder: check the path",
    errno.EISDIR: "is a folder, expected a file",
    errno.EEXIST: "exists and is not a folder: choose another output folder (--out DIR)",
    errno.EACCES: "permission denied: choose a folder you can write (--out DIR) or a file you can read",
    errno.EPERM: "operation not permitted: choose a folder you can write (--out DIR)",
    errno.EROFS: "read-only file system: choose a folder you can write (--out DIR)",
    errno.ENOSPC: "no space left on the device: free some or choose another folder (--out DIR)",
}


def _error_text(exc):
    """The message of an error the user can fix: the library's own (it names the file, line or
    key), or for an OSError the path and what to do."""
    if not isinstance(exc, OSError):
        return str(exc)
    path = exc.filename2 or exc.filename  # a rename's target (an atomic write's file), else the one path
    if exc.errno == errno.ENOTDIR and path is not None:
        # mkdir or open through a regular file: name the file in the way
        blocking = next((p for p in Path(path).parents if p.is_file()), None)
        fix = ("%s is a file, not a folder: choose another path" % blocking if blocking is not None
               else "a part of the path is not a folder: choose another path")
    else:
        fix = _OS_ERROR_FIXES.get(exc.errno, exc.strerror or str(exc))
    return fix if path is None else "%s: %s" % (path, fix)


def _print_in_full(title, table, console):
    """Print a title line and a table without losing a character: on a terminal the cells wrap
    (fold) where the table is too wide; to a pipe or a file it is printed at its full width (no
    '…', no dropped column)."""
    if console.is_terminal:
        for column in table.columns:
            column.no_wrap = False
            column.overflow = "fold"
    else:
        console.width = 100_000  # measured unconstrained, then printed at that width
        console.width = max(console.measure(table).maximum, 40)
    console.print(title, markup=False, highlight=False, soft_wrap=not console.is_terminal)
    console.print(table)


# --- nmea decode -------------------------------------------------------------------------------

_TABLE_COLUMNS = (
    # (row key, header, format of a present value)
    ("time_utc", "time UTC", "%s"),
    ("tod_s", "tod [s]", "%.2f"),
    ("lat_deg", "lat [deg]", "%.7f"),
    ("lon_deg", "lon [deg]", "%.7f"),
    ("alt_msl_m", "MSL [m]", "%.1f"),
    ("alt_hae_m", "HAE [m]", "%.1f"),
    ("speed_mps", "speed [m/s]", "%.2f"),
    ("track_deg", "track [deg]", "%.1f"),
    ("fix_quality", "q", "%d"),
    ("num_sats", "sats", "%d"),
    ("hdop", "hdop", "%.2f"),
)


def _print_table(rows, title):
    table = Table()
    for _key, header, _fmt in _TABLE_COLUMNS:
        table.add_column(escape(header), justify="right", no_wrap=True)
    for row in rows:
        table.add_row(*("" if row[key] is None else fmt % row[key] for key, _h, fmt in _TABLE_COLUMNS))
    _print_in_full(title, table, Console())


def _print_summary(name, stats, shown, hidden, show_all):
    """The decode summary on stderr: counts, then ignored/rejected lines and warnings by reason."""
    err = Console(stderr=True, highlight=False, soft_wrap=True)
    what = "fixes" if show_all else "fixes with a position"
    extra = "" if show_all else " (%d without a position not shown; --all shows them)" % hidden
    err.print("%s: %d lines, %d sentences, %d %s%s" % (name, stats.lines, stats.sentences, shown, what, extra), markup=False)
    for label, counts in (("ignored", stats.ignored), ("rejected", stats.rejected), ("warnings", stats.warnings)):
        total = sum(counts.values())
        if total:
            detail = ", ".join("%s %d" % (reason, n) for reason, n in sorted(counts.items()))
            err.print("  %s %d: %s" % (label, total, detail), markup=False)
        else:
            err.print("  %s 0" % label, markup=False)


def _decode_file(path, output, show_all, pairing, strict, title=None):
    """Decode one NMEA log and print it (stdout) and its summary (stderr); exit 2 on bad input."""
    try:
        source = NmeaFileSource(path, pairing=pairing, strict=strict)
    except SourceError as exc:
        _fail(exc)
    shown = hidden = 0
    rows = []
    writer = csv.writer(sys.stdout, lineterminator="\n") if output == OutputFormat.csv else None
    header_due = writer is not None  # written with the first row: a file that is no log prints nothing
    try:
        with source:
            for fix in source:
                if not (show_all or fix_has_position(fix)):
                    hidden += 1
                    continue
                shown += 1
                row = fix_row(fix)
                if output == OutputFormat.jsonl:
                    sys.stdout.write(json.dumps(row) + "\n")
                elif writer is not None:
                    if header_due:
                        writer.writerow(FIX_ROW_KEYS)
                        header_due = False
                    writer.writerow([csv_cell(row[key]) for key in FIX_ROW_KEYS])
                else:
                    rows.append(row)
    except NmeaError as exc:
        sys.stdout.flush()
        _fail("%s: line %d: %s (--strict stops at the first bad line): %r" % (path, exc.line_no, exc.reason, exc.text))
    except (SourceError, OSError) as exc:
        sys.stdout.flush()
        _fail(exc)
    stats = source.stats
    if not stats.sentences:
        _fail("%s: no NMEA sentence in %s: expected an NMEA 0183 log (text, one $... sentence a line)"
              % (path, "the file (it is empty)" if not stats.lines else "its %d lines (ignored: %s)" % (
                  stats.lines, ", ".join("%s %d" % kv for kv in sorted(stats.ignored.items())) or "none")))
    if header_due:
        writer.writerow(FIX_ROW_KEYS)
    if output == OutputFormat.table:
        _print_table(rows, title or str(path))
    sys.stdout.flush()
    _print_summary(str(path), source.stats, shown, hidden, show_all)


def _choices(kind):
    """The metavar of an option taking one of an enum's values: ``[table|jsonl|csv]``."""
    return "[%s]" % "|".join(member.value for member in kind)


@nmea_app.command("decode")
def nmea_decode(
    file: Path = typer.Argument(..., metavar="FILE",
                                help="NMEA 0183 log (text, one sentence a line; binary mixed in is skipped)."),
    output: OutputFormat = typer.Option(OutputFormat.table, "--format", "-f", metavar=_choices(OutputFormat),
                                        help="Output: a table, JSON lines or CSV."),
    show_all: bool = typer.Option(False, "--all", help="Also print cycles without a valid position (no-fix)."),
    pairing: Pairing = typer.Option(Pairing.time, "--pairing", metavar=_choices(Pairing),
                                    help="Fix assembly: 'time' (same UTC time) or 'thesis' (the seed's RMC then GGA)."),
    strict: bool = typer.Option(False, "--strict", help="Stop with exit code 2 at the first bad line instead of counting it."),
):
    """Decode an NMEA log into one line per fix.

    A summary of the skipped lines goes to stderr.  The JSONL and CSV columns and units are
    described in docs/formats.md.
    """
    _decode_file(file, output, show_all, pairing.value, strict)


# --- demo: the bundled thesis route end to end ----------------------------------------------------


DEMO_EXPORTS = ("gpx", "kml", "geojson")


@app.command()
def demo(
    out: Path = typer.Option(Path("hybridnav-demo"), "--out", metavar="DIR", show_default=False,
                             help="Folder for the run, its report and exports (default: ./hybridnav-demo)."),
):
    """Run the bundled thesis route: drift, report and exports.

    The seed's road test, simulated (no files, no network): prints the drift table, writes the
    run folder, the report (report.html, PNG figures, map.html) and the exports.
    """
    bundled = resources.files("hybridnav") / "data" / "scenarios" / "thesis-route.toml"
    with resources.as_file(bundled) as path:
        scenario, text = _load_for_run(path, None, ())
        made = {}

        def finish(result):  # the report and exports belong to the run folder: made before it is in place
            # imported here, after the run chose compiled or interpreted kernels (_choose_jit)
            export, html = _report_modules()
            try:
                made["report"] = _with_progress("report", lambda progress: html.build_report(
                    result.out_dir, progress=progress))
                # The demo's exports: the drawn tracks (GPX, KML, GeoJSON lines); the TSV logs repeat the
                # CSVs beside them and the per-sample GeoJSON points are opt-in (`hybridnav export`).
                made["written"] = _with_progress("export", lambda progress: export.export_run(
                    result.out_dir, DEMO_EXPORTS, progress=progress))
            except _run_folder_errors() as exc:
                _fail(exc)

        # the demo replaces its previous run folder (never a folder that is not a run folder)
        result = _run_with_progress(scenario, out, text, (), overwrite=True, finish=finish)
    print_drift_table(result)
    report = _moved(made["report"], result.out_dir)
    written = [result.out_dir / Path(p).name for p in made["written"]]
    err = Console(stderr=True, highlight=False, soft_wrap=True)
    for stem, reason in report["missing"]:
        err.print("figure %s not drawn: %s" % (stem, reason), markup=False)
    sys.stdout.write("run folder: %s (run %.1f s)\nreport: %s\nmap: %s\nfigures: %d PNG in %s\nexports: %s\n" % (
        out, result.elapsed_s, report["report"], report["map"], len(report["figures"]), report["report"].parent,
        ", ".join(p.name for p in written)))


# --- scenario schema | check ---------------------------------------------------------------------

scenario_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None,
                           help="Scenario files (TOML): schema and validation.")
app.add_typer(scenario_app, name="scenario")


@scenario_app.command("schema")
def scenario_schema():
    """Print the JSON Schema of the scenario TOML (keys as written in the file)."""
    from hybridnav.scenario import scenario_json_schema

    sys.stdout.write(json.dumps(scenario_json_schema(), indent=2) + "\n")


#: The dashboard's bind options, one definition for `run --realtime --dashboard` and `live --dashboard`.
_HOST_OPTION = typer.Option("127.0.0.1", "--host", metavar="H", help="With --dashboard: the address to bind "
                            "(another than loopback needs --token).")
_PORT_OPTION = typer.Option(8765, "--port", metavar="P", min=0, max=65535, help="With --dashboard: the TCP port "
                            "(0: any free one).")
_TOKEN_OPTION = typer.Option(None, "--token", metavar="T", help="With --dashboard: every request must carry this "
                             "token (open the printed address, which includes it).")
_TILES_OPTION = typer.Option(None, "--tiles", metavar="URL", help="With --dashboard: the raster map tiles under "
                             "the map, a URL template with {z}, {x} and {y} (default: CARTO's light OpenStreetMap "
                             "basemap), fetched by the dashboard's server; offline, or with 'none', the map is "
                             "the east/north metre grid.")
_DATA_DIR_HELP = "Folder for relative input paths (overrides run.data_dir)."


@scenario_app.command("check")
def scenario_check(
    file: Path = typer.Argument(..., metavar="SCENARIO", help="Scenario TOML file."),
    data_dir: Path = typer.Option(None, "--data-dir", metavar="DIR", help=_DATA_DIR_HELP),
):
    """Validate a scenario file.

    Checks keys, types, units, cross-field rules and that its input files exist.  A device
    scenario's ports are not opened (hybridnav live opens them).
    """
    from hybridnav.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(file, data_dir=data_dir)
    except ScenarioError as exc:
        _fail(exc)
    sources = "simulated" if scenario.simulated else "log files"
    if scenario.devices:
        gnss = scenario.gnss
        devices = ["%s on %s (%s)" % (imu.name, imu.port, imu.protocol) for imu in scenario.imus if imu.enabled]
        if gnss.enabled:
            devices.append("gnss on %s (%s)" % (gnss.port, gnss.protocol))
        sources = "live devices: %s; ports not checked" % ", ".join(devices)
    outages = "%d outage(s)" % len(scenario.outages)
    sch = scenario.outage_schedule
    if sch is not None:
        # the schedule is placed on the GNSS log's epochs, known only when the run reads it
        outages += " + an outage schedule (%g s every %g s, from %g s after the first GNSS epoch)" % (
            sch.length_s, sch.period_s, sch.first_start_after_first_epoch_s)
    sys.stdout.write("%s: valid (run %r, %s, %d IMU(s), solutions: %s, %s)\n" % (
        file, scenario.run.name, sources, len(scenario.imus), ", ".join(scenario.solution_names()), outages))



# --- sim | run (scenarios end to end: hybridnav.runner) ---------------------------------------------


def _runner_errors():
    from hybridnav.io.csv_formats import FormatError
    from hybridnav.io.run_folder import RunFolderError
    from hybridnav.runner import RunError
    from hybridnav.scenario import ScenarioError

    return (ScenarioError, RunError, FormatError, RunFolderError, OSError)


def _load_for_run(scenario_file, data_dir, overrides):
    from hybridnav.runner import load_scenario_for_run

    try:
        return load_scenario_for_run(scenario_file, data_dir=data_dir, overrides=overrides or ())
    except _runner_errors() as exc:
        _fail(exc)


def _text_table(header, rows, left):
    """A rich table of plain strings: the first ``left`` columns left-aligned, numbers right."""
    table = Table()
    for i, name in enumerate(header):
        table.add_column(escape(name), justify="left" if i < left else "right", no_wrap=True)
    for row in rows:
        table.add_row(*(escape(cell) for cell in row))
    return table


def _moved(report, run_dir):
    """A :func:`hybridnav.report.html.build_report` result made in the temporary run folder, with its
    paths in the run folder ``run_dir`` (moved into place since)."""
    def move(path):
        parts = Path(path).parts
        return Path(run_dir, *parts[parts.index("report"):]) if "report" in parts else Path(run_dir) / Path(path).name
    return dict(report, report=move(report["report"]), map=move(report["map"]),
                figures=[move(p) for p in report["figures"]])


def print_drift_table(result, console=None):
    """A run's tables on stdout, printed in full (:func:`_print_in_full`): the drift at the
    checkpoints of every dead-reckoning window (with the legend of its before-update marker when a
    cell has it), then each solution's whole-run RMS and max; rejections and notes on stderr."""
    from hybridnav.runner import drift_table, drift_table_legend, run_summary_table

    console = console or Console()
    scenario = result.scenario
    if result.metrics is None:
        console.print("no reference: no drift table (evaluation.reference)", markup=False)
    else:
        header, rows = drift_table(result)
        if rows:
            _print_in_full("%s: drift in dead reckoning (error = solution - %s; + ahead / + right)" % (
                scenario.run.name, scenario.evaluation.reference), _text_table(header, rows, 2), console)
            for line in drift_table_legend(result):
                console.print(line, markup=False, highlight=False, soft_wrap=not console.is_terminal)
        else:
            console.print("no dead-reckoning window: no drift table (outage, outage_schedule, event)", markup=False)
        header, rows = run_summary_table(result)
        _print_in_full("%s: over the whole run, GNSS updates and dead reckoning (error = solution - %s)" % (
            scenario.run.name, scenario.evaluation.reference), _text_table(header, rows, 1), console)
    err = Console(stderr=True, highlight=False, soft_wrap=True)
    for line in result.rejection_lines():
        err.print("rejected: " + line, markup=False)
    for line in result.data_quality_lines():
        err.print("data quality: " + line, markup=False)
    for note in result.notes:
        err.print("note: " + note, markup=False)
    for warning in result.warnings:
        err.print("warning: " + warning, markup=False)


def _choose_jit(scenario):
    """On a cold numba cache, run a short scenario interpreted and compile in the background
    (:mod:`hybridnav.runner.warm`); says so on stderr.  Before any kernel is imported, and only
    in the command's own process (:func:`main`)."""
    if not _OWN_PROCESS:
        return
    from hybridnav.core._jit import cache_folder, disable, enabled
    from hybridnav.runner import warm

    try:
        interpreted, reason = warm.plan(scenario)
    except ValueError as exc:
        _fail(exc)
    if not interpreted or not enabled():
        return
    err = Console(stderr=True, highlight=False, soft_wrap=True)
    try:
        disable()
    except RuntimeError:
        return  # kernels already loaded in this process: compile as usual
    if warm.jit_mode() == "never":
        return
    pid = warm.start_background_warmup()
    err.print("note: %s; this run is interpreted%s" % (
        reason, "" if pid is None else " while numba compiles in the background (pid %d, log %s)"
        % (pid, os.path.join(cache_folder(), warm.LOG_FILE))), markup=False)


def _start_dashboard(scenario, host, port, token, tiles, err, start_from_page=False, provider=None):
    """Serve the dashboard of a paced run, or of ``provider`` (a live session's), exit 2 at once when
    it cannot be; prints its address (with ``start_from_page`` the run, once set up, waits for the
    page's start button).  ``tiles``: the ``--tiles`` value (None: the default tiles, "none": no tiles)."""
    try:
        from hybridnav.live.dashboard.server import DashboardError, check_bind
    except ImportError as exc:
        _fail("--dashboard needs the dashboard extra (pip install 'hybridnav[all]'): %s" % exc)
    try:
        check_bind(host, token)
        from hybridnav.fusion.pipeline import Controls
        from hybridnav.live.dashboard.provider import PacedRunProvider
        from hybridnav.live.dashboard.server import serve_dashboard

        if provider is None:
            provider = PacedRunProvider(scenario, Controls(), wait_for_start=start_from_page)
        from hybridnav.io.map_tiles import TILE_URL

        tile_url = TILE_URL if tiles is None else None if tiles.strip().lower() == "none" else tiles
        board = serve_dashboard(provider, host, port, token, tile_url)
    except DashboardError as exc:
        _fail(exc)
    err.print("dashboard: %s" % board.url, markup=False)
    if start_from_page:
        err.print("dashboard: the run starts when you press start on the page", markup=False)
    return board


def _run_with_progress(scenario, out, text, overrides, overwrite=False, finish=None, sinks=(), realtime_speed=None,
                       controls=None, fixes_on_arrival=False):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    _choose_jit(scenario)
    from hybridnav.runner import run_scenario

    err = Console(stderr=True)
    with Progress(TextColumn("[progress.description]{task.description}"), BarColumn(),
                  MofNCompleteColumn(), TextColumn("IMU samples"), TimeElapsedColumn(),
                  console=err, transient=True, disable=not err.is_terminal) as bar:
        task = bar.add_task("running %s" % escape(scenario.run.name), total=None)

        def progress(done, total):
            bar.update(task, completed=done, total=total)

        def finish_after_the_bar(result):  # one live display at a time: the run's bar ends first
            bar.stop()
            finish(result)

        try:
            return run_scenario(scenario, out, progress=progress, scenario_text=text, overrides=overrides or (),
                                overwrite=overwrite, finish=None if finish is None else finish_after_the_bar,
                                sinks=sinks, realtime_speed=realtime_speed, controls=controls,
                                fixes_on_arrival=fixes_on_arrival)
        except _runner_errors() as exc:
            bar.stop()
            _fail(exc)


_SET_HELP = ("Override a scenario key, e.g. --set imu.filter.levelling=off (every IMU) or "
             "--set imu[1].filter.levelling_s=5, or remove one (its default then holds): --set '~imu.odometer'; "
             "repeat for several.")


@app.command("sim")
def sim_command(
    scenario_file: Path = typer.Argument(..., metavar="SCENARIO", help="Scenario TOML with a [trajectory]."),
    out: Path = typer.Option(..., "--out", metavar="DIR", help="Folder for imu_<name>.csv, gnss.nmea and reference.csv."),
    data_dir: Path = typer.Option(None, "--data-dir", metavar="DIR", help=_DATA_DIR_HELP),
    overrides: list[str] = typer.Option(None, "--set", metavar="KEY=VALUE", help=_SET_HELP),
):
    """Simulate a scenario's sensor logs.

    Writes the IMU logs (generic IMU CSV), the receiver's NMEA log and the truth (reference.csv).
    """
    from hybridnav.runner import simulate_scenario

    scenario, _text = _load_for_run(scenario_file, data_dir, overrides)
    try:
        files = simulate_scenario(scenario, out)
    except _runner_errors() as exc:
        _fail(exc)
    for path in files:
        sys.stdout.write("%s\n" % path)


@app.command("run")
def run_command(
    scenario_file: Path = typer.Argument(..., metavar="SCENARIO", help="Scenario TOML file."),
    out: Path = typer.Option(None, "--out", metavar="DIR", help="Run folder to write (docs/formats.md, "
                             "'Run folder'); default: the scenario's output.dir."),
    data_dir: Path = typer.Option(None, "--data-dir", metavar="DIR", help=_DATA_DIR_HELP),
    overrides: list[str] = typer.Option(None, "--set", metavar="KEY=VALUE", help=_SET_HELP),
    smooth: bool = typer.Option(False, "--smooth", help="Also run the RTS smoother of every ins15 filter "
                                "(solution <imu>-ins15_smoothed beside the forward <imu>-ins15)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing run folder at --out whole "
                                   "(never a folder that is not a run folder, nor one holding the run's inputs)."),
    numbered: bool = typer.Option(False, "--numbered", help="When --out exists and is not empty, write OUT-2 "
                                  "(or the next free number) instead."),
    realtime: bool = typer.Option(False, "--realtime", help="Play the IMU samples against the wall clock and "
                                  "serve the scenario's [nmea_out] (docs/formats.md, 'NMEA out') while it runs."),
    speed: float = typer.Option(None, "--speed", metavar="X", help="With --realtime: X data seconds per "
                                "wall-clock second (default 1)."),
    dashboard: bool = typer.Option(False, "--dashboard", help="With --realtime: serve the live dashboard (a web "
                                   "page: map, plots, status, controls) while the run goes; the address is printed."),
    host: str = _HOST_OPTION,
    port: int = _PORT_OPTION,
    token: str = _TOKEN_OPTION,
    tiles: str = _TILES_OPTION,
    start_from_page: bool = typer.Option(False, "--start-from-page", help="With --dashboard: wait for the page's "
                                         "start button before the run begins."),
):
    """Run a scenario and print its drift table.

    Simulates or reads its logs, runs every IMU's filters, writes the run folder, prints the drift
    in dead reckoning and each solution's whole-run error.
    """
    if smooth:
        overrides = list(overrides or ()) + ["imu.filter.ins15.smooth=true"]
    scenario, text = _load_for_run(scenario_file, data_dir, overrides)
    if out is None:
        if scenario.output.dir is None:
            _fail("%s: no run folder: give --out DIR or set [output] dir in the scenario" % scenario_file)
        out = Path(scenario.output.dir).expanduser()
        if not out.is_absolute():  # relative to the scenario file's folder, like its other paths
            out = Path(scenario_file).resolve().parent / out
    if overwrite and numbered:
        _fail("--overwrite and --numbered: choose one (replace the run folder, or write a new numbered one)")
    if numbered:
        from hybridnav.io.run_folder import numbered_folder

        out = numbered_folder(out)
    made = {}
    finish = None
    if scenario.output.exports or scenario.output.report:
        _check_report_extra()  # refused before the run, not after it

        def report_and_exports(result):  # the report and exports belong to the run folder: made before it is in place
            export, html = _report_modules()
            try:
                if scenario.output.report:
                    made["report"] = _with_progress("report", lambda progress: html.build_report(
                        result.out_dir, progress=progress))
                if scenario.output.exports:
                    made["exports"] = _with_progress("export", lambda progress: export.export_run(
                        result.out_dir, list(scenario.output.exports), progress=progress))
            except _run_folder_errors() as exc:
                _fail(exc)

        finish = report_and_exports

    err = Console(stderr=True, highlight=False, soft_wrap=True)
    if speed is not None and not realtime:
        _fail("--speed needs --realtime")
    if speed is not None and not speed > 0:
        _fail("--speed: %r, expected a number > 0" % speed)
    if (host != "127.0.0.1" or port != 8765 or token is not None or tiles is not None or start_from_page) and not dashboard:
        _fail("--host, --port, --token, --tiles and --start-from-page are options of --dashboard")
    if dashboard and not realtime:
        _fail("--dashboard needs --realtime (the run is paced on the wall clock while the page shows it)")
    board = None
    if dashboard:
        board = _start_dashboard(scenario, host, port, token, tiles, err, start_from_page)
    nmea_out = None
    if realtime and scenario.nmea_out is not None:
        from hybridnav.live.nmea_out import NmeaOut, NmeaOutError

        try:
            nmea_out = NmeaOut.from_scenario(scenario.nmea_out)
        except NmeaOutError as exc:
            _fail(exc)
        where = ([] if nmea_out.tcp is None else ["tcp %s:%d" % nmea_out.tcp.server_address[:2]]) + \
            ([] if scenario.nmea_out.serial is None else ["serial %s" % scenario.nmea_out.serial])
        err.print("nmea_out: %s at %g Hz on %s" % (nmea_out.solution, scenario.nmea_out.rate_hz, ", ".join(where)),
                  markup=False)
    elif scenario.nmea_out is not None:
        err.print("note: [nmea_out] is served only with --realtime", markup=False)
    sinks = [] if nmea_out is None else [nmea_out]
    live = {}
    if board is not None:
        sinks += [board.provider.feed, board.provider]
        live = {"controls": board.provider.controls, "fixes_on_arrival": True}
    try:
        result = _run_with_progress(scenario, out, text, overrides, overwrite=overwrite, finish=finish,
                                    sinks=sinks, realtime_speed=(speed or 1.0) if realtime else None, **live)
    finally:
        if nmea_out is not None:
            nmea_out.close()
        if board is not None:
            board.provider.finish()
            board.stop()
    if nmea_out is not None:
        stats = nmea_out.stats()
        err.print("nmea_out: %d epochs; %s" % (stats["epochs"], "; ".join(
            "%s: %d sent, %d dropped" % (o["output"], o["sent_epochs"], o["dropped_epochs"])
            for o in stats["outputs"]) or "no client connected"), markup=False)
    print_drift_table(result)
    err.print("run folder: %s (%.1f s)" % (result.out_dir, result.elapsed_s), markup=False)
    if "report" in made:
        err.print("report: %s" % _moved(made["report"], result.out_dir)["report"], markup=False)
    if "exports" in made:
        err.print("exports: %s" % ", ".join(Path(p).name for p in made["exports"]), markup=False)
    if result.warnings:
        raise typer.Exit(code=EXIT_WARNINGS)


# --- simulate-devices (a simulated scenario as device byte streams: hybridnav.live.device_sim) -------


@app.command("simulate-devices")
def simulate_devices_command(
    scenario_file: Path = typer.Argument(..., metavar="SCENARIO", help="Scenario TOML with a [trajectory]."),
    tcp: bool = typer.Option(False, "--tcp", help="One TCP port per device on 127.0.0.1 instead of "
                             "pseudo-terminals."),
    speed: float = typer.Option(1.0, "--speed", metavar="X", min=0.01, max=1000.0,
                                help="Scenario seconds per wall-clock second."),
    duration: float = typer.Option(None, "--duration", metavar="S", min=0.001,
                                   help="Play S scenario seconds (default: the whole scenario)."),
    loop: bool = typer.Option(False, "--loop", help="Start again at the end, until Ctrl-C."),
    now: bool = typer.Option(False, "--now", help="The GPS's UTC times start at the wall clock (as a real "
                             "receiver's, for `hybridnav live` on a host clock kept on UTC)."),
    link_dir: Path = typer.Option(None, "--link-dir", metavar="DIR", help="Reach each pty through the link "
                                  "DIR/<device> (printed instead of /dev/pts/N; it follows the device across --drop)."),
    drop: list[str] = typer.Option(None, "--drop", metavar="NAME:AT_S:FOR_S", help="The device NAME goes away "
                                   "(port closed) at scenario time AT_S for FOR_S seconds, then comes back."),
    data_dir: Path = typer.Option(None, "--data-dir", metavar="DIR", help=_DATA_DIR_HELP),
    overrides: list[str] = typer.Option(None, "--set", metavar="KEY=VALUE", help=_SET_HELP),
):
    """Play a simulated scenario's devices as byte streams.

    NMEA for the GPS, each IMU in its protocol (xsens, inemo, vectornav, line), in real time on
    pseudo-terminals (or TCP ports), one line per device on stdout: its name and port.  A device
    streams once a program opens its port; the iNEMO waits for the host's start commands.  Stops
    at the end of the scenario, or on Ctrl-C / SIGTERM.
    """
    import signal

    from hybridnav.live.device_sim import DeviceSimError, device_streams, open_ports, play

    drops = []
    for item in drop or ():
        name, _, rest = item.partition(":")
        at_s, _, for_s = rest.partition(":")
        try:
            drops.append((name, float(at_s), float(for_s)))
        except ValueError:
            _fail("--drop %r: expected NAME:AT_S:FOR_S (e.g. gps:8:4)" % item)
    if link_dir is not None and tcp:
        _fail("--link-dir is for pseudo-terminals, not --tcp")
    scenario, _text = _load_for_run(scenario_file, data_dir, overrides)
    try:
        streams = device_streams(scenario)
        names = [s.name for s in streams]
        for name, _at, _for in drops:
            if name not in names:
                raise DeviceSimError("--drop %s: not a device of the scenario (%s)" % (name, ", ".join(names)))
        if link_dir is not None:
            link_dir.mkdir(parents=True, exist_ok=True)
        ports = open_ports(streams, tcp=tcp, link_dir=link_dir)
    except (DeviceSimError, OSError) + _runner_errors() as exc:
        _fail(exc)
    stopping = []
    previous = signal.signal(signal.SIGTERM, lambda _signum, _frame: stopping.append(True))
    try:
        for stream, port in zip(streams, ports):
            baud = "" if tcp else ", %d baud" % stream.baud
            sys.stdout.write("%s: %s (%s%s)\n" % (stream.name, port.name, stream.protocol, baud))
        sys.stdout.flush()
        try:
            sent = play(streams, ports, speed=speed, duration_s=duration, loop=loop, stop=lambda: bool(stopping),
                        clock_now=now, drops=drops)
        except KeyboardInterrupt:
            sent = None
    finally:
        for port in ports:
            port.close()
        signal.signal(signal.SIGTERM, previous)
    if sent is not None:
        Console(stderr=True, highlight=False, soft_wrap=True).print("sent: " + ", ".join(
            "%s %d" % (name, entry["sent"]) + (" (%d bytes dropped: the host did not read)" % entry["dropped_bytes"]
                                              if entry["dropped_bytes"] else "")
            for name, entry in sent.items()), markup=False)


# --- live | replay | devices (real devices: hybridnav.live) --------------------------------------


def _choose_jit_live(scenario):
    """A live session pushes samples one by one as they arrive: compiled kernels when numba's cache
    holds them, else interpreted (fast enough at device rates) while numba compiles in the background."""
    if not _OWN_PROCESS:
        return
    from hybridnav.core._jit import cache_folder, disable, enabled, is_warm
    from hybridnav.runner import warm

    if not enabled() or warm.jit_mode() == "always":
        return
    missing = [e for e in warm.engines(scenario) if not is_warm(e)]
    if warm.jit_mode() != "never" and not missing:
        return
    try:
        disable()
    except RuntimeError:
        return
    if warm.jit_mode() == "never":
        return
    pid = warm.start_background_warmup()
    Console(stderr=True, highlight=False, soft_wrap=True).print(
        "note: numba's cache has no compiled %s yet: this session is interpreted%s" % (
            " and ".join(missing), "" if pid is None else " while numba compiles in the background (pid %d, log %s)"
            % (pid, os.path.join(cache_folder(), warm.LOG_FILE))), markup=False)


def _fmt(value, spec, missing="-"):
    return missing if value is None else spec % value


def _status_lines(st):
    """The session's status as short plain lines (the non-terminal output, and the rich table's rows)."""
    lines = []
    elapsed = st.get("elapsed_s") or 0.0
    g = st.get("gnss") or {}
    switches = "updates %s%s" % ("on" if st["updates_enabled"] else "OFF (dead reckoning)",
                                 ", force fix" if st["force_fix"] else "")
    lines.append("t+%.1f s  %s  queue %d/%d" % (elapsed, switches, st["queue"]["size"], st["queue"]["bound"]))
    for d in st["devices"].values():
        extra = ""
        if d["state"] != "connected":
            extra = " since %s" % _fmt(None if d["lost_at_s"] is None else st["t_s"] - d["lost_at_s"], "%.1f s ago")
            if d.get("error"):
                extra += " (%s)" % d["error"]
        lines.append("%s %s%s: %d records, %d rejects, %d overflows, %d reconnects, last %s" % (
            d["name"], d["state"].upper() if d["state"] != "connected" else d["state"], extra, d["records"],
            d["rejects"], d["overflows"], d["reconnects"], _fmt(d.get("age_s"), "%.2f s ago")))
    if g.get("fixes"):
        lines.append("gnss: %d fixes, quality %s, %s sats, HDOP %s, age %s" % (
            g["fixes"], g.get("fix_quality"), _fmt(g.get("num_sats"), "%d"), _fmt(g.get("hdop"), "%.1f"),
            _fmt(g.get("age_s"), "%.1f s")))
    for name, sol in st["solutions"].items():
        where = ""
        if sol.get("lat_deg") is not None:
            where = "  %.7f %.7f %.1f m  %.2f m/s  rpy %.1f %.1f %.1f deg  %s m from fix  dr %s" % (
                sol["lat_deg"], sol["lon_deg"], sol["alt_hae_m"], sol["speed_mps"], sol["roll_deg"],
                sol["pitch_deg"], sol["yaw_deg"], _fmt(sol.get("metres_from_fix"), "%.1f"),
                _fmt(sol.get("dead_reckoning_s"), "%.1f s"))
        lines.append("%s: %s%s" % (name, sol["phase"], where))
    return lines


class _Keys:
    """Single keys from a terminal's stdin without blocking (cbreak mode, restored at exit)."""

    def __init__(self):
        import termios
        import tty

        self._fd = sys.stdin.fileno()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)

    def read(self):
        import select

        out = ""
        while select.select([self._fd], [], [], 0)[0]:
            ch = os.read(self._fd, 1).decode("utf-8", "replace")
            if not ch:
                break
            out += ch
        return out

    def close(self):
        import termios

        termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)


@app.command("live")
def live_command(
    scenario_file: Path = typer.Argument(..., metavar="SCENARIO", help="A device scenario (source = serial | tcp)."),
    out: Path = typer.Option(None, "--out", metavar="SESSION", help="The session folder (a run folder plus raw/ "
                             "recordings; docs/formats.md, 'Live session folder'); default: output.dir."),
    duration: float = typer.Option(None, "--duration", metavar="S", min=0.001, help="End after S seconds "
                                   "(default: at Ctrl-C, q or SIGTERM)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing run folder at --out whole."),
    status_every: float = typer.Option(1.0, "--status-every", metavar="S", min=0.05, help="Seconds between "
                                       "status lines when stdout is not a terminal."),
    status_json: bool = typer.Option(False, "--status-json", help="Status lines as JSON (one object per line: "
                                     "LiveSession.status()) instead of text."),
    dashboard: bool = typer.Option(False, "--dashboard", help="Serve the live dashboard (a web page: map, plots, "
                                   "read-outs, the seed's switches and Pcov/Vcov/Hcov; docs/formats.md, 'Dashboard')."),
    host: str = _HOST_OPTION,
    port: int = _PORT_OPTION,
    token: str = _TOKEN_OPTION,
    tiles: str = _TILES_OPTION,
    data_dir: Path = typer.Option(None, "--data-dir", metavar="DIR", help=_DATA_DIR_HELP),
    overrides: list[str] = typer.Option(None, "--set", metavar="KEY=VALUE", help=_SET_HELP),
):
    """Run the filters on live devices, recording every byte.

    Reads every enabled device of the scenario (one thread each), runs the pipeline as samples
    arrive, shows a status (per IMU position, speed, attitude, metres from the GPS fix; fix quality,
    satellites, HDOP; convergence countdown, levelling, dead-reckoning time; rejects per device),
    and ends cleanly on Ctrl-C, SIGTERM, q or --duration: the session folder is a run folder with
    raw/ recordings that `hybridnav replay` plays to the same solutions (and the report and
    exports when the scenario's [output] asks for them).  Keys (on a terminal):
    u GPS updates on/off, f force fix on/off, q quit.
    """
    import signal
    import time

    scenario, text = _load_for_run(scenario_file, data_dir, overrides)
    if not scenario.devices:
        _fail("%s: not a device scenario (source = 'serial' | 'tcp' in every [[imu]] and [gnss]): use "
              "`hybridnav run`" % scenario_file)
    if out is None:
        if scenario.output.dir is None:
            _fail("%s: no session folder: give --out SESSION or set [output] dir in the scenario" % scenario_file)
        out = Path(scenario.output.dir).expanduser()
        if not out.is_absolute():
            out = Path(scenario_file).resolve().parent / out
    _choose_jit_live(scenario)
    from hybridnav.io.run_folder import RunFolderError
    from hybridnav.live.devices import DeviceError
    from hybridnav.live.session import LiveSession, SessionError

    if (host != "127.0.0.1" or port != 8765 or token is not None or tiles is not None) and not dashboard:
        _fail("--host, --port, --token and --tiles are options of --dashboard")
    sinks = []
    provider = None
    if dashboard:
        from hybridnav.live.dashboard.server import DashboardError, check_bind

        try:
            check_bind(host, token)  # before any device is opened
        except DashboardError as exc:
            _fail(exc)
        from hybridnav.live.dashboard.provider import LiveSessionProvider

        provider = LiveSessionProvider(scenario)
        sinks.append(provider.feed)
    nmea_out = None
    if scenario.nmea_out is not None:
        from hybridnav.live.nmea_out import NmeaOut, NmeaOutError

        try:
            nmea_out = NmeaOut.from_scenario(scenario.nmea_out)
        except NmeaOutError as exc:
            _fail(exc)
        sinks.append(nmea_out)
    try:
        session = LiveSession(scenario, out, duration_s=duration, sinks=sinks, scenario_text=text, overwrite=overwrite)
        session.start()
    except (DeviceError, SessionError, RunFolderError, OSError) + _runner_errors() as exc:
        if nmea_out is not None:
            nmea_out.close()
        _fail(exc)
    previous = signal.signal(signal.SIGTERM, lambda _signum, _frame: session.stop())
    err = Console(stderr=True, highlight=False, soft_wrap=True)
    board = None
    if provider is not None:
        provider.attach(session)
        board = _start_dashboard(scenario, host, port, token, tiles, err, provider=provider)
    console = Console(highlight=False, soft_wrap=True)
    keys = _Keys() if (sys.stdin.isatty() and not status_json) else None
    live = None
    try:
        if console.is_terminal and not status_json:
            from rich.live import Live

            live = Live(console=console, refresh_per_second=4, transient=False)
            live.start()
        next_line = 0.0
        while not session.wait(timeout_s=0.1 if live is not None else min(0.1, status_every)):
            for ch in keys.read() if keys is not None else "":
                if ch == "u":
                    session.controls.toggle("updates_enabled")
                elif ch == "f":
                    session.controls.toggle("force_fix")
                elif ch == "q":
                    session.stop()
            st = session.status()
            if live is not None:
                live.update(escape("\n".join(_status_lines(st) + ["keys: u updates on/off, f force fix, q quit"])))
            elif time.monotonic() >= next_line:
                next_line = time.monotonic() + status_every
                sys.stdout.write((json.dumps(st, sort_keys=True) if status_json else " | ".join(_status_lines(st)))
                                 + "\n")
                sys.stdout.flush()
    except KeyboardInterrupt:
        pass
    finally:
        if live is not None:
            live.stop()
        if keys is not None:
            keys.close()
        signal.signal(signal.SIGTERM, previous)
    def report_and_exports(done):  # part of the session folder: made before it is moved into place
        export, html = _report_modules()
        try:
            if scenario.output.report:
                html.build_report(done.path)
            if scenario.output.exports:
                export.export_run(done.path, list(scenario.output.exports))
        except _run_folder_errors() as exc:
            err.print("warning: the report or exports could not be made: %s" % _error_text(exc), markup=False)

    finish = report_and_exports if (scenario.output.report or scenario.output.exports) else None
    try:
        result = session.close(finish)
    except SessionError as exc:
        _fail(exc)
    finally:
        if nmea_out is not None:
            nmea_out.close()
        if board is not None:
            provider.feed.log("message", "session ended")
            board.stop()
    for d in result["live"]["devices"].values():
        err.print("%s: %d bytes, %d records, %d rejects, %d overflows, %d reconnects" % (
            d["name"], d["bytes"], d["records"], d["rejects"], d["overflows"], d["reconnects"]), markup=False)
    err.print("session folder: %s (solutions: %s)" % (session.target, ", ".join(result["solutions"]) or "none"),
              markup=False)
    if result["warnings"]:
        for w in result["warnings"]:
            err.print("warning: %s" % w, markup=False)
        raise typer.Exit(code=EXIT_WARNINGS)


class ReplaySpeed(str, enum.Enum):
    one = "1"
    four = "4"
    max = "max"


@app.command("replay")
def replay_command(
    session_dir: Path = typer.Argument(..., metavar="SESSION", help="A live session folder (or a killed "
                                       "session's folder: .NAME.hybridnav-tmp-PID or NAME-interrupted-PID)."),
    speed: ReplaySpeed = typer.Option(ReplaySpeed.max, "--speed", help="Recorded seconds per wall-clock second "
                                      "(max: as fast as it goes)."),
    out: Path = typer.Option(None, "--out", metavar="DIR", help="The replay's run folder (default: "
                             "SESSION-replay)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing run folder at --out whole."),
    data_dir: Path = typer.Option(None, "--data-dir", metavar="DIR", help=_DATA_DIR_HELP),
    dashboard: bool = typer.Option(False, "--dashboard", help="Serve the live dashboard while the replay goes (the "
                                   "session's solutions, its recorded control changes in the log, the same "
                                   "controls; docs/formats.md, 'Dashboard')."),
    host: str = _HOST_OPTION,
    port: int = _PORT_OPTION,
    token: str = _TOKEN_OPTION,
    tiles: str = _TILES_OPTION,
    start_from_page: bool = typer.Option(False, "--start-from-page", help="With --dashboard: wait for the page's "
                                         "start button before the replay begins."),
):
    """Replay a live session's recordings.

    Through the same pipeline: the recorded bytes are decoded and pushed in the order and with the stamps the session used,
    the control changes applied where they were: the solutions are the session's, byte for byte (with --dashboard,
    unless a switch or parameter is changed on the page).
    """
    from hybridnav.io.run_folder import RunFolderError
    from hybridnav.live.recording import RecordingError
    from hybridnav.live.session import SessionError, read_session, replay_session

    if out is None:
        out = session_dir.with_name(session_dir.name.lstrip(".") + "-replay")
    try:
        manifest = read_session(session_dir)[0]
        scenario_path = session_dir / manifest["scenario"]
    except (SessionError, RecordingError, OSError) as exc:
        _fail(exc)
    if (host != "127.0.0.1" or port != 8765 or token is not None or tiles is not None or start_from_page) and not dashboard:
        _fail("--host, --port, --token, --tiles and --start-from-page are options of --dashboard")
    scenario, _text = _load_for_run(scenario_path, data_dir or manifest.get("data_dir"), ())
    _choose_jit_live(scenario)
    err = Console(stderr=True, highlight=False, soft_wrap=True)
    board, live = None, {}
    if dashboard:
        from hybridnav.live.dashboard.provider import ReplayProvider

        provider = ReplayProvider(scenario, session_dir, manifest, wait_for_start=start_from_page)
        board = _start_dashboard(scenario, host, port, token, tiles, err, start_from_page, provider=provider)
        live = {"sinks": [provider.feed, provider], "controls": provider.controls}
    try:
        info = replay_session(session_dir, out, speed=None if speed == ReplaySpeed.max else float(speed.value),
                              overwrite=overwrite, data_dir=data_dir, **live)
    except (SessionError, RecordingError, RunFolderError, OSError) + _runner_errors() as exc:
        _fail(exc)
    finally:
        if board is not None:
            board.provider.finish()
            board.stop()
    rep = info["replay"]
    torn = {f: r["torn_tail_bytes"] for f, r in rep["recordings"].items() if r["torn_tail_bytes"]}
    err.print("replayed %d chunks (%d dropped by the session), %d connections, %d control changes%s" % (
        rep["chunks"], rep["dropped_chunks"], rep["connections"], rep["controls"],
        "" if not torn else "; torn tails ignored: " + ", ".join("%s %d bytes" % kv for kv in sorted(torn.items()))),
        markup=False)
    err.print("run folder: %s (solutions: %s)" % (out, ", ".join(info["solutions"]) or "none"), markup=False)


@app.command("devices")
def devices_command(
    probe: bool = typer.Option(False, "--probe", help="Open each port at common baud rates for about a second "
                               "each and say which protocol's decoder gets valid records."),
    seconds: float = typer.Option(1.0, "--seconds", metavar="S", min=0.05, help="With --probe: seconds per baud rate."),
    port: list[str] = typer.Option(None, "--port", metavar="PORT", help="Probe this port too (a pty, a port "
                                   "list_ports does not list); repeatable."),
):
    """List the serial ports and what each speaks.

    pyserial's list_ports; with --probe each port is listened to.  Protocols tried: nmea, ubx, xsens, vectornav, inemo, line.  Probing only listens (it sends
    nothing; an iNEMO board streams only after its start commands, so it shows as silent).
    """
    from serial.tools import list_ports

    from hybridnav.live.probe import PROBE_BAUDS, probe_port

    ports = [(p.device, p.description or "", p.hwid or "") for p in sorted(list_ports.comports(), key=lambda p: p.device)]
    ports += [(p, "given with --port", "") for p in port or ()]
    if not ports:
        Console(stderr=True).print("no serial ports found", markup=False)
        return
    for device, description, hwid in ports:
        line = "%s\t%s\t%s" % (device, description, hwid)
        if probe:
            found = probe_port(device, seconds_per_baud=seconds)
            line += "\t" + ("; ".join("%d baud: %s" % (b, ", ".join("%s %d" % kv for kv in sorted(r.items())))
                                      for b, r in found.items() if r) or "no valid records at %s baud"
                            % "/".join(str(b) for b in PROBE_BAUDS))
        sys.stdout.write(line + "\n")


# --- report | export (a run folder's saved outputs) ------------------------------------------------


class ExportFormat(str, enum.Enum):
    gpx = "gpx"
    kml = "kml"
    geojson = "geojson"
    tsv = "tsv"
    geojson_points = "geojson-points"


def _with_progress(description, work):
    """Run ``work(progress)`` under a rich progress bar on stderr (none when stderr is not a terminal)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    err = Console(stderr=True)
    with Progress(TextColumn("[progress.description]{task.description}"), BarColumn(),
                  TextColumn("{task.completed}/{task.total} steps"), TimeElapsedColumn(),
                  console=err, transient=True, disable=not err.is_terminal) as bar:
        task = bar.add_task(escape(description), total=None)

        def progress(done, total):
            bar.update(task, completed=done, total=total)

        return work(progress)


def _check_report_extra():
    """Exit with the install hint when the 'report' extra is missing, without importing the report
    layer (which loads the kernels: a run has not chosen compiled or interpreted ones yet)."""
    from importlib.util import find_spec

    missing = [name for name in ("matplotlib", "plotly") if find_spec(name) is None]
    if missing:
        _fail("this command needs the 'report' extra (%s not installed): pip install 'hybridnav[report]'"
              % ", ".join(missing))


def _report_modules():
    """Import the report layer, or exit with the install hint when its extra is missing."""
    try:
        from hybridnav.report import export, html
    except ImportError as exc:
        _fail("this command needs the 'report' extra (%s): pip install 'hybridnav[report]'" % exc)
    return export, html


def _run_folder_errors():
    from hybridnav.io.csv_formats import FormatError
    from hybridnav.io.exports import ExportError
    from hybridnav.report.run_data import RunFolderError
    from hybridnav.scenario import ScenarioError

    return (FormatError, ExportError, RunFolderError, ScenarioError, OSError)


@app.command("report")
def report_command(
    run_dir: Path = typer.Argument(..., metavar="RUN_DIR", help="Run folder (solution_*.csv, gnss.csv, "
                                   "reference.csv, metrics.json, scenario.toml)."),
    out: Path = typer.Option(None, "--out", metavar="DIR", help="Output folder (default: RUN_DIR/report)."),
):
    """Rebuild the report of a run folder.

    From the run's saved outputs: report.html, the figures as PNG, map.html.
    """
    _export, html = _report_modules()
    try:
        result = _with_progress("report %s" % run_dir, lambda progress: html.build_report(run_dir, out, progress=progress))
    except _run_folder_errors() as exc:
        _fail(exc)
    err = Console(stderr=True, highlight=False, soft_wrap=True)
    for stem, reason in result["missing"]:
        err.print("figure %s not drawn: %s" % (stem, reason), markup=False)
    sys.stdout.write("%s\n%s\n" % (result["report"], result["map"]))
    for path in result["figures"]:
        sys.stdout.write("%s\n" % path)


@app.command("export")
def export_command(
    run_dir: Path = typer.Argument(..., metavar="RUN_DIR", help="Run folder."),
    formats: list[ExportFormat] = typer.Option(
        None, "--format", "-f", metavar="FORMAT",
        help="gpx, kml, geojson (drawn tracks, within 0.5 m), tsv (the seed's MATLAB logs, full rate) or "
             "geojson-points (one point per sample: large); repeat for several; default: gpx, kml, geojson, tsv."),
    out: Path = typer.Option(None, "--out", metavar="DIR", help="Output folder (default: RUN_DIR)."),
):
    """Export a run's tracks and records.

    GPX, KML, GeoJSON and the tab-separated logs of the seed's MATLAB scripts; per-sample GeoJSON
    points on request.
    """
    export, _html = _report_modules()
    chosen = [f.value for f in formats] if formats else list(export.DEFAULT_FORMATS)
    try:
        written = _with_progress("export %s" % run_dir, lambda progress: export.export_run(
            run_dir, chosen, out, progress=progress))
    except _run_folder_errors() as exc:
        _fail(exc)
    for path in written:
        sys.stdout.write("%s\n" % path)


# --- sweep (Monte Carlo and parameter grids on Dask: hybridnav.sweep) --------------------------------


@app.command("sweep")
def sweep_command(
    scenario_file: Path = typer.Argument(..., help="Scenario TOML."),
    out: Path = typer.Option(..., "--out", help="Sweep folder (resumed when it holds the same sweep)."),
    runs: int = typer.Option(1, "--runs", min=1, help="Seeds per setting combination (run.seed, run.seed+1, ...)."),
    grid: list[str] = typer.Option(None, "--set", help="KEY=V1,V2,... a swept scenario key (as for run --set); "
                                   "A:B:STEP is a range, [..] one list value; repeat for a grid."),
    workers: int = typer.Option(None, "--workers", min=1, help="Worker processes of the local Dask cluster "
                                "(default: the CPUs)."),
    scheduler: str = typer.Option(None, "--scheduler", help="An existing Dask cluster's scheduler, e.g. "
                                  "tcp://HOST:8786 (its workers must see the scenario and data files)."),
    data_dir: Path = typer.Option(None, "--data-dir", help="Folder for relative input paths (overrides run.data_dir)."),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="Run again the runs that failed last time."),
):
    """Run a grid of settings times N seeds on Dask.

    Each run is one Dask task; results.csv, summary.json and drift plots go to --out, which a
    repeated command resumes.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from hybridnav import sweep as sw
    from hybridnav.io.run_folder import RunFolderError
    from hybridnav.scenario import ScenarioError

    if workers is not None and scheduler is not None:
        _fail("--workers and --scheduler: choose one (a local cluster of K processes, or an existing cluster)")
    err = Console(stderr=True, highlight=False, soft_wrap=True)
    try:
        plan = sw.Sweep(scenario_file, grid or [], runs, out, data_dir=data_dir)
    except (sw.SweepError, ScenarioError) as exc:
        _fail(exc)
    with Progress(TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TextColumn("runs, {task.fields[failed]} "
                  "failed"), TimeRemainingColumn(), console=err, disable=not err.is_terminal) as bar:
        task = bar.add_task("sweep", total=len(plan.tasks), failed=0)

        def progress(done, failed, total):
            bar.update(task, completed=done, total=total, failed=failed)

        def on_cluster(client):
            bar.console.print("dask dashboard: %s" % client.dashboard_link, markup=False, highlight=False)

        try:
            with plan:
                outcome = sw.run_sweep(plan, scheduler=scheduler, workers=workers or sw.default_workers(),
                                       retry_failed=retry_failed, progress=progress, on_cluster=on_cluster)
        except (sw.SweepError, RunFolderError) as exc:
            bar.stop()
            _fail(exc)
    err.print("sweep %s: %d runs in %d combination(s): %d run now, %d already stored, %d failed (%.1f s)" % (
        out, len(plan.tasks), len(plan.combos), outcome["ran"], outcome["skipped"], outcome["failed"],
        outcome["elapsed_s"]), markup=False)
    for combo in outcome["summary"]["combinations"]:
        for error in combo["errors"]:
            err.print("failed: %s: %s" % (", ".join(combo["settings"].values()) or "(base)", error), markup=False)
    sys.stdout.write("%s\n%s\n" % (Path(out) / sw.RESULTS_FILE, Path(out) / sw.SUMMARY_FILE))


# --- calibrate six-position | static, allan (IMU logs: runner/imu_logs.py) ------------------------

calibrate_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None,
                            help="Accelerometer calibration and static biases from IMU logs.")
app.add_typer(calibrate_app, name="calibrate")


class ImuFormat(str, enum.Enum):
    generic = "generic"
    raw_timetag = "raw_timetag"
    rosbag = "rosbag"


_FORMAT_HELP = ("The log's format (as the scenario's imu.format): generic (a generic IMU CSV, docs/formats.md), "
                "raw_timetag (raw CSV + RTKLIB TIMETAG), rosbag (sensor_msgs/Imu on --topic).")
_COLUMNS_HELP = ("Generic CSV: the file's header name of canonical columns, e.g. --columns "
                 "t_s=time_ms,acc_x_mps2=ax (as imu.columns; repeat or comma-separate).")
_UNITS_HELP = "Generic CSV: units, e.g. --units time=ms,acc=g,gyro=degps (as imu.units)."
_ACC_STD_HELP = "Still: every accelerometer axis's moving std below this [m/s^2]."
_GYRO_STD_HELP = "Still: every gyro axis's moving std below this [deg/s]."
_WINDOW_HELP = "The moving window of the stillness test [s]."

# The options of a command that reads one IMU log (calibrate six-position, calibrate static, allan):
# one definition each, shared by those commands.
_IMU_FORMAT_OPTION = typer.Option(ImuFormat.generic, "--format", metavar=_choices(ImuFormat), help=_FORMAT_HELP)
_IMU_COLUMNS_OPTION = typer.Option(None, "--columns", metavar="COLUMN=HEADER", help=_COLUMNS_HELP)
_IMU_UNITS_OPTION = typer.Option(None, "--units", metavar="QUANTITY=UNIT", help=_UNITS_HELP)
_IMU_TOPIC_OPTION = typer.Option(None, "--topic", help="ROS bag: the sensor_msgs/Imu topic.")
_IMU_TAG_FILE_OPTION = typer.Option(None, "--tag-file", metavar="FILE", help="raw_timetag: the TIMETAG (default LOG.tag).")
_IMU_RATE_OPTION = typer.Option(None, "--rate-hz", min=0.001, help="Sampling rate (default: the log's median step).")
_LOG_START_OPTION = typer.Option(None, "--start-s", help="Use the samples from this many seconds after the first.")
_LOG_END_OPTION = typer.Option(None, "--end-s", help="... up to this many seconds after the first.")
_STILL_WINDOW_OPTION = typer.Option(1.0, "--window-s", help=_WINDOW_HELP)
_STILL_ACC_STD_OPTION = typer.Option(0.05, "--acc-std-max", help=_ACC_STD_HELP)
_STILL_GYRO_STD_OPTION = typer.Option(0.5, "--gyro-std-max", help=_GYRO_STD_HELP)


def _pairs(values, option):
    """``KEY=VALUE`` items of a repeated, comma-separated option as a dict (a usage error names the item)."""
    out = {}
    for value in values or ():
        for item in value.split(","):
            key, sep, val = item.partition("=")
            if not sep or not key.strip() or not val.strip():
                _fail("%s %r: expected KEY=VALUE (see hybridnav calibrate --help)" % (option, item))
            out[key.strip()] = val.strip()
    return out


def _angles_option(text, option):
    """Three finite numbers ``A,B,C`` of an option (a usage error names the option and the value)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        _fail("%s %r: expected three numbers ROLL,PITCH,YAW [deg]" % (option, text))
    return values


def _read_imu_log(path, fmt, columns, units, topic, tag_file, rate_hz, start_s=None, end_s=None):
    """A whole IMU log as arrays (:func:`hybridnav.runner.imu_logs.load_imu_arrays`), a progress bar
    while it is read; exit 2 naming the problem."""
    from hybridnav.runner.imu_logs import load_imu_arrays

    try:
        log = _with_progress("reading %s" % path, lambda progress: load_imu_arrays(
            path, fmt.value, _pairs(columns, "--columns"), _pairs(units, "--units"), topic, tag_file, rate_hz,
            progress=progress))
        return log.window(start_s, end_s) if start_s is not None or end_s is not None else log
    except _runner_errors() as exc:
        _fail(exc)


def _hold_rules(window_s, acc_std_max, gyro_std_max, min_hold_s=20.0):
    from hybridnav.sensors.six_position import HoldRules, SixPositionError

    try:
        return HoldRules(window_s=window_s, acc_std_max_mps2=acc_std_max, gyro_std_max_degps=gyro_std_max,
                         min_hold_s=min_hold_s)
    except SixPositionError as exc:
        _fail(exc)


def _site_gravity(lat_deg, alt_m):
    from hybridnav.core.constants import STANDARD_GRAVITY_MPS2, deg_to_rad
    from hybridnav.core.earth import normal_gravity

    return STANDARD_GRAVITY_MPS2 if lat_deg is None else normal_gravity(deg_to_rad(lat_deg), alt_m)


@calibrate_app.command("six-position")
def calibrate_six_position(
    logs: list[Path] = typer.Argument(None, metavar="[LOG...]", help="One log of the six holds, or several logs."),
    out: Path = typer.Option(..., "--out", metavar="FILE", help="Calibration JSON to write (docs/formats.md)."),
    live: Path = typer.Option(None, "--live", metavar="DEVICE-SCENARIO",
                              help="Guide a person through the six positions on a live IMU of this device "
                                   "scenario (instead of logs)."),
    imu: str = typer.Option(None, "--imu", metavar="NAME", help="--live: the IMU to calibrate (default: the only one)."),
    samples: int = typer.Option(10000, "--samples", min=1,
                                help="--live: still samples averaged per position (the seed's 10,000)."),
    timeout_s: float = typer.Option(None, "--timeout-s", min=0.0, help="--live: give up after this long [s]."),
    fmt: ImuFormat = _IMU_FORMAT_OPTION,
    columns: list[str] = _IMU_COLUMNS_OPTION,
    units: list[str] = _IMU_UNITS_OPTION,
    topic: str = _IMU_TOPIC_OPTION,
    tag_file: Path = _IMU_TAG_FILE_OPTION,
    rate_hz: float = _IMU_RATE_OPTION,
    lat_deg: float = typer.Option(None, "--lat-deg", min=-90.0, max=90.0,
                                  help="Latitude of the test site: g from WGS84 normal gravity (default: standard gravity 9.80665)."),
    alt_m: float = typer.Option(0.0, "--alt-m", help="Ellipsoidal height of the test site [m] (with --lat-deg)."),
    window_s: float = _STILL_WINDOW_OPTION,
    acc_std_max: float = _STILL_ACC_STD_OPTION,
    gyro_std_max: float = _STILL_GYRO_STD_OPTION,
    min_hold_s: float = typer.Option(20.0, "--min-hold-s", help="A hold is at least this long, still, on one face [s]."),
    device: str = typer.Option(None, "--device", help="Provenance: the IMU's name or serial number."),
):
    """Calibrate an accelerometer from six static holds.

    Finds the still stretches (moving std over --window-s below --acc-std-max m/s^2 on every
    accelerometer axis and --gyro-std-max deg/s on every gyro axis; defaults 1 s, 0.05, 0.5), the
    face of each (the axis within 25.8 deg of vertical), keeps those of at least --min-hold-s
    (20 s) and averages all of each.  Writes the seed's offset and scale per axis and the
    least-squares model (offset, scale, cross-axis misalignment, residuals).  Refuses, naming
    the position, a missing position, a hold that moved, two holds on one face.
    """
    import dataclasses

    from hybridnav.sensors.calibration import CalibrationError, save_calibration
    from hybridnav.sensors.six_position import calibration_from_holds, six_position_holds

    rules = _hold_rules(window_s, acc_std_max, gyro_std_max, min_hold_s)
    if live is not None:
        if logs:
            _fail("give either LOG... or --live DEVICE-SCENARIO, not both")
        _calibrate_live(live, imu, samples, timeout_s, rules, _site_gravity(lat_deg, alt_m), device, out)
        return
    if not logs:
        _fail("no LOG given (or --live DEVICE-SCENARIO for a guided calibration on a live IMU)")
    arrays = [_read_imu_log(path, fmt, columns, units, topic, tag_file, rate_hz) for path in logs]
    try:
        holds = six_position_holds([(str(a.path), a.t_s, a.acc_mps2, a.gyro_radps, a.rate_hz) for a in arrays], rules)
        cal = calibration_from_holds(holds, _site_gravity(lat_deg, alt_m))
        if device is not None:
            cal = dataclasses.replace(cal, device=device)
        save_calibration(out, cal)
    except (CalibrationError, OSError) as exc:
        _fail(exc)
    rows = [[p, h.source, "%.1f" % h.start_s, "%.1f" % h.end_s, "%d" % h.n_samples]
            + ["%.5f" % v for v in h.acc_mean_mps2] for p, h in holds.items()]
    console = Console()
    _print_in_full("holds (%s)" % rules.describe(), _text_table(
        ["position", "log", "from [s]", "to [s]", "samples", "mean x [m/s^2]", "mean y", "mean z"], rows, 2), console)
    ls = cal.least_squares
    rows = [[axis, "%.6f" % cal.offset_mps2[k], "%.6f" % cal.scale[k], "%.6f" % ls.offset_mps2[k], "%.6f" % ls.scale[k]]
            + ["%.6f" % ls.misalignment[k][j] for j in range(3)] for k, axis in enumerate("xyz")]
    _print_in_full("calibration (g = %.5f m/s^2): seed's offset and scale; least squares, residual RMS %.2g m/s^2"
                   % (cal.g_mps2, ls.residual_rms_mps2), _text_table(
                       ["axis", "offset [m/s^2]", "scale", "LS offset", "LS scale", "LS mis. x", "LS mis. y",
                        "LS mis. z"], rows, 1), console)
    sys.stdout.write("calibration: %s\n" % out)


def _calibrate_live(scenario_path, imu_name, samples, timeout_s, rules, g_mps2, device, out):
    """``calibrate six-position --live``: the guide's instructions and a progress bar per hold (plain
    lines when stdout is not a terminal); Ctrl-C / SIGTERM end it cleanly (exit 2, nothing written)."""
    import dataclasses
    import signal
    import threading

    from rich.progress import BarColumn, Progress, TextColumn

    from hybridnav.live.devices import DeviceError
    from hybridnav.live.guided_calibration import GuidedCalibrationError, imu_device, run_guided_calibration
    from hybridnav.sensors.calibration import CalibrationError, save_calibration
    from hybridnav.sensors.six_position import SixPositionError, SixPositionGuide

    scenario, _text = _load_for_run(scenario_path, None, ())
    try:
        spec = imu_device(scenario, imu_name)
        guide = SixPositionGuide(spec.rate_hz or 50.0, samples_per_position=samples, rules=rules)
    except (DeviceError, SixPositionError) as exc:
        _fail(exc)
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    terminal = sys.stdout.isatty()
    console = Console()
    state = {"bar": None, "task": None, "position": None}

    def on_event(text):
        sys.stderr.write(text + "\n")

    def on_status(st):
        if st.warning:
            sys.stdout.write("warning: %s\n" % st.warning)
        if st.state in ("place", "moved") and st.position != state["position"]:
            state["position"] = st.position
            sys.stdout.write("next: %s\n" % st.instruction)
        if st.state in ("next", "finished"):
            sys.stdout.write("held: %s (%d samples)\n" % (st.position, st.needed))
            state["position"] = None
        if terminal:
            if state["bar"] is None:
                state["bar"] = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                                        console=console, transient=True)
                state["bar"].start()
                state["task"] = state["bar"].add_task("hold", total=st.needed)
            state["bar"].update(state["task"], completed=st.done, description="holding %s" % (st.position or ""))
        elif st.state == "holding" and st.done and st.done % max(1, st.needed // 10) == 0:
            sys.stdout.write("holding %s: %d/%d\n" % (st.position, st.done, st.needed))
        sys.stdout.flush()

    try:
        sys.stdout.write("six-position calibration of %s on %s (%s): %d still samples per position\nnext: %s\n"
                         % (spec.name, spec.port, spec.protocol, samples, guide.instruction()))
        sys.stdout.flush()
        state["position"] = guide.position
        run_guided_calibration(spec, guide, on_status=on_status, on_event=on_event, stop=stop, timeout_s=timeout_s)
        cal = guide.result(g_mps2)
        if device is not None:
            cal = dataclasses.replace(cal, device=device)
        save_calibration(out, cal)
    except KeyboardInterrupt:
        _fail("interrupted: nothing written")
    except (GuidedCalibrationError, SixPositionError, CalibrationError, OSError) as exc:
        _fail(exc)
    finally:
        signal.signal(signal.SIGTERM, previous)
        if state["bar"] is not None:
            state["bar"].stop()
    rows = [[axis, "%.6f" % cal.offset_mps2[k], "%.6f" % cal.scale[k]] for k, axis in enumerate("xyz")]
    _print_in_full("calibration (g = %.5f m/s^2), restarted holds: %s" % (
        cal.g_mps2, ", ".join("%s %d" % (p, n) for p, n in guide.restarts.items() if n) or "none"),
        _text_table(["axis", "offset [m/s^2]", "scale"], rows, 1), console)
    sys.stdout.write("calibration: %s\n" % out)


@calibrate_app.command("static")
def calibrate_static(
    log: Path = typer.Argument(..., metavar="LOG", help="An IMU log standing still (or a still stretch of it)."),
    fmt: ImuFormat = _IMU_FORMAT_OPTION,
    columns: list[str] = _IMU_COLUMNS_OPTION,
    units: list[str] = _IMU_UNITS_OPTION,
    topic: str = _IMU_TOPIC_OPTION,
    tag_file: Path = _IMU_TAG_FILE_OPTION,
    rate_hz: float = _IMU_RATE_OPTION,
    start_s: float = _LOG_START_OPTION,
    end_s: float = _LOG_END_OPTION,
    lat_deg: float = typer.Option(None, "--lat-deg", min=-90.0, max=90.0, help="Latitude of the site [deg]."),
    alt_m: float = typer.Option(None, "--alt-m", help="Ellipsoidal height of the site [m] (default 0, or the scenario's)."),
    scenario_file: Path = typer.Option(None, "--scenario", metavar="SCENARIO", help="Take the latitude and height "
                                       "from this scenario: its [trajectory] start, else its GNSS log's first fix."),
    window_s: float = _STILL_WINDOW_OPTION,
    acc_std_max: float = _STILL_ACC_STD_OPTION,
    gyro_std_max: float = _STILL_GYRO_STD_OPTION,
):
    """Gyro and accelerometer biases of an IMU standing still.

    Prints each axis's mean and standard deviation (and the mean's standard error), the
    specific force's magnitude against WGS84 normal gravity at the site, and the earth-rate
    check (the mean rate along the vertical against 15.04 deg/h x sin(latitude)).  The stretch
    must be still (moving std below --acc-std-max and --gyro-std-max over --window-s).
    """
    from hybridnav.core.constants import deg_to_rad, degph_to_radps, g_to_mps2
    from hybridnav.sensors.static_bias import StaticError, static_biases

    if lat_deg is None and scenario_file is None:
        _fail("calibrate static: give the site's latitude (--lat-deg) or a scenario (--scenario)")
    if lat_deg is None:
        lat_deg, scenario_alt_m = _scenario_site(scenario_file)
        alt_m = scenario_alt_m if alt_m is None else alt_m
    alt_m = 0.0 if alt_m is None else alt_m
    rules = _hold_rules(window_s, acc_std_max, gyro_std_max)
    a = _read_imu_log(log, fmt, columns, units, topic, tag_file, rate_hz, start_s, end_s)
    try:
        r = static_biases(a.t_s, a.acc_mps2, a.gyro_radps, a.rate_hz, deg_to_rad(lat_deg), alt_m, rules, str(log))
    except StaticError as exc:
        _fail(exc)
    degph = degph_to_radps(1.0)
    mg = g_to_mps2(1e-3)
    rows = [["gyro %s" % ax, "%.3f" % (r.gyro_mean_radps[k] / degph), "%.3f" % (r.gyro_std_radps[k] / degph),
             "%.3f" % (r.gyro_mean_sigma_radps[k] / degph), "deg/h"] for k, ax in enumerate("xyz")]
    rows += [["acc %s" % ax, "%.3f" % (r.acc_mean_mps2[k] / mg), "%.3f" % (r.acc_std_mps2[k] / mg),
              "%.4f" % (r.acc_mean_sigma_mps2[k] / mg), "mg"] for k, ax in enumerate("xyz")]
    console = Console()
    _print_in_full("%s: %d still samples over %.1f s at %.6g Hz" % (log, r.n_samples, r.duration_s, a.rate_hz),
                   _text_table(["axis", "mean", "std", "std of mean", "unit"], rows, 1), console)
    sys.stdout.write("gravity: |mean specific force| %.5f m/s^2, normal gravity %.5f m/s^2 at %.5f deg, %.1f m: "
                     "difference %+.5f m/s^2 (%+.3f mg)\n" % (r.gravity_mps2, r.normal_gravity_mps2, lat_deg, alt_m,
                                                              r.gravity_error_mps2, r.gravity_error_mps2 / mg))
    sys.stdout.write("earth rate: vertical part expected %.3f deg/h (15.041 x sin %.3f deg), measured %.3f deg/h "
                     "along the mean specific force, std of mean %.3f deg/h: %s\n" % (
                         r.earth_rate_up_radps / degph, lat_deg, r.gyro_up_radps / degph,
                         max(r.gyro_mean_sigma_radps) / degph, _earth_rate_verdict(r)))


def _earth_rate_verdict(r):
    """What the earth-rate check says: hidden by the noise, matched, or hidden by the gyro bias."""
    from hybridnav.core.constants import degph_to_radps

    sigma = max(r.gyro_mean_sigma_radps)
    excess = r.gyro_up_radps - r.earth_rate_up_radps
    if abs(excess) > 3.0 * sigma and abs(excess) > abs(r.earth_rate_up_radps):
        return ("the gyro bias along the vertical, %.3f deg/h, is above the earth rate: this gyro cannot sense it"
                % (excess / degph_to_radps(1.0)))
    if not r.earth_rate_resolved:
        return "below the noise of this stretch: the check cannot see it (a longer still log)"
    if abs(excess) <= 3.0 * sigma:
        return "matches (within 3 standard errors)"
    return "off by %.3f deg/h (%.1f standard errors): a gyro bias of that size" % (
        excess / degph_to_radps(1.0), abs(excess) / sigma)


def _scenario_site(scenario_file):
    """(latitude [deg], height [m]) of a scenario: its trajectory's start, else its GNSS log's first fix."""
    from hybridnav.runner.sources import read_gnss

    scenario, _text = _load_for_run(scenario_file, None, ())
    if scenario.trajectory is not None:
        start = scenario.trajectory.start
        return start.lat_deg, start.alt_hae_m
    if scenario.gnss.source != "file":
        _fail("%s: no [trajectory] and no GNSS log (gnss.file) to take the latitude from: give --lat-deg" % scenario_file)
    try:
        fixes = read_gnss(scenario).fixes
    except _runner_errors() as exc:
        _fail(exc)
    fix = next((f for f in fixes if f.lat_deg is not None), None)
    if fix is None:
        _fail("%s: gnss.file has no fix with a position: give --lat-deg" % scenario_file)
    return fix.lat_deg, fix.alt_hae_m if fix.alt_hae_m is not None else 0.0


@app.command("allan")
def allan_command(
    log: Path = typer.Argument(..., metavar="LOG", help="An IMU log standing still (the longer the better: hours)."),
    out: Path = typer.Option(..., "--out", metavar="DIR", help="Folder for imu_noise.toml, allan.csv, allan.json, allan.png."),
    fmt: ImuFormat = _IMU_FORMAT_OPTION,
    columns: list[str] = _IMU_COLUMNS_OPTION,
    units: list[str] = _IMU_UNITS_OPTION,
    topic: str = _IMU_TOPIC_OPTION,
    tag_file: Path = _IMU_TAG_FILE_OPTION,
    rate_hz: float = _IMU_RATE_OPTION,
    start_s: float = _LOG_START_OPTION,
    end_s: float = _LOG_END_OPTION,
    mounting_deg: str = typer.Option(
        "0,0,0", "--mounting-deg", metavar="ROLL,PITCH,YAW",
        help="The scenario's imu.mounting_deg: the gyro densities are written per vehicle axis, the log's axes "
             "turned by it."),
    misalignment_deg: str = typer.Option(
        "0,0,0", "--misalignment-deg", metavar="ROLL,PITCH,YAW",
        help="... and its imu.misalignment_deg (added angle by angle, as the scenario does)."),
):
    """Allan deviation of a still IMU log and its noise keys.

    Overlapping Allan deviation (allantools), a fit of white noise (slope -1/2), a Gauss-Markov
    bias (its top: slope 0) and rate random walk (+1/2), and DIR/imu_noise.toml: an
    [imu.filter.ins15] table (gyro_arw_degps_rthz, accel_vrw_ug_rthz, gyro_bias_instability_degph,
    accel_bias_instability_ug, bias_tau_s) as measured, ready to paste; the curves in allan.csv
    and allan.json, the figure in allan.png (docs/formats.md, 'Allan deviation').
    """
    from hybridnav.sensors.allan import AllanError, allan_analysis, ins15_noise_keys, key_text, write_allan_files
    from hybridnav.sensors.imu_log import mounting_angles_deg

    _check_report_extra()
    angles_deg = mounting_angles_deg(_angles_option(mounting_deg, "--mounting-deg"),
                                     _angles_option(misalignment_deg, "--misalignment-deg"))
    a = _read_imu_log(log, fmt, columns, units, topic, tag_file, rate_hz, start_s, end_s)
    try:
        result = _with_progress("Allan deviation", lambda progress: allan_analysis(
            a.acc_mps2, a.gyro_radps, a.rate_hz, str(log), progress=progress))
        files = write_allan_files(result, out, angles_deg)
        from hybridnav.report.allan_figure import write_allan_png

        files.append(write_allan_png(result, Path(out) / "allan.png"))
    except (AllanError, OSError) as exc:
        _fail(exc)
    keys, notes = ins15_noise_keys(result, angles_deg)
    err = Console(stderr=True, highlight=False, soft_wrap=True)
    sys.stdout.write("[imu.filter.ins15] from %s (%d samples, %.1f s):\n" % (log, result.n_samples,
                                                                             result.n_samples / result.rate_hz))
    for key, value in keys.items():
        sys.stdout.write("  %s = %s\n" % (key, key_text(value)))
    for note in notes:
        err.print("note: " + note, markup=False)
    for path in files:
        sys.stdout.write("%s\n" % path)


def main():
    """The ``hybridnav`` command: this process is the command's own, so on a cold numba cache a short
    run may go interpreted (:func:`_choose_jit`); ``app`` called in another program never does."""
    global _OWN_PROCESS
    _OWN_PROCESS = True
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
