"""The compiled CSV writer: byte-identical to Python's "%" formatting, streaming, atomic.

Every expected text here is built by Python's own ``"%.6f" % x`` (etc.) inside the test, the
reference the writer must reproduce byte for byte; values read back go through ``read_csv``.
"""

import math
import os
import struct
from datetime import datetime, timezone

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridnav.core.constants import degps_to_radps, g_to_mps2
from hybridnav.io.csv_formats import (
    GNSS_CSV,
    IMU_CSV,
    SOLUTION_CSV,
    CsvWriter,
    FormatError,
    format_rows,
    read_csv,
    read_solution_csv,
    write_atomic_bytes,
    write_csv,
    write_solution_csv,
)

FORMATS = ("%.6f", "%.10f", "%.0f", "%.10g")


def _python_text(values, fmt):
    """One line per value by Python's "%", NaN as an empty field (the writer's reference)."""
    return "".join(("" if v != v else fmt % v) + "\n" for v in values).encode("ascii")


def _python_table(names, formats, columns):
    """A whole CSV file by Python's "%" per cell, NaN blank."""
    rows = zip(*[np.asarray(columns[n], dtype=float).tolist() for n in names])
    body = "".join(",".join("" if v != v else f % v for f, v in zip(formats, row)) + "\n" for row in rows)
    return (",".join(names) + "\n" + body).encode("ascii")


def _fast_domain(x, fmt):
    """True when the compiled path must format x itself (no fallback); bounds with margin.

    "%.Nf": |x| 10**N below 2**52 (the path takes up to 2**53); "%.Pg": decimal exponents
    P-22 .. P+19 (the path takes P-23 .. P+21, where the scale 10**k is an exact float64).
    """
    if not math.isfinite(x) or x == 0.0:
        return True
    prec = int(fmt[2:-1])
    if fmt.endswith("f"):
        return abs(x) * 10.0 ** prec < 2.0 ** 52
    return 10.0 ** (prec - 22) <= abs(x) < 10.0 ** (prec + 20)


def _check(values, fmt):
    values = [float(v) for v in values]
    got, n_fallback = format_rows(np.array(values).reshape(-1, 1), [fmt])
    assert got == _python_text(values, fmt)
    if all(_fast_domain(v, fmt) for v in values):
        assert n_fallback == 0
    return n_fallback


# ---------------------------------------------------------------------------------------------
# Byte-identical formatting
# ---------------------------------------------------------------------------------------------

any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
#: Binary fractions m / 2**e: exact decimal ties for every precision that reaches their last bit.
binary_fraction = st.builds(lambda m, e: m / 2.0 ** e, st.integers(-(10 ** 15), 10 ** 15), st.integers(0, 60))
#: Decimal strings ending in 5 one place past the printed precision (the nearest double is a hair
#: above or below the tie), at magnitudes the writer sees.
decimal_tie = st.builds(lambda m, e: float("%d5e%d" % (m, e)), st.integers(-(10 ** 12), 10 ** 12),
                        st.integers(-25, 5))
#: Magnitudes across the fast path and beyond it, both signs.
scaled = st.builds(lambda s, e: s * 10.0 ** e, st.floats(-10, 10, allow_nan=False), st.integers(-20, 40))
some_floats = st.lists(st.one_of(any_float, binary_fraction, decimal_tie, scaled), min_size=1, max_size=40)


@pytest.mark.parametrize("fmt", FORMATS)
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(values=some_floats)
def test_every_float64_matches_python_percent(fmt, values):
    _check(values, fmt)


@pytest.mark.parametrize("fmt", ("%.3f", "%.18f", "%.1g", "%.15g"))
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(values=some_floats)
def test_other_precisions_match_python_percent(fmt, values):
    # Not used by the formats today, but format_rows accepts them: they must be exact too.
    _check(values, fmt)


@settings(max_examples=200, deadline=None)
@given(rows=st.lists(st.tuples(any_float, any_float, any_float, any_float), min_size=1, max_size=30))
def test_mixed_columns_match_python_percent_row_by_row(rows):
    data = np.array(rows, dtype=float).reshape(-1, 4)
    got, _ = format_rows(data, list(FORMATS))
    expected = "".join(",".join("" if v != v else f % v for f, v in zip(FORMATS, row)) + "\n"
                       for row in data.tolist()).encode("ascii")
    assert got == expected


