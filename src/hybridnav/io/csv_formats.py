"""The project's CSV files (docs/formats.md): IMU, GNSS, reference trajectory, solution.

Every format is one header line of unit-bearing column names (conventions in :mod:`hybridnav`)
followed by one comma-separated row per epoch.  A format declares required columns (they must be
in the header; writers put them first, in this order), optional columns (known names, may be
absent or empty) and the *key* columns whose values must be finite for a row to be accepted.
Extra columns may follow; an unknown extra column must end in a unit suffix
(:data:`UNIT_SUFFIXES`) or be one of the known unit-less names (:data:`UNITLESS_NAMES`).

Reading policy (explicit, like the NMEA reader's): structural problems (no header, a missing
required column, a duplicated or unit-less unknown column) raise :class:`FormatError` naming the
file, line and column.  A bad row is *rejected*: counted and reported in :class:`ReadReport`
with its line number and reason (wrong column count, non-numeric field, non-finite key value
or, in the IMU and GNSS inputs, an infinite value in any column, time going backwards or
repeated), and reading goes on; ``strict=True`` raises on the first one instead.  A row whose
``t_s`` is not greater than that of every row accepted before it is rejected (time backwards or
duplicate), so a single glitch stamped far in the future rejects the rows after it until time
passes it again: the report's first rejected line points at it.
Empty fields in optional columns read as NaN (the missing value).  Lines end at "\\n" or
"\\r\\n" (a lone "\\r" ends no line: line N follows the (N-1)th "\\n"); a UTF-8 byte order
mark and blank lines before the header are skipped; a byte that is not UTF-8 raises
:class:`FormatError` naming its line.

The generic IMU CSV in the user's units: :func:`iter_imu_csv` (and :func:`read_imu_csv`, the
whole file) also takes each quantity in another unit, named by the column's suffix (``t_ms``,
``acc_x_g``, ``gyro_x_degps``, ``mag_x_gauss``, ``roll_deg``, ``speed_kmph``: :data:`IMU_UNITS`)
or by a caller's mapping of header names and units (a scenario's), and yields the canonical SI
columns, converted at the edge with the named converters of :mod:`hybridnav.core.constants`.

Reading in chunks: :func:`iter_csv` reads a file block by block (``chunk_rows`` lines at a time,
incrementally from disk) and yields a :class:`CsvTable` per block; the time rule carries across
blocks, so the chunks are :func:`read_csv`'s table bit for bit, and :func:`read_csv` is that
iterator read to the end (one implementation).  Memory: one block and its arrays, plus the
rejected rows.  A block whose rows are all well formed is parsed by numpy's C reader
(:func:`numpy.loadtxt`); a block with a malformed row is parsed row by row so that each bad
row can be named.  :func:`last_row_t_s` reads only the header and the file's tail.

Writing: :class:`CsvWriter` writes a file chunk by chunk (:func:`write_csv` is one chunk through
it): one header line, then one line per row, each column in its printf format
(:meth:`CsvFormat.number_format`), NaN as an empty field.  The bytes are exactly those of
Python's ``"%.6f" % x`` (etc.): a compiled formatter (:func:`format_rows`, numba) rounds the
exact binary value as CPython does, and a row holding a value it cannot vouch for (beyond 2**53
after scaling, or a "%g" exponent beyond the exact float64 powers of ten; none on the real car
drive) is formatted by Python's ``%`` itself.  The bytes go to a temporary file in the same
folder, moved into place with :func:`os.replace` at close, so a reader never sees a
half-written file, and an error while writing leaves any old file as it was.  Memory: the chunk
given plus a buffer of 8,192 rows.  Measured on this machine (2 shared cores, other work
running: load average 1.9-5.4), best of 9 (``benchmarks/csv_write.py``): the car drive's
53,720-row, 16-column solution (9.9 MB) writes in 0.040-0.096 s, against 0.48-0.97 s for the
per-row ``%`` writer it replaced in the same runs (8.6-12.3x); a synthetic 54,860-row solution,
7.8-10.5x.  240,000 IMU rows (22 MB) write in 0.12 s and read in 0.57 s.  The formatter
compiles once, 9.8-13.3 s, then loads from numba's cache in about 0.4 s.  It is compiled under
:mod:`hybridnav.core._jit`'s switch: with ``HYBRIDNAV_NO_JIT=1`` (or without numba) the same
functions run as plain Python and numba is not imported: the same bytes, at about 140 us a
7-column row (30x slower than Python's ``%``).
"""

import gzip
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from hybridnav.core._jit import ENABLED as JIT_ENABLED
from hybridnav.sensors.imu_units import (
    IMU_BY_NAME,
    IMU_CANONICAL,
    IMU_STEMS,
    IMU_TO_SI,
    IMU_UNITS,
    check_imu_mapping,
)

#: Suffixes an extra (unknown) column must end with, so its unit is never a guess.
UNIT_SUFFIXES = (
    "_s", "_m", "_m2", "_mps", "_mps2", "_m2ps2", "_radps", "_degps", "_rad", "_rad2", "_deg",
    "_ut", "_hz", "_degc", "_pa", "_hpa", "_g", "_count", "_flag", "_ratio",
)
#: Known unit-less column names accepted as extras.
UNITLESS_NAMES = (
    "fix_quality", "update", "counter", "num_sats", "hdop", "vdop", "pdop", "valid", "segment",
)


class FormatError(ValueError):
    """A file does not follow its format; the message names the file, line and column.

    Attributes ``path``, ``line`` (1-based, or None) and ``column`` (name, or None) repeat what
    the message says, for callers that want to point at it.
    """

    def __init__(self, message, path=None, line=None, column=None):
        where = str(path) if path is not None else "<data>"
        if line is not None:
            where += ":%d" % line
        if column is not None:
            where += " column %r" % column
        super().__init__("%s: %s" % (where, message))
        self.path = path
        self.line = line
        self.column = column


class RejectedRow:
    """One rejected data row: its 1-based line number in the file and why."""

    __slots__ = ("line", "reason", "detail")

    #: The reasons a row can be rejected (the keys of :attr:`ReadReport.counts`).
    REASONS = ("column_count", "non_numeric", "non_finite", "time_backwards", "time_duplicate")

    def __init__(self, line, reason, detail=""):
        self.line = line
        self.reason = reason
        self.detail = detail

    def __repr__(self):
        return "RejectedRow(line=%d, reason=%r, detail=%r)" % (self.line, self.reason, self.detail)


class ReadReport:
    """What a reader accepted and rejected.

    Attributes
    ----------
    path : Path or None
    n_rows : int
        Data rows seen (blank lines after the header are not rows).
    n_accepted : int
    rejected : list of RejectedRow
        In line order (whatever the reason).
    """

    def __init__(self, path, n_rows, rejected):
        self.path = path
        self.n_rows = n_rows
        self.rejected = sorted(rejected, key=lambda r: r.line)
        self.n_accepted = n_rows - len(self.rejected)

    def add_block(self, n_rows, rejected):
        """Count the rows of the next block of the file (``rejected``: its rejections, in line order).

        The readers call it as they go (:class:`CsvChunks`); the report is then the file's so far.
        """
        self.n_rows += n_rows
        self.rejected.extend(rejected)
        self.n_accepted = self.n_rows - len(self.rejected)

    @property
    def counts(self):
        """Rejections per reason, every reason present (0 when none)."""
        out = {reason: 0 for reason in RejectedRow.REASONS}
        for row in self.rejected:
            out[row.reason] += 1
        return out

    def summary(self, max_lines=5):
        """One line for logs: accepted/total and the first rejected lines per reason."""
        text = "%s: %d of %d rows accepted" % (self.path, self.n_accepted, self.n_rows)
        if not self.rejected:
            return text
        parts = []
        for reason, count in self.counts.items():
            if count:
                lines = [str(r.line) for r in self.rejected if r.reason == reason][:max_lines]
                more = ", ..." if count > max_lines else ""
                parts.append("%d %s (lines %s%s)" % (count, reason.replace("_", " "), ", ".join(lines), more))
        return text + "; rejected " + "; ".join(parts)


class CsvFormat:
    """A CSV format: its name, required and optional columns, key columns and number formats.

    Parameters
    ----------
    name : str
        Shown in error messages ("IMU CSV").
    required : tuple of str
        Columns that must be in the header (writers put them first, in this order).
    optional : tuple of str
        Known columns that may be absent or empty.
    key : tuple of str
        Columns whose values must be finite for a row to be accepted (the first is ``t_s``).
    reject_inf : bool
        An infinite value in any column rejects the row as non-finite (the input formats: a
        user's log holds no infinite measurement, and an ``inf`` fix quality or velocity would
        reach the filters); NaN outside the key columns stays the missing value.
    """

    def __init__(self, name, required, optional=(), key=("t_s",), reject_inf=False):
        self.name = name
        self.required = tuple(required)
        self.optional = tuple(optional)
        self.key = tuple(key)
        self.reject_inf = bool(reject_inf)

    @property
    def known(self):
        return self.required + self.optional

    def number_format(self, column):
        """The printf format a writer uses for a column (round trips to the stated precision)."""
        if column == "t_s":
            return "%.6f"  # microseconds; POSIX times near 1.3e9 s keep ~0.2 us in float64
        if column in ("lat_deg", "lon_deg"):
            return "%.10f"  # 1e-10 deg is about 10 um
        if column in ("update", "fix_quality", "counter", "num_sats", "segment"):
            return "%.0f"  # integers (NaN, like every column, is written as an empty field)
        for suffix, fmt in _UNIT_FORMATS:
            if column.endswith(suffix):
                return fmt
        return "%.10g"


