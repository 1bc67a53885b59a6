"""Late fixes applied by rewinding (:mod:`hybridnav.fusion.runners`): the rows are the batch run's, to the bit.

Reference: the same samples and fixes as one whole-log run, every fix in the table from the start
(no rewind at all).  The live path pushes the samples one at a time (or in blocks, as a paced run
does) with the rewind history and each fix when it arrives, several rows to more than a second
after its measurement time: lateness chosen so that the fix's row falls on, just after and just
before a snapshot of the history (one every ``SNAPSHOT_EVERY_ROWS`` rows), so that fixes arrive
out of order and several are pending at once, and one arrives later than the history (it is
counted ``too_late`` and never applied, so the reference run leaves it out).
Synthetic data of ``pipeline_helpers``: a 50 Hz IMU moving north at 10 m/s, 1 Hz fixes of the truth.
"""

import numpy as np
import pytest
from pipeline_helpers import RATE_HZ, ahrs9_imu, config, ins15_imu, make_fixes, make_imu, run_batch

from hybridnav.core.stream import IM_SIZE, ROW_T, ROW_UPDATE
from hybridnav.fusion.pipeline import Pipeline
from hybridnav.fusion.rows import imu_rows_from_samples
from hybridnav.fusion.runners import SNAPSHOT_EVERY_ROWS, RewindHistory
from hybridnav.runner.sinks import RecordSink

SPEED_MPS = 10.0
DURATION_S = 40.0
HISTORY_S = 2.0
ROW_S = 1.0 / RATE_HZ
#: Rows from each fix's measurement to its arrival (cycled over the fixes): on a snapshot's row,
#: one either side of it, within the first block, beyond 1 s (after the next fix has come in).
LATE_ROWS = (1, 9, 10, 11, 20, 3, 23, 60, 37, 19, 75, 2)
TOO_LATE_FIX = 27  # arrives 2.5 s after its measurement: older than the 2 s history
IMUS = {
    "ahrs9": lambda: ahrs9_imu(models=("corrected",), convergence_s=4.0, levelling_s=2.0),
    "ins15": lambda: ins15_imu(declination_deg=0.0),
}


def _arrivals(fixes):
    """``(arrival time, index, fix)`` in arrival order."""
    out = []
    for k, fix in enumerate(fixes):
        late_s = 2.5 if k == TOO_LATE_FIX else LATE_ROWS[k % len(LATE_ROWS)] * ROW_S
        out.append((fix.t_s + late_s + 0.25 * ROW_S, k, fix))  # between two samples: no tie
    return sorted(out, key=lambda a: a[0])


def _live(cfg, samples, fixes, block_rows):
    """Samples pushed ``block_rows`` at a time with the history, each fix before the first block after
    its arrival.  Returns ``(pipeline, rows, pending)``: ``pending`` marks the rows emitted while a
    fix measured at or before them had not arrived (predictions, not comparable)."""
    sink = RecordSink()
    p = Pipeline(cfg, [sink])
    name = p.solution_names[0]
    rows = imu_rows_from_samples(samples)
    arrivals = _arrivals(fixes)
    emitted_before = []  # (measurement time, rows emitted before the fix arrived)
    for a in range(0, len(rows), block_rows):
        while arrivals and arrivals[0][0] <= rows[a, 0]:
            _t, k, fix = arrivals.pop(0)
            emitted_before.append((fix.t_s, len(sink.rows(name))))
            p.push_fix(fix)
        p.push_imu_rows("a", rows[a:a + block_rows], keep_history=True)
    p.finish()
    out = sink.rows(name)
    pending = np.zeros(len(out), dtype=bool)
    for t_meas, n in emitted_before:
        pending[:n] |= out[:n, ROW_T] >= t_meas
    return p, out, pending


def _counts(p, kind):
    s = p.stats()
    return s["ins15"]["a"] if kind == "ins15" else s["pipeline"]["a"]["solutions"]["a-corrected"]


