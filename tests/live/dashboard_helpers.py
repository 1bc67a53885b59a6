"""Shared by the dashboard tests: the short two-IMU scenario, a paced-run provider over a real pipeline,
the address a ``hybridnav ... --dashboard`` process prints, and a wait on the page that lets it
finish building what the wait reads."""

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


_ARROW_FUNCTION = re.compile(r"^\s*(\([^()]*\)|[A-Za-z_$][\w$]*)\s*=>")


def wait_js(page, predicate, arg=None, timeout=None):
    """``page.wait_for_function(predicate, arg=arg, timeout=timeout)``, except that a ``TypeError``
    while the page is still building what ``predicate`` reads (a plot whose trace is not drawn yet, no
    status received yet) counts as "not yet" instead of failing the wait at once; any other error in
    the predicate (a typo: ``ReferenceError``, ``SyntaxError``) still fails it.  ``predicate`` is a
    JavaScript expression or an arrow function of ``arg``."""
    call = "(%s)(arg)" % predicate if _ARROW_FUNCTION.match(predicate) else "(%s)" % predicate
    guarded = ("(arg) => { try { return %s; } catch (e) { if (e instanceof TypeError) return false; throw e; } }"
               % call)
    return page.wait_for_function(guarded, arg=arg, timeout=timeout)
