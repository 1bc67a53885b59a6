"""Shared by the dashboard tests: the short two-IMU scenario, a paced-run provider over a real pipeline,
and the address a ``hybridnav ... --dashboard`` process prints."""

import re
import threading
from pathlib import Path

from hybridnav.fusion.pipeline import Controls, Pipeline
from hybridnav.live.dashboard.provider import PacedRunProvider
from hybridnav.scenario import load_scenario, pipeline_config

SCENARIO = Path(__file__).resolve().parents[1] / "data" / "scenario_dashboard.toml"
T0_S = 1718445600.0  # the scenario's t0_utc


def provider_with_pipeline():
    """A :class:`PacedRunProvider` of the dashboard scenario whose pipeline has started (no samples yet)."""
    scenario = load_scenario(SCENARIO)
    controls = Controls()
    provider = PacedRunProvider(scenario, controls)
    pipe = Pipeline(pipeline_config(scenario, T0_S), [provider.feed, provider], controls=controls)
    provider.started(pipe)
    return provider, pipe


def dashboard_address(proc):
    """The ``http://...`` address ``proc`` (a ``hybridnav ... --dashboard`` process with its stderr a
    text pipe) prints, read from its stderr, and the stderr lines so far, which a thread goes on
    collecting; ``(None, lines)`` when the process ends without printing one."""
    lines = []
    url = None
    for line in proc.stderr:
        lines.append(line)
        found = re.search(r"dashboard: (http://\S+)", line)
        if found:
            url = found.group(1)
            break
    threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True).start()
    return url, lines