#: Fixed decimals by unit suffix, finer than any sensor or filter resolves (and what makes the
#: full-rate files compress: no noise digits): 0.1 mm, 10 um/s, 1 um/s^2 (0.1 ug), 1e-9 rad/s
#: (0.0002 deg/h), 1e-9 rad, 1e-7 deg, 0.1 nT.  Other columns: ten significant digits.
_UNIT_FORMATS = (("_mps2", "%.6f"), ("_mps", "%.5f"), ("_radps", "%.9f"), ("_rad", "%.9f"),
                 ("_deg", "%.7f"), ("_ut", "%.4f"), ("_m", "%.4f"))


#: Generic IMU log.  Body axes forward-right-down, specific force (about -9.81 m/s^2 on z level
#: and still); roll/pitch/yaw are the device's AHRS output in the convention the scenario states;
#: ``speed_mps`` an odometer's (wheel) forward speed.  These are the canonical (SI) names; other
#: units are read by :func:`iter_imu_csv` (:data:`IMU_UNITS`).
IMU_CSV = CsvFormat(
    "IMU CSV",
    required=("t_s", "acc_x_mps2", "acc_y_mps2", "acc_z_mps2", "gyro_x_radps", "gyro_y_radps", "gyro_z_radps"),
    optional=("mag_x_ut", "mag_y_ut", "mag_z_ut", "roll_rad", "pitch_rad", "yaw_rad", "speed_mps"),
    key=("t_s", "acc_x_mps2", "acc_y_mps2", "acc_z_mps2", "gyro_x_radps", "gyro_y_radps", "gyro_z_radps"),
    reject_inf=True,
)

#: Generic GNSS fixes.  ``alt_hae_m`` may be empty (a 2D fix); lat/lon must be present.
GNSS_CSV = CsvFormat(
    "GNSS CSV",
    required=("t_s", "lat_deg", "lon_deg", "alt_hae_m"),
    optional=("vel_north_mps", "vel_east_mps", "vel_down_mps", "sigma_north_m", "sigma_east_m",
              "sigma_down_m", "fix_quality", "num_sats", "hdop",
              "sigma_vel_north_mps", "sigma_vel_east_mps", "sigma_vel_down_mps"),
    key=("t_s", "lat_deg", "lon_deg"),
    reject_inf=True,
)

#: Reference trajectory (the simulator's truth is one), position at the reference point.
REFERENCE_CSV = CsvFormat(
    "reference CSV",
    required=("t_s", "lat_deg", "lon_deg", "alt_hae_m"),
    optional=("vel_north_mps", "vel_east_mps", "vel_down_mps", "roll_deg", "pitch_deg", "yaw_deg"),
    key=("t_s", "lat_deg", "lon_deg", "alt_hae_m"),
)

#: One filter's output, one row per IMU sample (after any update at it); position at the IMU.  The optional
#: ``segment`` (0, then + 1 at each restart of the filter) is written when the IMU's log may be split.
SOLUTION_CSV = CsvFormat(
    "solution CSV",
    required=("t_s", "lat_deg", "lon_deg", "alt_hae_m", "vel_north_mps", "vel_east_mps", "vel_down_mps",
              "roll_deg", "pitch_deg", "yaw_deg", "update",
              "sigma_north_m", "sigma_east_m", "sigma_down_m", "acc_north_mps2", "acc_east_mps2"),
    optional=("segment",),
    key=("t_s", "lat_deg", "lon_deg", "alt_hae_m"),
)

FORMATS = {"imu": IMU_CSV, "gnss": GNSS_CSV, "reference": REFERENCE_CSV, "solution": SOLUTION_CSV}

#: Quantities every generic IMU CSV has (all their axes), whose values must be finite.
_IMU_KEY_QUANTITIES = ("time", "acc", "gyro")


class CsvTable:
    """Columns read from a CSV file: ``table["t_s"]`` is a float64 array, one entry per accepted row.

    Attributes
    ----------
    columns : dict of str to numpy.ndarray
        Every header column, in header order (optional columns absent from the file are absent here).
    lines : numpy.ndarray of int
        The 1-based file line of each accepted row.
    report : ReadReport
    """

    def __init__(self, columns, lines, report):
        self.columns = columns
        self.lines = lines
        self.report = report

    def __getitem__(self, name):
        return self.columns[name]

    def __contains__(self, name):
        return name in self.columns

    def __len__(self):
        return len(self.lines)

    def get(self, name, default=None):
        return self.columns.get(name, default)


def _check_name(fmt, name, seen, path, line):
    """One header name: not empty, not seen before (``seen`` is updated)."""
    if not name:
        raise FormatError("empty column name in the header of a %s" % fmt.name, path, line)
    if name in seen:
        raise FormatError("column appears twice in the header", path, line, name)
    seen.add(name)


def _check_extra(fmt, name, path, line):
    """An unknown column must carry a unit suffix or be a known unit-less name."""
    if name not in UNITLESS_NAMES and not name.endswith(UNIT_SUFFIXES):
        raise FormatError(
            "unknown column without a unit suffix (a %s has %s; extra columns must end in one of %s)"
            % (fmt.name, ", ".join(fmt.known), ", ".join(UNIT_SUFFIXES)), path, line, name)


def _check_header(fmt, names, path, line):
    seen = set()
    for name in names:
        _check_name(fmt, name, seen, path, line)
        if name not in fmt.known:
            _check_extra(fmt, name, path, line)
    for name in fmt.required:
        if name not in seen:
            raise FormatError("missing required column %r (a %s starts with %s)"
                              % (name, fmt.name, ", ".join(fmt.required)), path, line, name)


def _parse_rows_slowly(body, first_line, names, fmt, rejected):
    """Row-by-row parse for files the fast path refused: collects rejections with line numbers."""
    n_col = len(names)
    rows = []
    lines = []
    for offset, text in enumerate(body):
        line_no = first_line + offset
        if not text.strip():
            continue
        fields = text.split(",")
        if len(fields) != n_col:
            rejected.append(RejectedRow(line_no, "column_count", "%d fields, header has %d" % (len(fields), n_col)))
            continue
        values = []
        bad = None
        for j, field in enumerate(fields):
            field = field.strip()
            if not field:
                values.append(math.nan)
                continue
            try:
                values.append(float(field))
            except ValueError:
                bad = RejectedRow(line_no, "non_numeric", "column %r: %r" % (names[j], field))
                break
        if bad is not None:
            rejected.append(bad)
            continue
        rows.append(values)
        lines.append(line_no)
    data = np.array(rows, dtype=float).reshape(len(rows), n_col)
    return data, np.array(lines, dtype=np.int64)


def _fill_empty_fields(text):
    """Write "nan" into every empty field (str.replace runs in C; a regex is 30x slower here)."""
    # Two passes: a run ",,," becomes ",nan,," after the first (matches do not overlap).
    text = text.replace(",,", ",nan,").replace(",,", ",nan,")
    text = text.replace("\n,", "\nnan,").replace(",\n", ",nan\n")
    if text.startswith(","):
        text = "nan" + text
    if text.endswith(","):
        text += "nan"
    return text


def _has_empty_field(text):
    """True if some line of ``text`` ("\\n"-separated) may have an empty field (a cheap C-level scan)."""
    return ",," in text or ",\n" in text or "\n," in text or text.startswith(",") or text.endswith(",")


def _parse_fast(body, first_line, n_col, has_empty_field=True):
    """Parse with numpy's C reader when every non-blank line is a well-formed row.

    Empty fields become "nan" first (missing values; in a key column the row is then rejected
    as non-finite, exactly as the row-by-row parser does); ``has_empty_field=False`` (the
    caller saw none in the block's text) skips that pass.  Returns (None, None) when some row
    is malformed, so the caller falls back to :func:`_parse_rows_slowly`, which names it.
    """
    if all(map(str.strip, body)):  # no blank line (the usual case): no per-line Python loop
        rows = body
        lines = first_line + np.arange(len(body), dtype=np.int64)
    else:
        keep = [i for i, text in enumerate(body) if text.strip()]
        rows = [body[i] for i in keep]
        lines = first_line + np.asarray(keep, dtype=np.int64)
    if not rows:
        return np.empty((0, n_col)), np.empty(0, dtype=np.int64)
    if has_empty_field:
        text = "\n".join(rows)
        if _has_empty_field(text):
            rows = _fill_empty_fields(text).split("\n")
    try:
        # A list of lines: numpy reads it about a fifth faster than the same text in a StringIO.
        data = np.loadtxt(rows, delimiter=",", dtype=float, ndmin=2, comments=None)
    except ValueError:
        return None, None
    if data.shape != (len(rows), n_col):
        return None, None
    return data, lines


#: Bytes per line assumed when sizing a read (the generic IMU CSV has about 90-170).
_READ_BYTES_PER_LINE = 64
#: Bytes read at a time from the end of a file by :func:`last_row_t_s`.
_TAIL_BLOCK_BYTES = 1 << 16
#: gzip level of the ``.gz`` files written (6: zlib's default; about 2.8x smaller run-folder CSVs).
GZIP_LEVEL = 6


