"""The CSV readers and writers of docs/formats.md: round trips, bad rows, structural errors."""

import gzip
import math
import os

import numpy as np
import pytest

from hybridnav.io.csv_formats import (
    GNSS_CSV,
    IMU_CSV,
    REFERENCE_CSV,
    SOLUTION_CSV,
    FormatError,
    read_gnss_csv,
    read_imu_csv,
    read_reference_csv,
    read_solution_csv,
    write_gnss_csv,
    write_imu_csv,
    write_reference_csv,
    write_solution_csv,
)

IMU_HEADER = "t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps"


def _random_columns(fmt, n, rng, optional=True):
    cols = {"t_s": 1339754400.0 + np.cumsum(rng.uniform(0.005, 0.02, n))}
    names = fmt.required + (fmt.optional if optional else ())
    for name in names[1:]:
        if name == "lat_deg":
            cols[name] = rng.uniform(-89, 89, n)
        elif name == "lon_deg":
            cols[name] = rng.uniform(-180, 180, n)
        elif name in ("update",):
            cols[name] = rng.integers(0, 2, n).astype(float)
        elif name == "fix_quality":
            cols[name] = rng.integers(0, 9, n).astype(float)
        elif name == "num_sats":
            cols[name] = rng.integers(0, 40, n).astype(float)
        elif name == "segment":
            cols[name] = np.sort(rng.integers(0, 4, n)).astype(float)
        else:
            cols[name] = rng.normal(0, 10, n)
    return cols


#: The resolution docs/formats.md states per column (the unit suffix decides; half a last digit).
_STATED_ATOL = {"t_s": 0.5e-6, "lat_deg": 0.5e-10, "lon_deg": 0.5e-10}
_STATED_BY_SUFFIX = (("_mps2", 0.5e-6), ("_mps", 0.5e-5), ("_radps", 0.5e-9), ("_rad", 0.5e-9), ("_deg", 0.5e-7),
                     ("_ut", 0.5e-4), ("_m", 0.5e-4))


def _stated_atol(name):
    if name in _STATED_ATOL:
        return _STATED_ATOL[name]
    return next((atol for suffix, atol in _STATED_BY_SUFFIX if name.endswith(suffix)), None)


@pytest.mark.parametrize("compressed", [False, True], ids=["csv", "csv.gz"])
@pytest.mark.parametrize("fmt, write, read", [
    (IMU_CSV, write_imu_csv, read_imu_csv),
    (GNSS_CSV, write_gnss_csv, read_gnss_csv),
    (REFERENCE_CSV, write_reference_csv, read_reference_csv),
    (SOLUTION_CSV, write_solution_csv, read_solution_csv),
])
def test_round_trip_every_format(tmp_path, fmt, write, read, compressed):
    rng = np.random.default_rng(1)
    cols = _random_columns(fmt, 500, rng)
    path = tmp_path / ("f.csv.gz" if compressed else "f.csv")
    write(path, cols)
    if compressed:  # a real gzip file (zcat reads it), the same text as the plain file
        plain = tmp_path / "plain.csv"
        write(plain, cols)
        assert gzip.decompress(path.read_bytes()) == plain.read_bytes()
    table = read(path)
    assert table.report.n_rows == 500 and not table.report.rejected
    assert list(table.columns)[: len(fmt.required)] == list(fmt.required)
    for name, values in cols.items():
        atol = _stated_atol(name)
        if atol is not None:  # fixed decimals: within half a last digit (plus float64 rounding)
            np.testing.assert_allclose(table[name], values, rtol=0, atol=atol * (1 + 1e-6) + 1e-12 * abs(values).max())
        else:  # ten significant digits
            np.testing.assert_allclose(table[name], values, rtol=1e-9, atol=0)
    np.testing.assert_array_equal(table.lines, np.arange(2, 502))


def test_gzip_file_bytes_do_not_depend_on_name_or_time(tmp_path):
    """The same rows give the same .gz bytes (run.json digests; replays compared byte for byte)."""
    cols = _random_columns(SOLUTION_CSV, 50, np.random.default_rng(2))
    write_solution_csv(tmp_path / "a.csv.gz", cols)
    (tmp_path / "sub").mkdir()
    write_solution_csv(tmp_path / "sub" / "b.csv.gz", cols)
    assert (tmp_path / "a.csv.gz").read_bytes() == (tmp_path / "sub" / "b.csv.gz").read_bytes()