def _neighbours(values, ulps=2):
    """Each value and its neighbours up to ``ulps`` float64 steps either way."""
    out = []
    for v in values:
        lo = hi = v
        out.append(v)
        for _ in range(ulps):
            lo = math.nextafter(lo, -math.inf)
            hi = math.nextafter(hi, math.inf)
            out += [lo, hi]
    return out


HARD_FIXED = [0.0, -0.0, 0.5, 1.5, 2.5, 3.5, -0.5, -2.5, 0.125, 0.375, 1e-7, 5e-7, 0.0000005, 1.0000005,
              2.0000005, 4.9999999999999996e-07, 5.0000000000000004e-07, 0.00000000005, 45.00000000005,
              -105.1474483, 40.0966268, 1280000000.0000005, 1751962301.5, 1e9 + 0.25,
              4503599627370495.5, 4503599627370496.0, 2.0 ** 53 - 1, 2.0 ** 53, 2.0 ** 53 + 2, 1e16,
              1e22, 1e300, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
              math.inf, -math.inf, math.nan]
HARD_GENERAL = [0.0, -0.0, 1e16, 9.9999999995e9, 9999999999.4, 9999999999.5, 9999999999.6, 1e10, 1e9,
                123456789012.0, 1e-5, 1.5e-5, 1e-4, 0.0001, 0.00009999999999995, 0.000099999999995,
                99999.999995, 0.5, 2.5, 1.00000000005, 9.81, -9.80665, 1e-13, 1e-14, 1e31, 1e32,
                1.2345678905e-7, 12345678905.0, 12345678915.0, 123456789050.0, 123456789150.0,
                1.2345678905e20, 9.9999999995e25, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
                math.inf, -math.inf, math.nan]


@pytest.mark.parametrize("fmt", ("%.6f", "%.10f", "%.0f"))
def test_crafted_hard_cases_fixed(fmt):
    _check(_neighbours(HARD_FIXED), fmt)
    _check([-v for v in _neighbours(HARD_FIXED)], fmt)


def test_crafted_hard_cases_general():
    _check(_neighbours(HARD_GENERAL), "%.10g")
    _check([-v for v in _neighbours(HARD_GENERAL)], "%.10g")


def test_exact_ties_are_rounded_to_even_by_the_compiled_path():
    # Exact binary ties at the printed precision: the fast path must decide them (no fallback).
    ties = {"%.0f": [0.5, 1.5, 2.5, 3.5, 4503599627370495.5, -0.5, -1.5],
            # m / 128 with m odd is k + 1/2 millionths exactly (10**6 / 2**7 = 15625 / 2)
            "%.6f": [m / 128 for m in (1, 3, 5, 127, 1001)] + [1751962301 + 1 / 128, -3 / 128],
            "%.10f": [m / 2 ** 11 for m in (1, 3, 2047)] + [40.0 + 1 / 2 ** 11],
            "%.10g": [9999999999.5, 9999999998.5, 1234567890.5, 123456789.25, 0.03125 * 3,
                      12345678905.0, 12345678915.0, 123456789050.0, 98765432150000.0]}
    for fmt, values in ties.items():
        assert _check(values, fmt) == 0
    # The crafted cases named by the brief, each printed as Python prints it.
    got, n = format_rows(np.array([[1e16, 9.9999999995e9, 1e-5, -0.0]]).T, ["%.10g"])
    assert got == b"1e+16\n1e+10\n1e-05\n-0\n" and n == 0
    got, n = format_rows(np.array([[0.5, 2.5, -0.0, 0.0000005]]).T, ["%.0f"])
    assert got == b"0\n2\n-0\n0\n" and n == 0


def test_values_the_compiled_path_cannot_vouch_for_go_through_python():
    # Beyond 2**53 after scaling, and %g exponents outside the exact powers of ten.
    values = [1e300, 1e40, 1e-300, 5e-324]
    got, n = format_rows(np.array(values).reshape(-1, 1), ["%.6f"])
    assert got == _python_text(values, "%.6f") and n == 2  # the two tiny ones print 0.000000
    got, n = format_rows(np.array(values).reshape(-1, 1), ["%.10g"])
    assert got == _python_text(values, "%.10g") and n == 4


