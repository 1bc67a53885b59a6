"""The generic IMU CSV in the user's units (docs/formats.md, "Generic IMU CSV"): iter_imu_csv.

References: the expected SI values are computed here from the file's numbers with the physical
definitions (standard gravity 9.80665 m/s^2, pi/180, 1 G = 100 uT, 1 km/h = 1/3.6 m/s) and, for
the exact bits, with the named converters the reader must use; the chunked reads are compared
with the whole read bit for bit (NaN included), and an SI file with read_csv's own table.
"""

import math

import numpy as np
import pytest

from hybridnav.core.constants import (
    deg_to_rad,
    degps_to_radps,
    g_to_mps2,
    gauss_to_ut,
    kmph_to_mps,
    ms_to_s,
    nt_to_ut,
    us_to_s,
)
from hybridnav.io.csv_formats import (
    IMU_CSV,
    IMU_UNITS,
    FormatError,
    iter_csv,
    iter_imu_csv,
    last_imu_row_t_s,
    read_csv,
    read_imu_csv,
)

T0_MS = 1339754400000.0  # 2012-06-15T10:00:00Z in milliseconds
USER_HEADER = ("t_ms,acc_x_g,acc_y_g,acc_z_g,gyro_x_degps,gyro_y_degps,gyro_z_degps,"
               "mag_x_gauss,mag_y_gauss,mag_z_gauss,roll_deg,pitch_deg,yaw_deg,speed_kmph,counter,temp_degc")


def _user_rows(n, rng):
    """n rows of a device log in ms, g, deg/s, gauss, degrees and km/h (as text: what the file holds)."""
    rows = []
    for i in range(n):
        acc = rng.normal(0, 0.05, 3) + (0.0, 0.0, -1.0)
        gyro = rng.normal(0, 2.0, 3)
        mag = rng.normal(0, 0.3, 3)
        att = rng.uniform(-180, 180, 3)
        rows.append("%.3f,%s,%s,%s,%s,%.2f,%d,%.1f" % (
            T0_MS + 10.0 * i, ",".join("%.6f" % v for v in acc), ",".join("%.4f" % v for v in gyro),
            ",".join("%.5f" % v for v in mag), ",".join("%.3f" % v for v in att), 36.0 + 0.1 * i, 1000 + i,
            20.0 + 0.01 * i))
    return rows


def _write(path, header, rows):
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


def _bits_equal(a, b):
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))


def _same_table(a, b):
    assert list(a.columns) == list(b.columns)
    for name in a.columns:
        assert _bits_equal(a[name], b[name]), name
    assert np.array_equal(a.lines, b.lines)
    assert [(r.line, r.reason, r.detail) for r in a.report.rejected] == \
           [(r.line, r.reason, r.detail) for r in b.report.rejected]
    assert (a.report.n_rows, a.report.n_accepted) == (b.report.n_rows, b.report.n_accepted)


def test_unit_suffixes_are_converted_to_the_canonical_si_columns(tmp_path):
    path = _write(tmp_path / "imu.csv", USER_HEADER, _user_rows(50, np.random.default_rng(1)))
    raw = np.loadtxt(path, delimiter=",", skiprows=1)
    table = read_imu_csv(path, time_offset_s=0.25)
    assert list(table.columns) == ["t_s", "acc_x_mps2", "acc_y_mps2", "acc_z_mps2", "gyro_x_radps",
                                   "gyro_y_radps", "gyro_z_radps", "mag_x_ut", "mag_y_ut", "mag_z_ut",
                                   "roll_rad", "pitch_rad", "yaw_rad", "speed_mps", "counter", "temp_degc"]
    # Physical definitions (independent of the library's constants), to 1 ulp or so.
    close = {"t_s": raw[:, 0] / 1000.0 + 0.25, "acc_z_mps2": raw[:, 3] * 9.80665,
             "gyro_x_radps": raw[:, 4] * math.pi / 180.0, "mag_y_ut": raw[:, 8] * 100.0,
             "yaw_rad": raw[:, 12] * math.pi / 180.0, "speed_mps": raw[:, 13] * 1000.0 / 3600.0}
    for name, expected in close.items():
        np.testing.assert_allclose(table[name], expected, rtol=2e-16 * 4, atol=0, err_msg=name)
    # The exact bits: the named converters of hybridnav.core.constants, at the edge.
    exact = {"t_s": ms_to_s(raw[:, 0]) + 0.25, "acc_x_mps2": g_to_mps2(raw[:, 1]),
             "gyro_z_radps": degps_to_radps(raw[:, 6]), "mag_x_ut": gauss_to_ut(raw[:, 7]),
             "roll_rad": deg_to_rad(raw[:, 10]), "speed_mps": kmph_to_mps(raw[:, 13]),
             "counter": raw[:, 14], "temp_degc": raw[:, 15]}  # unit-less and extra columns as read
    for name, expected in exact.items():
        assert _bits_equal(table[name], expected), name
    assert np.all(np.diff(table["t_s"]) > 0) and table.report.n_accepted == 50