def test_hand_written_imu_file_reads_exact_values(tmp_path):
    path = tmp_path / "imu.csv"
    path.write_text(IMU_HEADER + ",mag_x_ut,temp_degc\n"
                    "100.0,0.1,-0.2,-9.81,0.01,0.02,-0.03,20.5,25.0\n"
                    "100.02,0.2,-0.1,-9.80,0.0,0.0,0.0,,25.5\n")
    table = read_imu_csv(path)
    assert table["acc_z_mps2"].tolist() == [-9.81, -9.80]
    assert table["t_s"].tolist() == [100.0, 100.02]
    assert table["mag_x_ut"][0] == 20.5 and math.isnan(table["mag_x_ut"][1])  # empty optional = missing
    assert table["temp_degc"].tolist() == [25.0, 25.5]  # extra column with a unit suffix is kept
    assert "roll_rad" not in table


def test_bad_rows_are_counted_with_line_numbers(tmp_path):
    path = tmp_path / "imu.csv"
    lines = [
        IMU_HEADER,                                  # 1
        "1.00,0,0,-9.81,0,0,0",                      # 2 ok
        "1.01,0,0,-9.81,0,0,0",                      # 3 ok
        "1.02,nan,0,-9.81,0,0,0",                    # 4 NaN sample
        "1.03,0,0,-9.81,0,0",                        # 5 six fields
        "1.04,0,abc,-9.81,0,0,0",                    # 6 non-numeric
        "1.05,0,0,-9.81,0,,0",                       # 7 empty required value
        "1.06,0,0,-9.81,0,0,0",                      # 8 ok
        "1.055,0,0,-9.81,0,0,0",                     # 9 time backwards
        "1.06,0,0,-9.81,0,0,0",                      # 10 time repeated
        "",                                          # 11 blank: not a row
        "1.07,0,0,inf,0,0,0",                        # 12 infinite
        "1.08,0,0,-9.81,0,0,0",                      # 13 ok
    ]
    path.write_text("\n".join(lines) + "\n")
    table = read_imu_csv(path)
    report = table.report
    got = [(r.line, r.reason) for r in report.rejected]
    assert got == [(4, "non_finite"), (5, "column_count"), (6, "non_numeric"), (7, "non_finite"),
                   (9, "time_backwards"), (10, "time_duplicate"), (12, "non_finite")]
    assert report.n_rows == 11 and report.n_accepted == 4  # the blank line is not a row
    assert report.counts["non_finite"] == 3 and report.counts["time_duplicate"] == 1
    assert table["t_s"].tolist() == [1.00, 1.01, 1.06, 1.08]
    assert table.lines.tolist() == [2, 3, 8, 13]
    assert "4 of 11 rows accepted" in report.summary()
    assert "3 non finite (lines 4, 7, 12)" in report.summary()
    with pytest.raises(FormatError, match=r"imu\.csv:4: row rejected \(non finite"):
        read_imu_csv(path, strict=True)


def test_time_glitch_in_the_future_rejects_until_time_passes_it(tmp_path):
    path = tmp_path / "gnss.csv"
    rows = ["t_s,lat_deg,lon_deg,alt_hae_m"] + ["%s,45,9,100" % t for t in (1, 2, 1000, 3, 4, 1001)]
    path.write_text("\n".join(rows) + "\n")
    table = read_gnss_csv(path)
    assert table["t_s"].tolist() == [1, 2, 1000, 1001]
    assert [(r.line, r.reason) for r in table.report.rejected] == [(5, "time_backwards"), (6, "time_backwards")]


