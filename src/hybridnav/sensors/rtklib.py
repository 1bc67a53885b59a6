"""RTKLIB solution files (``.pos``) and GPS time: reader, GPST -> UTC, GnssFix conversion.

Host side (numpy; not portable).  Conventions: :mod:`hybridnav` (SI units, POSIX UTC ``t_s``).

The ``.pos`` format is the text solution RTKLIB's ``rtkpost``/``rnx2rtkp``/``rtknavi`` write
(RTKLIB 2.4.3 manual, appendix B.3 "Solution File"; the demo5 fork writes the same layout).
Header lines start with ``%``; the last of them names the columns, for example::

    %  GPST          latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)
       sdne(m)   sdeu(m)   sdun(m) age(s)  ratio  vn(m/s)  ve(m/s)  vu(m/s)  sdvn  sdve  sdvu ...

(one line in the file).  The first column label is the time system (``GPST``, ``UTC`` or
``JST``); each data line then starts with two time tokens, either ``yyyy/mm/dd hh:mm:ss.sss``
or ``week tow`` (GPS week and seconds of week, used with GPST).  This reader supports the
latitude/longitude-in-degrees layout (the one in ``../shared/data/gnss_imu``) with the
whitespace separator; the ECEF (``x-ecef(m)``), ENU baseline (``e-baseline(m)``) and
degree-minute-second (``latitude(d'")``) layouts raise :class:`RtklibFormatError` naming the
file and line, as does any column name it does not know.

Columns of the returned :class:`PosSolution` (``name: header label``; absent labels give no
column): ``t_s`` (POSIX UTC), ``lat_deg``, ``lon_deg``, ``alt_hae_m: height(m)`` (``alt_msl_m``
instead when a header line says ``height=.../geodetic``), ``q: Q`` (RTKLIB solution quality:
1 fix, 2 float, 3 SBAS, 4 DGPS, 5 single, 6 PPP, 7 dead reckoning), ``num_sats: ns``,
``sigma_north_m/sigma_east_m/sigma_up_m: sdn/sde/sdu``, ``sqrtcov_north_east_m,
sqrtcov_east_up_m, sqrtcov_up_north_m: sdne/sdeu/sdun`` (RTKLIB writes the signed square root
of the covariance, ``sign(c)*sqrt(|c|)``), ``age_s: age(s)`` (differential age), ``ar_ratio:
ratio`` (ambiguity ratio test), ``vel_north_mps/vel_east_mps/vel_up_mps: vn/ve/vu``,
``sigma_vel_north_mps/..._east_mps/..._up_mps: sdvn/sdve/sdvu`` and
``sqrtcov_vel_north_east_mps, sqrtcov_vel_east_up_mps, sqrtcov_vel_up_north_mps:
sdvne/sdveu/sdvun``; plus ``line`` (1-based line number of each row in the file).

Bad data lines (wrong token count, a non-number, an out-of-range time field or quality, a time
that does not increase) are never silently dropped: each is recorded in
:attr:`PosSolution.bad_lines` with its line number and reason (``strict=True`` raises on the
first one instead).

Two parsers, one result: the per-line parser states every rule; the bulk parser (tried first)
reads a file in one vectorised pass when it can vouch for every data line, and otherwise hands
the whole file to the per-line parser, so bad lines are always named by the per-line rules.
The bulk parser converts the numbers with :func:`decimal_fields`, a numba kernel for plain
decimals that gives Python's ``float`` bits (also used by :mod:`hybridnav.sensors.imu_log`),
or ``np.loadtxt`` when a token is not a plain decimal or numba is absent.

GPS time
--------
GPST runs without leap seconds; ``GPST - UTC`` is the number of leap seconds inserted since the
GPS epoch (1980-01-06T00:00:00Z).  :data:`GPS_UTC_LEAP_SECONDS` lists each count with the UTC
instant it took effect, from the IERS Bulletin C history of TAI - UTC
(https://hpiers.obspm.fr/iers/bul/bulc/Leap_Second.dat): ``GPS - UTC = (TAI - UTC) - 19 s``.
The last entry, 18 s since 2017-01-01, is still current up to at least
:data:`LEAP_TABLE_VALID_UNTIL_UTC_S` (Bulletin C 70, July 2025: no leap second at the end of
December 2025); later times are converted with the last count.
"""

import calendar
import datetime
import io
import math
from pathlib import Path

import numpy as np

from hybridnav.core._jit import ENABLED as JIT_ENABLED, jit
from hybridnav.core.constants import rad_to_deg
from hybridnav.sensors.records import GnssFix
from hybridnav.sensors.rejections import BadLine, LogFileError

#: POSIX time of the GPS epoch, 1980-01-06T00:00:00Z.
GPS_EPOCH_POSIX_S = 315964800
SECONDS_PER_WEEK = 604800

# (UTC date the count took effect, GPS - UTC [s]); IERS Bulletin C history (TAI - UTC - 19 s).
_LEAP_DATES = (
    ((1980, 1, 6), 0),
    ((1981, 7, 1), 1),
    ((1982, 7, 1), 2),
    ((1983, 7, 1), 3),
    ((1985, 7, 1), 4),
    ((1988, 1, 1), 5),
    ((1990, 1, 1), 6),
    ((1991, 1, 1), 7),
    ((1992, 7, 1), 8),
    ((1993, 7, 1), 9),
    ((1994, 7, 1), 10),
    ((1996, 1, 1), 11),
    ((1997, 7, 1), 12),
    ((1999, 1, 1), 13),
    ((2006, 1, 1), 14),
    ((2009, 1, 1), 15),
    ((2012, 7, 1), 16),
    ((2015, 7, 1), 17),
    ((2017, 1, 1), 18),
)