def test_every_unit_word_has_a_converter_and_microseconds_and_nanotesla_read(tmp_path):
    assert IMU_UNITS["acc"] == ("mps2", "g") and IMU_UNITS["time"][0] == "s"
    header = "t_us,acc_x_mps2,acc_y_mps2,acc_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps,mag_x_nt,mag_z_ut"
    path = _write(tmp_path / "imu.csv", header.replace(",mag_z_ut", ""),
                  ["1500000,0,0,-9.8,0,0,0,48000", "1520000,0,0,-9.8,0,0,0,"])
    table = read_imu_csv(path)
    assert table["t_s"].tolist() == [us_to_s(1500000.0), us_to_s(1520000.0)] == [1.5, 1.52]
    assert table["mag_x_ut"][0] == nt_to_ut(48000.0) == 48.0 and math.isnan(table["mag_x_ut"][1])
    assert "mag_y_ut" not in table and "roll_rad" not in table and "speed_mps" not in table


def test_only_time_acceleration_and_rate_is_a_complete_file(tmp_path):
    path = _write(tmp_path / "imu.csv", "t_ms,acc_x_g,acc_y_g,acc_z_g,gyro_x_degps,gyro_y_degps,gyro_z_degps",
                  ["0,0,0,-1,0,0,0", "10,0,0,-1,0,0,90"])
    table = read_imu_csv(path)
    assert list(table.columns) == list(IMU_CSV.required)
    assert table["acc_z_mps2"].tolist() == [-9.80665, -9.80665]
    assert table["gyro_z_radps"][1] == pytest.approx(math.pi / 2, rel=1e-15)
    assert table["t_s"].tolist() == [0.0, 0.01]


def test_a_caller_mapping_with_units(tmp_path):
    header = "time,ax,ay,az,wx,wy,wz,heading,sample,v,board_degc"
    rows = ["%d,0.01,-0.02,-1.0,1.5,0,-3,%d,%d,%.1f,30" % (1000 * i, 10 * i, 7 + i, 36.0) for i in range(5)]
    path = _write(tmp_path / "dev.csv", header, rows)
    columns = {"t_s": "time", "acc_x_mps2": "ax", "acc_y_mps2": "ay", "acc_z_mps2": "az", "gyro_x_radps": "wx",
               "gyro_y_radps": "wy", "gyro_z_radps": "wz", "yaw_rad": "heading", "counter": "sample",
               "speed_mps": "v"}
    units = {"time": "ms", "acc": "g", "gyro": "degps", "angles": "deg", "speed": "kmph"}
    table = read_imu_csv(path, columns=columns, units=units, time_offset_s=1e9)
    assert list(table.columns) == ["t_s", "acc_x_mps2", "acc_y_mps2", "acc_z_mps2", "gyro_x_radps", "gyro_y_radps",
                                   "gyro_z_radps", "yaw_rad", "counter", "speed_mps", "board_degc"]
    assert table["t_s"].tolist() == [1e9 + i for i in range(5)]
    assert table["acc_z_mps2"].tolist() == [-9.80665] * 5
    assert table["gyro_z_radps"][0] == degps_to_radps(-3.0)
    assert table["yaw_rad"][1] == deg_to_rad(10.0) and table["speed_mps"][0] == 10.0
    assert table["counter"].tolist() == [7, 8, 9, 10, 11] and table["board_degc"][0] == 30.0
    chunks = iter_imu_csv(path, chunk_rows=2, columns=columns, units=units)
    assert chunks.names == list(table.columns) and chunks.header == header.split(",")
    chunks.close()
    # Without units a mapped column is SI; a mapping may swap axes (a mapped name is read only as mapped).
    swap = _write(tmp_path / "swap.csv", ",".join(IMU_CSV.required), ["1,1,2,3,4,5,6"])
    table = read_imu_csv(swap, columns={"acc_x_mps2": "acc_y_mps2", "acc_y_mps2": "acc_x_mps2"})
    assert (table["acc_x_mps2"][0], table["acc_y_mps2"][0], table["acc_z_mps2"][0]) == (2.0, 1.0, 3.0)


