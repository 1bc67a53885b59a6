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


@pytest.mark.parametrize("with_velocity", [True, False])
def test_gnss_columns_from_pos_match_the_record_path(tmp_path, with_velocity):
    """The array path for .pos files gives exactly the columns of pos_to_fixes + gnss_columns_from_fixes."""
    from hybridnav.io.records_columns import gnss_columns_from_pos
    from hybridnav.sensors.rtklib import pos_to_fixes, read_pos

    pos = read_pos(_pos_file(tmp_path, with_velocity))
    expected, skipped = gnss_columns_from_fixes(pos_to_fixes(pos))
    assert skipped == 0
    _same_columns(gnss_columns_from_pos(pos), expected)
    assert ("vel_north_mps" in expected) == with_velocity


def test_gnss_columns_from_pos_on_the_real_drive():
    from hybridnav.io.records_columns import gnss_columns_from_pos
    from hybridnav.sensors.rtklib import pos_to_fixes, read_pos

    pos = read_pos(shared_path("gnss_imu", "drive_0708", "gnss_1934_sf.pos"))
    expected, _ = gnss_columns_from_fixes(pos_to_fixes(pos))
    _same_columns(gnss_columns_from_pos(pos), expected)