def test_the_three_parse_paths_agree(tmp_path):
    # Clean rows go through numpy's C reader; empty fields are filled with "nan" and still go
    # through it; a malformed row sends the whole file through the row-by-row parser.
    rng = np.random.default_rng(3)
    cols = _random_columns(GNSS_CSV, 200, rng)
    clean = tmp_path / "clean.csv"
    write_gnss_csv(clean, cols)
    a = read_gnss_csv(clean)
    holed = dict(cols)
    holed["sigma_down_m"] = cols["sigma_down_m"].copy()
    holed["sigma_down_m"][[0, 7]] = np.nan
    holed["fix_quality"] = cols["fix_quality"].copy()
    holed["fix_quality"][[7, 199]] = np.nan  # adjacent empty fields and an empty last field
    write_gnss_csv(tmp_path / "holed.csv", holed)
    b = read_gnss_csv(tmp_path / "holed.csv")
    lines = (tmp_path / "holed.csv").read_text().splitlines()
    lines[50] = lines[50] + ",1"  # one field too many
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    c = read_gnss_csv(tmp_path / "bad.csv")
    assert [(r.line, r.reason) for r in c.report.rejected] == [(51, "column_count")]
    for name in cols:
        expected = np.where(np.isnan(holed[name]), np.nan, a[name])  # as read back, with the holes
        np.testing.assert_array_equal(b[name], expected)
        np.testing.assert_array_equal(c[name], np.delete(b[name], 49))
    np.testing.assert_array_equal(c.lines, np.delete(np.arange(2, 202), 49))


def test_nan_is_written_as_an_empty_field(tmp_path):
    cols = {"t_s": [1.0, 2.0], "lat_deg": [45.0, 45.0], "lon_deg": [9.0, 9.0], "alt_hae_m": [np.nan, 10.0],
            "fix_quality": [np.nan, 1.0]}
    path = tmp_path / "g.csv"
    write_gnss_csv(path, cols)
    lines = path.read_text().splitlines()
    assert lines[0] == "t_s,lat_deg,lon_deg,alt_hae_m,fix_quality"
    assert lines[1] == "1.000000,45.0000000000,9.0000000000,,"
    assert lines[2] == "2.000000,45.0000000000,9.0000000000,10.0000,1"  # metres to 0.1 mm
    table = read_gnss_csv(path)  # alt may be empty in a GNSS CSV (2D fix); lat/lon may not
    assert len(table) == 2 and math.isnan(table["alt_hae_m"][0])


def test_missing_required_column_names_file_line_and_column(tmp_path):
    path = tmp_path / "ref.csv"
    path.write_text("\n\nt_s,lat_deg,alt_hae_m\n1,45,10\n")
    with pytest.raises(FormatError) as info:
        read_reference_csv(path)
    assert info.value.line == 3 and info.value.column == "lon_deg"
    assert str(path) in str(info.value) and "missing required column 'lon_deg'" in str(info.value)


