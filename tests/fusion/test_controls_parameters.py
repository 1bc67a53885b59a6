"""Run-time parameters of the pipeline's Controls (GNSS delay, the seed's Pcov / Vcov / Hcov factors).

References: a factor set before the first sample gives, bit for bit, the run whose configuration
holds the scaled value (ahrs9: R; ins15: the accelerometer VRW, the fix sigmas); a change mid-run
leaves the rows before it untouched; a replay of Controls.log reproduces a live run; bad values
are refused with nothing changed.
"""

import dataclasses
import math

import numpy as np
import pytest
from pipeline_helpers import RATE_HZ, T0, ahrs9_imu, config, ins15_imu, make_fixes, make_imu

from hybridnav.core.stream import ROW_SIG
from hybridnav.fusion.config import ImuConfig
from hybridnav.fusion.pipeline import ControlError, Controls, Pipeline
from hybridnav.fusion.rows import imu_rows_from_samples
from hybridnav.runner.sinks import RecordSink

SPEED_MPS = 5.0
DURATION_S = 40.0


def _run(cfg, fixes, controls=None, samples=None, during=None, arrivals=False):
    """Every fix first (``arrivals``: each fix before the first block at or after its stamp), then the
    IMU's samples in 1 s blocks; ``during(pipeline, k)`` before block k.  Returns ``{solution: rows}``."""
    sink = RecordSink()
    p = Pipeline(cfg, [sink], controls=controls)
    pending = list(fixes)
    if not arrivals:
        p.add_fixes(pending)
        pending = []
    rows = imu_rows_from_samples(samples if samples is not None else make_imu(DURATION_S))
    for k in range(int(DURATION_S)):
        if during is not None:
            during(p, k)
        block = rows[k * RATE_HZ:(k + 1) * RATE_HZ]
        while pending and pending[0].t_s <= block[0, 0]:
            p.push_fix(pending.pop(0))
        p.push_imu_rows("a", block, keep_history=arrivals)
    p.finish()
    return {name: np.concatenate(blocks) for name, blocks in sink.blocks.items()}


def _fixes():
    return make_fixes(DURATION_S, speed_mps=0.0)


def _scaled_ahrs9(imu, **scale):
    filters = tuple(dataclasses.replace(f, pcov_rad2=f.pcov_rad2 * scale.get("pcov", 1.0),
                                        vcov_m2ps2=f.vcov_m2ps2 * scale.get("vcov", 1.0),
                                        hcov_m2=f.hcov_m2 * scale.get("hcov", 1.0)) for f in imu.filters)
    return dataclasses.replace(imu, filters=filters)


def _assert_same(a, b):
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])


def test_no_change_and_factors_of_one_leave_the_run_bit_for_bit():
    cfg = config(ahrs9_imu(convergence_s=2.0, levelling="off"))
    plain = _run(cfg, _fixes())
    ones = Controls()
    for name in ("pcov_scale", "vcov_scale", "hcov_scale"):
        ones.set_parameter(name, 1.0, t_s=T0 + 10.0)
    _assert_same(plain, _run(cfg, _fixes(), ones))


@pytest.mark.parametrize("which", ["pcov", "vcov", "hcov"])
def test_an_ahrs9_factor_from_the_start_is_the_configured_r_times_it(which):
    imu = ahrs9_imu(convergence_s=2.0, levelling="off")
    controls = Controls()
    controls.set_parameter(which + "_scale", 25.0, t_s=T0 - 1.0)
    live = _run(config(imu), _fixes(), controls)
    reference = _run(config(_scaled_ahrs9(imu, **{which: 25.0})), _fixes())
    _assert_same(live, reference)
    assert not np.array_equal(live["a-corrected"], _run(config(imu), _fixes())["a-corrected"])


def test_an_ins15_vcov_factor_scales_the_accelerometer_vrw():
    imu = ins15_imu()
    controls = Controls()
    controls.set_parameter("vcov_scale", 16.0, t_s=T0 - 1.0)
    live = _run(config(imu), _fixes(), controls)
    f = imu.filters[0]
    noise = f.noise
    scaled_noise = type(noise)(**{n: getattr(noise, n) for n in noise.FIELDS})
    scaled_noise.accel_vrw_mps2_rthz = noise.accel_vrw_mps2_rthz * 4.0
    reference = _run(config(ImuConfig(name="a", euler_convention="ned", rate_hz=RATE_HZ, calibration=None,
                                      filters=(dataclasses.replace(f, noise=scaled_noise),))), _fixes())
    _assert_same(live, reference)