def test_a_units_entry_matching_the_names_is_fine(tmp_path):
    path = _write(tmp_path / "imu.csv", "t_ms,acc_x_g,acc_y_g,acc_z_g,gyro_x_radps,gyro_y_radps,gyro_z_radps",
                  ["0,0,0,-1,0,0,0"])
    assert read_imu_csv(path, units={"time": "ms", "acc": "g", "mag": "nt"})["acc_z_mps2"][0] == -9.80665


@pytest.mark.parametrize("chunk_rows", [1, 2, 3, 7, 64, 199, 200, 201, 65536])
def test_chunks_are_the_whole_read_bit_for_bit(tmp_path, chunk_rows):
    rows = _user_rows(200, np.random.default_rng(7))
    rows[10] = rows[10].replace(",", ",,", 1)  # a field too many
    rows[20] = rows[19]  # the same time again
    rows[30] = "%.3f" % (T0_MS + 10.0 * 25) + rows[30][rows[30].index(","):]  # backwards
    fields = rows[40].split(",")
    fields[1] = "abc"  # not a number
    rows[40] = ",".join(fields)
    fields = rows[50].split(",")
    fields[7] = ""  # an empty optional field: NaN
    rows[50] = ",".join(fields)
    fields = rows[60].split(",")
    fields[2] = ""  # an empty key field: rejected
    rows[60] = ",".join(fields)
    rows[70] = ""  # a blank line: not a row
    path = _write(tmp_path / "imu.csv", USER_HEADER, rows)
    whole = read_imu_csv(path, time_offset_s=-0.5)
    got = [(r.line, r.reason) for r in whole.report.rejected]
    assert got == [(12, "column_count"), (22, "time_duplicate"), (32, "time_backwards"), (42, "non_numeric"),
                   (62, "non_finite")]
    assert whole.report.n_rows == 199 and len(whole) == 194
    assert math.isnan(whole["mag_x_ut"][list(whole.lines).index(52)])
    chunks = iter_imu_csv(path, chunk_rows=chunk_rows, time_offset_s=-0.5)
    parts = list(chunks)
    assert all(len(p) <= chunk_rows for p in parts)
    assert chunks.report.n_rows == whole.report.n_rows
    assert [(r.line, r.reason, r.detail) for r in chunks.report.rejected] == \
           [(r.line, r.reason, r.detail) for r in whole.report.rejected]
    for name in whole.columns:
        assert _bits_equal(np.concatenate([p[name] for p in parts]), whole[name]), name
    assert np.array_equal(np.concatenate([p.lines for p in parts]), whole.lines)