#: ``((utc_start_posix_s, gps_minus_utc_s), ...)`` in increasing time.
GPS_UTC_LEAP_SECONDS = tuple(
    (calendar.timegm((y, m, d, 0, 0, 0)), n) for (y, m, d), n in _LEAP_DATES
)

#: The table is known complete up to this UTC instant (2026-01-01, IERS Bulletin C 70).
LEAP_TABLE_VALID_UNTIL_UTC_S = calendar.timegm((2026, 1, 1, 0, 0, 0))

_LEAP_UTC_START_S = np.array([s for s, _ in GPS_UTC_LEAP_SECONDS], dtype=float)
_LEAP_COUNT_S = np.array([n for _, n in GPS_UTC_LEAP_SECONDS], dtype=float)
# The same instants on the GPST axis (GPST "seconds since 1970 without leap seconds").
_LEAP_GPST_START_S = _LEAP_UTC_START_S + _LEAP_COUNT_S


class RtklibFormatError(LogFileError):
    """A file does not follow the RTKLIB format; the message names the file and line.

    Attributes ``path`` and ``line`` (1-based, or None) repeat what the message says.
    """


class GpsTimeError(ValueError):
    """A GPS time outside the range the leap-second table covers (before the GPS epoch)."""


def _check_after_gps_epoch(t, what):
    if np.any(t < GPS_EPOCH_POSIX_S - 1e-9):
        raise GpsTimeError("%s before the GPS epoch 1980-01-06 cannot be converted" % what)


def gps_minus_utc_s(t_gpst_s):
    """Leap seconds ``GPST - UTC`` [s] in force at a GPS time.

    Parameters
    ----------
    t_gpst_s : float or array_like
        GPS time as POSIX-like seconds since 1970 without leap seconds (the form RTKLIB's
        ``gtime_t`` and TIMETAG files use).

    Returns
    -------
    float or ndarray
        The IERS Bulletin C count (:data:`GPS_UTC_LEAP_SECONDS`) minus 19 s (TAI - GPS).
    """
    t = np.asarray(t_gpst_s, dtype=float)
    _check_after_gps_epoch(t, "GPS time")
    idx = np.searchsorted(_LEAP_GPST_START_S, t, side="right") - 1
    out = _LEAP_COUNT_S[idx]
    return float(out) if out.ndim == 0 else out


def gpst_to_utc(t_gpst_s):
    """GPS time to POSIX UTC seconds: ``t_utc = t_gpst - (GPST - UTC)`` (leap-second table).

    A time inside an inserted leap second (23:59:60 UTC) has no POSIX value and maps onto the
    first second of the next day.
    """
    t = np.asarray(t_gpst_s, dtype=float)
    out = t - gps_minus_utc_s(t)
    return float(out) if np.ndim(out) == 0 else out


def utc_to_gpst(t_utc_s):
    """POSIX UTC seconds to GPS time (inverse of :func:`gpst_to_utc`)."""
    t = np.asarray(t_utc_s, dtype=float)
    _check_after_gps_epoch(t, "UTC time")
    idx = np.searchsorted(_LEAP_UTC_START_S, t, side="right") - 1
    out = t + _LEAP_COUNT_S[idx]
    return float(out) if out.ndim == 0 else out


def gps_week_tow_to_gpst(week, tow_s):
    """GPS week number (continuous, not modulo 1024) and seconds of week to GPST seconds."""
    return GPS_EPOCH_POSIX_S + np.asarray(week, dtype=float) * SECONDS_PER_WEEK + np.asarray(
        tow_s, dtype=float)


# header label -> (column name, integer column)
_POS_COLUMNS = {
    "latitude(deg)": ("lat_deg", False),
    "longitude(deg)": ("lon_deg", False),
    "height(m)": ("alt_hae_m", False),
    "Q": ("q", True),
    "ns": ("num_sats", True),
    "sdn(m)": ("sigma_north_m", False),
    "sde(m)": ("sigma_east_m", False),
    "sdu(m)": ("sigma_up_m", False),
    "sdne(m)": ("sqrtcov_north_east_m", False),
    "sdeu(m)": ("sqrtcov_east_up_m", False),
    "sdun(m)": ("sqrtcov_up_north_m", False),
    "age(s)": ("age_s", False),
    "ratio": ("ar_ratio", False),
    "vn(m/s)": ("vel_north_mps", False),
    "ve(m/s)": ("vel_east_mps", False),
    "vu(m/s)": ("vel_up_mps", False),
    "sdvn": ("sigma_vel_north_mps", False),
    "sdve": ("sigma_vel_east_mps", False),
    "sdvu": ("sigma_vel_up_mps", False),
    "sdvne": ("sqrtcov_vel_north_east_mps", False),
    "sdveu": ("sqrtcov_vel_east_up_mps", False),
    "sdvun": ("sqrtcov_vel_up_north_mps", False),
}
# first position label of the layouts RTKLIB can write but this reader does not support
_UNSUPPORTED_LAYOUTS = {
    "x-ecef(m)": "ECEF x/y/z",
    "e-baseline(m)": "ENU baseline",
    "latitude(d'\")": "latitude/longitude in degrees-minutes-seconds",
}
_TIME_SYSTEMS = {"GPST": 0.0, "UTC": 0.0, "JST": 9 * 3600.0}  # JST = UTC + 9 h
_REQUIRED = ("lat_deg", "lon_deg", "q", "num_sats")
_MAX_Q = 7


