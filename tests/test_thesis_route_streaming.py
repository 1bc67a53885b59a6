"""The thesis route fed record by record in arrival order, against the whole-log run, both filters.

The seed's receiver stamps its fixes 0.5 s after the measurement (``gnss.latency_s``) and the
scenario's ``gnss_delay_s = 0.5`` lines them up.  Live, a fix arrives when the IMU has reached
its stamp, 0.5 s after its measurement time: the pipeline applies it there by rewinding.  Here
every IMU sample and fix of ``scenarios/thesis-route-ins15.toml`` (the MTi: faithful, corrected,
ins15) is pushed in arrival order and compared with the run that knew every fix from the start:
after each fix has arrived the rows are that run's to the bit, and the first row after each
arrival carries the update flag (the issue's symptom was 0 such rows, against 122).
"""

import numpy as np
import pytest

from conftest import REPO_ROOT
from hybridnav.core.stream import IM_T, ROW_LAT, ROW_LON, ROW_T, ROW_UPDATE
from hybridnav.fusion.pipeline import Pipeline
from hybridnav.runner import load_scenario_for_run, simulated_inputs
from hybridnav.runner.sinks import RecordSink
from hybridnav.runner.sources import imu_source, read_gnss
from hybridnav.scenario import pipeline_config

SCENARIO = REPO_ROOT / "scenarios" / "thesis-route-ins15.toml"
SOLUTIONS = ("mti-faithful", "mti-corrected", "mti-ins15")


@pytest.fixture(scope="module")
def runs():
    scenario = load_scenario_for_run(SCENARIO, overrides=['imu[1].filter.models=["corrected"]'])[0]
    sim = simulated_inputs(scenario)
    gnss = read_gnss(scenario, sim)
    sources = [imu_source(scenario, k, imu, gnss.fixes, sim) for k, imu in enumerate(scenario.imus)]
    t0 = min(s.t_first_s for s in sources)
    facts = {s.name: {"rate_hz": s.rate_hz, "euler_convention": s.euler_convention} for s in sources}
    cfg = pipeline_config(scenario, t0, facts)
    rows = {s.name: np.concatenate(list(s.blocks())) for s in sources}
    whole = RecordSink()
    p = Pipeline(cfg, [whole])
    p.add_fixes(gnss.fixes)
    for name, r in rows.items():
        p.push_imu_rows(name, r)
    p.finish()
    # arrival order: a fix right after the last IMU sample at or before its stamp
    events = [(r[i, IM_T], 0, name, i) for name, r in rows.items() for i in range(len(r))]
    events += [(f.t_s, 1, None, f) for f in gnss.fixes if f.t_s is not None]
    events.sort(key=lambda e: (e[0], e[1]))
    fed = RecordSink()
    q = Pipeline(cfg, [fed])
    for _t, kind, name, x in events:
        if kind == 0:
            q.push_imu_rows(name, rows[name][x:x + 1], keep_history=True)
        else:
            q.push_fix(x)
    q.finish()
    delay = scenario.gnss.gnss_delay_s
    stamps = np.array([f.t_s for f in gnss.fixes if f.t_s is not None])
    return whole, fed, p.stats(), q.stats(), delay, stamps, float(rows["mti"][-1, IM_T])


@pytest.mark.parametrize("name", SOLUTIONS)
def test_after_each_fix_has_arrived_the_rows_are_the_whole_log_runs(runs, name):
    whole, fed, _ps, _qs, delay, stamps, _t_last = runs
    b, s = whole.rows(name), fed.rows(name)
    # the first row comes when the initialising fix has arrived (0.5 s after its measurement)
    i0 = int(np.searchsorted(b[:, ROW_T], s[0, ROW_T]))
    assert 0 < i0 <= 26 and np.array_equal(b[i0:, ROW_T], s[:, ROW_T])
    b = b[i0:]
    t = s[:, ROW_T]
    pending = np.zeros(len(t), dtype=bool)
    for stamp in stamps:
        pending |= (t >= stamp - delay) & (t <= stamp)  # a sample at the stamp comes before the fix
    assert (~pending).sum() > 0.3 * len(t)
    cols = [c for c in range(s.shape[1]) if c != ROW_UPDATE]
    np.testing.assert_array_equal(s[~pending][:, cols], b[~pending][:, cols])
    # the rows before a fix arrives are predictions: they differ by the correction it brings
    dn = (s[:, ROW_LAT] - b[:, ROW_LAT]) * 111_195.0
    de = (s[:, ROW_LON] - b[:, ROW_LON]) * 111_195.0 * np.cos(np.radians(b[:, ROW_LAT]))
    dh = np.hypot(dn, de)[pending]
    # (docs/results.md quotes these: median 0.75 m for the seed's filters, 0.06 m for ins15; the
    # largest is the dead-reckoning error when updates come back)
    assert 0.0 < np.median(dh) < (1.5 if name != "mti-ins15" else 0.2)


@pytest.mark.parametrize("name", SOLUTIONS)
def test_the_first_row_after_each_arrival_says_an_update_was_applied(runs, name):
    whole, fed, ps, qs, delay, stamps, t_last = runs
    s = fed.rows(name)
    t = s[:, ROW_T]
    flagged = set(np.flatnonzero(s[:, ROW_UPDATE] == 1))
    b = whole.rows(name)
    n_whole = int((b[:, ROW_UPDATE] == 1).sum())
    # every fix that updates (not in the dead-reckoning window) is announced by the first row
    # at or after its arrival, the last one excepted when no sample follows its arrival
    announced = {int(np.searchsorted(t, stamp, side="right")) for stamp in stamps if stamp < t_last}
    assert flagged <= announced
    assert n_whole - 1 <= len(flagged) <= n_whole
    if name != "mti-ins15":
        sol_p = ps["pipeline"]["mti"]["solutions"][name]
        sol_q = qs["pipeline"]["mti"]["solutions"][name]
        assert sol_q["used_update"] == sol_p["used_update"] == 122
        assert sol_q["late_rewound"] == len(stamps)
    else:
        assert qs["ins15"]["mti"]["position_updates"] == ps["ins15"]["mti"]["position_updates"]