def _block_lines(raw, path, first_line, fmt):
    """The lines of a block of whole lines (bytes, "\\n"-terminated but maybe the last) as str,
    and whether some line may have an empty field.

    Lines end at "\\n"; a "\\r" before it (CRLF) is dropped, and so is one ending the last line.
    A lone "\\r" is not a line end (it stays in its line, which then fails to parse), so line
    numbers are those editors show on LF and CRLF files.
    """
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line_start = raw.rfind(b"\n", 0, exc.start) + 1
        raise FormatError("not UTF-8 text (expected a %s): byte 0x%02x, byte %d of the line (%s)"
                          % (fmt.name, raw[exc.start], exc.start - line_start + 1, exc.reason),
                          path, first_line + raw.count(b"\n", 0, exc.start)) from None
    return _split_text(text)


def _split_text(text):
    """``(lines, may have an empty field)`` of decoded text; see :func:`_block_lines`."""
    if "\r" in text:
        text = text.replace("\r\n", "\n")
        if text.endswith("\r"):
            text = text[:-1]
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()  # the block ended with a newline (it does unless it holds an unterminated last line)
    return lines, _has_empty_field(text)


def is_gzip_path(path):
    """True for a ``.gz`` file name: the project's CSV readers and writers (de)compress it (gzip)."""
    return str(path).endswith(".gz")


def _open_for_reading(path, fmt):
    try:
        if is_gzip_path(path):
            return _GzipReader(path)
        return open(path, "rb")
    except FileNotFoundError:
        raise FormatError("no such file (expected a %s)" % fmt.name, path) from None
    except OSError as exc:
        raise FormatError("cannot read (%s; expected a %s)" % (exc.strerror or exc, fmt.name), path) from None


def _read_header(f, path, fmt, chunk_rows, layout_of=None):
    """Find and check the header line: ``(layout, header_line, rest, body_offset, blocks)``.

    ``layout`` is ``layout_of(names, header_line)`` (it checks the header's names and says how
    they map onto the columns read; default :class:`_HeaderLayout`, the format's own rules).

    ``blocks`` is the file's generator of ``(bytes, first line number)`` blocks of
    ``chunk_rows`` lines, positioned after the block holding the header; ``rest`` is that
    block's ``(bytes, first line number)`` after the header (only the header is decoded here);
    ``body_offset`` is the byte offset in the file where ``rest`` starts.  Blank lines before
    the header are skipped; a UTF-8 byte order mark at the start of the file is dropped.
    """
    # Deferred import: the block splitter is the raw IMU reader's (one implementation).
    from hybridnav.sensors.imu_log import line_blocks as _line_blocks

    blocks = _line_blocks(f, chunk_rows, max(1 << 16, _READ_BYTES_PER_LINE * chunk_rows))
    offset = 0  # bytes of the file before the current block
    for raw, first_line in blocks:
        pos = 3 if offset == 0 and raw.startswith(b"\xef\xbb\xbf") else 0
        line_no = first_line
        while pos < len(raw):
            end = raw.find(b"\n", pos)
            end = len(raw) if end < 0 else end + 1
            text = _block_lines(raw[pos:end], path, line_no, fmt)[0]
            pos = end
            if text and text[0].strip():
                names = [name.strip() for name in text[0].lstrip("\ufeff").split(",")]
                if layout_of is None:
                    layout = _HeaderLayout(fmt, names, path, line_no)
                else:
                    layout = layout_of(names, line_no)
                return layout, line_no, (raw[pos:], line_no + 1), offset + pos, blocks
            line_no += 1
        offset += len(raw)
    raise FormatError("empty file (expected a %s header: %s)" % (fmt.name, ", ".join(fmt.required)), path, 1)


class _HeaderLayout:
    """A file's columns as its header names them, unconverted: the format's own header rules.

    Every layout has ``header`` (the file's column names, in order: the per-row rules' columns),
    ``row_format`` (a :class:`CsvFormat` whose ``key`` names the header columns that must be
    finite), ``names`` (the columns of the tables read, in order) and :meth:`convert`.
    """

    def __init__(self, fmt, header, path, line):
        _check_header(fmt, header, path, line)
        self.header = header
        self.row_format = fmt
        self.names = header

    def convert(self, data, lines, rejected):
        """``(columns, lines)`` of the checked rows ``data`` (``rejected`` gets any row dropped here)."""
        return {name: data[:, j] for j, name in enumerate(self.header)}, lines


class _ImuMapping:
    """A caller's mapping for :func:`iter_imu_csv`, checked before the file is opened.

    ``columns``: canonical name -> the file's header name; ``units``: quantity -> unit word
    (:data:`IMU_UNITS`); ``time_offset_s`` added to every ``t_s``.
    """

    def __init__(self, columns, units, time_offset_s, path):
        try:
            self.units, self.columns = check_imu_mapping(columns, units)
        except ValueError as exc:
            raise FormatError(str(exc), path) from None
        self.time_offset_s = float(time_offset_s)
        if not math.isfinite(self.time_offset_s):
            raise ValueError("time_offset_s must be finite, not %r" % (time_offset_s,))


class _ImuLayout:
    """A generic IMU CSV's header resolved onto the canonical SI columns (see :func:`iter_imu_csv`).

    Each header column is, in this order of precedence: mapped by the caller (its unit is the
    quantity's in ``units``, SI when not given), named ``<stem>_<unit>`` (:data:`IMU_UNITS`), or
    an extra (a unit suffix or a known unit-less name, kept as it is).  Each quantity has one
    unit, each canonical column one source; time, acceleration and angular rate are complete.
    """

    def __init__(self, header, mapping, path, line):
        fmt = IMU_CSV
        seen = set()
        for name in header:
            _check_name(fmt, name, seen, path, line)
        mapped = {}  # header name -> canonical name
        for canonical, name in mapping.columns.items():
            if name not in seen:
                raise FormatError("columns[%r] is %r: no such column in the header (it has %s)"
                                  % (canonical, name, ", ".join(header)), path, line, name)
            mapped[name] = canonical
        sources = []  # (output name, quantity or None, unit or None, header index)
        for j, name in enumerate(header):
            if name in mapped:
                quantity = IMU_CANONICAL[mapped[name]]
                unit = None if quantity is None else mapping.units.get(quantity, IMU_UNITS[quantity][0])
                sources.append((mapped[name], quantity, unit, j))
            elif name in IMU_BY_NAME:
                quantity, unit, canonical = IMU_BY_NAME[name]
                sources.append((canonical, quantity, unit, j))
            else:
                _check_extra(fmt, name, path, line)
                sources.append((name, None, None, j))

        def described(j):
            name = header[j]
            return "column %r" % name + (" (columns[%r])" % mapped[name] if name in mapped else "")

        unit_of = {q: (unit, "units[%r] is %r" % (q, unit)) for q, unit in mapping.units.items()}
        for _, quantity, unit, j in sources:
            if quantity is None:
                continue
            first_unit, first = unit_of.setdefault(quantity, (unit, "%s is in %s" % (described(j), unit)))
            if unit != first_unit:
                raise FormatError("%s but %s is in %s: one unit per quantity (%s)"
                                  % (first, described(j), unit, quantity), path, line, header[j])
        source_of = {}  # output name -> header index
        for out, _, _, j in sources:
            if out in source_of:
                raise FormatError("%s and %s both give %s" % (described(source_of[out]), described(j), out),
                                  path, line, header[j])
            source_of[out] = j
        for quantity in _IMU_KEY_QUANTITIES:
            unit = unit_of.get(quantity, (IMU_UNITS[quantity][0],))[0]
            for stem in IMU_STEMS[quantity]:
                if stem + "_" + IMU_UNITS[quantity][0] not in source_of:
                    raise FormatError(
                        "missing required column %r (an IMU CSV has t, acc_x/y/z and gyro_x/y/z, each "
                        "quantity in one unit named by the suffix: %s; or mapped by the caller)"
                        % (stem + "_" + unit, "; ".join("%s %s" % (q, "/".join(IMU_UNITS[q]))
                                                        for q in _IMU_KEY_QUANTITIES)),
                        path, line, stem + "_" + unit)
        self.header = header
        self.names = [out for out, _, _, _ in sources]
        # The key columns in the format's order (the rejection details name them in that order).
        key = [(IMU_CSV.key.index(out), header[j]) for out, q, _, j in sources if q in _IMU_KEY_QUANTITIES]
        self.row_format = CsvFormat(fmt.name, required=(), key=tuple(name for _, name in sorted(key)),
                                    reject_inf=fmt.reject_inf)
        self.time_offset_s = mapping.time_offset_s
        self._sources = [(out, j, IMU_TO_SI.get((q, unit))) for out, q, unit, j in sources]
        # Columns a conversion could push beyond float64 (g, an offset): checked again once converted.
        self._checked = [(out, header[j]) for out, q, unit, j in sources
                         if (q, unit) in IMU_TO_SI or (out == "t_s" and self.time_offset_s)]

    def convert(self, data, lines, rejected):
        """``(columns, lines)``: the canonical SI columns of the checked rows ``data``, in header order.

        A row with a value that is infinite once converted (finite in the file: an overflow)
        is dropped and counted in ``rejected`` as non-finite.
        """
        columns = {}
        with np.errstate(over="ignore"):  # a value beyond float64 in SI is rejected below, not warned about
            for out, j, to_si in self._sources:
                values = data[:, j]
                columns[out] = values if to_si is None else to_si(values)
            if self.time_offset_s:
                columns["t_s"] = columns["t_s"] + self.time_offset_s
        if self._checked and len(lines):
            finite = np.ones(len(lines), dtype=bool)
            for out, _ in self._checked:
                finite &= ~np.isinf(columns[out])  # NaN stays the missing value of an optional column
            if not finite.all():
                for i in np.flatnonzero(~finite):
                    bad = [name for out, name in self._checked if np.isinf(columns[out][i])]
                    rejected.append(RejectedRow(int(lines[i]), "non_finite",
                                                "column(s) %s beyond float64 once in SI units" % ", ".join(bad)))
                columns = {out: values[finite] for out, values in columns.items()}
                lines = lines[finite]
        return columns, lines