class PosSolution:
    """Columns of an RTKLIB ``.pos`` file (see the module docstring for the names).

    Attributes
    ----------
    path : Path
    columns : dict of str -> ndarray
        One array per column, all of the same length (``q``, ``num_sats`` and ``line`` are
        int64, the rest float64).
    bad_lines : list of BadLine
    header : list of str
        The ``%`` lines, without the ``%``.
    time_system : str
        ``"GPST"``, ``"UTC"`` or ``"JST"`` (as labelled in the file; ``t_s`` is always UTC).
    time_format : str
        ``"calendar"`` (``yyyy/mm/dd hh:mm:ss``) or ``"week_tow"``.
    parsed_by : str
        ``"bulk"`` or ``"lines"``: which parser of :func:`read_pos` read the file (the
        results are the same; this is for tests and profiles).
    """

    def __init__(self, path, columns, bad_lines, header, time_system, time_format,
                 parsed_by="lines"):
        self.path = path
        self.columns = columns
        self.bad_lines = bad_lines
        self.header = header
        self.time_system = time_system
        self.time_format = time_format
        self.parsed_by = parsed_by

    def __len__(self):
        return len(self.columns["t_s"])

    def __getitem__(self, name):
        return self.columns[name]

    def __contains__(self, name):
        return name in self.columns

    def keys(self):
        return self.columns.keys()

    def __repr__(self):
        return "PosSolution(%s, %d epochs, %d bad lines)" % (self.path, len(self),
                                                           len(self.bad_lines))


def _parse_header(path, header_lines):
    """Column names (output names) and the time system from the ``%`` lines."""
    col_line = None
    for line_no, text in header_lines:
        tokens = text.split()
        if tokens and tokens[0] in _TIME_SYSTEMS:
            col_line = (line_no, tokens)
    if col_line is None:
        raise RtklibFormatError("no column header line (a '%' line starting with GPST, UTC or "
                                "JST) before the first data line", path,
                                header_lines[-1][0] if header_lines else 1)
    line_no, tokens = col_line
    geodetic = any("geodetic" in text and "height" in text for _, text in header_lines)
    names = []
    for label in tokens[1:]:
        if label in _UNSUPPORTED_LAYOUTS:
            raise RtklibFormatError(
                "unsupported RTKLIB solution layout: %s (column %r); only latitude(deg) "
                "longitude(deg) height(m) is supported" % (_UNSUPPORTED_LAYOUTS[label], label),
                path, line_no)
        if "," in label:
            raise RtklibFormatError("unsupported field separator in column header %r (only "
                                    "whitespace-separated files are supported)" % label,
                                    path, line_no)
        if label not in _POS_COLUMNS:
            raise RtklibFormatError("unknown column %r in the header (expected one of %s)"
                                    % (label, ", ".join(_POS_COLUMNS)), path, line_no)
        name = _POS_COLUMNS[label][0]
        if name == "alt_hae_m" and geodetic:
            name = "alt_msl_m"
        if name in names:
            raise RtklibFormatError("duplicated column %r" % label, path, line_no)
        names.append(name)
    missing = [n for n in _REQUIRED if n not in names]
    if missing:
        raise RtklibFormatError("column header lacks %s" % ", ".join(missing), path, line_no)
    return names, tokens[0]


class _LineError(Exception):
    pass


def _calendar_time_s(date_tok, time_tok, day_cache):
    """``yyyy/mm/dd`` and ``hh:mm:ss.sss`` to seconds since 1970 (in the file's time system)."""
    day_s = day_cache.get(date_tok)
    if day_s is None:
        parts = date_tok.split("/")
        if len(parts) != 3:
            raise _LineError("bad date %r (expected yyyy/mm/dd)" % date_tok)
        try:
            y, m, d = (int(p) for p in parts)
            datetime.date(y, m, d)  # validates the day of the month
        except ValueError:
            raise _LineError("bad date %r (expected yyyy/mm/dd)" % date_tok) from None
        day_s = calendar.timegm((y, m, d, 0, 0, 0))
        day_cache[date_tok] = day_s
    parts = time_tok.split(":")
    if len(parts) != 3:
        raise _LineError("bad time of day %r (expected hh:mm:ss.sss)" % time_tok)
    try:
        hh = int(parts[0])
        mm = int(parts[1])
        ss = float(parts[2])
    except ValueError:
        raise _LineError("bad time of day %r (expected hh:mm:ss.sss)" % time_tok) from None
    if not (0 <= hh <= 23 and 0 <= mm <= 59 and 0.0 <= ss < 61.0):
        raise _LineError("time of day %r out of range" % time_tok)
    return day_s + hh * 3600 + mm * 60 + ss


