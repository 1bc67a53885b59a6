"""Run a scenario end to end (layer 5): its sources, the one pipeline, the run folder (sinks), the evaluation.

:mod:`~hybridnav.runner.sources` reads every input a scenario names (IMU rows, GNSS fixes),
:mod:`~hybridnav.runner.sinks` writes the solutions into the run folder, :mod:`~hybridnav.runner.run`
ties them to :class:`hybridnav.fusion.pipeline.Pipeline` (what ``hybridnav run`` and ``hybridnav
sim`` do) and :mod:`~hybridnav.runner.overrides` reads a scenario with ``--set`` overrides.
"""

import importlib

#: public name -> the submodule that defines it; imported on first use, so that reading a
#: scenario (``load_scenario_for_run``) does not load the compiled kernels (docs/performance.md)
_HOMES = {
    "apply_overrides": "overrides", "load_scenario_for_run": "overrides",
    "RUN_INFO_FORMAT": "run", "RunResult": "run", "dead_reckoning_windows": "run", "drift_table": "run",
    "drift_table_legend": "run", "outage_schedule": "run", "run_scenario": "run", "run_summary_table": "run",
    "simulate_scenario": "run", "simulated_inputs": "run",
    "RunError": "sources",
}

__all__ = sorted(_HOMES)


def __getattr__(name):
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError("module 'hybridnav.runner' has no attribute %r" % (name,))
    value = getattr(importlib.import_module("hybridnav.runner." + home), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_HOMES))