def test_an_si_file_reads_exactly_as_read_csv(tmp_path):
    rng = np.random.default_rng(3)
    names = list(IMU_CSV.required) + ["temp_degc", "mag_x_ut", "roll_rad", "counter"]  # extra before optional
    rows = ["%.6f," % (100.0 + 0.01 * i) + ",".join("%.9g" % v for v in rng.normal(0, 3, len(names) - 1))
            for i in range(300)]
    rows[5] = rows[4]
    rows[9] = rows[9] + ",1"
    path = _write(tmp_path / "imu.csv", ",".join(names), rows)
    _same_table(read_imu_csv(path), read_csv(path, IMU_CSV))
    assert list(read_imu_csv(path).columns) == names  # header order, as before
    assert iter_imu_csv(path).names == iter_csv(path, IMU_CSV).names == names
    assert last_imu_row_t_s(path) == 100.0 + 0.01 * 299


def test_the_time_rule_compares_converted_times(tmp_path):
    # 1e-6 ms apart in the file, equal once in seconds with the offset added (ulp(1.7e9) = 2.4e-7 s).
    base = "0,0,-1,0,0,0"
    path = _write(tmp_path / "imu.csv", "t_ms,acc_x_g,acc_y_g,acc_z_g,gyro_x_degps,gyro_y_degps,gyro_z_degps",
                  ["0," + base, "100," + base, "100.000001," + base, "50," + base, "200," + base])
    table = read_imu_csv(path, time_offset_s=1.7e9)
    assert [(r.line, r.reason) for r in table.report.rejected] == [(4, "time_duplicate"), (5, "time_backwards")]
    assert "t_s 1700000000.050000 after 1700000000.100000" in table.report.rejected[1].detail
    assert table["t_s"].tolist() == [1.7e9, 1.7e9 + 0.1, 1.7e9 + 0.2]
    assert table.lines.tolist() == [2, 3, 6]
    plain = read_imu_csv(path)  # without the offset lines 3 and 4 differ
    assert [(r.line, r.reason) for r in plain.report.rejected] == [(5, "time_backwards")]
    with pytest.raises(FormatError, match=r"imu\.csv:4: row rejected \(time duplicate"):
        read_imu_csv(path, strict=True, time_offset_s=1.7e9)
    assert last_imu_row_t_s(path, time_offset_s=1.7e9) == 1.7e9 + 0.2


def test_a_value_beyond_float64_once_converted_is_rejected(tmp_path):
    path = _write(tmp_path / "imu.csv", "t_s,acc_x_g,acc_y_g,acc_z_g,gyro_x_radps,gyro_y_radps,gyro_z_radps",
                  ["1,0,0,-1,0,0,0", "2,1e308,0,-1,0,0,0", "3,0,0,-1,0,0,0"])
    table = read_imu_csv(path)
    assert [(r.line, r.reason) for r in table.report.rejected] == [(3, "non_finite")]
    assert "acc_x_g" in table.report.rejected[0].detail and table["t_s"].tolist() == [1.0, 3.0]


IMU_G = "t_s,acc_x_g,acc_y_g,acc_z_g,gyro_x_radps,gyro_y_radps,gyro_z_radps"