def _week_tow_time_s(week_tok, tow_tok):
    try:
        week = int(week_tok)
        tow = float(tow_tok)
    except ValueError:
        raise _LineError("bad GPS week/seconds %r %r" % (week_tok, tow_tok)) from None
    if week < 0 or not (0.0 <= tow < SECONDS_PER_WEEK):
        raise _LineError("GPS week/seconds %r %r out of range" % (week_tok, tow_tok))
    return GPS_EPOCH_POSIX_S + week * SECONDS_PER_WEEK + tow


def read_pos(path, strict=False, bulk=True):
    """Read an RTKLIB ``.pos`` solution file (lat/lon/height layout) into columns.

    Parameters
    ----------
    path : str or Path
    strict : bool
        Raise :class:`RtklibFormatError` at the first bad data line instead of recording it
        in ``bad_lines``.
    bulk : bool
        Try the bulk parser first (:func:`_read_pos_bulk`: one vectorised pass over the
        file, for files whose every data line it can vouch for); it gives the per-line
        parser's result bit for bit, and the per-line parser reads any file it declines
        (``PosSolution.parsed_by`` says which one did).  ``False`` forces the per-line
        parser (the reference the bulk one is tested against).

    Returns
    -------
    PosSolution
        ``t_s`` is POSIX UTC: GPST times are converted with :func:`gpst_to_utc` (leap-second
        table), JST minus 9 h.

    Raises
    ------
    RtklibFormatError
        Missing or unsupported column header (ECEF, ENU, d-m-s layouts, unknown labels), no
        data, or (``strict``) a bad data line; the message names the file and line.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise RtklibFormatError("cannot read file (%s)" % exc.strerror, path) from None
    if bulk:
        pos = _read_pos_blocks(path, raw)
        if pos is not None:
            return pos
    # the text the per-line parser has always read (ASCII, undecodable bytes replaced)
    return _read_pos_lines(path, raw.decode("ascii", errors="replace"), strict)


def _pos_solution(path, names, time_system, t_file, table, line_nos, bad, header,
                  time_format, parsed_by):
    """The :class:`PosSolution` of parsed rows (``t_file`` in the file's time system)."""
    if time_system == "GPST":
        t_s = gpst_to_utc(t_file)
    else:
        t_s = t_file - _TIME_SYSTEMS[time_system]
    columns = {"t_s": np.atleast_1d(t_s)}
    for j, name in enumerate(names):
        is_int = name in ("q", "num_sats")
        columns[name] = table[:, j].astype(np.int64) if is_int else table[:, j]
    columns["line"] = np.asarray(line_nos, dtype=np.int64)
    return PosSolution(path, columns, bad, header, time_system, time_format, parsed_by)


# ---------------------------------------------------------------- bulk number conversion
# (shared with hybridnav.sensors.imu_log: the two bulk log readers' one token converter)

_POW10 = np.array([10.0 ** k for k in range(23)])  # exact doubles (10**22 < 2**53 * 2**22)
_MAX_DIGITS = 15  # significant digits: the mantissa stays below 10**15 < 2**53


@jit
def _decimal_fields_kernel(buf, starts, ends, is_sep, collapse, out, ok):
    """Plain decimal tokens of each line -> ``out[i, :]``; ``ok[i]`` when the line is exactly
    ``out.shape[1]`` such tokens.

    A token is ``[+-]digits[.digits]`` (``5.`` and ``.5`` too) with at most 15 significant
    and 22 fraction digits; its value is ``M / 10**k`` with the integer mantissa ``M`` and
    ``10**k`` both exact doubles, so the one division is the correctly rounded value of the
    decimal, which is what Python's ``float`` (and ``np.loadtxt``) return (Clinger 1990, "How
    to read floating point numbers accurately", the exact fast path).  Anything else (an
    exponent, more digits, a foreign byte, a wrong count) leaves the line not ok for the
    caller's general path.  ``is_sep`` (256 bools) marks separator bytes; ``collapse``: a
    run of separators is one (blanks), else exactly one separator between tokens (commas).
    """
    n_cols = out.shape[1]
    for i in range(len(starts)):
        p = starts[i]
        e = ends[i]
        ok[i] = False
        if collapse:
            while p < e and is_sep[buf[p]]:
                p += 1
        col = 0
        good = True
        while p < e:
            if col == n_cols:
                good = False
                break
            neg = False
            c = buf[p]
            if c == 45 or c == 43:  # - +
                neg = c == 45
                p += 1
            mant = 0
            sig = 0
            frac = 0
            n_dig = 0
            seen_point = False
            while p < e:
                c = buf[p]
                if 48 <= c <= 57:
                    n_dig += 1
                    if mant > 0 or c != 48:
                        sig += 1
                    mant = mant * 10 + (c - 48)
                    if seen_point:
                        frac += 1
                elif c == 46 and not seen_point:
                    seen_point = True
                else:
                    break
                p += 1
            if n_dig == 0 or sig > _MAX_DIGITS or frac > 22:
                good = False
                break
            if p < e and not is_sep[buf[p]]:
                good = False  # exponent, second point, foreign byte
                break
            value = mant / _POW10[frac]
            out[i, col] = -value if neg else value
            col += 1
            if p < e:  # at a separator
                p += 1
                if collapse:
                    while p < e and is_sep[buf[p]]:
                        p += 1
                elif p == e:
                    good = False  # a trailing separator: an empty last field
                    break
        ok[i] = good and col == n_cols
    return 0


def decimal_fields(buf, starts, ends, n_cols, separators, collapse):
    """Convert the plain decimal fields of many lines at once (host wrapper of the kernel).

    Parameters
    ----------
    buf : ndarray of uint8
        The file bytes.
    starts, ends : ndarray of int64
        Each line's first byte and end (exclusive; without its line break).
    n_cols : int
        Fields per line.
    separators : bytes
        The separator bytes.
    collapse : bool
        Runs of separators count as one (and may lead or trail the line).

    Returns
    -------
    values : ndarray (n, n_cols)
        Meaningful where ``ok``.
    ok : ndarray (n,) of bool
        Lines of exactly ``n_cols`` plain decimals (see :func:`_decimal_fields_kernel`),
        converted to the bits Python's ``float`` gives; None when numba is not available
        (the kernel would then be far slower than ``np.loadtxt``: callers use that instead).
    """
    if not JIT_ENABLED:
        return None, None
    is_sep = np.zeros(256, dtype=np.bool_)
    is_sep[np.frombuffer(separators, dtype=np.uint8)] = True
    out = np.empty((len(starts), n_cols))
    ok = np.zeros(len(starts), dtype=np.bool_)
    _decimal_fields_kernel(buf, np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64),
                           is_sep, bool(collapse), out, ok)
    return out, ok


