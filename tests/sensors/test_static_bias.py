"""``hybridnav calibrate static``: biases and their spread, gravity against the normal-gravity
model, the earth-rate check; a moving stretch refused; and the real logs of ../shared/data end
to end (the drive's standstill with the engine running, the walk's first seconds)."""

import math

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import shared_path
from hybridnav.cli import app
from hybridnav.core.constants import WGS84_OMEGA_IE_RADPS, deg_to_rad, degph_to_radps
from hybridnav.core.earth import earth_rate_n, normal_gravity
from hybridnav.core.rotation import dcm_from_euler
from hybridnav.sensors.six_position import HoldRules
from hybridnav.sensors.static_bias import StaticError, static_biases

RATE_HZ = 100.0
LAT_DEG, ALT_M = 40.097, 1601.0
GYRO_BIAS_RADPS = np.array([degph_to_radps(3.0), degph_to_radps(-2.0), degph_to_radps(1.0)])
ACC_BIAS_MPS2 = np.array([0.02, -0.01, 0.03])


def still_imu(duration_s, roll_deg, pitch_deg, yaw_deg, gyro_noise_radps, acc_noise_mps2, seed=9):
    """A navigation-grade IMU standing still at the site: gravity and the Earth's rotation in
    body axes, known biases, white noise."""
    lat = deg_to_rad(LAT_DEG)
    c_nb = np.array(dcm_from_euler(*map(deg_to_rad, (roll_deg, pitch_deg, yaw_deg)))).reshape(3, 3)
    f_b = c_nb.T @ np.array([0.0, 0.0, -normal_gravity(lat, ALT_M)])
    w_b = c_nb.T @ np.array(earth_rate_n(lat))
    n = int(duration_s * RATE_HZ)
    rng = np.random.default_rng(seed)
    acc = f_b + ACC_BIAS_MPS2 + rng.normal(0.0, acc_noise_mps2, (n, 3))
    gyro = w_b + GYRO_BIAS_RADPS + rng.normal(0.0, gyro_noise_radps, (n, 3))
    return np.arange(n) / RATE_HZ, acc, gyro, f_b, w_b


def test_biases_gravity_and_the_earth_rate_of_a_still_imu():
    t, acc, gyro, f_b, w_b = still_imu(600.0, 2.0, -3.0, 40.0, degph_to_radps(30.0), 0.001)
    r = static_biases(t, acc, gyro, RATE_HZ, deg_to_rad(LAT_DEG), ALT_M)
    # means: truth + bias within 5 standard errors
    for k in range(3):
        assert r.gyro_mean_radps[k] == pytest.approx(w_b[k] + GYRO_BIAS_RADPS[k], abs=5 * r.gyro_mean_sigma_radps[k])
        assert r.acc_mean_mps2[k] == pytest.approx(f_b[k] + ACC_BIAS_MPS2[k], abs=5 * r.acc_mean_sigma_mps2[k])
        assert r.gyro_std_radps[k] == pytest.approx(degph_to_radps(30.0), rel=0.02)
    assert r.normal_gravity_mps2 == normal_gravity(deg_to_rad(LAT_DEG), ALT_M)
    # the gravity error is the bias along the vertical
    up = f_b / np.linalg.norm(f_b)  # specific force at rest points up
    assert r.gravity_error_mps2 == pytest.approx(float(ACC_BIAS_MPS2 @ up), abs=1e-4)
    # earth rate: omega_ie sin L up; measured along the mean specific force, the biases' share added
    assert r.earth_rate_up_radps == pytest.approx(WGS84_OMEGA_IE_RADPS * math.sin(deg_to_rad(LAT_DEG)))
    assert r.gyro_up_radps == pytest.approx(r.earth_rate_up_radps + float(GYRO_BIAS_RADPS @ up),
                                            abs=degph_to_radps(0.2))
    assert r.earth_rate_resolved


def test_mems_noise_hides_the_earth_rate():
    t, acc, gyro, _f, _w = still_imu(30.0, 0.0, 0.0, 0.0, math.radians(0.3), 0.01)
    r = static_biases(t, acc, gyro, RATE_HZ, deg_to_rad(LAT_DEG), ALT_M, HoldRules(gyro_std_max_degps=2.0))
    assert not r.earth_rate_resolved


