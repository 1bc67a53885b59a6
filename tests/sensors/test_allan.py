"""Allan deviation and the noise fit: known white noise, rate random walk and a first-order
Gauss-Markov bias given back within 10 % (seeded), the documented relation of the Gauss-Markov
top to the IEEE 952 bias instability, and ``hybridnav allan`` end to end: its imu_noise.toml
loads through the scenario schema."""

import csv
import json
import math
import tomllib

import numpy as np
import pytest
from typer.testing import CliRunner

from hybridnav.cli import app
from hybridnav.core.constants import degph_to_radps, degps_to_radps, g_to_mps2
from hybridnav.scenario import scenario_from_dict
from hybridnav.sensors.allan import (
    GM_PEAK_FACTOR,
    GM_PEAK_TAU_FACTOR,
    IEEE952_FLICKER_FACTOR,
    AllanError,
    allan_analysis,
    gauss_markov_avar,
    ins15_noise_keys,
)
from hybridnav.sim.imu_errors import ImuErrorModel, apply_errors

RATE_HZ = 20.0
N_SAMPLES = int(3 * 3600 * RATE_HZ)  # three hours: about 500 correlation times of a 20 s bias
GYRO, ACC = ("gyro_x", "gyro_y", "gyro_z"), ("acc_x", "acc_y", "acc_z")


def static_imu(model, seed):
    """The simulator's outputs of an IMU at rest (level: -g on z) with an error model."""
    ideal = np.zeros((N_SAMPLES, 3))
    return apply_errors(ideal + [0.0, 0.0, -9.8], ideal, RATE_HZ, model, np.random.default_rng(seed))


def test_white_noise_is_given_back():
    arw, vrw = degps_to_radps(0.05), 0.002  # the MTi's datasheet densities
    acc, gyro = static_imu(ImuErrorModel(gyro_noise_density_radps_rthz=arw, accel_noise_density_mps2_rthz=vrw), 1)
    result = allan_analysis(acc, gyro, RATE_HZ)
    for axis in GYRO:
        assert result.fits[axis].white == pytest.approx(arw, rel=0.10)
        assert result.fits[axis].gm_sigma is None
    for axis in ACC:
        assert result.fits[axis].white == pytest.approx(vrw, rel=0.10)
    keys, _notes = ins15_noise_keys(result)
    assert keys["gyro_arw_degps_rthz"] == pytest.approx([0.05] * 3, rel=0.10)  # per axis
    assert keys["accel_vrw_ug_rthz"] == pytest.approx(vrw / g_to_mps2(1e-6), rel=0.10)
    assert "gyro_bias_instability_degph" not in keys
    # at tau = 1 s the white noise's deviation is N itself (IEEE 952 C.1)
    i = int(np.argmin(np.abs(result.tau_s - 1.0)))
    assert result.tau_s[i] == pytest.approx(1.0)
    assert result.adev["gyro_x"][i] == pytest.approx(arw, rel=0.05)


def test_rate_random_walk_is_given_back():
    rng = np.random.default_rng(2)
    k_rrw, n_white = 1e-4, 1e-4  # unit/sqrt(s), unit/sqrt(Hz): the random walk dominates past 2 s
    walk = np.cumsum(rng.normal(0.0, k_rrw / math.sqrt(RATE_HZ), (N_SAMPLES, 6)), axis=0)
    x = walk + rng.normal(0.0, n_white * math.sqrt(RATE_HZ), (N_SAMPLES, 6))
    result = allan_analysis(x[:, 3:] + [0.0, 0.0, -9.8], x[:, :3], RATE_HZ)
    for axis in GYRO + ACC:
        fit = result.fits[axis]
        assert fit.rrw == pytest.approx(k_rrw, rel=0.10), axis
        assert fit.white == pytest.approx(n_white, rel=0.10), axis