@pytest.mark.parametrize("header, columns, units, message, column", [
    # two units of one quantity: both columns named
    (IMU_G + ",acc_x_mps2", None, None, r"column 'acc_x_g' is in g but column 'acc_x_mps2' is in mps2", "acc_x_mps2"),
    ("t_s,acc_x_g,acc_y_mps2,acc_z_g,gyro_x_radps,gyro_y_radps,gyro_z_radps", None, None,
     r"column 'acc_x_g' is in g but column 'acc_y_mps2' is in mps2: one unit per quantity \(acc\)", "acc_y_mps2"),
    (IMU_G + ",t_ms", None, None, r"'t_s' is in s but column 't_ms' is in ms", "t_ms"),
    (IMU_G + ",mag_x_gauss,mag_y_nt", None, None, r"'mag_x_gauss' is in gauss but column 'mag_y_nt'", "mag_y_nt"),
    (IMU_G + ",roll_deg,pitch_rad", None, None, r"'roll_deg' is in deg but column 'pitch_rad'", "pitch_rad"),
    (IMU_G + ",speed_mps,speed_kmph", None, None, r"'speed_mps' is in mps but column 'speed_kmph'", "speed_kmph"),
    # units contradicting a column's own name
    (IMU_G, None, {"acc": "mps2"}, r"units\['acc'\] is 'mps2' but column 'acc_x_g' is in g", "acc_x_g"),
    # two columns for one canonical name (same unit)
    (IMU_G + ",time", {"t_s": "time"}, None, r"column 't_s' and column 'time' \(columns\['t_s'\]\) both give t_s",
     "time"),
    # a mapped header that is not in the file: the key and the header's columns
    (IMU_G, {"t_s": "time"}, None, r"columns\['t_s'\] is 'time': no such column in the header \(it has t_s, acc_x_g",
     "time"),
    # a missing required column, in the file's unit
    ("t_s,acc_x_g,acc_y_g,gyro_x_radps,gyro_y_radps,gyro_z_radps", None, None, r"missing required column 'acc_z_g'",
     "acc_z_g"),
    ("t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2", None, None, r"missing required column 'gyro_x_radps'", "gyro_x_radps"),
    # the existing header rules still hold
    (IMU_G + ",temperature", None, None, r"'temperature'.*unit suffix", "temperature"),
    (IMU_G + ",acc_x_g", None, None, r"twice", "acc_x_g"),
])
def test_header_errors_name_the_columns(tmp_path, header, columns, units, message, column):
    path = _write(tmp_path / "imu.csv", "\n" + header, ["1" + ",0" * (header.count(","))])
    with pytest.raises(FormatError, match=message) as info:
        iter_imu_csv(path, columns=columns, units=units)  # raised when made, before any chunk
    assert info.value.line == 2 and info.value.column == column and str(path) in str(info.value)
    with pytest.raises(FormatError, match=message):
        read_imu_csv(path, columns=columns, units=units)


@pytest.mark.parametrize("columns, units, message", [
    (None, {"acc": "G"}, r"units\['acc'\] is 'G': not a unit of acc \(allowed: mps2, g\)"),
    (None, {"time": "min"}, r"units\['time'\] is 'min': not a unit of time \(allowed: s, ms, us\)"),
    (None, {"accel": "g"}, r"units: unknown quantity 'accel' \(the quantities are time, acc, gyro, mag, angles"),
    ({"acc_x_g": "ax"}, None, r"columns: 'acc_x_g' is not a canonical IMU column \(the keys are t_s, acc_x_mps2"),
    ({"t_s": ""}, None, r"columns\['t_s'\] is '': expected a column name"),
    ({"acc_x_mps2": "a", "acc_y_mps2": "a"}, None, r"header column 'a' is given for both acc_x_mps2 and acc_y_mps2"),
])
def test_bad_mappings_are_refused_before_the_file_is_read(tmp_path, columns, units, message):
    with pytest.raises(FormatError, match=message) as info:
        iter_imu_csv(tmp_path / "absent.csv", columns=columns, units=units)
    assert str(tmp_path / "absent.csv") in str(info.value)
    with pytest.raises(FormatError, match=message):
        last_imu_row_t_s(tmp_path / "absent.csv", columns=columns, units=units)


def test_offset_and_chunk_rows_are_checked(tmp_path):
    path = _write(tmp_path / "imu.csv", ",".join(IMU_CSV.required), ["1,0,0,-9.8,0,0,0"])
    with pytest.raises(ValueError, match="time_offset_s"):
        iter_imu_csv(path, time_offset_s=math.nan)
    with pytest.raises(ValueError, match="chunk_rows"):
        iter_imu_csv(path, chunk_rows=0)
    with pytest.raises(FormatError, match="no such file"):
        iter_imu_csv(tmp_path / "absent.csv")


def test_the_raw_drive_log_is_still_refused_clearly(shared_data):
    path = shared_data / "gnss_imu" / "drive_0708" / "imu_1934.csv"
    with pytest.raises(FormatError) as info:
        read_imu_csv(path, units={"acc": "g", "gyro": "degps"})
    assert info.value.line == 1 and "unit suffix" in str(info.value)
