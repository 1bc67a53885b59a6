"""Pipeline.split_imu: every filter of an IMU starts again as at the first sample of a log.

Synthetic data of :mod:`pipeline_helpers` (a level, still 50 Hz IMU and 1 Hz fixes of the same
truth).  Independent references: the seed's runtime phases by their documented times (the
convergence wait, then the levelling window, counted from the first sample after the split), the
run of the samples after the hole alone in a fresh pipeline, and the rows before the hole.
"""

import numpy as np
import pytest
from pipeline_helpers import RATE_HZ, T0, ahrs9_imu, config, ins15_imu, make_fixes, make_imu

from hybridnav.core.stream import ROW_SEGMENT, ROW_T
from hybridnav.fusion.pipeline import Pipeline
from hybridnav.fusion.rows import imu_rows_from_samples
from hybridnav.runner.sinks import RecordSink

HOLE_S = (10.0, 20.0)  # no sample in [10, 20) s


def _rows(duration_s):
    rows = imu_rows_from_samples(make_imu(duration_s))
    t = rows[:, ROW_T] - T0
    return rows[t < HOLE_S[0]], rows[t >= HOLE_S[1]]


def test_after_a_split_the_seed_s_filter_converges_levels_and_starts_at_the_next_fix_again():
    before, after = _rows(40.0)
    sink = RecordSink()
    pipe = Pipeline(config(ahrs9_imu(models=("corrected",), convergence_s=4.0, levelling_s=3.0)), [sink])
    pipe.add_fixes(make_fixes(40.0))
    pipe.push_imu_rows("a", before)
    runner = pipe.runner("a-corrected")
    assert runner.phase() == ("running", None)
    pipe.split_imu("a")
    phases = []
    for k in range(0, len(after), RATE_HZ // 2):  # half a second at a time
        pipe.push_imu_rows("a", after[k:k + RATE_HZ // 2])
        phases.append((round(after[min(k + RATE_HZ // 2, len(after)) - 1, ROW_T] - T0, 2), runner.phase()[0]))
    # the wait runs from the first sample after the hole (20 s): converging to 24 s, levelling to 27 s
    assert [p for t, p in phases if t < 24.0] == ["converging"] * 8
    assert [p for t, p in phases if 24.0 <= t < 27.0] == ["levelling"] * 6
    assert {p for t, p in phases if t >= 27.0} == {"running"}
    rows = sink.rows("a-corrected")
    seg = rows[:, ROW_SEGMENT]
    assert set(seg[rows[:, ROW_T] < T0 + HOLE_S[0]]) == {0.0} and set(seg[rows[:, ROW_T] > T0 + HOLE_S[0]]) == {1.0}
    first_after = rows[seg == 1.0][0]
    assert first_after[ROW_T] == T0 + 24.0  # the fix at the end of the new wait initialises it
    stats = pipe.stats()["pipeline"]["a"]["solutions"]["a-corrected"]
    assert stats["used_init"] == 2 and stats["segments"] == 2


@pytest.mark.parametrize("imu", [ahrs9_imu(convergence_s=4.0), ins15_imu(smooth=True)], ids=["ahrs9", "ins15"])
def test_a_split_run_after_the_hole_is_the_run_of_those_samples_alone(imu):
    """The rows after the split equal a fresh pipeline's on the same samples and fixes (bit for bit),
    those before it the unsplit run's; the smoothed solution is smoothed per segment."""
    before, after = _rows(40.0)
    fixes = make_fixes(40.0)

    def run(blocks, split):
        sink = RecordSink()
        pipe = Pipeline(config(imu), [sink])
        pipe.add_fixes(fixes)
        for k, block in enumerate(blocks):
            if k and split:
                pipe.split_imu("a")
            pipe.push_imu_rows("a", block)
        pipe.finish()
        return pipe, sink

    pipe, split = run([before, after], True)
    _, alone_after = run([after], False)
    _, alone_before = run([before], False)
    _, bridged = run([before, after], False)
    for name in pipe.solution_names:
        rows = split.rows(name)
        seg = rows[:, ROW_SEGMENT]
        assert np.array_equal(rows[seg == 1.0][:, :ROW_SEGMENT], alone_after.rows(name)[:, :ROW_SEGMENT], equal_nan=True), name
        assert np.array_equal(rows[seg == 0.0][:, :ROW_SEGMENT], alone_before.rows(name)[:, :ROW_SEGMENT], equal_nan=True), name
        if not name.endswith("_smoothed"):
            bridged_before = bridged.rows(name)[bridged.rows(name)[:, ROW_T] < T0 + HOLE_S[0]]
            assert np.array_equal(rows[seg == 0.0], bridged_before, equal_nan=True), name
        assert np.all(np.diff(rows[:, ROW_T]) > 0.0)  # one file, continuous in time