def test_gauss_markov_bias_is_given_back_and_its_top_is_the_ieee952_level():
    sigma_g, sigma_a, tau_c = degph_to_radps(200.0), g_to_mps2(2e-3), 20.0
    model = ImuErrorModel(gyro_noise_density_radps_rthz=degps_to_radps(0.0005), accel_noise_density_mps2_rthz=1e-5,
                          gyro_bias_instability_radps=sigma_g, accel_bias_instability_mps2=sigma_a,
                          bias_correlation_time_s=tau_c)
    acc, gyro = static_imu(model, 3)
    result = allan_analysis(acc, gyro, RATE_HZ)
    keys, _notes = ins15_noise_keys(result)
    # the keys (RMS of the three axes) are the Gauss-Markov sigmas and correlation time
    assert keys["gyro_bias_instability_degph"] == pytest.approx(200.0, rel=0.10)
    assert keys["accel_bias_instability_ug"] == pytest.approx(2000.0, rel=0.10)
    assert keys["bias_tau_s"] == pytest.approx(tau_c, rel=0.25)
    for axis, sigma in [(a, sigma_g) for a in GYRO] + [(a, sigma_a) for a in ACC]:
        fit = result.fits[axis]
        assert fit.gm_sigma == pytest.approx(sigma, rel=0.15), axis
        # docs/formats.md: the top of the curve, 0.6174 sigma at 1.893 T_c, read by IEEE 952 as
        # 0.664 B: B = 0.930 sigma
        assert fit.flat and fit.tau_flat_s == pytest.approx(GM_PEAK_TAU_FACTOR * fit.gm_tau_s, rel=0.05)
        assert fit.bias_instability_ieee952 == pytest.approx(GM_PEAK_FACTOR / IEEE952_FLICKER_FACTOR * fit.gm_sigma,
                                                             rel=0.01)


def test_gauss_markov_allan_variance_against_its_autocorrelation():
    # the definition, numerically: AVAR(tau) = Var(mean over [tau, 2 tau] - mean over [0, tau]) / 2
    # for a stationary process of autocorrelation R(t) = sigma^2 e^(-|t| / T_c)
    sigma, t_c = 1.3, 7.0
    for tau in (0.5, 7.0, 13.25, 60.0):
        u = np.linspace(0.0, 2.0 * tau, 4001)
        du = u[1] - u[0]
        r = sigma ** 2 * np.exp(-np.abs(u[:, None] - u[None, :]) / t_c)
        w = np.where(u < tau, -1.0, 1.0) / tau * du  # trapezoid weights of the difference of the means
        w[0] *= 0.5
        w[-1] *= 0.5
        w[2000] = 0.0  # the end of one interval (-1/2) and the start of the other (+1/2)
        expected = float(w @ r @ w) / 2.0
        assert gauss_markov_avar(tau, sigma, t_c) == pytest.approx(expected, rel=2e-3)


def test_too_short_a_log_is_refused_naming_the_axis():
    with pytest.raises(AllanError, match="gyro_x: 10 samples"):
        allan_analysis(np.zeros((10, 3)), np.zeros((10, 3)), 100.0, source="tiny.csv")


