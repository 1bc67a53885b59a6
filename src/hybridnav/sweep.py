"""Monte Carlo and parameter sweeps on Dask (``hybridnav sweep``).

A sweep is a grid of scenario settings times N seeds; each (setting combination, seed) is one
run of :func:`hybridnav.runner.run_scenario`, one Dask task, on a
:class:`distributed.LocalCluster` of worker processes or on an existing cluster (its scheduler's
address).  A task carries only the scenario (its path and the SHA-256 of its text), the
overrides and the seed: workers read the scenario and its data files themselves, so they must
see them at the same paths (one machine, or a shared file system).

Grid syntax (:func:`parse_grid_item`): ``KEY=V1,V2,...`` with the keys of ``hybridnav run
--set``; values split at top-level commas (a list in brackets or a quoted string stays one
value); ``A:B:STEP`` (three numbers) is the range A, A+STEP, ... up to B inclusive.

The sweep folder (``--out``; docs/formats.md, "Sweep folder"):

``sweep.json``
    What the sweep is: the scenario (path, SHA-256), the grid, the seeds.  The same command on
    the same folder resumes; a different scenario, grid or seeds there is refused.
``runs/<key>.json``
    One per finished run, written atomically as it finishes; ``key`` is derived from the
    scenario's SHA-256, the overrides and the seed, so a resumed sweep skips what is there.  A
    failed run holds its error (and is not retried unless asked).
``results.csv``
    One row per run in grid order: the settings, the seed, ``status``, ``error``, then per
    solution, dead-reckoning window and checkpoint the horizontal error [m] and per solution the
    whole-run horizontal RMS, max and NEES.  No wall-clock field: two sweeps of the same inputs
    give identical files.
``summary.json``
    Per setting combination and solution, per checkpoint: the drift over every run and window
    (``n``, ``median_along_m``, ``median_cross_m`` (signed: the bias), ``cep50_m``, ``cep95_m``,
    ``max_m``), and the mean horizontal NEES.
``timings.json``
    Wall-clock figures, apart: total, runs per second, each run's seconds.
``drift_cdf.png``, ``drift_vs_<key>.png``
    The CDF of the horizontal drift at each checkpoint per combination and solution; with one
    numeric swept key, CEP50 / CEP95 against it.
"""

import csv
import hashlib
import io
import json
import math
import re
import tempfile
import time
import traceback
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from hybridnav.io.csv_formats import write_atomic_text
from hybridnav.io.json_formats import write_json
from hybridnav.io.run_folder import FolderLock
from hybridnav.runner.prefetch import usable_cpus

SWEEP_FORMAT = "hybridnav-sweep"
SWEEP_VERSION = 1
#: Bumped when a run's figures change meaning: part of every run key.
FIGURES_VERSION = 1
SWEEP_FILE = "sweep.json"
RUNS_DIR = "runs"
RESULTS_FILE = "results.csv"
SUMMARY_FILE = "summary.json"
TIMINGS_FILE = "timings.json"


class SweepError(ValueError):
    """A sweep that cannot start or resume: the message names the item, key or folder."""


# --- the grid ----------------------------------------------------------------------------------

def _split_top_level(text):
    """Split at commas outside brackets, braces and quotes."""
    parts, depth, quote, current = [], 0, None, []
    for ch in text:
        if quote:
            current.append(ch)
            if ch == quote:
                quote = None
            continue
        if ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(current).strip())
            current = []
            continue
        current.append(ch)
    parts.append("".join(current).strip())
    return parts


_RANGE = re.compile(r"^\s*([-+]?[0-9.eE+-]+)\s*:\s*([-+]?[0-9.eE+-]+)\s*:\s*([-+]?[0-9.eE+-]+)\s*$")


def _range_values(text, item):
    """``A:B:STEP`` -> the values as TOML texts, or None when ``text`` is not a range."""
    m = _RANGE.match(text)
    if not m:
        return None
    try:
        a, b, step = (Decimal(g) for g in m.groups())
    except InvalidOperation:
        return None
    if not step > 0 or b < a:
        raise SweepError("--set %s: a range A:B:STEP needs STEP > 0 and B >= A, got %s" % (item, text.strip()))
    count = int((b - a) / step) + 1
    if count > 100000:
        raise SweepError("--set %s: the range %s has %d values (at most 100000)" % (item, text.strip(), count))
    integral = all(g == g.to_integral_value() and "." not in s and "e" not in s.lower()
                   for g, s in zip((a, b, step), m.groups()))
    values = [a + k * step for k in range(count)]
    return [str(int(v)) if integral else repr(float(v)) for v in values]


