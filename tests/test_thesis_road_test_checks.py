"""Issue 12's thesis road-test checks over the 40 seeds of ``benchmarks/thesis_road_test.py``.

``scenarios/thesis-route-ins15.toml`` (the bundled scenario, with the receiver's error model:
0.3 m white plus 0.95 m Gauss-Markov per horizontal axis) for seeds 2000-2039, the medians of the
``metrics.json`` checkpoints 10, 20 and 30 s into the dead reckoning of lap 2 (docs/results.md,
"Over 40 seeds").  Asserted: the must-show's parts that the scenario meets, at the must-show's
own thresholds (found 2026-12-24 in brackets):

- the iNemo's faithful cross-track at 10 s inside 1.5-6 m (2.22 m; the thesis: about 3 m);
- the MTi's faithful horizontal error below the iNemo's at 10, 20 and 30 s (2.96 / 3.67,
  5.89 / 7.43, 8.33 / 10.75 m);
- the corrected model below the faithful one, both IMUs, at 10, 20 and 30 s;
- ins15 below the faithful model at 10, 20 and 30 s, both IMUs (with its gyro coupling states,
  2026-12-24: at 20 s MTi 4.90 against 5.89 m, iNemo 6.67 against 7.43 m; 6.23 / 8.97 m before).

Not asserted, because the scenario does not meet it and docs/results.md says why with the
numbers: the iNemo's faithful cross-track at 20 s inside 7.5-30 m (5.29 m median).
"""

import sys

import numpy as np
import pytest

from conftest import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT / "benchmarks"))
from thesis_road_test import CROSS_BANDS_M, errors_by_seed, parse_seeds  # noqa: E402

CHECKPOINTS_S = (10, 20, 30)


@pytest.fixture(scope="module")
def medians():
    """``{"cross": {(solution, t): median |cross-track| [m]}, "horizontal": {...}}`` over the 40 seeds."""
    errs = errors_by_seed(parse_seeds("2000:2040"), [], 2)
    assert len(errs) == 40
    out = {"cross": {}, "horizontal": {}}
    for name in errs[2012]:
        for t in CHECKPOINTS_S:
            along_cross_horizontal_m = np.array([errs[s][name][t] for s in sorted(errs)])
            assert np.all(np.isfinite(along_cross_horizontal_m)), (name, t)
            out["cross"][name, t] = float(np.median(np.abs(along_cross_horizontal_m[:, 1])))
            out["horizontal"][name, t] = float(np.median(along_cross_horizontal_m[:, 2]))
    return out


@pytest.mark.slow
def test_inemo_faithful_cross_track_at_10_s_is_the_thesis_band(medians):
    lo, hi = CROSS_BANDS_M[10]
    assert lo <= medians["cross"]["inemo-faithful", 10] <= hi, medians["cross"]["inemo-faithful", 10]


@pytest.mark.slow
@pytest.mark.parametrize("t", CHECKPOINTS_S)
def test_mti_faithful_drifts_less_than_inemo_faithful(medians, t):
    horizontal = medians["horizontal"]
    assert horizontal["mti-faithful", t] < horizontal["inemo-faithful", t], (horizontal["mti-faithful", t],
                                                                              horizontal["inemo-faithful", t])


@pytest.mark.slow
@pytest.mark.parametrize("imu", ["mti", "inemo"])
@pytest.mark.parametrize("t", CHECKPOINTS_S)
def test_corrected_drifts_less_than_faithful(medians, imu, t):
    horizontal = medians["horizontal"]
    assert horizontal[imu + "-corrected", t] < horizontal[imu + "-faithful", t]


@pytest.mark.slow
@pytest.mark.parametrize("imu", ["mti", "inemo"])
@pytest.mark.parametrize("t", CHECKPOINTS_S)
def test_ins15_drifts_less_than_faithful(medians, imu, t):
    horizontal = medians["horizontal"]
    assert horizontal[imu + "-ins15", t] < horizontal[imu + "-faithful", t]
