"""``--set KEY=VALUE`` (and ``--set ~KEY``) overrides of a scenario document, and reading a scenario for a run."""

import tomllib
from pathlib import Path

from hybridnav.scenario import ScenarioError, read_scenario_file, scenario_from_dict


def _parse_value(text):
    """A ``--set`` value as TOML (``off`` and other bare words are strings)."""
    try:
        return tomllib.loads("v = " + text)["v"]
    except tomllib.TOMLDecodeError:
        return text


def _parse_key(key):
    """``imu[1].filter.levelling`` -> [("imu", 1), ("filter", None), ("levelling", None)]."""
    parts = []
    for raw in key.split("."):
        name, index = raw, None
        if raw.endswith("]") and "[" in raw:
            name, _, idx = raw[:-1].partition("[")
            try:
                index = int(idx)
            except ValueError:
                return None
        if not name:
            return None
        parts.append((name, index))
    return parts


def apply_overrides(document, overrides, path="<scenario>"):
    """Set ``key.path=value`` items in a parsed scenario document (in place; returns it).

    A list of tables (``imu``, ``outage``, ``event``) without an index sets every element
    (``imu.filter.levelling=off`` turns levelling off for every IMU); ``imu[1].filter.x=...``
    sets one.  Missing intermediate tables are created, so a key the schema does not know is
    refused by the validation as an unknown key.  Values are read as TOML (``10``, ``true``,
    ``"wmm"``, ``[1, 2]``); anything that is not a TOML value is a string (``off``).  An item
    ``~key.path`` removes that key or table (the schema's default then holds: ``~imu.odometer``
    runs without the file's odometer); removing what the document does not hold is refused.

    Raises
    ------
    ScenarioError
        A malformed item, an index beyond a list, or a removal of a key that is not there.
    """
    for item in overrides:
        if item.strip().startswith("~"):
            _remove(document, item.strip()[1:].strip(), item, path)
            continue
        key, sep, value_text = item.partition("=")
        key = key.strip()
        parts = _parse_key(key) if sep else None
        if not parts:
            raise ScenarioError(path, [("--set %s" % item, "expected KEY=VALUE with a dotted key, e.g. "
                                        "imu.filter.levelling=off or imu[0].filter.levelling_s=5")])
        value = _parse_value(value_text.strip())
        targets = [document]
        for depth, (name, index) in enumerate(parts):
            last = depth == len(parts) - 1
            nxt = []
            for target in targets:
                if not isinstance(target, dict):
                    raise ScenarioError(path, [(key, "--set: %r is not a table" % name)])
                if last and index is None:
                    target[name] = value
                    continue
                child = target.setdefault(name, [] if index is not None else {})
                if isinstance(child, list):
                    if index is None:
                        nxt += child
                    elif index >= len(child):
                        raise ScenarioError(path, [(key, "--set: %s has %d entries, no index %d"
                                                    % (name, len(child), index))])
                    elif last:
                        child[index] = value
                    else:
                        nxt.append(child[index])
                else:
                    if index is not None:
                        raise ScenarioError(path, [(key, "--set: %s is not a list of tables" % name)])
                    nxt.append(child)
            targets = nxt
    return document


def _remove(document, key, item, path):
    """The ``~key`` item of :func:`apply_overrides`: delete the key from every table the path reaches."""
    parts = _parse_key(key) if "=" not in key else None
    if not parts:
        raise ScenarioError(path, [("--set %s" % item, "expected ~KEY with a dotted key, e.g. ~imu.odometer or "
                                    "~imu[0].filter.ins15.odometer_scale_sigma")])
    targets = [document]
    for depth, (name, index) in enumerate(parts):
        last = depth == len(parts) - 1
        nxt = []
        for target in targets:
            if not isinstance(target, dict) or name not in target:
                raise ScenarioError(path, [(key, "--set ~%s: the scenario has no %r to remove" % (key, name))])
            child = target[name]
            if index is not None:
                if not isinstance(child, list):
                    raise ScenarioError(path, [(key, "--set ~%s: %s is not a list of tables" % (key, name))])
                if index >= len(child):
                    raise ScenarioError(path, [(key, "--set ~%s: %s has %d entries, no index %d"
                                                % (key, name, len(child), index))])
                if last:
                    del child[index]
                else:
                    nxt.append(child[index])
            elif last:
                del target[name]
            else:
                nxt += child if isinstance(child, list) else [child]
        targets = nxt


def load_scenario_for_run(path, data_dir=None, overrides=()):
    """Read a scenario file, apply ``--set`` overrides, validate; see :func:`hybridnav.scenario.load_scenario`.

    Returns
    -------
    (Scenario, str)
        The scenario and the TOML text to keep in the run folder: the file as given, or with
        overrides the effective document written back as TOML (comments are not kept; a header
        names the source file and the overrides).
    """
    import tomli_w  # only needed here

    path = Path(path)
    text, document = read_scenario_file(path)
    overrides = list(overrides)
    if overrides:
        apply_overrides(document, overrides, path)
    scenario = scenario_from_dict(document, path, data_dir)
    if overrides:
        header = "# Effective scenario: %s with --set %s\n" % (path.name, " --set ".join(overrides))
        text = header + tomli_w.dumps(document)
    return scenario, text
