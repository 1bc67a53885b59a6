"""Columns <-> records (ImuSample, GnssFix, NavSolution), through the CSV files."""

import math

import numpy as np
import pytest

from conftest import shared_path

from hybridnav.io.csv_formats import read_gnss_csv, read_imu_csv, read_solution_csv, write_gnss_csv, write_imu_csv, write_solution_csv
from hybridnav.io.records_columns import (
    gnss_columns_from_fixes,
    gnss_fixes_from_columns,
    imu_columns_from_samples,
    imu_samples_from_columns,
    solution_columns_from_records,
    solutions_from_columns,
)
from hybridnav.sensors.records import GnssFix, ImuSample, NavSolution


def test_imu_samples_through_a_csv_file(tmp_path):
    samples = [ImuSample(t_s=10.0 + 0.02 * i, acc_x_mps2=0.1 * i, acc_y_mps2=-0.2, acc_z_mps2=-9.81,
                         gyro_x_radps=0.001, gyro_y_radps=0.0, gyro_z_radps=-0.5 * i,
                         yaw_rad=0.3 if i else None, counter=1000 + i) for i in range(5)]
    path = tmp_path / "imu.csv"
    write_imu_csv(path, imu_columns_from_samples(samples))
    back = imu_samples_from_columns(read_imu_csv(path).columns, device="mti")
    assert [s.device for s in back] == ["mti"] * 5
    assert back[0].yaw_rad is None and back[1].yaw_rad == 0.3  # missing stays missing
    assert back[0].mag_x_ut is None  # a column no sample had is not written
    assert [s.counter for s in back] == [1000, 1001, 1002, 1003, 1004]
    assert "mag_x_ut" not in (tmp_path / "imu.csv").read_text().splitlines()[0]
    for a, b in zip(samples, back):
        for field in ("t_s", "acc_x_mps2", "acc_z_mps2", "gyro_z_radps"):
            assert math.isclose(getattr(a, field), getattr(b, field), rel_tol=1e-9, abs_tol=1e-12)


def test_gnss_fixes_skip_rows_without_time_or_position(tmp_path):
    fixes = [
        GnssFix(t_s=100.0, lat_deg=37.5, lon_deg=15.08, alt_hae_m=50.0, fix_quality=1, valid=True),
        GnssFix(t_s=None, tod_s=36001.0, lat_deg=37.5, lon_deg=15.08, fix_quality=1),  # no date
        GnssFix(t_s=102.0, lat_deg=None, lon_deg=None, fix_quality=0, valid=False),  # no position
        GnssFix(t_s=103.0, lat_deg=37.5001, lon_deg=15.0801, alt_hae_m=None, fix_quality=0, valid=False),
    ]
    columns, skipped = gnss_columns_from_fixes(fixes)
    assert skipped == 2
    path = tmp_path / "gnss.csv"
    write_gnss_csv(path, columns)
    back = gnss_fixes_from_columns(read_gnss_csv(path).columns)
    assert [f.t_s for f in back] == [100.0, 103.0]
    assert back[0].valid is True and back[1].valid is False and back[1].fix_quality == 0
    assert back[1].alt_hae_m is None and back[0].vel_north_mps is None