def test_unsupported_format_is_refused():
    with pytest.raises(ValueError, match="%.3e"):
        format_rows(np.zeros((1, 1)), ["%.3e"])
    with pytest.raises(ValueError, match="one column per format"):
        format_rows(np.zeros((1, 3)), ["%.6f", "%.6f"])
    with pytest.raises(ValueError, match="one column per format"):
        format_rows(np.zeros((3, 0)), [])
    with pytest.raises(ValueError, match="precision above 15"):
        format_rows(np.zeros((1, 1)), ["%.16g"])


# ---------------------------------------------------------------------------------------------
# Whole files
# ---------------------------------------------------------------------------------------------

def _solution_like(n, seed):
    """Solution columns as a run writes them: 100 Hz POSIX times, degrees, metres, NaN sigmas."""
    rng = np.random.default_rng(seed)
    cols = {"t_s": 1339754400.0 + np.arange(n) * 0.01 + rng.normal(0, 1e-4, n),
            "lat_deg": 40.0966 + np.cumsum(rng.normal(0, 1e-6, n)),
            "lon_deg": -105.1474 + np.cumsum(rng.normal(0, 1e-6, n)),
            "alt_hae_m": 1601.0 + rng.normal(0, 3, n)}
    for name in SOLUTION_CSV.required[4:]:
        cols[name] = rng.normal(0, 5, n) * 10.0 ** rng.integers(-6, 3, n)
    cols["update"] = rng.integers(0, 2, n).astype(float)
    cols["temp_degc"] = rng.normal(25, 1, n)  # an extra column with a unit suffix
    for name, every in (("sigma_north_m", 3), ("sigma_down_m", 5), ("temp_degc", 7), ("update", 11)):
        cols[name][::every] = np.nan
    return cols


def test_whole_file_equals_python_reference_and_reads_back(tmp_path):
    cols = _solution_like(20_000, 1)  # more rows than CsvWriter.BLOCK_ROWS
    cols["acc_east_mps2"][[0, 9999, 19_999]] = [np.inf, -np.inf, np.nan]
    cols["temp_degc"][[5, 6, 7]] = [1e300, -1e-300, 1e40]  # fallback rows, two of them adjacent
    path = tmp_path / "solution.csv"
    write_solution_csv(path, cols)
    names = list(SOLUTION_CSV.required) + ["temp_degc"]
    formats = [SOLUTION_CSV.number_format(n) for n in names]
    assert path.read_bytes() == _python_table(names, formats, cols)
    table = read_solution_csv(path)
    assert len(table) == 20_000 and not table.report.rejected
    for name, f in zip(names, formats):
        expected = [math.nan if v != v else float(f % v) for v in cols[name].tolist()]
        np.testing.assert_array_equal(table[name], expected)


def test_fallback_rows_are_counted_and_spliced_in_place(tmp_path):
    cols = _solution_like(50, 2)
    cols["temp_degc"][[0, 1, 25, 49]] = [1e300, 1e-200, 2.0 ** 110, -1e35]
    path = tmp_path / "s.csv"
    with CsvWriter(path, SOLUTION_CSV, cols) as out:
        out.write(cols)
    assert out.n_rows == 50 and out.n_fallback_rows == 4
    names = list(SOLUTION_CSV.required) + ["temp_degc"]
    assert path.read_bytes() == _python_table(names, [SOLUTION_CSV.number_format(n) for n in names], cols)


def test_empty_table_is_the_header_alone(tmp_path):
    path = tmp_path / "g.csv"
    write_csv(path, GNSS_CSV, {name: [] for name in GNSS_CSV.required})
    assert path.read_bytes() == b"t_s,lat_deg,lon_deg,alt_hae_m\n"