def parse_grid_item(item):
    """``KEY=V1,V2,...`` -> ``(key, [value text, ...])`` (values as ``--set`` reads them).

    Raises
    ------
    SweepError
        No ``=``, an empty key or value, or a bad range.
    """
    key, sep, values = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SweepError("--set %s: expected KEY=V1,V2,... (e.g. imu.filter.pcov=0.1,1,10 or "
                         "outage_schedule.first_start_after_first_epoch_s=40:470:1)" % item)
    out = []
    for part in _split_top_level(values):
        if not part:
            raise SweepError("--set %s: an empty value (two commas, or a comma at the end)" % item)
        expanded = _range_values(part, item)
        out.extend(expanded if expanded is not None else [part])
    return key, out


def expand_grid(items):
    """Every combination of the grid items, in order (the last item varies fastest): a list of
    tuples of ``KEY=VALUE`` override strings.  Repeating a key is refused."""
    axes = [parse_grid_item(item) for item in items]
    keys = [k for k, _ in axes]
    for k in keys:
        if keys.count(k) > 1:
            raise SweepError("--set %s: the key is given twice; give its values in one item (%s=V1,V2)" % (k, k))
    combos = [()]
    for key, values in axes:
        combos = [c + ("%s=%s" % (key, v),) for c in combos for v in values]
    return combos


def run_key(scenario_sha256, overrides, seed):
    """The key a run's figures are stored under: from everything that determines them."""
    doc = json.dumps({"scenario_sha256": scenario_sha256, "overrides": list(overrides), "seed": int(seed),
                      "figures": FIGURES_VERSION}, sort_keys=True)
    return hashlib.sha256(doc.encode("utf-8")).hexdigest()[:24]


# --- one run (in a worker) ---------------------------------------------------------------------

def run_figures(result):
    """The figures of one :class:`hybridnav.runner.RunResult`: per solution the horizontal error at
    every window's checkpoints (``"<window index>/<t into it>"`` -> ``[along, cross, horizontal]``),
    the whole-run horizontal RMS / max and the mean horizontal NEES; the windows' kinds."""
    figures = {"windows": [kind for _a, _b, kind in result.windows], "solutions": {}}
    metrics = result.metrics or {"checkpoints": [], "summary": {}}
    for name, summ in metrics["summary"].items():
        figures["solutions"][name] = {"checkpoints": {}, "horizontal_rms_m": summ.get("horizontal_rms_m"),
                                      "horizontal_max_m": summ.get("horizontal_max_m"),
                                      "nees_horizontal_mean": summ.get("nees_horizontal_mean")}
    for cp in metrics["checkpoints"]:
        sol = figures["solutions"].setdefault(cp["imu"], {"checkpoints": {}})
        sol["checkpoints"]["%d/%g" % (cp["outage_index"], cp["t_into_outage_s"])] = [
            cp["along_track_m"], cp["cross_track_m"], cp["horizontal_m"]]
    return figures


def run_one(scenario_path, scenario_sha256, data_dir, overrides, seed):
    """One run of the sweep (a Dask task): read the scenario (refused when its text is no longer
    the one the sweep started with), apply the overrides and the seed, run it into a temporary
    folder, return ``{"status": "ok", "figures": ..., "elapsed_s": ...}`` or ``{"status": "failed",
    "error": "..."}`` (an exception in the run is the run's result, not the sweep's)."""
    from hybridnav.runner import load_scenario_for_run, run_scenario

    started = time.perf_counter()
    try:
        text = Path(scenario_path).read_bytes()
        if hashlib.sha256(text).hexdigest() != scenario_sha256:
            raise SweepError("%s changed since the sweep started (another SHA-256): the runs would mix two "
                             "scenarios" % scenario_path)
        scenario, toml_text = load_scenario_for_run(scenario_path, data_dir=data_dir,
                                                    overrides=list(overrides) + ["run.seed=%d" % seed])
        with tempfile.TemporaryDirectory(prefix="hybridnav-sweep-") as tmp:
            # the workers already fill the cores: no second thread per run (runner.prefetch)
            result = run_scenario(scenario, Path(tmp) / "run", scenario_text=toml_text, source_thread=False)
            figures = run_figures(result)
        return {"status": "ok", "figures": figures, "elapsed_s": time.perf_counter() - started}
    except Exception as exc:  # noqa: BLE001  (the run's failure is its result)
        last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
        where = " (%s:%d)" % (Path(last[0].filename).name, last[0].lineno) if last else ""
        return {"status": "failed", "error": "%s: %s%s" % (type(exc).__name__, exc, where),
                "elapsed_s": time.perf_counter() - started}