class _RowChecker:
    """The per-row rules of a format's file: column count, numbers, finite key values (no time rule)."""

    def __init__(self, names, fmt):
        self.names = names
        self.fmt = fmt
        self.key_index = [names.index(name) for name in fmt.key if name in names]
        #: The other columns, where +-inf rejects a row of an input format (``fmt.reject_inf``).
        self.other_index = [j for j in range(len(names)) if fmt.reject_inf and j not in self.key_index]

    def rows(self, body, first_line, rejected, has_empty_field=True):
        """(values, line numbers, rows seen) of the lines ``body``; rejections appended to ``rejected``."""
        names = self.names
        n_before = len(rejected)
        data, lines = _parse_fast(body, first_line, len(names), has_empty_field)
        if data is None:
            data, lines = _parse_rows_slowly(body, first_line, names, self.fmt, rejected)
        n_rows = len(lines) + len(rejected) - n_before
        # Key values must be finite (NaN, inf or empty in a key column rejects the row); in an
        # input format, +-inf in any other column too (NaN there is the missing value).
        finite = np.all(np.isfinite(data[:, self.key_index]), axis=1)
        if self.other_index:
            finite &= ~np.any(np.isinf(data[:, self.other_index]), axis=1)
        if not finite.all():
            for i in np.flatnonzero(~finite):
                bad_cols = [names[j] for j in self.key_index if not np.isfinite(data[i, j])]
                bad_cols += [names[j] for j in self.other_index if np.isinf(data[i, j])]
                rejected.append(RejectedRow(int(lines[i]), "non_finite", "column(s) %s" % ", ".join(bad_cols)))
            data = data[finite]
            lines = lines[finite]
        return data, lines, n_rows


class CsvChunks:
    """Iterator over one of the project's CSV files in chunks of lines (see :func:`iter_csv`).

    Attributes
    ----------
    path : Path
    fmt : CsvFormat
    names : list of str
        The columns of every chunk, in order: the header's (for :func:`iter_imu_csv`, the
        header's columns under their canonical SI names).
    header : list of str
        The header's column names, as in the file.
    header_line : int
        1-based line of the header.
    report : ReadReport
        Shared by every chunk and updated as chunks are read: the file's totals once the
        iteration has ended.
    """

    def __init__(self, path, fmt, chunk_rows=65536, strict=False, time_rule=True):
        if isinstance(chunk_rows, bool) or not isinstance(chunk_rows, int) or chunk_rows < 1:
            raise ValueError("chunk_rows must be a positive integer, not %r" % (chunk_rows,))
        self.path = path = Path(path)
        self.fmt = fmt
        self.chunk_rows = chunk_rows
        self.strict = bool(strict)
        self.time_rule = bool(time_rule)
        self.report = ReadReport(path, 0, [])
        self._file = _open_for_reading(path, fmt)
        try:
            self._layout, self.header_line, rest, _, blocks = _read_header(
                self._file, path, fmt, chunk_rows, self._layout_of)
        except BaseException:
            self._file.close()
            raise
        self.header = self._layout.header
        self.names = self._layout.names
        self._chunks = self._generate(rest, blocks)

    def _layout_of(self, header, line):
        """Check the header and say how it maps onto the chunks' columns (:class:`_HeaderLayout`)."""
        return _HeaderLayout(self.fmt, header, self.path, line)

    def __iter__(self):
        return self

    def __next__(self):
        return next(self._chunks)

    def close(self):
        """Close the file (iterating to the end, or an error while reading, also closes it)."""
        self._chunks.close()
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()
        return False

    def __del__(self):
        # Dropped before the end of the file: close it quietly (no ResourceWarning).
        f = getattr(self, "_file", None)
        if f is not None:
            f.close()

    def _generate(self, block, blocks):
        try:
            checker = _RowChecker(self.header, self._layout.row_format)
            max_t_s = -math.inf  # the largest t_s accepted so far (the time rule crosses chunks)
            while block is not None:
                raw, first_line = block
                body, has_empty = _block_lines(raw, self.path, first_line, self.fmt)
                raw = block = None  # keep only the lines while parsing
                if body:
                    table, max_t_s = self._chunk(checker, body, first_line, max_t_s, has_empty)
                    body = None
                    if len(table):
                        yield table
                    table = None
                block = next(blocks, None)
        finally:
            self._file.close()

    def _chunk(self, checker, body, first_line, max_t_s, has_empty):
        rejected = []
        data, lines, n_rows = checker.rows(body, first_line, rejected, has_empty)
        columns, lines = self._layout.convert(data, lines, rejected)
        # Time must increase: accept a row only if t_s (as read, converted) exceeds every earlier
        # accepted t_s (of this chunk and the ones before).  A rejected row's time never exceeds
        # that maximum, so the running maximum over all rows is the same as over the accepted ones.
        t = columns["t_s"]
        if len(t) and self.time_rule:
            running = np.maximum.accumulate(np.concatenate(([max_t_s], t)))
            prev_max = running[:-1]
            order_ok = t > prev_max
            if not order_ok.all():
                for i in np.flatnonzero(~order_ok):
                    reason = "time_duplicate" if t[i] == prev_max[i] else "time_backwards"
                    rejected.append(RejectedRow(int(lines[i]), reason, "t_s %.6f after %.6f" % (t[i], prev_max[i])))
                columns = {name: values[order_ok] for name, values in columns.items()}
                lines = lines[order_ok]
            max_t_s = float(running[-1])
        rejected.sort(key=lambda r: r.line)
        self.report.add_block(n_rows, rejected)
        if self.strict and rejected:
            first = rejected[0]
            raise FormatError("row rejected (%s: %s)" % (first.reason.replace("_", " "), first.detail),
                              self.path, first.line)
        columns = {name: np.ascontiguousarray(values) for name, values in columns.items()}
        return CsvTable(columns, lines, self.report), max_t_s


def iter_csv(path, fmt, chunk_rows=65536, strict=False):
    """Read one of the project's CSV files chunk by chunk, in bounded memory.

    The header is read and checked when the iterator is made (a bad header fails before any
    chunk).  Then each chunk is a :class:`CsvTable` of the rows accepted among the next
    ``chunk_rows`` lines of the file (the header's block: the lines after the header; blank
    lines count as lines); a block with no accepted row yields no chunk.  The rules are
    :func:`read_csv`'s, applied across chunks: the time rule compares each ``t_s`` with every
    earlier accepted one, line numbers are the file's (1-based), ``strict=True`` raises
    :class:`FormatError` at the first rejected row, naming file and line.  Concatenated, the
    chunks are :func:`read_csv`'s table bit for bit (``read_csv`` is this iterator read to the end).

    Memory: one block of lines (read from the file as it goes) and its arrays, plus the
    rejected rows' list.  Lines end at "\\n" or "\\r\\n"; a UTF-8 byte order mark at the start
    of the file and a last line without a newline are read as expected.

    Parameters
    ----------
    path : str or Path
    fmt : CsvFormat
    chunk_rows : int
        Lines per chunk (positive).
    strict : bool
        Raise on the first rejected row instead of counting it.

    Returns
    -------
    CsvChunks
        An iterator of :class:`CsvTable`; its ``report`` (shared by every chunk) holds the
        totals once the iteration has ended; ``names`` is the header.

    Raises
    ------
    FormatError
        When made: the file is missing or unreadable, has no header, or its header lacks a
        required column or has a duplicated or unit-less unknown column.  While iterating:
        a line is not UTF-8 (file and line named), or (strict) a row is rejected.
    ValueError
        ``chunk_rows`` is not a positive integer.
    """
    return CsvChunks(path, fmt, chunk_rows, strict)


def read_csv(path, fmt, strict=False):
    """Read one of the project's CSV files into columns.

    The concatenation of :func:`iter_csv`'s chunks (one implementation of the rules).

    Parameters
    ----------
    path : str or Path
    fmt : CsvFormat
        One of :data:`IMU_CSV`, :data:`GNSS_CSV`, :data:`REFERENCE_CSV`, :data:`SOLUTION_CSV`.
    strict : bool
        Raise :class:`FormatError` on the first (lowest-numbered) rejected row instead of
        counting it.

    Returns
    -------
    CsvTable
        ``report.rejected`` is in line order.

    Raises
    ------
    FormatError
        The file is missing, has no header, lacks a required column, has a duplicated or
        unit-less unknown column, is not UTF-8 text; or (strict) a row is bad.
    """
    return _read_all(CsvChunks(path, fmt, strict=strict))


