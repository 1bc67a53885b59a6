"""The ins15 strapdown step (mechanisation + covariance propagation): the current kernel against the old one.

Times :func:`hybridnav.core.ins15.propagate_rates_batch` (the compiled per-sample loop, no
measurement updates) over ``--samples`` (200,000) samples of a synthetic 100 Hz drive (a
noisy IMU on a slowly weaving, accelerating car: every entry of ``F`` non-zero), against the
frozen copy of the kernel before issue 6 (``benchmarks/_ins15_baseline.py``: dense ``F dt``
zeroed every step, two passes over its non-zeros, a separate symmetrisation).  Both run in
the SAME process, alternately (old, new, old, new ...), ``--repeat`` (7) times each after an
untimed compile / cache-load run, so machine noise (up to 2x on a shared 2-core machine) hits
both alike; best and median steps/s are printed with the load average before and after.

Before timing it checks that both kernels agree over the timed run (state 1e-12 relative, P
1e-12 of max|P|; the full acceptance check over 10,000 steps and every option is
``tests/core/test_ins15.py``).  Cases: 15 and 21 states, Gauss-Markov biases (tau 300 s),
``accumulate_phi`` 0 (``--phi`` adds the smoother's ``accumulate_phi`` 1 cases).

Run from the repository root::

    .venv/bin/python benchmarks/ins15_kernel.py [--samples 200000] [--repeat 7] [--phi] [--json]
"""

import argparse
import importlib.util
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from hybridnav.core import ins15 as k
from hybridnav.core.rotation import quat_from_euler

RATE_HZ = 100.0
G_MPS2 = 9.806
BASELINE = Path(__file__).resolve().parent / "_ins15_baseline.py"


def load_baseline():
    """The frozen kernel, always under one module name (numba's disk cache refers to it by name;
    ``tests/core/test_ins15.py`` loads it the same way)."""
    name = "hybridnav_ins15_baseline"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, BASELINE)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