# Bytes the bulk parser accepts in data lines (numbers, the date and time separators, blanks).
_BULK_DATA_BYTES = b"0123456789+-.eE/: \t\n"
_DATE_TIME_TO_BLANK = bytes.maketrans(b"/:", b"  ")
# Bytes that break or end a line for str.splitlines()/str.split() beyond \n and \r (the
# per-line parser's rules): a file holding any is left to the per-line parser.
_LINE_BREAK_BYTES = (b"\x0b", b"\x0c", b"\x1c", b"\x1d", b"\x1e", b"\x1f")
_WS = np.zeros(256, dtype=bool)
_WS[[32, 9]] = True
_DIGIT = np.zeros(256, dtype=bool)
_DIGIT[48:58] = True
# "yyyy/mm/dd hh:mm:ss": byte class of the first 19 bytes of a calendar data line (RTKLIB's
# "%04d/%02d/%02d %02d:%02d:%0*.*f" time, outtime() of solution.c)
_CAL_TEMPLATE = "dddd/dd/dd_dd:dd:dd"
_CAL_DIGIT_COLS = np.array([i for i, c in enumerate(_CAL_TEMPLATE) if c == "d"])
_CAL_SLASH_COLS = np.array([i for i, c in enumerate(_CAL_TEMPLATE) if c == "/"])
_CAL_COLON_COLS = np.array([i for i, c in enumerate(_CAL_TEMPLATE) if c == ":"])
_CAL_BLANK_COL = _CAL_TEMPLATE.index("_")
_DAYS_IN_MONTH = np.array([31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31], dtype=np.int64)


def _days_from_civil(y, m, d):
    """Days since 1970-01-01 of proleptic Gregorian dates (int64 arrays; ``calendar.timegm``
    / 86400).  H. Hinnant, "chrono-compatible low-level date algorithms" (days_from_civil)."""
    y = y - (m <= 2)
    era = np.floor_divide(y, 400)
    yoe = y - era * 400
    doy = (153 * (m + np.where(m > 2, -3, 9)) + 2) // 5 + d - 1
    doe = yoe * 365 + yoe // 4 - yoe // 100 + doy
    return era * 146097 + doe - 719468


#: Data lines per call of the bulk parser: its working arrays (a few bytes per byte of text) stay
#: at a few MB whatever the file's length (an hour of 4 Hz epochs is 14,400 lines).
_BULK_BLOCK_LINES = 4096


def _read_pos_blocks(path, raw):
    """:func:`_read_pos_bulk` block by block: the per-line parser's result, or None.

    The lines before the first data line (the ``%`` header) are put in front of every block of
    :data:`_BULK_BLOCK_LINES` lines, so each block is parsed as a file of its own; line numbers
    are moved back to the file's, the header's copies are dropped, and the times must still
    increase across blocks.  Any block the bulk parser declines sends the whole file to the
    per-line parser, as for one block.
    """
    nl = [-1]
    start = 0
    while True:  # end of the header: the line before the first line not blank and not '%'
        end = raw.find(b"\n", start)
        line = raw[start:] if end < 0 else raw[start:end]
        text = line.strip()
        if text and not text.startswith(b"%"):
            break
        if end < 0:
            return _read_pos_bulk(path, raw)  # no data line: the bulk parser's own verdict
        start = end + 1
    prefix = raw[:start]
    n_prefix = prefix.count(b"\n")
    # block boundaries: _BULK_BLOCK_LINES data lines each (blank and '%' lines ride along); a
    # tail without data lines joins the last block
    bounds = []
    pos = start
    while pos < len(raw):
        end = pos
        n_data = 0
        while end < len(raw) and n_data < _BULK_BLOCK_LINES:
            k = raw.find(b"\n", end)
            nxt = len(raw) if k < 0 else k + 1
            text = raw[end:nxt].strip()
            if text and not text.startswith(b"%"):
                n_data += 1
            end = nxt
        if n_data == 0 and bounds:
            bounds[-1] = (bounds[-1][0], end)
        else:
            bounds.append((pos, end))
        pos = end
    parts = []
    first_line = n_prefix + 1  # 1-based file line of the block's first line
    for pos, end in bounds:
        block = raw[pos:end]
        sol = _read_pos_bulk(path, prefix + block)
        if sol is None:
            return None
        shift = first_line - 1 - n_prefix
        sol.columns["line"] = sol.columns["line"] + shift
        parts.append((sol, shift))
        first_line += block.count(b"\n")
    if len(parts) == 1:
        return parts[0][0]
    first = parts[0][0]
    cols = {name: np.concatenate([p.columns[name] for p, _ in parts]) for name in first.columns}
    if not np.all(np.diff(cols["t_s"]) > 0) or any(p.time_format != first.time_format for p, _ in parts):
        return None
    n_prefix_header = sum(1 for line in prefix.split(b"\n") if line.strip().startswith(b"%"))
    header = list(first.header)
    for p, _ in parts[1:]:
        # a later block's header list is the prefix's copy, then any '%' comment line of its own
        header += p.header[n_prefix_header:]
    return PosSolution(path, cols, [], header, first.time_system, first.time_format, "bulk")