def test_allan_command_writes_a_fragment_the_scenario_schema_loads(tmp_path):
    rng = np.random.default_rng(4)
    n, rate = 60000, 100.0
    gyro = rng.normal(0.0, degps_to_radps(0.01) * math.sqrt(rate), (n, 3))
    acc = rng.normal(0.0, g_to_mps2(150e-6) * math.sqrt(rate), (n, 3)) + [0.0, 0.0, -9.8]
    path = tmp_path / "static.csv"
    with open(path, "w") as fh:
        fh.write("t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps\n")
        for k in range(n):
            fh.write("%.3f,%.7f,%.7f,%.7f,%.8f,%.8f,%.8f\n" % ((1.6e9 + k / rate,) + tuple(acc[k]) + tuple(gyro[k])))
    out = tmp_path / "noise"
    result = CliRunner().invoke(app, ["allan", str(path), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["allan.csv", "allan.json", "allan.png", "imu_noise.toml"]
    fragment = tomllib.loads((out / "imu_noise.toml").read_text())
    ins15 = fragment["imu"]["filter"]["ins15"]
    assert ins15["gyro_arw_degps_rthz"] == pytest.approx([0.01] * 3, rel=0.10)
    assert ins15["accel_vrw_ug_rthz"] == pytest.approx(150.0, rel=0.10)
    # pasted into an [[imu]] of a scenario, it loads through the schema
    scenario = scenario_from_dict({
        "run": {"name": "pasted"}, "trajectory": {"start": {"lat_deg": 40.0, "lon_deg": -105.0},
                                                  "segments": [{"kind": "wait", "duration_s": 5.0}]},
        "imu": [{"name": "mine", "preset": "consumer", "filter": {"models": ["ins15"], "ins15": ins15}}]})
    assert scenario.imus[0].filter.ins15.gyro_arw_degps_rthz == tuple(ins15["gyro_arw_degps_rthz"])
    doc = json.loads((out / "allan.json").read_text())
    assert doc["format"] == "hybridnav-allan" and sorted(doc["ins15"]) == sorted(ins15)
    for key, value in ins15.items():
        assert doc["ins15"][key] == pytest.approx(value, rel=1e-5), key
    with open(out / "allan.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(doc["tau_s"])
    assert float(rows[3]["gyro_y_radps"]) == pytest.approx(doc["axes"]["gyro_y"]["adev"][3], rel=1e-8)


def _white_log(path, gyro_degps_rthz, n=60000, rate=100.0, seed=5):
    """A still log of white noise, the gyro's density per sensor axis [deg/s/sqrt(Hz)]; its gyro samples."""
    rng = np.random.default_rng(seed)
    gyro = rng.normal(0.0, 1.0, (n, 3)) * degps_to_radps(np.asarray(gyro_degps_rthz)) * math.sqrt(rate)
    acc = rng.normal(0.0, g_to_mps2(150e-6) * math.sqrt(rate), (n, 3)) + [0.0, 0.0, -9.8]
    with open(path, "w") as fh:
        fh.write("t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2,gyro_x_radps,gyro_y_radps,gyro_z_radps\n")
        for k in range(n):
            fh.write("%.3f,%.7f,%.7f,%.7f,%.9f,%.9f,%.9f\n" % ((1.6e9 + k / rate,) + tuple(acc[k]) + tuple(gyro[k])))
    return gyro


@pytest.mark.parametrize("mounting, misalignment", [
    ("0,0,90", "0,0,0"),  # the sensor's x is the vehicle's -y: x and y swap
    ("180,0,180", "0,-6.79,5.35"),  # the car drive's roof mount (scenarios/car-drive-15s.toml)
])
def test_allan_writes_the_gyro_noise_per_vehicle_axis(tmp_path, mounting, misalignment):
    """Axes of different noise: ``gyro_arw_degps_rthz = [x, y, z]`` in the vehicle's axes, against the
    white noise of the log's samples turned into those axes by the scenario's own mounting
    (``hybridnav.runner.sources.Mounting``, what a run feeds the filter): each vehicle axis's sample
    deviation over sqrt(rate)."""
    from hybridnav.runner.sources import Mounting
    from hybridnav.scenario import Imu

    rate = 100.0
    gyro = _white_log(tmp_path / "still.csv", (0.01, 0.04, 0.003), rate=rate)
    out = tmp_path / "noise"
    result = CliRunner().invoke(app, ["allan", str(tmp_path / "still.csv"), "--out", str(out),
                                      "--mounting-deg", mounting, "--misalignment-deg", misalignment])
    assert result.exit_code == 0, result.output
    written = tomllib.loads((out / "imu_noise.toml").read_text())["imu"]["filter"]["ins15"]["gyro_arw_degps_rthz"]
    m = Mounting(Imu(name="roof", file="still.csv", mounting_deg=[float(v) for v in mounting.split(",")],
                           misalignment_deg=[float(v) for v in misalignment.split(",")]))
    turned = gyro @ m.C_vehicle_imu.T
    want = np.degrees(turned.std(axis=0) / math.sqrt(rate))
    assert written == pytest.approx(want, rel=0.05)
    if mounting == "0,0,90":
        assert written == pytest.approx([0.04, 0.01, 0.003], rel=0.05)
    assert "x, y, z of the vehicle's axes (the log's turned by the mounting" in (out / "imu_noise.toml").read_text()


@pytest.mark.parametrize("value", ["0,0", "a,b,c", "0,nan,0"])
def test_allan_refuses_a_bad_mounting_naming_the_option(tmp_path, value):
    _white_log(tmp_path / "still.csv", (0.01, 0.01, 0.01), n=2000)
    result = CliRunner().invoke(app, ["allan", str(tmp_path / "still.csv"), "--out", str(tmp_path / "o"),
                                      "--mounting-deg", value])
    assert result.exit_code == 2
    assert "--mounting-deg" in result.output and "expected three numbers" in result.output
    assert not (tmp_path / "o").exists()
