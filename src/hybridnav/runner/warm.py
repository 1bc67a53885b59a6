"""The first runs of a fresh install: interpreted at once while a background process compiles.

numba compiles the filters' loops on their first call and keeps the machine code in its cache
(:mod:`hybridnav.core._jit`); on an empty cache that costs about 16 s for the seed's filter and
45 s for the strapdown INS on this machine (docs/performance.md), far longer than a short run
takes interpreted (the demo: about 7 s).  :func:`plan` decides, before any kernel is imported,
whether a run on a cold cache finishes sooner interpreted, from the scenario alone (its filters
and an estimate of its IMU samples); ``hybridnav run`` and ``hybridnav demo`` then run it so and
start :func:`start_background_warmup`, a detached ``python -m hybridnav.runner.warm`` that runs
the bundled thesis route with every filter, so that the next run loads compiled code.  Results
do not depend on the choice: the interpreted kernels are the same functions (the no-JIT runs
are byte-identical, ``tests/test_cli_run.py``).

``HYBRIDNAV_JIT=always`` compiles in the process whatever the cache holds (``never``: run
interpreted); ``HYBRIDNAV_NO_JIT=1`` turns numba off everywhere (:mod:`hybridnav.core._jit`).
"""

import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

#: interpreted IMU samples per second and solution, measured on the thesis route (ahrs9) and the
#: car drive (ins15) with HYBRIDNAV_NO_JIT=1 (docs/performance.md)
INTERPRETED_SAMPLES_PER_S = {"ahrs9": 6000.0, "ins15": 1900.0}
#: seconds to compile each filter's loop on an empty cache (docs/performance.md)
COMPILE_S = {"ahrs9": 16.0, "ins15": 45.0}
#: bytes per row of an IMU log, for the sample estimate (the generic CSV as hybridnav writes it;
#: the raw 7-column log of the car drive)
BYTES_PER_ROW = {"generic": 150.0, "raw_timetag": 45.0, "rosbag": 250.0}
JIT_MODE_VARIABLE = "HYBRIDNAV_JIT"
JIT_MODES = ("auto", "always", "never")
LOG_FILE = "warmup.log"
_POS_HEADER = ("%  GPST            latitude(deg) longitude(deg) height(m) Q  ns  sdn(m)  sde(m)  sdu(m)  sdne(m)  "
               "sdeu(m)  sdun(m) age(s)  ratio  vn(m/s)  ve(m/s)  vu(m/s)  sdvn  sdve  sdvu  sdvne  sdveu  sdvun")


def engines(scenario):
    """The compiled loops a scenario runs: a subset of ``{"ahrs9", "ins15"}``."""
    out = set()
    for imu in scenario.imus:
        if imu.filter.ahrs9_models:
            out.add("ahrs9")
        if "ins15" in imu.filter.models:
            out.add("ins15")
    return out


def _segment_seconds(seg, speed_mps):
    """A route segment's (a dict of :meth:`hybridnav.scenario.Trajectory.segment_dicts`) duration
    at the entry speed, and the exit speed: an estimate (the simulator adds smooth ramps)."""
    kind = seg["kind"]
    moving = max(speed_mps, 0.1)
    if kind == "wait":
        return seg["duration_s"], 0.0
    if kind == "accelerate":
        return abs(seg["speed_mps"] - speed_mps) / seg["accel_mps2"], seg["speed_mps"]
    if kind == "stop":
        return speed_mps / seg["decel_mps2"], 0.0
    if kind == "straight":
        return (seg.get("duration_s") or seg["length_m"] / moving), speed_mps
    if kind == "turn":
        if seg.get("rate_degps"):
            return abs(seg["angle_deg"]) / seg["rate_degps"], speed_mps
        return math.radians(abs(seg["angle_deg"])) * seg["radius_m"] / moving, speed_mps
    return seg.get("length_m", 0.0) / moving, speed_mps  # climb


def estimated_imu_samples(scenario):
    """IMU samples the run will push, summed over IMUs and solutions, roughly (``math.inf`` when
    unknown): simulated routes from their segments (plus a second per segment for the ramps),
    logs from their file sizes."""
    total = 0.0
    traj = scenario.trajectory
    duration_s = None
    if traj is not None:
        speed = traj.start.speed_mps
        duration_s = 0.0
        for seg in traj.segment_dicts():
            dt, speed = _segment_seconds(seg, speed)
            duration_s += dt + 1.0
    for imu in scenario.imus:
        if duration_s is not None:
            rows = duration_s * imu.nominal_rate_hz
        else:
            try:
                size = os.path.getsize(scenario.resolve_path(imu.file))
            except (OSError, TypeError):
                return math.inf
            rows = size / BYTES_PER_ROW.get(imu.format, 150.0)
        total += rows * len(imu.filter.models)
    return total


def jit_mode():
    """``HYBRIDNAV_JIT`` (``auto`` when unset); ValueError naming the variable for another value."""
    mode = os.environ.get(JIT_MODE_VARIABLE, "auto").strip().lower() or "auto"
    if mode not in JIT_MODES:
        raise ValueError("%s=%r: expected one of %s" % (JIT_MODE_VARIABLE, mode, ", ".join(JIT_MODES)))
    return mode