def _read_pos_bulk(path, raw):
    """The bulk parser of :func:`read_pos`: the per-line parser's result, or None.

    It vouches for a file only if the per-line rules cannot reject or read any of its lines
    differently: no line breaks other than LF and CR LF; no data line starting with a blank;
    data lines all in one time form (calendar lines laid out as RTKLIB writes them,
    ``yyyy/mm/dd hh:mm:ss...``, and no other ``/`` or ``:``; week/tow lines with an all-digit
    week), each of the expected field count; every date, time of day, quality and ``ns`` in
    range, every value finite and the times strictly increasing.  Anything else returns None:
    the per-line parser then reads the whole file, so bad lines are always found and named by
    the per-line rules.  The numbers: :func:`decimal_fields` (plain decimals, numba), else one
    ``np.loadtxt`` over the number bytes; both give the bits of Python's ``float`` (loadtxt
    converts with the same correctly rounded ``PyOS_string_to_double``; the tests compare the
    two parsers on real, made and randomly damaged files).
    """
    if any(b in raw for b in _LINE_BREAK_BYTES):
        return None
    if b"\r" in raw:
        if raw.count(b"\r") != raw.count(b"\r\n"):
            return None
        raw = raw.replace(b"\r\n", b"\n")
    # the lines of raw.split(b"\n") (a final empty one included), as byte ranges
    buf = np.frombuffer(raw, dtype=np.uint8)
    nl = np.flatnonzero(buf == 10)
    starts = np.concatenate(([0], nl + 1))
    lengths = np.concatenate((nl, [len(raw)])) - starts
    nonempty = np.flatnonzero(lengths > 0)
    first = buf[starts[nonempty]]
    header = []  # (line_no, text without the %)
    # header lines, blank-led lines: few; Python for them only
    special = nonempty[(first == 37) | _WS[first]]
    for i in special.tolist():
        stripped = raw[starts[i]:starts[i] + lengths[i]].strip()
        if not stripped:
            continue
        if not stripped.startswith(b"%"):
            return None  # a data line led by blanks
        header.append((i + 1, stripped[1:].decode("ascii", errors="replace")))
    is_data = np.zeros(len(starts), dtype=bool)
    is_data[nonempty] = True
    is_data[special] = False
    data_idx = np.flatnonzero(is_data)
    n = len(data_idx)
    if n == 0:
        return None
    first_data = int(data_idx[0])
    names, time_system = _parse_header(path, [h for h in header if h[0] <= first_data])
    if data_idx[-1] - data_idx[0] + 1 == n:  # contiguous: slice, no copy of lines
        data = raw[starts[data_idx[0]]:starts[data_idx[-1]] + lengths[data_idx[-1]]]
        line_starts = starts[data_idx] - starts[data_idx[0]]
    else:
        data = b"\n".join([raw[a:a + k] for a, k in zip(starts[data_idx].tolist(),
                                                         lengths[data_idx].tolist())])
        line_starts = np.concatenate(([0], np.cumsum(lengths[data_idx] + 1)[:-1]))
    dbuf = np.frombuffer(data, dtype=np.uint8)
    n_slash, n_colon = data.count(b"/"), data.count(b":")
    if n_slash == 2 * n and n_colon == 2 * n:
        time_format = "calendar"
        if np.any(lengths[data_idx] < len(_CAL_TEMPLATE)):
            return None
        head = dbuf[line_starts[:, None] + np.arange(len(_CAL_TEMPLATE))]
        if not (_DIGIT[head[:, _CAL_DIGIT_COLS]].all() and (head[:, _CAL_SLASH_COLS] == 47).all()
                and (head[:, _CAL_COLON_COLS] == 58).all() and _WS[head[:, _CAL_BLANK_COL]].all()):
            return None
        n_time = 6
    elif n_slash == 0 and n_colon == 0:
        time_format = "week_tow"
        # the week (token 0) must be digits only, as int() reads it
        token_end = np.append(np.flatnonzero(_WS[dbuf] | (dbuf == 10)), len(dbuf))
        end0 = token_end[np.searchsorted(token_end, line_starts)]
        non_digit = np.flatnonzero(~_DIGIT[dbuf] & ~_WS[dbuf] & (dbuf != 10))
        if np.any(np.searchsorted(non_digit, end0) != np.searchsorted(non_digit, line_starts)):
            return None
        n_time = 2
    else:
        return None
    n_cols = n_time + len(names)
    table, ok = decimal_fields(dbuf, line_starts, line_starts + lengths[data_idx], n_cols,
                               b" \t/:", True)
    if ok is None or not ok.all():
        # exponents, long mantissas, no numba: loadtxt over the number bytes (date and time
        # separators turned into blanks)
        if data.translate(None, _BULK_DATA_BYTES):
            return None
        try:
            table = np.loadtxt(io.BytesIO(data.translate(_DATE_TIME_TO_BLANK)), dtype=float,
                               ndmin=2, comments=None)
        except ValueError:
            return None
    if table.shape != (n, n_cols) or not np.all(np.isfinite(table)):
        return None
    if time_format == "calendar":
        y, m, d, hh, mm = (table[:, j].astype(np.int64) for j in range(5))
        ss = table[:, 5]
        if not (np.all((y >= 1) & (y <= 9999) & (m >= 1) & (m <= 12) & (d >= 1))
                and np.all((hh <= 23) & (mm <= 59) & (ss >= 0.0) & (ss < 61.0))):
            return None
        leap = (y % 4 == 0) & ((y % 100 != 0) | (y % 400 == 0))
        if np.any(d > _DAYS_IN_MONTH[m - 1] + (leap & (m == 2))):
            return None
        # the per-line sum: integer seconds (exact) plus the float seconds, one rounding
        t_file = (_days_from_civil(y, m, d) * 86400 + hh * 3600 + mm * 60) + ss
    else:
        week, tow = table[:, 0], table[:, 1]
        if not (np.all(week < 2 ** 31) and np.all((tow >= 0.0) & (tow < SECONDS_PER_WEEK))):
            return None
        t_file = (GPS_EPOCH_POSIX_S + week.astype(np.int64) * SECONDS_PER_WEEK) + tow
    values = table[:, n_time:]
    q = values[:, names.index("q")]
    ns = values[:, names.index("num_sats")]
    if not (np.all((q == np.trunc(q)) & (q >= 0) & (q <= _MAX_Q))
            and np.all((ns == np.trunc(ns)) & (ns >= 0)) and np.all(np.diff(t_file) > 0)):
        return None
    return _pos_solution(path, names, time_system, t_file, values, data_idx + 1, [],
                         [h for _, h in header], time_format, "bulk")