def test_gnss_num_sats_hdop_and_velocity_sigmas_round_trip(tmp_path):
    """Fixes -> gnss.csv -> fixes keeps num_sats (an int) and hdop; the velocity sigmas go through
    the file and come back once GnssFix has the fields (read with getattr until then)."""
    from hybridnav.io.csv_formats import GNSS_CSV

    fixes = [GnssFix(t_s=100.0 + i, lat_deg=37.5, lon_deg=15.08, alt_hae_m=50.0, fix_quality=1, valid=True,
                     num_sats=n, hdop=h) for i, (n, h) in enumerate(((7, 1.3), (12, 0.85), (None, None)))]
    for fix, sigma in zip(fixes, (0.05, 0.1, None)):  # the fields another change adds to GnssFix
        for axis in ("north", "east", "down"):
            setattr(fix, "sigma_vel_%s_mps" % axis, sigma)
    columns, _ = gnss_columns_from_fixes(fixes)
    path = tmp_path / "gnss.csv"
    write_gnss_csv(path, columns)
    header = path.read_text().splitlines()[0].split(",")
    # Writers put the new optional columns after the earlier ones, in the format's order.
    assert header == ["t_s", "lat_deg", "lon_deg", "alt_hae_m", "fix_quality", "num_sats", "hdop",
                      "sigma_vel_north_mps", "sigma_vel_east_mps", "sigma_vel_down_mps"]
    assert [n for n in GNSS_CSV.optional if n in header] == header[4:]
    back = gnss_fixes_from_columns(read_gnss_csv(path).columns)
    assert [f.num_sats for f in back] == [7, 12, None] and all(type(f.num_sats) is int for f in back[:2])
    assert [f.hdop for f in back] == [1.3, 0.85, None]
    if "sigma_vel_north_mps" in GnssFix.FIELDS:
        assert [f.sigma_vel_down_mps for f in back] == [0.05, 0.1, None]
    # Fixes without the fields (GnssFix today): no such columns, no error.
    plain, _ = gnss_columns_from_fixes([GnssFix(t_s=1.0, lat_deg=1.0, lon_deg=2.0, num_sats=5)])
    assert "sigma_vel_north_mps" not in plain and plain["num_sats"].tolist() == [5.0]


def test_imu_speed_column_through_records(tmp_path):
    """speed_mps, an IMU CSV column: carried by the records when ImuSample has the field, else left out."""
    columns = {"t_s": [1.0, 1.01], "acc_x_mps2": [0.0, 0.1], "acc_y_mps2": [0.0, 0.0], "acc_z_mps2": [-9.8, -9.8],
               "gyro_x_radps": [0.0, 0.0], "gyro_y_radps": [0.0, 0.0], "gyro_z_radps": [0.01, 0.02],
               "speed_mps": [3.5, 3.6]}
    path = tmp_path / "imu.csv"
    write_imu_csv(path, columns)
    table = read_imu_csv(path)
    assert table["speed_mps"].tolist() == [3.5, 3.6]
    samples = imu_samples_from_columns(table.columns)
    assert [s.acc_x_mps2 for s in samples] == [0.0, 0.1]
    if "speed_mps" in ImuSample.FIELDS:
        assert [s.speed_mps for s in samples] == [3.5, 3.6]
        assert imu_columns_from_samples(samples)["speed_mps"].tolist() == [3.5, 3.6]
    else:
        assert "speed_mps" not in imu_columns_from_samples(samples)


def test_solution_records_convert_attitude_to_degrees(tmp_path):
    sol = [NavSolution(t_s=1.0 + i, lat_deg=37.5, lon_deg=15.08, alt_hae_m=50.0, vel_north_mps=1.0,
                       vel_east_mps=2.0, vel_down_mps=0.0, roll_rad=0.1, pitch_rad=-0.2, yaw_rad=math.pi / 2,
                       update=bool(i % 2), sigma_north_m=1.5, sigma_east_m=1.6, sigma_down_m=2.0,
                       acc_north_mps2=0.0, acc_east_mps2=0.1) for i in range(3)]
    columns = solution_columns_from_records(sol)
    assert columns["yaw_deg"][0] == 90.0
    assert math.isclose(columns["roll_deg"][0], math.degrees(0.1), rel_tol=1e-15)
    assert columns["update"].tolist() == [0.0, 1.0, 0.0]
    path = tmp_path / "solution_mti-faithful.csv"
    write_solution_csv(path, columns)
    back = solutions_from_columns(read_solution_csv(path).columns, source="mti-faithful")
    assert [s.update for s in back] == [False, True, False]
    assert all(s.source == "mti-faithful" for s in back)
    np.testing.assert_allclose([s.pitch_rad for s in back], -0.2, rtol=1e-9)