def test_an_ins15_pcov_and_hcov_factor_scale_the_fix_sigmas():
    imu = ins15_imu()
    f = imu.filters[0]
    fixes = _fixes()
    for fix in fixes:
        fix.hdop = None  # no sigma of the receiver: the filter's defaults
    controls = Controls()
    controls.set_parameter("pcov_scale", 9.0, t_s=T0 - 1.0)
    controls.set_parameter("hcov_scale", 4.0, t_s=T0 - 1.0)
    live = _run(config(imu), fixes, controls)
    wider = dataclasses.replace(f, sigma_horizontal_default_m=f.sigma_horizontal_default_m * 3.0,
                                sigma_down_default_m=f.sigma_down_default_m * 2.0)
    reference = _run(config(ImuConfig(name="a", euler_convention="ned", rate_hz=RATE_HZ, calibration=None,
                                      filters=(wider,))), fixes)
    _assert_same(live, reference)
    assert not np.array_equal(live["a-ins15"], _run(config(imu), fixes)["a-ins15"])


def test_a_change_mid_run_leaves_the_rows_before_it_and_a_larger_vcov_grows_the_dead_reckoning_sigma():
    # nothing but the IMU in dead reckoning (no constraint), on a vehicle at 5 m/s: the fixes give its
    # heading (at rest an ins15 never aligns, and its unaligned velocity is held at zero); its course:
    # at a constant velocity the velocity matching, the default without NHC, has nothing to match
    imu = ins15_imu(zupt=False, zaru=False, nhc=False, heading_alignment="course")
    fixes = make_fixes(DURATION_S, speed_mps=5.0)
    t_change = T0 + 20.0
    base = Controls()
    base.set_updates_enabled(False, t_s=T0 + 15.0)
    plain = _run(config(imu), fixes, base)["a-ins15"]
    changed = Controls()
    changed.set_updates_enabled(False, t_s=T0 + 15.0)
    changed.set_parameter("vcov_scale", 1e4, t_s=t_change)
    rows = _run(config(imu), fixes, changed)["a-ins15"]
    before = rows[:, 0] <= t_change
    np.testing.assert_array_equal(rows[before], plain[before])
    sigma = np.hypot(rows[-1, ROW_SIG], rows[-1, ROW_SIG + 1])
    sigma_plain = np.hypot(plain[-1, ROW_SIG], plain[-1, ROW_SIG + 1])
    assert sigma > 1.5 * sigma_plain  # 20 s of dead reckoning with 100x the velocity noise density


def test_a_gnss_delay_from_the_start_is_the_configured_delay():
    imu = ahrs9_imu(convergence_s=2.0, levelling="off")
    fixes = make_fixes(DURATION_S, lag_s=0.3)
    controls = Controls()
    controls.set_parameter("gnss_delay_s", 0.3, t_s=T0 - 1.0)
    _assert_same(_run(config(imu), fixes, controls), _run(config(imu, gnss_delay_s=0.3), fixes))


def test_the_log_of_live_changes_replayed_reproduces_the_run():
    imu = ahrs9_imu(convergence_s=2.0, levelling="off")
    live = Controls()

    def operator(p, k):  # changes made while the run goes, at the latest data time
        if k == 12:
            p.controls.set_parameter("vcov_scale", 0.01, imu="a")
        if k == 20:
            p.controls.set_updates_enabled(False)
        if k == 25:
            p.controls.set_parameter("hcov_scale", 50.0)

    first = _run(config(imu), _fixes(), live, during=operator, arrivals=True)
    assert [c[1] for c in live.live_log] == ["vcov_scale", "updates_enabled", "hcov_scale"]
    replay = Controls()
    for t_s, name, value, target in live.log:
        if name == "updates_enabled":
            replay.set_updates_enabled(value, t_s=t_s, imu=target)
        else:
            replay.set_parameter(name, value, t_s=t_s, imu=target)
    _assert_same(first, _run(config(imu), _fixes(), replay, arrivals=True))
    assert not np.array_equal(first["a-corrected"], _run(config(imu), _fixes(), arrivals=True)["a-corrected"])


@pytest.mark.parametrize("name, value, imu", [
    ("vcov_scale", 0.0, None), ("vcov_scale", math.nan, None), ("pcov_scale", 1e9, "a"), ("gnss_delay_s", -0.1, None),
    ("hcov_scale", 2.0, "a"), ("qcov_scale", 1.0, None), ("vcov_scale", True, None), ("vcov_scale", "2", None)])
def test_bad_parameter_changes_are_refused_and_change_nothing(name, value, imu):
    controls = Controls()
    with pytest.raises(ControlError, match=name):
        controls.set_parameter(name, value, imu=imu, t_s=T0)
    assert controls.log == [] and controls.parameter_changes("a") == []
    assert controls.parameters_at(T0 + 1.0, "a") == {"gnss_delay_s": None, "pcov_scale": 1.0, "vcov_scale": 1.0,
                                                     "hcov_scale": 1.0}