def plan(scenario):
    """``(interpreted, reason)``: whether this process should run the scenario interpreted.

    Interpreted when ``HYBRIDNAV_JIT=never``; compiled when numba is off, ``always``, or every
    loop the scenario needs is in the cache; otherwise (``auto``, a cold cache) interpreted when
    the estimate of the interpreted run is shorter than compiling the missing loops.
    """
    from hybridnav.core._jit import enabled, is_warm

    mode = jit_mode()
    if mode == "never":
        return True, "%s=never" % JIT_MODE_VARIABLE
    if not enabled() or mode == "always":
        return False, "numba off" if not enabled() else "%s=always" % JIT_MODE_VARIABLE
    missing = sorted(e for e in engines(scenario) if not is_warm(e))
    if not missing:
        return False, "numba's cache holds the compiled filters"
    samples = estimated_imu_samples(scenario)
    rate = min(INTERPRETED_SAMPLES_PER_S[e] for e in engines(scenario))
    interpreted_s = samples / rate
    compile_s = sum(COMPILE_S[e] for e in missing)
    if interpreted_s < compile_s:
        return True, ("numba's cache has no compiled %s yet: about %.0f s interpreted against %.0f s to compile"
                      % (" and ".join(missing), interpreted_s, compile_s))
    return False, "compiling %s (about %.0f s) is shorter than running interpreted" % (" and ".join(missing),
                                                                                      compile_s)


def start_background_warmup():
    """Start ``python -m hybridnav.runner.warm`` detached (unless one runs already); returns its pid or None.

    Its output goes to ``warmup.log`` in numba's cache folder.
    """
    from hybridnav.core._jit import cache_folder

    if cache_folder() is None:
        return None
    lock = Path(cache_folder()) / "warmup.pid"
    try:
        pid = int(lock.read_text())
        os.kill(pid, 0)
        return None  # a warm-up is running
    except (OSError, ValueError):
        pass
    env = dict(os.environ)
    env.pop("HYBRIDNAV_NO_JIT", None)
    env[JIT_MODE_VARIABLE] = "always"
    with open(Path(cache_folder()) / LOG_FILE, "ab") as log:
        proc = subprocess.Popen([sys.executable, "-m", "hybridnav.runner.warm"], stdout=log, stderr=log,
                                stdin=subprocess.DEVNULL, env=env, start_new_session=True, close_fds=True)
    lock.write_text(str(proc.pid))
    return proc.pid


def warm_caches():
    """Compile every loop a run uses into numba's cache: the bundled thesis route with the seed's
    filters and the strapdown INS (smoothed) beside them, written to a temporary folder, the RTKLIB
    reader's parser and the wheel-vibration speedometer's steps; then mark the loops warm.  Returns
    the run's solution names."""
    from importlib import resources

    from hybridnav.core._jit import mark_warm
    from hybridnav.runner.overrides import load_scenario_for_run
    from hybridnav.runner.run import run_scenario

    from hybridnav.sensors.rtklib import read_pos

    bundled = resources.files("hybridnav") / "data" / "scenarios" / "thesis-route-ins15.toml"
    with resources.as_file(bundled) as path, tempfile.TemporaryDirectory() as tmp:
        scenario, text = load_scenario_for_run(path, overrides=["imu.filter.ins15.smooth=true"])
        result = run_scenario(scenario, Path(tmp) / "run", scenario_text=text)
        pos = Path(tmp) / "warm.pos"  # the RTKLIB reader's compiled parser (two epochs of a real layout)
        pos.write_text(_POS_HEADER + "\n" + "\n".join(
            "2012/06/15 10:00:%02d.000 37.5245000 15.0710000 122.0000 1 9 0.0100 0.0100 0.0200 0.0010 0.0010 "
            "0.0010 1.00 3.00 0.0000 9.7000 0.0000 0.0500 0.0500 0.0500 0.0000 0.0000 0.0000" % k
            for k in range(2)) + "\n")
        read_pos(pos)
    _warm_wheel_vibration()
    for name in ("ahrs9", "ins15"):
        mark_warm(name)
    return list(result.solutions)


def _warm_wheel_vibration():
    """The wheel-vibration speedometer's compiled steps (``[imu.odometer] source = "vibration"``, the
    car drive's): 10 s of noise through an estimator, enough for a few windows."""
    import numpy as np

    from hybridnav.core.stream import IM_ACC, IM_GYRO, IM_SIZE, IM_STALE, IM_T
    from hybridnav.sensors.wheel_vibration import WheelVibrationEstimator

    rows = np.zeros((1000, IM_SIZE))
    rows[:, IM_T] = np.arange(1000) / 100.0
    rows[:, IM_STALE] = 0.0
    rows[:, IM_ACC:IM_ACC + 3] = np.random.default_rng(0).normal(size=(1000, 3))
    rows[:, IM_GYRO:IM_GYRO + 3] = np.random.default_rng(1).normal(size=(1000, 3))
    WheelVibrationEstimator(1.9, 100.0).push(rows)


def main():
    from hybridnav.core._jit import cache_folder

    try:
        warm_caches()
    finally:
        if cache_folder() is not None:
            try:
                (Path(cache_folder()) / "warmup.pid").unlink()
            except OSError:
                pass


if __name__ == "__main__":
    main()