# --- the sweep ---------------------------------------------------------------------------------

class Sweep:
    """A sweep's plan and folder: :meth:`open` (checks or writes ``sweep.json``), :meth:`pending`,
    :meth:`record` (one run's result), :meth:`write_results`.

    Parameters
    ----------
    scenario_path : str or Path
    grid : sequence of str
        The ``--set`` items (``KEY=V1,V2,...``).
    runs : int
        Seeds per combination: ``run.seed``, ``run.seed + 1``, ... of the scenario.
    out_dir : str or Path
    data_dir : str or Path, optional
        ``--data-dir``, as for ``hybridnav run``.
    """

    def __init__(self, scenario_path, grid, runs, out_dir, data_dir=None):
        from hybridnav.runner import load_scenario_for_run

        if int(runs) < 1:
            raise SweepError("--runs %r: expected a whole number >= 1" % (runs,))
        self.scenario_path = Path(scenario_path).resolve()
        self.out_dir = Path(out_dir)
        self.data_dir = None if data_dir is None else str(Path(data_dir).resolve())
        self.grid = list(grid)
        self.combos = expand_grid(self.grid)
        try:
            self.scenario_sha256 = hashlib.sha256(self.scenario_path.read_bytes()).hexdigest()
        except OSError as exc:
            raise SweepError("%s: cannot read the scenario: %s" % (scenario_path, exc.strerror or exc)) from None
        base, _text = load_scenario_for_run(self.scenario_path, data_dir=self.data_dir)
        for combo in self.combos:  # a bad key or value fails here, not in 1000 tasks
            load_scenario_for_run(self.scenario_path, data_dir=self.data_dir, overrides=combo)
        self.seeds = [base.run.seed + k for k in range(int(runs))]
        self.tasks = [(combo, seed, run_key(self.scenario_sha256, combo, seed))
                      for combo in self.combos for seed in self.seeds]
        self._lock = None

    @property
    def plan(self):
        return {"format": SWEEP_FORMAT, "version": SWEEP_VERSION, "scenario": str(self.scenario_path),
                "scenario_sha256": self.scenario_sha256, "data_dir": self.data_dir, "grid": self.grid,
                "seeds": self.seeds, "runs": len(self.tasks)}

    def open(self):
        """Lock the folder; write ``sweep.json`` or check it is this sweep's (resume)."""
        if self.out_dir.exists() and not self.out_dir.is_dir():
            raise SweepError("%s exists and is not a folder: choose another output folder (--out DIR)" % self.out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._lock = FolderLock(self.out_dir).acquire()
        try:
            path = self.out_dir / SWEEP_FILE
            if path.is_file():
                try:
                    old = json.loads(path.read_text(encoding="utf-8"))
                except ValueError:
                    raise SweepError("%s: not a sweep.json (not JSON): give --out a new folder" % path) from None
                if not isinstance(old, dict) or old.get("format") != SWEEP_FORMAT:
                    raise SweepError("%s: not a hybridnav sweep folder: give --out a new folder" % self.out_dir)
                differ = [k for k in ("scenario", "scenario_sha256", "data_dir", "grid", "seeds")
                          if old.get(k) != self.plan[k]]
                if differ:
                    raise SweepError("%s holds another sweep (its %s differ%s from this one's): give --out a new "
                                     "folder, or repeat that sweep's command to resume it"
                                     % (self.out_dir, ", ".join(differ), "s" if len(differ) == 1 else ""))
            elif any(self.out_dir.iterdir()):
                raise SweepError("%s: the folder exists, is not empty and holds no sweep: give --out a new folder"
                                 % self.out_dir)
            else:
                write_json(path, self.plan)
            (self.out_dir / RUNS_DIR).mkdir(exist_ok=True)
        except BaseException:
            self.close()
            raise
        return self

    def close(self):
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()
        return False

    def _run_path(self, key):
        return self.out_dir / RUNS_DIR / (key + ".json")

    def stored(self, key):
        """A finished run's record, or None."""
        try:
            return json.loads(self._run_path(key).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None

    def pending(self, retry_failed=False):
        """The tasks ``(overrides, seed, key)`` without a stored result (or with a failed one, when retrying)."""
        out = []
        for combo, seed, key in self.tasks:
            rec = self.stored(key)
            if rec is None or (retry_failed and rec.get("status") != "ok"):
                out.append((combo, seed, key))
        return out

    def record(self, combo, seed, key, outcome):
        """Store one run's outcome (atomically: a killed sweep never leaves half a record)."""
        write_json(self._run_path(key), dict(outcome, overrides=list(combo), seed=seed, key=key))

    # -- aggregation --------------------------------------------------------------------------

    def records(self):
        """Every task's stored record (None when not run), in grid order."""
        return [(combo, seed, key, self.stored(key)) for combo, seed, key in self.tasks]

    def write_results(self, timings=None):
        """``results.csv``, ``summary.json``, the plots and ``timings.json`` from the stored runs.

        Returns
        -------
        dict
            The summary document.
        """
        records = self.records()
        columns = _figure_columns(rec for *_x, rec in records)
        keys = [k for k, _v in (parse_grid_item(item) for item in self.grid)]
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(keys + ["seed", "status", "error"] + [c for c, _ in columns])
        for combo, seed, _key, rec in records:
            values = [o.partition("=")[2] for o in combo]
            if rec is None:
                writer.writerow(values + [seed, "not run", ""] + [""] * len(columns))
                continue
            row = values + [seed, rec["status"], rec.get("error", "")]
            ok = rec["status"] == "ok"
            row += [_cell(_lookup(rec, path)) if ok else "" for _c, path in columns]
            writer.writerow(row)
        write_atomic_text(self.out_dir / RESULTS_FILE, buf.getvalue())
        summary = self._summary(records, keys)
        write_json(self.out_dir / SUMMARY_FILE, summary)
        if timings is not None:
            write_json(self.out_dir / TIMINGS_FILE, timings)
        self._plots(summary, records, keys)
        return summary

    def _summary(self, records, keys):
        by_combo = {}
        for combo, _seed, _key, rec in records:
            entry = by_combo.setdefault(combo, {"settings": dict(o.split("=", 1) for o in combo), "runs": 0,
                                                "failed": 0, "not_run": 0, "errors": [], "solutions": {}})
            if rec is None:
                entry["not_run"] += 1
                continue
            if rec["status"] != "ok":
                entry["failed"] += 1
                if rec.get("error") and rec["error"] not in entry["errors"]:
                    entry["errors"].append(rec["error"])
                continue
            entry["runs"] += 1
            for name, sol in rec["figures"]["solutions"].items():
                acc = entry["solutions"].setdefault(name, {"checkpoints": {}, "nees": []})
                for label, (along, cross, horiz) in sol["checkpoints"].items():
                    t_into = label.split("/", 1)[1]
                    acc["checkpoints"].setdefault(t_into, []).append((along, cross, horiz))
                if sol.get("nees_horizontal_mean") is not None:
                    acc["nees"].append(sol["nees_horizontal_mean"])
        def statistics(accumulated):
            sols = {}
            for name, acc in accumulated.items():
                cps = {}
                for t_into, values in sorted(acc["checkpoints"].items(), key=lambda kv: float(kv[0])):
                    a = np.array(values, dtype=float)
                    cps[t_into] = drift_statistics(a[:, 0], a[:, 1], a[:, 2])
                sols[name] = {"checkpoints": cps,
                              "nees_horizontal_mean": float(np.mean(acc["nees"])) if acc["nees"] else None}
            return sols

        pooled = {}
        for entry in by_combo.values():
            for name, acc in entry["solutions"].items():
                into = pooled.setdefault(name, {"checkpoints": {}, "nees": []})
                for t_into, values in acc["checkpoints"].items():
                    into["checkpoints"].setdefault(t_into, []).extend(values)
                into["nees"].extend(acc["nees"])
        combos = [dict(entry, solutions=statistics(entry["solutions"])) for entry in by_combo.values()]
        everything = {"runs": sum(c["runs"] for c in combos), "failed": sum(c["failed"] for c in combos),
                      "solutions": statistics(pooled)}
        return {"format": "hybridnav-sweep-summary", "version": 1, "scenario": str(self.scenario_path),
                "keys": keys, "seeds": self.seeds, "combinations": combos, "all": everything}

    def _plots(self, summary, records, keys):
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError:
            return
        curves = {}
        for combo, _seed, _key, rec in records:
            if rec is None or rec["status"] != "ok":
                continue
            for name, sol in rec["figures"]["solutions"].items():
                for label, (_a, _c, horiz) in sol["checkpoints"].items():
                    t_into = label.split("/", 1)[1]
                    shown = combo if len(self.combos) <= 6 else ()  # many combinations: one curve, all pooled
                    curves.setdefault(t_into, {}).setdefault((shown, name), []).append(horiz)
        if curves:
            checkpoints = sorted(curves, key=float)
            fig, axes = plt.subplots(1, len(checkpoints), figsize=(4.2 * len(checkpoints), 3.6), squeeze=False)
            for ax, t_into in zip(axes[0], checkpoints):
                lines = curves[t_into]
                for (combo, name), values in list(lines.items())[:24]:
                    v = np.sort(np.asarray(values, dtype=float))
                    label = name + (" " + ", ".join(combo) if combo else "")
                    ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", label=label)
                every = np.concatenate([np.asarray(v, dtype=float) for v in lines.values()])
                if every.size and np.max(every) > 10 * max(np.percentile(every, 95), 1e-3):
                    ax.set_xscale("log")  # a few runs far out (a filter that diverged): every run shown
                ax.set_xlabel("horizontal drift at +%s s [m]" % t_into)
                ax.set_ylabel("fraction of windows")
                ax.grid(alpha=0.3)
            axes[0][0].legend(fontsize=6)
            n_ok = sum(1 for *_x, r in records if r and r["status"] == "ok")
            fig.suptitle("drift CDF (%d runs%s)" % (n_ok, "" if len(self.combos) <= 6 else
                                                       ", %d setting combinations pooled" % len(self.combos)))
            fig.tight_layout()
            fig.savefig(self.out_dir / "drift_cdf.png", dpi=110)
            plt.close(fig)
        numeric = [k for k in keys if all(_is_number(c["settings"].get(k)) for c in summary["combinations"])]
        if len(keys) == 1 and numeric and len(summary["combinations"]) > 1:
            key = keys[0]
            fig, ax = plt.subplots(figsize=(7, 3.8))
            names = sorted({n for c in summary["combinations"] for n in c["solutions"]})
            for name in names:
                for t_into in sorted({t for c in summary["combinations"] for t in c["solutions"].get(name, {})
                                      .get("checkpoints", {})}, key=float):
                    xs, p50, p95 = [], [], []
                    for c in summary["combinations"]:
                        st = c["solutions"].get(name, {}).get("checkpoints", {}).get(t_into)
                        if st:
                            xs.append(float(c["settings"][key]))
                            p50.append(st["cep50_m"])
                            p95.append(st["cep95_m"])
                    ax.plot(xs, p50, "-", label="%s +%s s CEP50" % (name, t_into))
                    ax.plot(xs, p95, "--", label="%s +%s s CEP95" % (name, t_into))
            ax.set_xlabel(key)
            ax.set_ylabel("horizontal drift [m]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6)
            fig.tight_layout()
            fig.savefig(self.out_dir / ("drift_vs_%s.png" % re.sub(r"[^A-Za-z0-9_.-]+", "_", key)), dpi=110)
            plt.close(fig)


def drift_statistics(along_m, cross_m, horizontal_m):
    """Drift over many windows: ``n``, ``median_along_m``, ``median_cross_m`` (signed: the bias),
    ``cep50_m`` and ``cep95_m`` (the radii holding 50 % and 95 % of the horizontal errors, by
    linear interpolation between order statistics), ``max_m``."""
    h = np.asarray(horizontal_m, dtype=float)
    return {"n": int(len(h)), "median_along_m": float(np.median(along_m)), "median_cross_m": float(np.median(cross_m)),
            "cep50_m": float(np.percentile(h, 50)), "cep95_m": float(np.percentile(h, 95)), "max_m": float(np.max(h))}


def _is_number(text):
    try:
        return text is not None and math.isfinite(float(text))
    except ValueError:
        return False


def _figure_columns(records):
    """``(column name, path into a record)`` of every figure any record has, in a stable order."""
    names, windows = {}, {}
    for rec in records:
        if not rec or rec.get("status") != "ok":
            continue
        for name, sol in rec["figures"]["solutions"].items():
            names.setdefault(name, set()).update(sol["checkpoints"])
            windows.setdefault(name, rec["figures"]["windows"])
    columns = []
    for name in names:
        for label in sorted(names[name], key=lambda s: (int(s.split("/")[0]), float(s.split("/")[1]))):
            k, t_into = label.split("/")
            columns.append(("%s/window%s/+%ss_horizontal_m" % (name, k, t_into), (name, "checkpoints", label, 2)))
        for fig in ("horizontal_rms_m", "horizontal_max_m", "nees_horizontal_mean"):
            columns.append(("%s/%s" % (name, fig), (name, fig)))
    return columns


def _lookup(rec, path):
    node = rec["figures"]["solutions"]
    for step in path:
        try:
            node = node[step]
        except (KeyError, IndexError, TypeError):
            return None
    return node


def _cell(value):
    return "" if value is None else repr(float(value))


def run_sweep(sweep, scheduler=None, workers=2, retry_failed=False, progress=None, on_cluster=None):
    """Run a sweep's pending tasks on Dask and write its results.

    Parameters
    ----------
    sweep : Sweep
        Opened (:meth:`Sweep.open`).
    scheduler : str, optional
        An existing cluster's scheduler address (``tcp://HOST:8786``); else a LocalCluster of
        ``workers`` single-threaded processes.
    retry_failed : bool
        Run again the tasks whose stored result is a failure.
    progress : callable, optional
        ``progress(done, failed, total)`` after each finished run (those already stored count as done).
    on_cluster : callable, optional
        ``on_cluster(client)`` once connected (to print the dashboard address).

    Returns
    -------
    dict
        ``{"summary", "ran", "failed", "skipped", "elapsed_s"}``.
    """
    from distributed import Client, LocalCluster, as_completed

    started = time.perf_counter()
    todo = sweep.pending(retry_failed)
    total = len(sweep.tasks)
    done = total - len(todo)
    failed = sum(1 for *_x, rec in sweep.records() if rec is not None and rec["status"] != "ok"
                 and not (retry_failed))
    ran = 0
    elapsed = {}
    cluster = None
    runs_wall_s = None
    if progress is not None:
        progress(done, failed, total)
    if todo:
        if scheduler is None:
            cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=40)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise SweepError("--scheduler %s: cannot connect: %s" % (scheduler, exc)) from None
        try:
            if on_cluster is not None:
                on_cluster(client)
            futures = {}
            t_submit = time.perf_counter()
            for combo, seed, key in todo:
                fut = client.submit(run_one, str(sweep.scenario_path), sweep.scenario_sha256, sweep.data_dir,
                                    list(combo), seed, key="hybridnav-run-%s" % key, pure=False)
                futures[fut] = (combo, seed, key)
            for fut in as_completed(futures):
                combo, seed, key = futures[fut]
                try:
                    outcome = fut.result()
                except Exception as exc:  # noqa: BLE001  (a worker that died: the run failed)
                    outcome = {"status": "failed", "error": "%s: %s (the worker)" % (type(exc).__name__, exc)}
                sweep.record(combo, seed, key, outcome)
                elapsed[key] = outcome.get("elapsed_s")
                ran += 1
                done += 1
                failed += outcome["status"] != "ok"
                if progress is not None:
                    progress(done, failed, total)
            runs_wall_s = time.perf_counter() - t_submit
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    wall = time.perf_counter() - started
    timings = {"elapsed_s": wall, "runs_this_session": ran, "runs_per_s": ran / wall if ran and wall > 0 else None,
               "runs_wall_s": runs_wall_s,
               "workers": None if scheduler else int(workers), "scheduler": scheduler,
               "run_elapsed_s": elapsed}
    summary = sweep.write_results(timings)
    return {"summary": summary, "ran": ran, "failed": failed, "skipped": total - len(todo), "elapsed_s": wall,
            "runs_wall_s": runs_wall_s}


def default_workers():
    """Worker processes of a LocalCluster by default: the CPUs this process may use."""
    return usable_cpus()


__all__ = ["Sweep", "SweepError", "expand_grid", "parse_grid_item", "run_key", "run_one",
           "run_sweep", "drift_statistics", "default_workers"]