def test_real_drive_imu_and_gnss_tables_match_python(tmp_path, shared_data):
    # Real values: the drive's raw IMU log converted to SI with its TIMETAG start time, and its
    # RTKLIB solution (lat/lon/height, sigmas, velocities); parsed here with numpy only.
    folder = shared_data / "gnss_imu" / "drive_0708"
    raw = np.loadtxt(folder / "imu_1934.csv", delimiter=",")
    tag = (folder / "imu_1934.csv.tag").read_bytes()
    _tick, time_t, frac_s = struct.unpack_from("<IId", tag, 60)
    imu = {"t_s": time_t + frac_s + (raw[:, 6] - raw[0, 6]) / 1000.0, "counter": raw[:, 6]}
    for k, axis in enumerate("xyz"):
        imu["acc_%s_mps2" % axis] = g_to_mps2(raw[:, k])
        imu["gyro_%s_radps" % axis] = degps_to_radps(raw[:, 3 + k])
    path = tmp_path / "imu.csv"
    with CsvWriter(path, IMU_CSV, imu) as out:
        out.write(imu)
    names = list(IMU_CSV.required) + ["counter"]
    assert path.read_bytes() == _python_table(names, [IMU_CSV.number_format(n) for n in names], imu)
    assert out.n_rows == len(raw) == 54_860 and out.n_fallback_rows == 0

    lines = [ln.split() for ln in (folder / "gnss_1934_sf.pos").read_text().splitlines() if not ln.startswith("%")]
    t_s = [datetime.strptime(ln[0] + " " + ln[1], "%Y/%m/%d %H:%M:%S.%f").replace(tzinfo=timezone.utc).timestamp()
           for ln in lines]
    pos = np.array([[float(v) for v in ln[2:]] for ln in lines])
    gnss = {"t_s": np.array(t_s), "lat_deg": pos[:, 0], "lon_deg": pos[:, 1], "alt_hae_m": pos[:, 2],
            "fix_quality": pos[:, 3], "sigma_north_m": pos[:, 5], "sigma_east_m": pos[:, 6],
            "sigma_down_m": pos[:, 7], "vel_north_mps": pos[:, 13], "vel_east_mps": pos[:, 14],
            "vel_down_mps": -pos[:, 15]}
    path = tmp_path / "gnss.csv"
    with CsvWriter(path, GNSS_CSV, gnss) as out:
        out.write(gnss)
    names = out.names
    assert path.read_bytes() == _python_table(names, [GNSS_CSV.number_format(n) for n in names], gnss)
    assert out.n_fallback_rows == 0 and out.n_rows == 2197


# ---------------------------------------------------------------------------------------------
# Streaming and atomicity
# ---------------------------------------------------------------------------------------------

def _chunks(cols, size):
    n = len(cols["t_s"])
    for start in range(0, n, size):
        yield {name: values[start:start + size] for name, values in cols.items()}


@pytest.mark.parametrize("chunk_rows, n_rows", [(1, 300), (7, 10_000), (4096, 10_000), (10_000, 10_000)])
def test_chunked_writes_give_the_same_bytes_as_one_chunk(tmp_path, chunk_rows, n_rows):
    cols = _solution_like(n_rows, 3)
    whole = tmp_path / "whole.csv"
    write_solution_csv(whole, cols)
    path = tmp_path / "chunked.csv"
    with CsvWriter(path, SOLUTION_CSV, list(cols)) as out:
        out.write({name: [] for name in cols})  # a chunk of zero rows changes nothing
        for chunk in _chunks(cols, chunk_rows):
            out.write(chunk)
            assert not path.exists()  # nothing under the final name until close
    assert out.n_rows == n_rows
    assert path.read_bytes() == whole.read_bytes()
    assert sorted(os.listdir(tmp_path)) == ["chunked.csv", "whole.csv"]


class _Interrupted(BaseException):
    pass


