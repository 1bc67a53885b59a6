"""Solution CSV writing speed: the compiled writer against the old per-row Python "%" method.

The table is a solution CSV (16 columns, ``SOLUTION_CSV``): by default synthetic but realistic
(POSIX times near 1.28e9 s at 100 Hz, lat/lon near the drive's 40.1 N 105.1 W, metres, m/s,
degrees, the update flag, sigmas with NaN before the first fix), or the values of an existing
solution file (``--solution run/solution_imu-ins15.csv``, e.g. from
``hybridnav run scenarios/car-drive-15s.toml``).  Each repeat times, interleaved so both see
the same machine load:

* ``old``: the writer before issue 6, kept here as the baseline: one ``%`` format string per
  row mapped over the rows, "nan" fields blanked with string replaces, then
  ``write_atomic_bytes``;
* ``new``: ``write_solution_csv`` (one chunk through ``CsvWriter``);
* ``chunked``: ``CsvWriter`` fed chunks of ``--chunk-rows`` rows (the streaming use).

The three files are checked byte for byte equal (exit status 1 if not).  Figures are the best
of ``--repeat`` wall times (the median and the best CPU time beside them), and the machine's
load average, since other work on the machine slows both writers.  Run from the repo root::

    .venv/bin/python benchmarks/csv_write.py [--rows 54860] [--solution FILE] [--repeat 7] [--json]
"""

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hybridnav.io.csv_formats import SOLUTION_CSV, CsvWriter, read_solution_csv, write_atomic_bytes, write_solution_csv


def synthetic_solution(n_rows, seed=0):
    """A solution-like table: 100 Hz from 1.28e9 s, a drive near 40.1 N 105.1 W."""
    rng = np.random.default_rng(seed)
    t_s = 1.28e9 + 0.01 * np.arange(n_rows)
    vel_n = np.cumsum(rng.normal(0, 0.02, n_rows))
    vel_e = np.cumsum(rng.normal(0, 0.02, n_rows))
    cols = {
        "t_s": t_s,
        "lat_deg": 40.0966 + np.cumsum(vel_n) * 0.01 / 111_000.0,
        "lon_deg": -105.1474 + np.cumsum(vel_e) * 0.01 / 85_000.0,
        "alt_hae_m": 1601.0 + np.cumsum(rng.normal(0, 0.01, n_rows)),
        "vel_north_mps": vel_n,
        "vel_east_mps": vel_e,
        "vel_down_mps": rng.normal(0, 0.05, n_rows),
        "roll_deg": rng.normal(0, 2, n_rows),
        "pitch_deg": rng.normal(0, 2, n_rows),
        "yaw_deg": rng.uniform(-180, 180, n_rows),
        "update": (np.arange(n_rows) % 25 == 0).astype(float),
        "sigma_north_m": 0.01 + np.abs(rng.normal(0, 0.5, n_rows)),
        "sigma_east_m": 0.01 + np.abs(rng.normal(0, 0.5, n_rows)),
        "sigma_down_m": 0.02 + np.abs(rng.normal(0, 0.5, n_rows)),
        "acc_north_mps2": rng.normal(0, 0.3, n_rows),
        "acc_east_mps2": rng.normal(0, 0.3, n_rows),
    }
    for name in ("sigma_north_m", "sigma_east_m", "sigma_down_m"):
        cols[name][: min(200, n_rows)] = np.nan  # no covariance before initialisation
    return cols


def old_write(path, columns):
    """The writer before issue 6 (baseline): one "%" per row, "nan" blanked, atomic write."""
    names = list(SOLUTION_CSV.required) + [n for n in columns if n not in SOLUTION_CSV.required]
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    row_format = ",".join(SOLUTION_CSV.number_format(n) for n in names) + "\n"
    text = ",".join(names) + "\n" + "".join(map(row_format.__mod__, map(tuple, data.tolist())))
    if np.isnan(data).any():
        text = "\n" + text
        text = text.replace(",nan,", ",,").replace(",nan,", ",,")
        text = text.replace("\nnan,", "\n,").replace(",nan\n", ",\n")
        text = text[1:]
    write_atomic_bytes(path, text.encode("utf-8"))


def chunked_write(path, columns, chunk_rows):
    n = len(columns["t_s"])
    with CsvWriter(path, SOLUTION_CSV, columns) as out:
        for start in range(0, n, chunk_rows):
            out.write({k: v[start:start + chunk_rows] for k, v in columns.items()})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=54_860, help="synthetic rows (the drive's IMU sample count)")
    ap.add_argument("--solution", type=Path, help="take the table from this solution CSV instead")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--chunk-rows", type=int, default=4096)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()

    if args.solution:
        cols = read_solution_csv(args.solution).columns
        source = str(args.solution)
    else:
        cols = synthetic_solution(args.rows)
        source = "synthetic"
    n_rows = len(cols["t_s"])
    times = {"old": [], "new": [], "chunked": []}
    cpu_times = {k: [] for k in times}
    with tempfile.TemporaryDirectory() as tmp:
        paths = {k: Path(tmp) / ("%s.csv" % k) for k in times}
        write_solution_csv(paths["new"], cols)  # compile (or load the numba cache) untimed
        fallback_rows = chunked_write(paths["chunked"], cols, args.chunk_rows).n_fallback_rows
        for _ in range(args.repeat):
            for label, fn in (("old", lambda p: old_write(p, cols)), ("new", lambda p: write_solution_csv(p, cols)),
                              ("chunked", lambda p: chunked_write(p, cols, args.chunk_rows))):
                paths[label].unlink(missing_ok=True)  # each run makes a new file, as a run does
                t0 = time.perf_counter()
                c0 = time.process_time()
                fn(paths[label])
                times[label].append(time.perf_counter() - t0)
                cpu_times[label].append(time.process_time() - c0)
        blobs = {k: p.read_bytes() for k, p in paths.items()}
    identical = blobs["old"] == blobs["new"] == blobs["chunked"]
    size = len(blobs["new"])
    out = {"source": source, "rows": n_rows, "columns": len(cols), "bytes": size, "repeat": args.repeat,
           "identical_bytes": identical, "fallback_rows": int(fallback_rows), "chunk_rows": args.chunk_rows}
    for label, values in times.items():
        best = min(values)
        out[label] = {"best_s": best, "median_s": statistics.median(values), "rows_per_s": n_rows / best,
                      "mb_per_s": size / 1e6 / best, "us_per_row": best / n_rows * 1e6,
                      "cpu_best_s": min(cpu_times[label])}
    out["ratio_best"] = out["old"]["best_s"] / out["new"]["best_s"]
    out["ratio_median"] = out["old"]["median_s"] / out["new"]["median_s"]
    out["ratio_cpu_best"] = out["old"]["cpu_best_s"] / out["new"]["cpu_best_s"]
    out["load_average_1min"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print("%s: %d rows x %d columns, %.2f MB; identical bytes: %s; rows through Python's %%: %d"
              % (source, n_rows, len(cols), size / 1e6, identical, fallback_rows))
        for label in times:
            d = out[label]
            print("  %-8s best %.4f s (median %.4f, CPU %.4f)  %10.0f rows/s  %6.1f MB/s  %.2f us/row"
                  % (label, d["best_s"], d["median_s"], d["cpu_best_s"], d["rows_per_s"], d["mb_per_s"],
                     d["us_per_row"]))
        print("  new / old: %.1fx faster (best), %.1fx (median), %.1fx (CPU time); load average %.2f"
              % (out["ratio_best"], out["ratio_median"], out["ratio_cpu_best"], out["load_average_1min"]))
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