def _pos_file(tmp_path, with_velocity):
    head = ("%  GPST            latitude(deg) longitude(deg) height(m) Q  ns  sdn(m)  sde(m)  sdu(m)"
            "  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio")
    if with_velocity:
        head += "  vn(m/s)  ve(m/s)  vu(m/s)  sdvn  sdve  sdvu  sdvne  sdveu  sdvun"
    lines = [head]
    for i, q in enumerate((1, 2, 5, 1, 4, 3, 6, 7, 0)):
        line = ("2025/07/08 19:34:%06.3f %.7f %.7f %.4f %d 12 %.4f 0.0200 0.0300 0.0 0.0 0.0 0.00 1.5"
                % (18.0 + 0.25 * i, 40.0966 + 1e-6 * i, -105.1474 - 2e-6 * i, 1601.5 - 0.01 * i, q, 0.01 * (i + 1)))
        if with_velocity:
            line += " %.4f %.4f %.4f 0.05 0.06 0.07 0.0 0.0 0.0" % (0.5 * i, -0.25 * i, 0.0 if i == 3 else 0.1 * i)
        lines.append(line)
    path = tmp_path / ("v.pos" if with_velocity else "p.pos")
    path.write_text("\n".join(lines) + "\n")
    return path


def _same_columns(a, b):
    assert list(a) == list(b)
    for name in a:
        np.testing.assert_array_equal(np.asarray(a[name]), np.asarray(b[name]), err_msg=name)
        # -0.0 and 0.0 compare equal: check the sign bits too
        np.testing.assert_array_equal(np.signbit(a[name]), np.signbit(b[name]), err_msg=name)


#: The GNSS CSV's velocity sigmas and the .pos columns they come from (sdvn, sdve, sdvu).
_VEL_SIGMAS = (("sigma_vel_north_mps", "sigma_vel_north_mps"), ("sigma_vel_east_mps", "sigma_vel_east_mps"),
               ("sigma_vel_down_mps", "sigma_vel_up_mps"))


def _pos_columns_match_the_record_path(pos):
    """gnss_columns_from_pos(pos) == gnss_columns_from_fixes(pos_to_fixes(pos)), bit for bit.

    The velocity sigmas come straight from the .pos columns; the record path has them only once
    GnssFix carries them (and pos_to_fixes fills them): compared then, else checked on their own.
    """
    from hybridnav.io.records_columns import gnss_columns_from_pos
    from hybridnav.sensors.rtklib import pos_to_fixes

    got = gnss_columns_from_pos(pos)
    expected, skipped = gnss_columns_from_fixes(pos_to_fixes(pos))
    assert skipped == 0
    compared = dict(got)
    for name, pos_name in _VEL_SIGMAS:
        if pos_name in pos.columns:
            np.testing.assert_array_equal(got[name], pos.columns[pos_name], err_msg=name)
        else:
            assert name not in got
        if name not in expected:
            compared.pop(name, None)
    _same_columns(compared, expected)
    np.testing.assert_array_equal(got["num_sats"], pos.columns["num_sats"])  # ns comes through
    assert "hdop" not in got  # a .pos has no HDOP
    return got


@pytest.mark.parametrize("with_velocity", [True, False])
def test_gnss_columns_from_pos_match_the_record_path(tmp_path, with_velocity):
    """The array path for .pos files gives exactly the columns of pos_to_fixes + gnss_columns_from_fixes."""
    from hybridnav.sensors.rtklib import read_pos

    got = _pos_columns_match_the_record_path(read_pos(_pos_file(tmp_path, with_velocity)))
    assert ("vel_north_mps" in got) == with_velocity
    assert ("sigma_vel_east_mps" in got) == with_velocity
    if with_velocity:
        assert got["sigma_vel_down_mps"].tolist() == [0.07] * 9  # sdvu
    assert got["num_sats"].tolist() == [12.0] * 9


def test_gnss_columns_from_pos_on_the_real_drive():
    from hybridnav.sensors.rtklib import read_pos

    _pos_columns_match_the_record_path(read_pos(shared_path("gnss_imu", "drive_0708", "gnss_1934_sf.pos")))