def test_exception_inside_with_keeps_the_old_file_and_leaves_no_temp(tmp_path):
    cols = _solution_like(100, 4)
    path = tmp_path / "s.csv"
    path.write_bytes(b"previous contents\n")
    with pytest.raises(RuntimeError, match="filter diverged"):
        with CsvWriter(path, SOLUTION_CSV, cols) as out:
            for k, chunk in enumerate(_chunks(cols, 30)):
                out.write(chunk)
                assert len(os.listdir(tmp_path)) == 2  # the old file and one hidden temporary
                if k == 2:
                    raise RuntimeError("filter diverged")
    assert path.read_bytes() == b"previous contents\n"
    assert os.listdir(tmp_path) == ["s.csv"]
    assert out.closed
    # A bad chunk inside the with: the same, and the error names the file.
    with pytest.raises(FormatError, match=r"s\.csv: columns have different lengths \[5, 10\]"):
        with CsvWriter(path, SOLUTION_CSV, cols) as out:
            out.write(next(_chunks(cols, 10)))
            bad = next(_chunks(cols, 10))
            bad["t_s"] = bad["t_s"][:5]
            out.write(bad)
    assert path.read_bytes() == b"previous contents\n" and os.listdir(tmp_path) == ["s.csv"]
    # A new file that fails: no file at all.
    with pytest.raises(_Interrupted):  # a BaseException (as Ctrl-C is) cleans up too
        with CsvWriter(tmp_path / "new.csv", SOLUTION_CSV, cols):
            raise _Interrupted
    assert os.listdir(tmp_path) == ["s.csv"]


def test_writer_dropped_without_close_leaves_no_file(tmp_path):
    cols = _solution_like(10, 6)
    out = CsvWriter(tmp_path / "s.csv", SOLUTION_CSV, cols)
    out.write(cols)
    assert len(os.listdir(tmp_path)) == 1  # the temporary file
    del out
    assert os.listdir(tmp_path) == []


def test_errors_name_the_file_and_column(tmp_path):
    cols = _solution_like(10, 5)
    path = tmp_path / "out.csv"
    no_update = {k: v for k, v in cols.items() if k != "update"}
    with pytest.raises(FormatError, match=r"out\.csv: cannot write a solution CSV without column\(s\) update"):
        CsvWriter(path, SOLUTION_CSV, no_update)
    with pytest.raises(FormatError, match=r"out\.csv column 'temperature': unknown column without a unit suffix"):
        CsvWriter(path, SOLUTION_CSV, list(cols) + ["temperature"])
    with pytest.raises(FormatError, match=r"out\.csv column 'update': column appears twice"):
        CsvWriter(path, SOLUTION_CSV, list(cols) + ["update"])
    assert os.listdir(tmp_path) == []  # refused before any file was made
    with CsvWriter(path, SOLUTION_CSV, cols) as out:
        with pytest.raises(FormatError, match=r"out\.csv: cannot write a solution CSV without column\(s\) update"):
            out.write(no_update)
        with pytest.raises(FormatError, match=r"out\.csv: column\(s\) extra_m not in the header"):
            out.write(dict(cols, extra_m=cols["t_s"]))
        out.write(cols)  # a refused chunk wrote nothing: the file is still whole
    assert path.read_bytes() == _python_table(out.names, out.formats, cols)
    with pytest.raises(ValueError, match=r"out\.csv: the CSV writer is closed"):
        out.write(cols)


def test_header_order_and_file_mode(tmp_path):
    cols = {"fix_quality": [1.0], "hdop": [0.9], "alt_hae_m": [10.0], "lon_deg": [9.0], "snr_ratio": [0.5],
            "sigma_north_m": [0.01], "lat_deg": [45.0], "t_s": [1.0]}
    path = tmp_path / "g.csv"
    write_csv(path, GNSS_CSV, cols)
    header = path.read_text().splitlines()[0]
    assert header == "t_s,lat_deg,lon_deg,alt_hae_m,sigma_north_m,fix_quality,hdop,snr_ratio"
    plain = tmp_path / "plain"
    plain.write_text("")
    assert os.stat(path).st_mode & 0o777 == os.stat(plain).st_mode & 0o777  # as open() would make it
    assert read_csv(path, GNSS_CSV)["snr_ratio"].tolist() == [0.5]


def test_atomic_bytes_shares_the_recipe(tmp_path):
    path = tmp_path / "blob.bin"
    write_atomic_bytes(path, b"one")
    write_atomic_bytes(path, b"two")
    assert path.read_bytes() == b"two" and os.listdir(tmp_path) == ["blob.bin"]
    with pytest.raises(TypeError):
        write_atomic_bytes(path, "not bytes")
    assert path.read_bytes() == b"two" and os.listdir(tmp_path) == ["blob.bin"]