def _read_all(chunks):
    """One :class:`CsvTable` of every chunk of ``chunks`` (:class:`CsvChunks`), concatenated."""
    parts = {name: [] for name in chunks.names}
    lines = []
    for table in chunks:
        for name, values in table.columns.items():
            parts[name].append(values)
        lines.append(table.lines)
    if len(lines) == 1:  # one chunk (files up to 65,536 lines): its arrays, no copy
        columns = {name: values[0] for name, values in parts.items()}
        return CsvTable(columns, lines[0], chunks.report)
    columns = {name: np.concatenate(values) if values else np.empty(0) for name, values in parts.items()}
    return CsvTable(columns, np.concatenate(lines) if lines else np.empty(0, dtype=np.int64), chunks.report)


def last_row_t_s(path, fmt):
    """``t_s`` of the file's last well-formed row, from its header and tail only.

    A run learns a log's end without reading it.  Well formed: :func:`read_csv`'s per-row rules
    (column count, numbers, finite key values); the time-order rule needs the rows before, so
    the result is the last accepted row's ``t_s`` unless that row is rejected for time order.
    The file is read backwards from its end, block by block (a line cut by a block start is
    joined to the block before it), until a block holds such a row; a line that is not UTF-8
    is not well formed here (:func:`read_csv` names it).

    Parameters
    ----------
    path : str or Path
    fmt : CsvFormat

    Returns
    -------
    float or None
        None when no row is well formed (or the file has only a header).

    Raises
    ------
    FormatError
        As :func:`iter_csv` when made (missing file, bad header).
    """
    return _last_row_t_s(Path(path), fmt, None)


class _GzipReader(gzip.GzipFile):
    """A ``.gz`` CSV opened for reading (its ``fileno`` is the compressed file's: not for sizes)."""

    def __init__(self, path):
        super().__init__(filename=path, mode="rb")


def _last_row_t_s(path, fmt, layout_of):
    """:func:`last_row_t_s` with a header layout (``layout_of`` as in :func:`_read_header`)."""
    if is_gzip_path(path):  # no tail to seek to in a gzip stream: the rows are read through once
        t_s = None
        with CsvChunks(path, fmt, 65536, False, time_rule=False) as chunks:
            for chunk in chunks:
                if len(chunk["t_s"]):
                    t_s = float(chunk["t_s"][-1])
        return t_s
    with _open_for_reading(path, fmt) as f:
        layout, _, _, body_offset, _ = _read_header(f, path, fmt, 64, layout_of)
        checker = _RowChecker(layout.header, layout.row_format)
        end = os.fstat(f.fileno()).st_size
        carry = b""  # the start of the line that continues into the block read last
        while end > body_offset:
            start = max(body_offset, end - _TAIL_BLOCK_BYTES)
            f.seek(start)
            data = f.read(end - start) + carry
            end = start
            if start > body_offset:
                k = data.find(b"\n")
                if k < 0:
                    carry = data
                    continue
                carry, data = data[:k], data[k + 1:]
            body = _split_text(data.decode("utf-8", errors="replace"))[0]
            values, lines, _ = checker.rows(body, 0, [])
            t_s = layout.convert(values, lines, [])[0]["t_s"]
            if len(t_s):
                return float(t_s[-1])
    return None


class ImuCsvChunks(CsvChunks):
    """Iterator over a generic IMU CSV in the user's units, as canonical SI columns (see :func:`iter_imu_csv`).

    Attributes are :class:`CsvChunks`' (``names``: the chunks' canonical columns; ``header``:
    the file's names), plus ``time_offset_s``.
    """

    def __init__(self, path, chunk_rows=65536, strict=False, columns=None, units=None, time_offset_s=0.0,
                 time_rule=True):
        self._mapping = _ImuMapping(columns, units, time_offset_s, Path(path))
        self.time_offset_s = self._mapping.time_offset_s
        super().__init__(path, IMU_CSV, chunk_rows, strict, time_rule)

    def _layout_of(self, header, line):
        return _ImuLayout(header, self._mapping, self.path, line)


def iter_imu_csv(path, chunk_rows=65536, columns=None, units=None, time_offset_s=0.0, strict=False, time_rule=True):
    """Read a generic IMU CSV chunk by chunk, in the file's units, as canonical SI columns.

    Each quantity may be in one of its units (:data:`IMU_UNITS`), named by the column's suffix
    (``t_ms``, ``acc_x_g``, ``gyro_x_degps``, ``mag_x_gauss``, ``mag_x_nt``, ``roll_deg``,
    ``speed_kmph`` ...) or given by the caller: ``columns`` maps a canonical name to the file's
    header name, and such a mapped column is in its quantity's unit from ``units`` (SI when not
    given).  Every chunk's columns are the canonical SI names of :data:`IMU_CSV` (``t_s``,
    ``acc_*_mps2``, ``gyro_*_radps``, the optional ``mag_*_ut``, ``roll_rad``/``pitch_rad``/
    ``yaw_rad`` and ``speed_mps`` when the file has them, ``counter``), in header order, then
    the extra columns as named; values converted with the named converters of
    :mod:`hybridnav.core.constants` (``g_to_mps2`` with standard gravity, ``degps_to_radps``,
    ``ms_to_s`` ...) and ``time_offset_s`` added to ``t_s``.  A column in SI units keeps the
    values as read (bit for bit :func:`iter_csv`'s).  Optional columns absent from the file are
    absent from the chunks (an empty field is NaN).

    The rows follow :func:`iter_csv`'s rules, in the same report (line numbers, reasons), with
    the time rule on the converted ``t_s`` (offset included): the yielded times are strictly
    increasing.  A value finite in the file but beyond float64 once converted (``1e308`` in
    ``acc_x_g`` or ``mag_x_gauss``) rejects its row as non-finite.  Concatenated, the chunks are
    :func:`read_imu_csv`'s table bit for bit, whatever ``chunk_rows``.  ``time_rule=False``
    leaves the time rule out (rows in file order, whatever their times: a run applies its own
    data-quality policy to them, :mod:`hybridnav.runner.quality`).

    Parameters
    ----------
    path : str or Path
    chunk_rows : int
        Lines per chunk (positive).
    columns : dict of str to str, optional
        Canonical name (``"t_s"``, ``"acc_x_mps2"``, ..., ``"speed_mps"``, ``"counter"``) -> the
        file's header name (``{"t_s": "time", "acc_x_mps2": "ax"}``).  A mapped header column is
        read only as its canonical column; the other columns are recognised by name.
    units : dict of str to str, optional
        Quantity -> unit word: ``time`` s/ms/us, ``acc`` mps2/g, ``gyro`` radps/degps, ``mag``
        ut/gauss/nt, ``angles`` rad/deg, ``speed`` mps/kmph.  It gives the unit of the mapped
        columns; a column named with another unit of the same quantity is an error.
    time_offset_s : float
        Added to every ``t_s`` (the IMU clock's offset from the GNSS clock).
    strict : bool
        Raise on the first rejected row instead of counting it.
    time_rule : bool
        Reject rows whose time does not increase (the default); False: keep them.

    Returns
    -------
    ImuCsvChunks
        An iterator of :class:`CsvTable`; ``report`` (shared by every chunk) holds the totals
        once the iteration has ended; ``names`` are the chunks' columns, ``header`` the file's.

    Raises
    ------
    FormatError
        Before the file is opened: a key of ``units`` that is not a quantity, or a unit word
        that is not one of its quantity's (the message lists the allowed ones); a key of
        ``columns`` that is not a canonical name, a header name given twice.  When made: as
        :func:`iter_csv` (missing file, no header, an empty, duplicated or unit-less unknown
        column), a mapped header name not in the header (the message lists the header's
        columns), two units of one quantity or two columns for one canonical name (both
        columns named), a time, acceleration or angular-rate column missing.  While iterating:
        as :func:`iter_csv`.
    ValueError
        ``chunk_rows`` is not a positive integer, or ``time_offset_s`` is not finite.
    """
    return ImuCsvChunks(path, chunk_rows, strict, columns, units, time_offset_s, time_rule)


def read_imu_csv(path, strict=False, columns=None, units=None, time_offset_s=0.0):
    """Read a whole generic IMU CSV as canonical SI columns: :func:`iter_imu_csv`'s chunks concatenated.

    A file in SI units reads as :func:`read_csv` with :data:`IMU_CSV` reads it.  Parameters,
    rules and errors: :func:`iter_imu_csv`.

    Returns
    -------
    CsvTable
    """
    chunks = ImuCsvChunks(path, strict=strict, columns=columns, units=units, time_offset_s=time_offset_s)
    return _read_all(chunks)


def last_imu_row_t_s(path, columns=None, units=None, time_offset_s=0.0):
    """:func:`last_row_t_s` of a generic IMU CSV in the user's units: the converted ``t_s`` (offset added).

    Parameters and errors (when the header is read): :func:`iter_imu_csv`.

    Returns
    -------
    float or None
    """
    path = Path(path)
    mapping = _ImuMapping(columns, units, time_offset_s, path)
    return _last_row_t_s(path, IMU_CSV, lambda header, line: _ImuLayout(header, mapping, path, line))


