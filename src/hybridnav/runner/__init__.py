"""Run a scenario end to end (layer 5): its sources, the one pipeline, the run folder (sinks), the evaluation.

:mod:`~hybridnav.runner.sources` reads every input a scenario names (IMU rows, GNSS fixes),
:mod:`~hybridnav.runner.sinks` writes the solutions into the run folder, :mod:`~hybridnav.runner.run`
ties them to :class:`hybridnav.fusion.pipeline.Pipeline` (what ``hybridnav run`` and ``hybridnav
sim`` do) and :mod:`~hybridnav.runner.overrides` reads a scenario with ``--set`` overrides.
"""

from hybridnav.runner.overrides import apply_overrides, load_scenario_for_run
from hybridnav.runner.run import (
    RUN_INFO_FORMAT,
    RunResult,
    dead_reckoning_windows,
    drift_table,
    outage_schedule,
    run_scenario,
    simulate_scenario,
)
from hybridnav.runner.sources import RunError

__all__ = ["RUN_INFO_FORMAT", "RunError", "RunResult", "apply_overrides", "dead_reckoning_windows", "drift_table",
           "load_scenario_for_run", "outage_schedule", "run_scenario", "simulate_scenario"]