def test_unitless_unknown_column_and_duplicates_are_errors(tmp_path):
    path = tmp_path / "imu.csv"
    path.write_text(IMU_HEADER + ",temperature\n1,0,0,-9.8,0,0,0,20\n")
    with pytest.raises(FormatError, match="'temperature'.*unit suffix"):
        read_imu_csv(path)
    path.write_text(IMU_HEADER + ",t_s\n1,0,0,-9.8,0,0,0,1\n")
    with pytest.raises(FormatError, match="twice"):
        read_imu_csv(path)


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(FormatError, match="no such file"):
        read_imu_csv(tmp_path / "absent.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(FormatError, match="empty file"):
        read_imu_csv(tmp_path / "empty.csv")


def test_header_only_file_has_zero_rows(tmp_path):
    path = tmp_path / "imu.csv"
    path.write_text(IMU_HEADER + "\n")
    table = read_imu_csv(path)
    assert len(table) == 0 and table["t_s"].shape == (0,) and table.report.n_rows == 0


def test_writer_is_atomic_and_refuses_bad_columns(tmp_path):
    path = tmp_path / "s.csv"
    cols = _random_columns(SOLUTION_CSV, 10, np.random.default_rng(4))
    write_solution_csv(path, cols)
    before = path.read_text()
    bad = dict(cols)
    bad["t_s"] = bad["t_s"][:5]
    with pytest.raises(FormatError, match="different lengths"):
        write_solution_csv(path, bad)
    missing = {k: v for k, v in cols.items() if k != "update"}
    with pytest.raises(FormatError, match="update"):
        write_solution_csv(path, missing)
    assert path.read_text() == before  # the old file is untouched
    assert os.listdir(tmp_path) == ["s.csv"]  # no temporary file left behind


def test_large_file_round_trip(tmp_path):
    # 200 Hz for 20 minutes: exercises the vectorised writer and the C-parser read path.
    n = 240_000
    rng = np.random.default_rng(5)
    cols = _random_columns(IMU_CSV, n, rng, optional=False)
    path = tmp_path / "big.csv"
    write_imu_csv(path, cols)
    table = read_imu_csv(path)
    assert len(table) == n
    np.testing.assert_allclose(table["gyro_z_radps"], cols["gyro_z_radps"], rtol=0, atol=0.5e-9 * (1 + 1e-6))  # 1e-9 rad/s


def test_real_raw_imu_log_is_refused_clearly(shared_data):
    # The recorded drive's IMU file is raw (no header, g and deg/s): not a generic IMU CSV.
    path = shared_data / "gnss_imu" / "drive_0708" / "imu_1934.csv"
    with pytest.raises(FormatError) as info:
        read_imu_csv(path)
    assert info.value.line == 1 and "unit suffix" in str(info.value)


_NO_JIT_CHILD = r"""
import sys
import numpy as np
import hybridnav.io.csv_formats as c

imported = "numba" in sys.modules
data = np.load(sys.argv[1])
text, n_fallback = c.format_rows(data, sys.argv[3].split(","))
with open(sys.argv[2], "wb") as out:
    out.write(text)
c.write_imu_csv(sys.argv[2] + ".csv", {name: 100.0 + 0.01 * np.arange(len(data)) if name == "t_s" else data[:, 1]
                                       for name in c.IMU_CSV.required})
table = c.read_imu_csv(sys.argv[2] + ".csv")
print(imported, "numba" in sys.modules, hasattr(c._format_block, "py_func"), n_fallback, len(table))
"""


def test_no_jit_formats_the_same_bytes_without_numba(tmp_path):
    """HYBRIDNAV_NO_JIT=1: csv_formats imports no numba, compiles nothing, writes the same bytes (the
    compiled path hands the values it cannot vouch for back to Python: at least 3 here)."""
    import subprocess
    import sys

    from hybridnav.core._jit import ENABLED
    from hybridnav.io.csv_formats import _format_block, format_rows

    rng = np.random.default_rng(11)
    n = 300
    data = np.column_stack([1339754400.0 + np.cumsum(rng.uniform(0.005, 0.02, n)), rng.uniform(-180, 180, n),
                            np.round(rng.normal(0, 5, n)), rng.normal(0, 10, n) * 10.0 ** rng.integers(-8, 9, n)])
    # NaN, infinities, signed zeros, exact ties and values the compiled path hands back to Python's %.
    data[:12, 3] = [np.nan, np.inf, -np.inf, -0.0, 0.0, 2.5, 9.9999999995e9, 1e16, 1e300, 5e-324, 1e-300, -1e40]
    data[:4, 2] = [0.5, 1.5, -0.5, 4503599627370495.5]
    data[5, 0] = 1e300  # "%.6f" beyond 2**53 after scaling
    formats = ["%.6f", "%.10f", "%.0f", "%.10g"]
    expected, expected_fallback = format_rows(data, formats)
    np.save(tmp_path / "data.npy", data)
    env = dict(os.environ, HYBRIDNAV_NO_JIT="1")
    out = subprocess.run([sys.executable, "-c", _NO_JIT_CHILD, str(tmp_path / "data.npy"), str(tmp_path / "out"),
                          ",".join(formats)], env=env, capture_output=True, text=True, check=True, timeout=120)
    # without numba every row goes through Python's "%" (no compiled path hands rows back: 0)
    assert out.stdout.split() == ["False", "False", "False", "0", str(n)]
    assert (tmp_path / "out").read_bytes() == expected and expected_fallback >= 3
    if ENABLED:  # this interpreter compiles it (the reference the child matched)
        assert hasattr(_format_block, "py_func")