@pytest.mark.parametrize("block_rows", [1, 7])
@pytest.mark.parametrize("kind", sorted(IMUS))
def test_late_fixes_give_the_batch_runs_rows_to_the_bit(kind, block_rows):
    samples = make_imu(DURATION_S)
    fixes = make_fixes(DURATION_S, speed_mps=SPEED_MPS)
    cfg = config(IMUS[kind](), history_s=HISTORY_S)
    p, fed, pending = _live(cfg, samples, fixes, block_rows)
    pb, bsink = run_batch(cfg, {"a": samples}, [f for k, f in enumerate(fixes) if k != TOO_LATE_FIX])
    ref = bsink.rows(p.solution_names[0])
    assert len(fed) > 0.7 * DURATION_S * RATE_HZ
    # every row emitted live is a row of the batch run (the rows a rewind runs again are not re-emitted)
    at = np.searchsorted(ref[:, ROW_T], fed[:, ROW_T])
    assert np.array_equal(ref[at, ROW_T], fed[:, ROW_T])
    ref = ref[at]
    cols = [c for c in range(fed.shape[1]) if c != ROW_UPDATE]  # the update flag moves to the arrival's row
    settled = ~pending
    assert settled.sum() > 0.3 * len(fed)
    np.testing.assert_array_equal(fed[settled][:, cols], ref[settled][:, cols])
    # the rows emitted while a fix was pending are predictions: they are not the batch rows (the test
    # compares rows the fixes changed)
    assert np.any(fed[pending][:, cols] != ref[pending][:, cols])
    counts = _counts(p, kind)
    assert counts["too_late"] == 1
    assert counts["late_rewound"] == len(fixes) - 1
    # every update the batch run applied was announced once on a live row
    assert fed[:, ROW_UPDATE].sum() == _updates(pb, kind) == _updates(p, kind)


def _updates(p, kind):
    counts = _counts(p, kind)
    return counts["position_updates"] if kind == "ins15" else counts["used_update"]


def test_a_late_fix_after_samples_run_without_the_history_is_too_late():
    """Rows run without the history cannot be run again: a fix before them is not applied."""
    samples = make_imu(12.0)
    fixes = make_fixes(12.0, speed_mps=SPEED_MPS)
    p = Pipeline(config(IMUS["ahrs9"](), history_s=HISTORY_S), [])
    rows = imu_rows_from_samples(samples)
    for fix in fixes[:8]:
        p.push_fix(fix)
    n = int(8.5 * RATE_HZ)
    for i in range(n):
        p.push_imu_rows("a", rows[i:i + 1], keep_history=True)
    p.push_imu_rows("a", rows[n:n + 10])  # a block without the history
    p.push_fix(fixes[8])  # measured at 8.0 s, before those rows
    assert _counts(p, "ahrs9")["too_late"] == 1


def test_the_history_keeps_a_snapshot_before_its_window_and_its_rows_in_one_block():
    h = RewindHistory(every=4)
    rows = np.zeros((30, IM_SIZE))
    rows[:, 0] = np.arange(30) * 0.1
    rows[5, 0] = np.nan
    for i in range(30):
        first = h.end
        h.append(rows[i:i + 1])
        for k in h.snapshots_due(first):
            h.add_snapshot(k, ("state before", k))
        h.evict(np.nanmax(rows[:i + 1, 0]) - 1.05)
    # window: the rows not older than 2.9 - 1.05 s, from row 19 on; the snapshot before it: row 16
    assert (h.live, h.end, h.start) == (19, 30, 16)
    assert h.t_evicted == pytest.approx(1.8)
    assert h.first_at_or_after(2.05) == 21
    assert h.first_at_or_after(9.0) is None
    assert h.snapshot_at_or_before(21) == (20, ("state before", 20))
    assert h.snapshot_at_or_before(19) == (16, ("state before", 16))
    np.testing.assert_array_equal(h.rows_between(16, 30), rows[16:30])
    blocks = [(a, b, None if s is None else s[0]) for a, b, s in h.blocks(16, 21)]
    assert blocks == [(16, 20, None), (20, 21, 20), (21, 24, None), (24, 28, 24), (28, 30, 28)]
    assert SNAPSHOT_EVERY_ROWS > 1