def read_gnss_csv(path, strict=False):
    """Read a generic GNSS CSV (:data:`GNSS_CSV`); see :func:`read_csv`."""
    return read_csv(path, GNSS_CSV, strict)


def read_reference_csv(path, strict=False):
    """Read a reference trajectory CSV (:data:`REFERENCE_CSV`); see :func:`read_csv`."""
    return read_csv(path, REFERENCE_CSV, strict)


def read_solution_csv(path, strict=False):
    """Read a ``solution_<name>.csv`` (:data:`SOLUTION_CSV`); see :func:`read_csv`."""
    return read_csv(path, SOLUTION_CSV, strict)


# ---------------------------------------------------------------------------------------------
# Writing.  Numbers are formatted by a compiled formatter that reproduces Python's "%.Nf" and
# "%.Ng" byte for byte (correct rounding of the exact binary value, ties to even, as CPython's
# dtoa does); the few values it cannot vouch for send their row back to Python's own "%".
# The helpers are inlined into the row loop (inline="always"): as separate functions each call
# passing the buffer paid an atomic reference-count increment and decrement (measured: about a
# fifth of the time).
# ---------------------------------------------------------------------------------------------


def _compiled(**options):
    """``numba.njit(cache=True, **options)`` under :mod:`hybridnav.core._jit`'s switch, else ``fn`` itself.

    The same switch as :func:`hybridnav.core._jit.jit` (``HYBRIDNAV_NO_JIT`` set, or numba
    missing: plain Python, and numba is not imported), with njit's options: the helpers are
    inlined into the row loop.  Numerics: njit's defaults (no fastmath, no parallel), IEEE
    float64 as in the interpreter, so both give the same bytes.
    """
    def decorate(fn):
        if not JIT_ENABLED:
            return fn
        import numba  # already imported by hybridnav.core._jit when enabled

        return numba.njit(cache=True, **options)(fn)

    return decorate


#: Column kinds of the compiled formatter: "%.Nf" and "%.Ng".
_KIND_FIXED = 0
_KIND_GENERAL = 1
#: Largest precisions the compiled formatter takes ("%.Nf": 10**N is an int64; "%.Ng": the N-digit
#: significand and its half-integer neighbours are exact float64 values).  Never reached by
#: :meth:`CsvFormat.number_format`; a larger one is refused with ValueError.
_MAX_FIXED_PRECISION = 18
_MAX_GENERAL_PRECISION = 15
#: Bytes a cell can take, its delimiter included: the longest fast-path cell is 21 characters
#: ("-0." and 18 digits) and "%.15g" takes at most 22 ("-1.23456789012345e-13").
_CELL_BYTES = 24
#: 10**k, k = 0..22, as float64 (all exact: 5**22 < 2**53) and 10**k, k = 0..18, as int64.
_POW10 = np.array([float(10 ** k) for k in range(23)])
_IPOW10 = np.array([10 ** k for k in range(19)], dtype=np.int64)
#: Approximate 10**k for k = -40..40 (index k + 40): the first guess of a decimal exponent.
_POW10_GUESS = np.array([float("1e%d" % k) for k in range(-40, 41)])
#: "00", "01", ..., "99" as ASCII bytes, and 100 as the unsigned divisor of :func:`_put_digits`.
_DIGIT_PAIRS = np.frombuffer("".join("%02d" % i for i in range(100)).encode("ascii"), dtype=np.uint8).copy()
_U100 = np.uint64(100)
#: 2**53: below it every integer is a float64, so the scaled value's integer part is exact.
_TWO53 = 9007199254740992.0
#: 2**27 + 1, Veltkamp's constant that splits a float64 into two 26-bit halves.
_SPLITTER = 134217729.0