def synthetic_drive(n_samples, seed=5):
    """Gyro [rad/s], accelerometer [m/s^2] and dt [s] of a weaving, speeding-up car with sensor noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_samples) / RATE_HZ
    gyro = rng.normal(0.0, 1e-3, (n_samples, 3))
    gyro[:, 2] += 0.15 * np.sin(2.0 * np.pi * t / 20.0)  # weaving yaw rate
    acc = rng.normal(0.0, 0.03, (n_samples, 3))
    acc[:, 0] += 0.3 * np.sin(2.0 * np.pi * t / 60.0)  # speeding up and slowing down
    acc[:, 1] += 1.5 * np.sin(2.0 * np.pi * t / 20.0)  # centripetal
    acc[:, 2] -= G_MPS2
    return gyro, acc, np.full(n_samples, 1.0 / RATE_HZ)


def initial_state(n, tau_s=300.0):
    """Nominal state, covariance and process-noise parameters of an aligned, moving filter."""
    nom = np.zeros(k.NOM_SIZE)
    nom[k.NOM_ORIGIN:k.NOM_ORIGIN + 3] = (0.785, 0.133, 250.0)
    nom[k.NOM_VEL:k.NOM_VEL + 3] = (12.0, 2.0, 0.0)
    nom[k.NOM_Q:k.NOM_Q + 4] = quat_from_euler(0.01, -0.02, 0.17)
    diag = [4.0] * 3 + [0.01] * 3 + [1e-4] * 3 + [1e-6] * 3 + [1e-3] * 3 + [1e-4] * (n - 15)
    P = np.diag(diag).ravel()
    prm = np.zeros(k.PRM_SIZE)
    prm[k.PRM_GYRO_ARW] = 1e-3 / np.sqrt(RATE_HZ)
    prm[k.PRM_ACC_VRW] = 0.02 / np.sqrt(RATE_HZ)
    prm[k.PRM_BG_SIGMA] = 1e-5
    prm[k.PRM_BG_TAU] = tau_s
    prm[k.PRM_BA_SIGMA] = 1e-3
    prm[k.PRM_BA_TAU] = tau_s
    prm[k.PRM_SG_RW] = 1e-6
    prm[k.PRM_SA_RW] = 1e-6
    return nom, P, prm


def run_once(module, n, accumulate_phi, drive):
    """One timed pass of ``module.propagate_rates_batch``; returns (seconds, nom, P, phi)."""
    gyro, acc, dt = drive
    nom, P, prm = initial_state(n)
    phi = np.eye(n).ravel()
    work = np.zeros(k.work_size(n))
    t0 = time.perf_counter()
    st, kk = module.propagate_rates_batch(nom, P, n, gyro, acc, dt, 0, len(dt), prm, phi, accumulate_phi, work)
    el = time.perf_counter() - t0
    if st != k.STATUS_OK or kk != len(dt):
        raise RuntimeError("%s: status %d at sample %d" % (module.__name__, st, kk))
    return el, nom, P, phi


def _agreement(a, b):
    _, nom_a, P_a, phi_a = a
    _, nom_b, P_b, phi_b = b
    nom_rel = float(np.max(np.abs(nom_a - nom_b) / np.maximum(np.abs(nom_b), 1e-300)))
    p_rel = float(np.max(np.abs(P_a - P_b)) / np.max(np.abs(P_b)))
    phi_rel = float(np.max(np.abs(phi_a - phi_b)) / np.max(np.abs(phi_b)))
    return {"nom_max_rel": nom_rel, "P_max_rel_of_max": p_rel, "phi_max_rel_of_max": phi_rel}


def bench_case(n, accumulate_phi, n_samples, repeat):
    baseline = load_baseline()
    drive = synthetic_drive(n_samples)
    # untimed: compile (or load the cache) and check the agreement
    ref = run_once(baseline, n, accumulate_phi, drive)
    new = run_once(k, n, accumulate_phi, drive)
    agree = _agreement(new, ref)
    if agree["nom_max_rel"] > 1e-12 or agree["P_max_rel_of_max"] > 1e-12 or agree["phi_max_rel_of_max"] > 1e-12:
        raise RuntimeError("kernels disagree: %r" % (agree,))
    old_sps = []
    new_sps = []
    for _ in range(repeat):
        old_sps.append(n_samples / run_once(baseline, n, accumulate_phi, drive)[0])
        new_sps.append(n_samples / run_once(k, n, accumulate_phi, drive)[0])
    ratios = [b / a for a, b in zip(old_sps, new_sps)]
    return {
        "n_state": n, "accumulate_phi": accumulate_phi, "samples": n_samples, "repeat": repeat,
        "old_best_sps": max(old_sps), "old_median_sps": statistics.median(old_sps),
        "new_best_sps": max(new_sps), "new_median_sps": statistics.median(new_sps),
        "speedup_of_best": max(new_sps) / max(old_sps), "speedup_median_of_pairs": statistics.median(ratios),
        "agreement": agree,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--phi", action="store_true", help="also the accumulate_phi 1 (smoother) cases")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    load_before = os.getloadavg()
    cases = [(15, 0), (21, 0)] + ([(15, 1), (21, 1)] if args.phi else [])
    results = [bench_case(n, acc, args.samples, args.repeat) for n, acc in cases]
    load_after = os.getloadavg()
    if args.json:
        print(json.dumps({"load_avg_before": load_before, "load_avg_after": load_after, "cases": results}, indent=1))
        return
    print("load average before: %.2f %.2f %.2f, after: %.2f %.2f %.2f" % (load_before + load_after))
    print("%5s %4s | %12s %12s | %12s %12s | %8s %8s" % (
        "n", "phi", "old best", "old median", "new best", "new median", "x best", "x median"))
    for r in results:
        print("%5d %4d | %12.0f %12.0f | %12.0f %12.0f | %8.2f %8.2f" % (
            r["n_state"], r["accumulate_phi"], r["old_best_sps"], r["old_median_sps"], r["new_best_sps"],
            r["new_median_sps"], r["speedup_of_best"], r["speedup_median_of_pairs"]))
    print("agreement (new vs old over the timed run): " + "; ".join(
        "n=%d phi=%d nom %.1e, P %.1e, Phi %.1e" % (r["n_state"], r["accumulate_phi"], r["agreement"]["nom_max_rel"],
                                                  r["agreement"]["P_max_rel_of_max"],
                                                  r["agreement"]["phi_max_rel_of_max"]) for r in results))


if __name__ == "__main__":
    main()