def test_a_stretch_that_moves_is_refused_with_the_time():
    t, acc, gyro, _f, _w = still_imu(60.0, 0.0, 0.0, 0.0, degph_to_radps(30.0), 0.001)
    gyro[3000:3100, 2] += math.radians(20.0)  # a 1 s turn at 30 s
    with pytest.raises(StaticError, match=r"log.csv: the IMU moved at 29\.\d s"):
        static_biases(t, acc, gyro, RATE_HZ, deg_to_rad(LAT_DEG), source="log.csv")


def test_the_command_takes_the_latitude_from_a_scenario(tmp_path):
    t, acc, gyro, _f, _w = still_imu(60.0, 0.0, 0.0, 0.0, degph_to_radps(30.0), 0.001)
    path = tmp_path / "still.csv"
    with open(path, "w") as fh:
        fh.write("t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps\n")
        for k in range(len(t)):
            fh.write("%.3f,%.7f,%.7f,%.7f,%.9f,%.9f,%.9f\n" % ((1.6e9 + t[k],) + tuple(acc[k]) + tuple(gyro[k])))
    scenario = tmp_path / "site.toml"
    scenario.write_text('[run]\nname = "site"\n[trajectory]\nstart = { lat_deg = %r, lon_deg = -105.147, '
                        'alt_hae_m = %r }\nsegments = [{ kind = "wait", duration_s = 5.0 }]\n[[imu]]\n'
                        'name = "a"\npreset = "tactical"\n' % (LAT_DEG, ALT_M))
    result = CliRunner().invoke(app, ["calibrate", "static", str(path), "--scenario", str(scenario)])
    assert result.exit_code == 0, result.output
    assert "normal gravity %.5f m/s^2 at 40.09700 deg, 1601.0 m" % normal_gravity(deg_to_rad(LAT_DEG), ALT_M) \
        in result.output
    assert "vertical part expected 9.688 deg/h" in result.output
    result = CliRunner().invoke(app, ["calibrate", "static", str(path)])
    assert result.exit_code == 2 and "--lat-deg" in result.output


def test_real_drive_standstill_and_walk_end_to_end(tmp_path):
    drive = shared_path("gnss_imu", "drive_0708", "imu_1934.csv")
    walk = shared_path("gnss_imu", "walk_0827", "imu_1730.csv")
    # the car stands still with its engine running for the first ~35 s of the IMU log: the
    # default thresholds (a bench) call it moving, the engine's vibration's thresholds do not
    args = ["calibrate", "static", str(drive), "--format", "raw_timetag", "--end-s", "33", "--lat-deg", "40.097",
            "--alt-m", "1601"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2 and "the IMU moved at" in result.output
    result = CliRunner().invoke(app, args + ["--acc-std-max", "0.5", "--gyro-std-max", "5"])
    assert result.exit_code == 0, result.output
    assert "is above the earth rate: this gyro cannot sense it" in result.output  # a MEMS gyro's bias
    gravity = float(result.output.split("|mean specific force| ")[1].split()[0])
    assert gravity == pytest.approx(1.012 * 9.80665, rel=0.003)  # the data's README: |a| about 1.012 g at rest
    # the walk's first 2.3 s are still on a table: bench thresholds hold there, the Allan run gives
    # the upstream configuration's white noise (0.0038 deg/s/rtHz, 70 ug/rtHz) within a factor 1.6
    result = CliRunner().invoke(app, ["calibrate", "static", str(walk), "--format", "raw_timetag", "--end-s", "2.3",
                                      "--lat-deg", "40.097"])
    assert result.exit_code == 0, result.output
    out = tmp_path / "walk_noise"
    result = CliRunner().invoke(app, ["allan", str(walk), "--format", "raw_timetag", "--end-s", "2.3", "--out", str(out)])
    assert result.exit_code == 0, result.output
    import tomllib

    ins15 = tomllib.loads((out / "imu_noise.toml").read_text())["imu"]["filter"]["ins15"]
    gyro_rms = math.sqrt(sum(v * v for v in ins15["gyro_arw_degps_rthz"]) / 3.0)  # written per axis: one figure
    assert 0.0038 / 1.6 < gyro_rms < 0.0038 * 1.6
    assert 70.0 / 1.6 < ins15["accel_vrw_ug_rthz"] < 70.0 * 1.6
    # six-position on a drive: refused, naming the missing positions
    result = CliRunner().invoke(app, ["calibrate", "six-position", str(drive), "--format", "raw_timetag", "--out",
                                      str(tmp_path / "c.json")])
    assert result.exit_code == 2 and "missing position(s)" in result.output