def _read_pos_lines(path, text, strict=False):
    """The per-line parser of :func:`read_pos` (every rule of a bad line is stated here)."""
    header = []  # (line_no, text without the %)
    names = None
    n_fields = None
    time_format = None
    time_system = None
    day_cache = {}
    values = []
    times = []
    line_nos = []
    bad = []
    last_t = -math.inf

    def reject(line_no, reason, raw):
        if strict:
            raise RtklibFormatError(reason, path, line_no)
        bad.append(BadLine(line_no, reason, raw))

    for line_no, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped:
            continue
        if stripped.startswith("%"):
            # a '%' line after the data started is kept as a comment; it cannot re-lay columns
            header.append((line_no, stripped[1:]))
            continue
        if names is None:
            names, time_system = _parse_header(path, header)
            n_fields = 2 + len(names)
        tokens = stripped.split()
        if len(tokens) != n_fields:
            reject(line_no, "expected %d fields, found %d" % (n_fields, len(tokens)), raw)
            continue
        try:
            # the time form is that of the first valid line; a line in the other form is bad
            line_format = "calendar" if "/" in tokens[0] else "week_tow"
            if time_format is not None and line_format != time_format:
                raise _LineError("time %s %s is not in the file's %s form"
                                 % (tokens[0], tokens[1], time_format))
            if line_format == "calendar":
                t = _calendar_time_s(tokens[0], tokens[1], day_cache)
            else:
                t = _week_tow_time_s(tokens[0], tokens[1])
            try:
                vals = [float(x) for x in tokens[2:]]
            except ValueError:
                raise _LineError("non-numeric field") from None
            if not all(math.isfinite(v) for v in vals):
                raise _LineError("non-finite field")
        except _LineError as exc:
            reject(line_no, str(exc), raw)
            continue
        iq = names.index("q")
        q = vals[iq]
        if q != int(q) or not (0 <= q <= _MAX_Q):
            reject(line_no, "quality Q=%r not an integer 0..%d" % (tokens[2 + iq], _MAX_Q), raw)
            continue
        ins = names.index("num_sats")
        if vals[ins] != int(vals[ins]) or vals[ins] < 0:
            reject(line_no, "ns=%r not a non-negative integer" % tokens[2 + ins], raw)
            continue
        if t <= last_t:
            reject(line_no, "time does not increase (%s %s)" % (tokens[0], tokens[1]), raw)
            continue
        last_t = t
        time_format = line_format
        times.append(t)
        values.append(vals)
        line_nos.append(line_no)
    if names is None:
        raise RtklibFormatError("no data lines", path)
    if not times:
        raise RtklibFormatError("no valid data lines (%d bad)" % len(bad), path)

    return _pos_solution(path, names, time_system, np.array(times, dtype=float),
                         np.array(values, dtype=float), line_nos, bad,
                         [h for _, h in header], time_format, "lines")