@_compiled(inline="always")
def _product_error(a, b, hi):
    """The rounding error of ``hi = a * b``: a*b == hi + error exactly.

    Dekker's TwoProduct with Veltkamp's split (Dekker 1971, "A floating-point technique for
    extending the available precision"; Muller et al., *Handbook of Floating-Point Arithmetic*,
    2nd ed. 2018, Algorithms 4.9-4.10); no FMA needed.  Exact for |a|, |b| < 2**995 unless the
    error is below the normal range (only for products below about 1e-292).
    """
    c = _SPLITTER * a
    a_hi = c - (c - a)
    a_lo = a - a_hi
    c = _SPLITTER * b
    b_hi = c - (c - b)
    b_lo = b - b_hi
    return ((a_hi * b_hi - hi) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo


@_compiled(inline="always")
def _round_scaled(hi, lo):
    """The integer nearest to the exact sum ``hi + lo``, ties to even.

    ``0 <= hi < 2**53`` and ``|lo| <= ulp(hi) / 2`` (an exact product split by
    :func:`_product_error`).  The fraction ``hi - floor(hi)`` is exact; minus 0.5 it is exact
    too (Sterbenz's lemma for a fraction in [0.25, 1), and for hi >= 1 a multiple of ulp(hi)
    below 1 in magnitude), or at most -0.25 when the fraction is below 0.25 with hi < 1 (where
    |lo| <= 2**-54).  A floating sum of two doubles has the sign of the exact sum and is zero
    only when it is, so the comparison with the half-way point is exact.
    """
    f = np.floor(hi)
    s = ((hi - f) - 0.5) + lo
    q = np.int64(f)
    # Branch-free: the half-way test is a coin toss on real data (a branch costs ~4x the rest).
    return q + np.int64((s > 0.0) | ((s == 0.0) & ((q & 1) == 1)))


@_compiled(inline="always")
def _put_digits(buf, pos, value, width):
    """Write ``value`` (0 <= value < 10**19) in decimal, zero-padded to ``width`` (>= 1) digits; return the end.

    Two digits per unsigned division by 100 (from a table of "00".."99"): the writer's hot loop.
    """
    n = width  # a width that is the digit count skips the (poorly predicted) counting loop
    while n < 19 and value >= _IPOW10[n]:
        n += 1
    end = pos + n
    k = end
    t = np.uint64(value)
    while t >= _U100:
        r = np.int64(t % _U100)
        t //= _U100
        buf[k - 1] = _DIGIT_PAIRS[2 * r + 1]
        buf[k - 2] = _DIGIT_PAIRS[2 * r]
        k -= 2
    r = np.int64(t)
    if r >= 10:
        buf[k - 1] = _DIGIT_PAIRS[2 * r + 1]
        buf[k - 2] = _DIGIT_PAIRS[2 * r]
        k -= 2
    else:
        buf[k - 1] = 48 + r
        k -= 1
    while k > pos:  # leading zeros up to the width
        k -= 1
        buf[k] = 48
    return end


@_compiled(inline="always")
def _put_fixed(buf, pos, x, prec):
    """Write ``"%.{prec}f" % x`` for finite x; return the new end, or -1 if it cannot be vouched for.

    Python's "%.Nf" prints the exact binary value rounded to N decimals, ties to even.  Scaling
    by the exact 10**N in float64 with the product's error kept (:func:`_product_error`) gives
    that rounding exactly (:func:`_round_scaled`) while the scaled magnitude is below 2**53.
    """
    a = abs(x)
    scale = _POW10[prec]
    hi = a * scale
    if not hi < _TWO53:
        return -1
    q = _round_scaled(hi, _product_error(a, scale, hi))
    # Python keeps the sign of -0.0 and of values rounding to 0.  Branch-free: signs are random.
    buf[pos] = 45  # "-", kept only when negative
    pos += np.int64(math.copysign(1.0, x) < 0.0)
    if prec == 0:
        return _put_digits(buf, pos, q, 1)
    # Integer and decimal parts without a 64-bit division by a run-time divisor (slow): the
    # integer part is floor(a), or one more when the decimals round up to 10**prec.
    unit = _IPOW10[prec]
    whole = np.int64(np.floor(a))
    frac = q - whole * unit
    carry = np.int64(frac >= unit)
    pos = _put_digits(buf, pos, whole + carry, 1)
    buf[pos] = 46  # "."
    return _put_digits(buf, pos + 1, frac - carry * unit, prec)


@_compiled(inline="always")
def _significand(a, prec, e2):
    """(q, exponent): finite a > 0 rounded to ``prec`` significant digits, ``q * 10**(exponent - prec + 1)``.

    ``10**(prec-1) <= q < 10**prec``, rounded from the exact value, ties to even (what "%e" and
    "%g" print).  ``e2`` is the binary exponent of a (``a = m 2**e2``, 0.5 <= m < 1, as
    math.frexp gives it for a normal number), read from the float's bits by the caller (numba's
    frexp is an out-of-line call); the decimal exponent guessed from it is corrected below.
    Returns (-1, 0) when the scale is not an exact float64 power of ten (|exponent| beyond about
    22 from ``prec - 1``), which the caller hands back to Python.
    """
    q_min = _IPOW10[prec - 1]
    q_max = _IPOW10[prec]
    # log10(a) lies in [(e2 - 1) log10(2), e2 log10(2)) for a = m 2**e2 (0.5 <= m < 1), so the
    # exponent is this floor or one more; the table decides (a wrong guess is caught below).
    e10 = np.int64(math.floor((e2 - 1) * 0.30102999566398120))
    if -41 <= e10 < 40:
        e10 += np.int64(a >= _POW10_GUESS[e10 + 41])  # branch-free: a coin toss near 10**k
    for _attempt in range(4):
        k = prec - 1 - e10
        if k >= 0:
            if k > 22:
                return np.int64(-1), np.int64(0)
            scale = _POW10[k]
            hi = a * scale
            if not hi < _TWO53:
                return np.int64(-1), np.int64(0)
            q = _round_scaled(hi, _product_error(a, scale, hi))
        else:
            if k < -22:
                return np.int64(-1), np.int64(0)
            # Divide: compare a with the half-way point (f + 0.5) * 10**-k, formed exactly as a
            # double-double; a minus its high part is exact (Sterbenz) whenever f >= 1.
            scale = _POW10[-k]
            f = np.floor(a / scale)
            half = f + 0.5
            p_hi = half * scale
            s = (a - p_hi) - _product_error(half, scale, p_hi)
            q = np.int64(f)
            q += np.int64((s > 0.0) | ((s == 0.0) & ((q & 1) == 1)))
        if q < q_min:
            e10 -= 1
        elif q > q_max:
            e10 += 1
        elif q == q_max:  # rounded up to the next power of ten: 9.9999999995 -> 10.00000000
            return q_min, e10 + 1
        else:
            return q, e10
    return np.int64(-1), np.int64(0)


@_compiled(inline="always")
def _put_general(buf, pos, x, prec, e2):
    """Write ``"%.{prec}g" % x`` for finite x; return the new end, or -1 if it cannot be vouched for.

    Python's rules (Python docs, "Format Specification Mini-Language", type 'g'): with the
    exponent X of the value rounded to ``prec`` significant digits, fixed notation when
    -4 <= X < prec, else exponent notation ("e+XX", at least two exponent digits); trailing
    zeros and a bare decimal point removed.
    """
    buf[pos] = 45  # "-", kept only when negative (branch-free, as in _put_fixed)
    pos += np.int64(math.copysign(1.0, x) < 0.0)
    if x == 0.0:
        buf[pos] = 48
        return pos + 1
    a = abs(x)
    q, exponent = _significand(a, prec, e2)
    if q < 0:
        return -1
    if 0 <= exponent < prec:  # integer part of exponent + 1 digits, then up to prec - 1 - X decimals
        # q is a scaled by 10**n_frac, rounded: split it as in _put_fixed (no run-time division).
        n_frac = prec - 1 - exponent
        unit = _IPOW10[n_frac]
        whole = np.int64(np.floor(a))
        frac = q - whole * unit
        carry = np.int64(frac >= unit)
        frac -= carry * unit
        pos = _put_digits(buf, pos, whole + carry, exponent + 1)
        if frac == 0:
            return pos
        while frac % 10 == 0:
            frac //= 10
            n_frac -= 1
        buf[pos] = 46  # "."
        return _put_digits(buf, pos + 1, frac, n_frac)
    n_digits = prec
    while q % 10 == 0:  # q >= 10**(prec-1) > 0, so this stops
        q //= 10
        n_digits -= 1
    if -4 <= exponent < 0:  # "0." then -X-1 zeros then the significant digits
        buf[pos] = 48
        buf[pos + 1] = 46
        pos += 2
        for _k in range(-exponent - 1):
            buf[pos] = 48
            pos += 1
        return _put_digits(buf, pos, q, n_digits)
    unit = _IPOW10[n_digits - 1]
    buf[pos] = 48 + q // unit
    pos += 1
    if n_digits > 1:
        buf[pos] = 46
        pos = _put_digits(buf, pos + 1, q % unit, n_digits - 1)
    buf[pos] = 101  # "e"
    buf[pos + 1] = 45 if exponent < 0 else 43  # "-" / "+"
    return _put_digits(buf, pos + 2, abs(exponent), 2)


@_compiled(nogil=True)  # the next IMU block is made meanwhile (hybridnav.runner.prefetch)
def _format_block(data, bits, kinds, precs, buf, row_end, fallback):
    """Format the rows of ``data`` (float64, rows x columns) as CSV lines into ``buf``.

    ``bits`` is ``data.view(np.uint64)`` (the exponent fields).

    Per column, ``kinds[j]`` is :data:`_KIND_FIXED` or :data:`_KIND_GENERAL` with precision
    ``precs[j]``; NaN is an empty field, +-inf is "inf"/"-inf" (as "%" prints it).  A row with a
    value the compiled path cannot vouch for is left out (``fallback[i] = 1``, no bytes);
    ``row_end[i]`` is the end of row i in ``buf`` (for a left-out row, where it belongs).
    ``buf`` holds ``_CELL_BYTES`` per cell.  Returns (bytes written, rows left out).
    """
    n_rows, n_cols = data.shape
    pos = 0
    n_fallback = 0
    for i in range(n_rows):
        start = pos
        ok = True
        for j in range(n_cols):
            if j > 0:
                buf[pos] = 44  # ","
                pos += 1
            x = data[i, j]
            if math.isnan(x):
                continue
            if math.isinf(x):
                if x < 0.0:
                    buf[pos] = 45
                    pos += 1
                buf[pos] = 105  # "inf"
                buf[pos + 1] = 110
                buf[pos + 2] = 102
                pos += 3
                continue
            if kinds[j] == _KIND_FIXED:
                pos = _put_fixed(buf, pos, x, precs[j])
            else:
                # the biased exponent field, less 1022: frexp's exponent for a normal number
                e2 = np.int64((bits[i, j] >> np.uint64(52)) & np.uint64(0x7FF)) - 1022
                pos = _put_general(buf, pos, x, precs[j], e2)
            if pos < 0:
                ok = False
                break
        if ok:
            buf[pos] = 10  # "\n"
            pos += 1
            fallback[i] = 0
        else:
            pos = start
            fallback[i] = 1
            n_fallback += 1
        row_end[i] = pos
    return pos, n_fallback


def _compiled_formats(formats):
    """(kinds, precisions) arrays for :func:`_format_block` from "%.Nf" / "%.Ng" strings."""
    kinds = np.empty(len(formats), dtype=np.int64)
    precs = np.empty(len(formats), dtype=np.int64)
    for j, text in enumerate(formats):
        body = text[2:-1]
        if not (text.startswith("%.") and text[-1:] in ("f", "g") and body.isdigit()):
            raise ValueError("number format %r: the CSV writer takes only '%%.Nf' and '%%.Ng'" % text)
        prec = int(body)
        if text[-1] == "f":
            kinds[j], limit = _KIND_FIXED, _MAX_FIXED_PRECISION
        else:
            kinds[j], limit = _KIND_GENERAL, _MAX_GENERAL_PRECISION
            prec = max(prec, 1)  # "%.0g" is "%.1g"
        if prec > limit:
            raise ValueError("number format %r: precision above %d" % (text, limit))
        precs[j] = prec
    return kinds, precs


def _python_row(formats, values):
    """One CSV line by Python's "%" (the reference the compiled path matches), NaN blank."""
    return ",".join("" if v != v else f % v for f, v in zip(formats, values)) + "\n"


def format_rows(data, formats):
    """CSV body bytes of a float64 table, one line per row, each column by its printf format.

    Parameters
    ----------
    data : array_like, shape (rows, columns)
    formats : sequence of str
        One "%.Nf" or "%.Ng" per column (:meth:`CsvFormat.number_format`).

    Returns
    -------
    bytes
        Byte for byte ``",".join(f % x ...) + "\\n"`` per row, with NaN as an empty field.
    int
        Rows formatted by Python's "%" because the compiled path could not vouch for a value
        (magnitudes beyond 2**53 after scaling, "%g" exponents beyond about +-22).
    """
    data = np.ascontiguousarray(data, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] != len(formats) or not formats:
        raise ValueError("format_rows: expected a 2-D array with one column per format (%d), got shape %s"
                         % (len(formats), data.shape))
    kinds, precs = _compiled_formats(formats)
    buf = np.empty(max(data.size * _CELL_BYTES, 1), dtype=np.uint8)
    text, n_fallback = _assemble(data, formats, kinds, precs, buf)
    return bytes(text), n_fallback


def _python_rows(formats, data):
    """Every line by Python's "%" (interpreted runs: without numba the compiled formatter would be
    far slower than ``%``); rows without NaN through one format string each."""
    line = ",".join(formats) + "\n"
    has_nan = np.isnan(data).any(axis=1).tolist()
    out = [(_python_row(formats, row) if nan else line % tuple(row)) for row, nan in zip(data.tolist(), has_nan)]
    return "".join(out).encode("ascii")


def _assemble(data, formats, kinds, precs, buf):
    """Run :func:`_format_block` and splice in Python's lines for the rows it left out (interpreted:
    every line by Python's "%", counted as 0 fallback rows)."""
    if not JIT_ENABLED:
        return _python_rows(formats, data), 0
    n_rows = data.shape[0]
    row_end = np.empty(n_rows, dtype=np.int64)
    fallback = np.empty(n_rows, dtype=np.uint8)
    end, n_fallback = _format_block(data, data.view(np.uint64), kinds, precs, buf, row_end, fallback)
    if not n_fallback:
        return memoryview(buf)[:end], 0  # no copy: the caller writes it before the next block
    pieces = []
    start = 0
    for i in np.flatnonzero(fallback):
        cut = int(row_end[i])
        pieces.append(buf[start:cut].tobytes())
        pieces.append(_python_row(formats, data[i].tolist()).encode("ascii"))
        start = cut
    pieces.append(buf[start:end].tobytes())
    return b"".join(pieces), int(n_fallback)


def _new_file_mode():
    """0666 less the process umask (read once, at import: os.umask can only be read by setting it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


_NEW_FILE_MODE = _new_file_mode()


class _AtomicFile:
    """A file written under a temporary name in its target's folder, moved into place at commit.

    The one recipe behind every write of the package: :func:`tempfile.mkstemp` beside the target
    (same file system, so :func:`os.replace` is atomic), the mode a plain ``open()`` would give,
    then :func:`os.replace`.  Until :meth:`commit`, readers see the old file or none; :meth:`abort`
    (or a failed commit) removes the temporary file and leaves any old file untouched.
    """

    def __init__(self, path):
        self.path = Path(path)
        fd, self.tmp = tempfile.mkstemp(dir=self.path.parent, prefix="." + self.path.name + ".", suffix=".tmp")
        try:
            self._fh = os.fdopen(fd, "wb")
        except BaseException:
            os.close(fd)
            os.unlink(self.tmp)
            raise
        # A ".gz" target is written gzip-compressed; no name and no time in its header, so the
        # same rows always give the same bytes (run.json's digests, replays compared byte for byte).
        self._gz = (gzip.GzipFile(filename="", mode="wb", fileobj=self._fh, compresslevel=GZIP_LEVEL, mtime=0)
                    if is_gzip_path(self.path) else None)
        self.finished = False

    def write(self, data):
        (self._fh if self._gz is None else self._gz).write(data)

    def commit(self):
        try:
            if self._gz is not None:
                self._gz.close()
            self._fh.close()
            # mkstemp creates the file private (0600); give it the mode a plain open() would.
            os.chmod(self.tmp, _NEW_FILE_MODE)
            os.replace(self.tmp, self.path)
        except BaseException:
            self.abort()
            raise
        self.finished = True

    def abort(self):
        if self.finished:
            return
        self.finished = True
        try:
            self._fh.close()
        except OSError:
            pass
        if os.path.exists(self.tmp):
            os.unlink(self.tmp)

    def __del__(self):
        # Never committed (a writer dropped without close): remove the temporary file, quietly.
        if not getattr(self, "finished", True):
            try:
                self.abort()
            except Exception:  # noqa: BLE001 - nothing to report to at garbage collection
                pass


def open_atomic(path):
    """A binary file written under a temporary name beside ``path``, for writing in pieces:
    ``write(bytes)`` as often as needed, then ``commit()`` (moved into place) or ``abort()``
    (removed; any old file untouched).  The recipe of :func:`write_atomic_bytes`."""
    return _AtomicFile(path)


class AtomicWriter:
    """Base of the writers that fill one file in pieces through :func:`open_atomic` (``self._out``):
    :meth:`close` puts the file in place, :meth:`abort` removes it (any old file untouched); as a
    context manager, an exception inside the ``with`` block aborts."""

    def close(self):
        self._out.commit()

    def abort(self):
        self._out.abort()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def write_atomic_text(path, text):
    """Write text to ``path`` through a temporary file in the same folder and :func:`os.replace`."""
    write_atomic_bytes(path, text.encode("utf-8"))


def write_atomic_bytes(path, data):
    """Write bytes to ``path`` through a temporary file in the same folder and :func:`os.replace`.

    The atomic-write helper of the package (text goes through :func:`write_atomic_text`, CSV
    files through :class:`CsvWriter`, both on the same recipe): an interrupted write leaves the
    old file or none, never half a file under the final name.
    """
    out = _AtomicFile(path)
    try:
        out.write(data)
    except BaseException:
        out.abort()
        raise
    out.commit()


def _column_order(fmt, names, path):
    """The header of a written file: required (format order), optional (format order), extras."""
    names = list(names)
    missing = [name for name in fmt.required if name not in names]
    if missing:
        raise FormatError("cannot write a %s without column(s) %s" % (fmt.name, ", ".join(missing)), path)
    order = list(fmt.required) + [n for n in fmt.optional if n in names]
    order += [n for n in names if n not in order]
    _check_header(fmt, order, path, None)
    if len(order) != len(names):  # a name given twice (the header check cannot see it after the merge)
        twice = sorted({n for n in names if names.count(n) > 1})
        raise FormatError("column appears twice in the header", path, None, twice[0])
    return order


class CsvWriter(AtomicWriter):
    """Write one of the project's CSV files chunk by chunk, atomically, in bounded memory.

    The header is written when the writer is made; each :meth:`write` appends the rows of one
    chunk; :meth:`close` moves the file into place.  Used as a context manager, an exception
    inside the ``with`` block removes the temporary file and leaves any existing file at
    ``path`` untouched.  Memory: the chunk given plus a formatting buffer of at most
    :attr:`BLOCK_ROWS` rows (24 bytes a cell).

    Parameters
    ----------
    path : str or Path
    fmt : CsvFormat
    names : iterable of str
        The columns every chunk will carry: every required column, optional and extra columns
        as wanted (extras must carry a unit suffix).  Header order: required (format order),
        then optional (format order), then extras (as given).

    Raises
    ------
    FormatError
        A required column is missing, or an extra one has no unit suffix or appears twice
        (raised before any file is made); :meth:`write`: a chunk lacks a column, has one not
        in the header, or has columns of different lengths.

    Examples
    --------
    >>> with CsvWriter(path, SOLUTION_CSV, columns) as out:   # doctest: +SKIP
    ...     for chunk in chunks:
    ...         out.write(chunk)
    """

    #: Rows per call of the compiled formatter.
    BLOCK_ROWS = 8192

    def __init__(self, path, fmt, names):
        self.path = Path(path)
        self.fmt = fmt
        self.names = _column_order(fmt, names, self.path)
        self.formats = [fmt.number_format(name) for name in self.names]
        self._kinds, self._precs = _compiled_formats(self.formats)
        #: Rows written so far, and those of them formatted by Python's "%" (see :func:`format_rows`).
        self.n_rows = 0
        self.n_fallback_rows = 0
        self._block = None
        self._buf = None
        self._out = _AtomicFile(self.path)
        try:
            self._out.write((",".join(self.names) + "\n").encode("utf-8"))
        except BaseException:
            self._out.abort()
            raise

    @property
    def closed(self):
        """True once the file is in place or abandoned."""
        return self._out.finished

    def write(self, columns):
        """Append the rows of one chunk.

        Parameters
        ----------
        columns : dict of str to array_like
            Exactly the writer's columns, all the same length (zero rows is allowed).  NaN is
            written as an empty field.
        """
        if self.closed:
            raise ValueError("%s: the CSV writer is closed" % self.path)
        missing = [name for name in self.names if name not in columns]
        if missing:
            raise FormatError("cannot write a %s without column(s) %s" % (self.fmt.name, ", ".join(missing)),
                              self.path)
        extra = [name for name in columns if name not in self.names]
        if extra:
            raise FormatError("column(s) %s not in the header (%s)" % (", ".join(extra), ", ".join(self.names)),
                              self.path)
        arrays = [np.asarray(columns[name], dtype=float).reshape(-1) for name in self.names]
        lengths = {len(a) for a in arrays}
        if len(lengths) > 1:
            raise FormatError("columns have different lengths %s" % sorted(lengths), self.path)
        n_rows = len(arrays[0])
        n_cols = len(arrays)
        for start in range(0, n_rows, self.BLOCK_ROWS):
            stop = min(start + self.BLOCK_ROWS, n_rows)
            if self._block is None or self._block.shape[0] < stop - start:
                rows = min(self.BLOCK_ROWS, n_rows)
                self._block = np.empty((rows, n_cols))
                self._buf = np.empty(rows * n_cols * _CELL_BYTES, dtype=np.uint8)
            block = self._block[: stop - start]
            for j, values in enumerate(arrays):
                block[:, j] = values[start:stop]
            text, n_fallback = _assemble(block, self.formats, self._kinds, self._precs, self._buf)
            self._out.write(text)
            self.n_fallback_rows += n_fallback
        self.n_rows += n_rows

    def close(self):
        """Move the file into place (no-op when already closed)."""
        if not self.closed:
            self._out.commit()


def write_csv(path, fmt, columns):
    """Write columns as one of the project's CSV files, atomically (one chunk through :class:`CsvWriter`).

    Parameters
    ----------
    path : str or Path
    fmt : CsvFormat
    columns : dict of str to array_like
        Every required column; optional and extra columns as wanted (extras must carry a unit
        suffix).  All the same length.  NaN is written as an empty field.

    Column order: required (format order), then optional (format order), then extras (as given).
    """
    with CsvWriter(path, fmt, columns) as out:
        out.write(columns)


def write_imu_csv(path, columns):
    """Write a generic IMU CSV; see :func:`write_csv`."""
    write_csv(path, IMU_CSV, columns)


def write_gnss_csv(path, columns):
    """Write a generic GNSS CSV; see :func:`write_csv`."""
    write_csv(path, GNSS_CSV, columns)


def write_reference_csv(path, columns):
    """Write a reference trajectory CSV; see :func:`write_csv`."""
    write_csv(path, REFERENCE_CSV, columns)


def write_solution_csv(path, columns):
    """Write a ``solution_<name>.csv``; see :func:`write_csv`."""
    write_csv(path, SOLUTION_CSV, columns)