#: RTKLIB solution quality Q -> GGA fix quality (see :func:`gga_quality_from_rtklib_q`).
RTKLIB_Q_TO_GGA = {0: 0, 1: 4, 2: 5, 3: 2, 4: 2, 5: 1, 6: 3, 7: 6}


def gga_quality_from_rtklib_q(q):
    """GGA fix quality (the ``GnssFix.fix_quality`` scale) from an RTKLIB solution quality.

    1 fix -> 4 (RTK fixed), 2 float -> 5 (RTK float), 3 SBAS -> 2 (differential), 4 DGPS -> 2,
    5 single -> 1 (GPS fix), 6 PPP -> 3, 7 dead reckoning -> 6, 0 -> 0 (invalid).  PPP has no
    GGA code; 3 is the one RTKLIB's own GGA writer uses for it (``solq_nmea`` table in
    RTKLIB ``src/solution.c``, which pairs NMEA 3 with SOLQ_PPP and 6 with SOLQ_DR).  RTKLIB
    writes SBAS as 0 there; 2 is used here because an SBAS solution is a differential fix.
    """
    try:
        return RTKLIB_Q_TO_GGA[int(q)]
    except KeyError:
        raise ValueError("RTKLIB quality Q=%r is not 0..7" % (q,)) from None


def pos_to_fixes(pos):
    """Convert a :class:`PosSolution` to :class:`~hybridnav.sensors.records.GnssFix` records.

    ``fix_quality`` from :func:`gga_quality_from_rtklib_q`, ``valid = Q != 0``;
    ``sigma_down_m = sdu`` (a standard deviation has no sign), ``vel_down_mps = -vu``, the velocity
    sigmas ``sdvn``, ``sdve``, ``sdvu`` where the file has them;
    ``speed_mps`` and ``track_deg`` (clockwise from north, in [0, 360)) from vn/ve when the
    file has velocities (the track is noise when the speed is near zero); ``alt_msl_m`` and
    ``geoid_sep_m`` are None (a ``.pos`` height is ellipsoidal unless the header says
    geodetic); ``date_ymd``/``tod_s`` from ``t_s`` (UTC); ``sentences = "RTKLIB-POS"``.

    Column by column (the calendar date once per UTC day); the records get exactly the
    attributes ``GnssFix(**fields)`` sets, without its per-field keyword handling (most of the
    cost of thousands of records).  Columnar users should take ``pos.columns`` instead; a long
    log is better read as :func:`iter_pos_fixes` (the records a block at a time).
    """
    return list(iter_pos_fixes(pos))


def iter_pos_fixes(pos, block_rows=4096):
    """:func:`pos_to_fixes`'s records, ``block_rows`` at a time (only one block's records exist at once)."""
    n = len(pos)
    for a in range(0, n, block_rows):
        yield from _pos_block_fixes({key: v[a:a + block_rows] for key, v in pos.columns.items()},
                                    min(block_rows, n - a))


def _pos_block_fixes(c, n):
    """The records of ``n`` rows of ``.pos`` columns ``c`` (:func:`pos_to_fixes`)."""
    has_vel = "vel_north_mps" in c and "vel_east_mps" in c
    none = [None] * n

    def col(name):
        return c[name].tolist() if name in c else none

    t_s = c["t_s"].tolist()
    whole = list(map(math.floor, t_s))
    tod = [(w % 86400) + round(t - w, 6) for t, w in zip(t_s, whole)]  # file resolution <= 1 us
    days = {}
    for day in set(w // 86400 for w in whole):
        d = datetime.datetime.fromtimestamp(day * 86400, tz=datetime.timezone.utc)
        days[day] = (d.year, d.month, d.day)
    date = [days[w // 86400] for w in whole]
    q = c["q"].tolist()
    vn, ve, vu = col("vel_north_mps"), col("vel_east_mps"), col("vel_up_mps")
    if has_vel:
        speed = list(map(math.hypot, vn, ve))
        track = [rad_to_deg(a) % 360.0 for a in map(math.atan2, ve, vn)]
    else:
        speed = track = none
    fields = {
        "t_s": t_s, "tod_s": tod, "date_ymd": date,
        "lat_deg": c["lat_deg"].tolist(), "lon_deg": c["lon_deg"].tolist(),
        "alt_hae_m": col("alt_hae_m"), "alt_msl_m": col("alt_msl_m"),
        "speed_mps": speed, "track_deg": track,
        "vel_north_mps": vn, "vel_east_mps": ve,
        "vel_down_mps": none if vu is none else [-v for v in vu],
        "fix_quality": list(map(gga_quality_from_rtklib_q, q)), "valid": [v != 0 for v in q],
        "num_sats": c["num_sats"].tolist(),
        "sigma_north_m": col("sigma_north_m"), "sigma_east_m": col("sigma_east_m"),
        "sigma_down_m": col("sigma_up_m"),
        "sigma_vel_north_mps": col("sigma_vel_north_mps"), "sigma_vel_east_mps": col("sigma_vel_east_mps"),
        "sigma_vel_down_mps": col("sigma_vel_up_mps"),
        "sentences": ["RTKLIB-POS"] * n,
    }
    names = GnssFix.FIELDS
    columns = [fields.get(name, none) for name in names]
    # through the records' own constructor (its field check), one keyword dict per epoch
    return [GnssFix(**dict(zip(names, row))) for row in zip(*columns)]
