"""The portable core under MicroPython (WebAssembly port driven by Node) against CPython.

* the portable test file passes under MicroPython (and the harness can fail);
* every portable module imports there;
* struct-packed ahrs9 input sequences (the shared seed vectors when present, and
  generated faithful and corrected sequences with subset updates and rejected
  samples; predictions, and GNSS fixes through ``ahrs9.gnss_measurement`` and
  ``ekf.ekf_update``) give the same state (1e-12 relative) and covariance (1e-9 of
  max|P|) under MicroPython as the numba-compiled kernels under CPython;
* a fixed ins15 sequence (strapdown steps, GNSS position updates through
  ``measurements`` and ``ekf``, error injection; 15 and 21 states, and the
  covariance gathered over 30 ms and brought up to date before each update) gives
  the same nominal state and covariance under MicroPython as under numba.

``examples/micropython/main.py`` is run in ``test_micropython_example.py``.

Needs Node and ``npm ci`` in ``tools/micropython``; skipped with the reason
when either is missing outside CI, and failing in CI (``CI`` set).
"""

import json
import math
import os
import random
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path.insert(0, str(HERE))

import ahrs9_replay_format as fmt  # noqa: E402
import harness  # noqa: E402
import test_core_portable  # noqa: E402

from hybridnav.core import _jit  # noqa: E402
from hybridnav.core import ahrs9 as k  # noqa: E402
from hybridnav.core.constants import THESIS_GRAVITY_MPS2, WGS84_A_M, WGS84_B_M  # noqa: E402
from hybridnav.core.frames import geodetic_from_curvilinear_offset  # noqa: E402

DRIVER = REPO / "tools" / "micropython" / "run.mjs"
MP_PACKAGE = REPO / "tools" / "micropython" / "node_modules" / "@micropython" / "micropython-webassembly-pyscript"
SHARED_VECTORS = (REPO / ".." / "shared" / "data" / "vectors" / "seed_ahrs9_faithful.json").resolve()


def _node():
    node = shutil.which("node")
    missing = None
    if node is None:
        missing = "node is not installed"
    elif not MP_PACKAGE.is_dir():
        missing = "the MicroPython WebAssembly package is not installed (run `npm ci` in tools/micropython)"
    if missing is not None:
        if os.environ.get("CI"):
            pytest.fail("MicroPython tests must run in CI: " + missing)
        pytest.skip(missing)
    return node


def run_mp(script, *args, add=(), out=None, pkg=None, timeout=300):
    """Run ``script`` under MicroPython; returns the CompletedProcess (text stdout/stderr).

    ``pkg``: a folder to use as the hybridnav package instead of the sources (.mpy files).
    """
    cmd = [_node(), str(DRIVER)]
    if pkg is not None:
        cmd += ["--pkg", str(pkg)]
    for a in add:
        cmd += ["--add", str(a)]
    if out is not None:
        cmd += ["--out", str(out)]
    cmd += [str(script)] + [str(a) for a in args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


# ---------------------------------------------------------------------------
# the portable tests and the harness


def test_portable_suite_passes_under_micropython():
    proc = run_mp(HERE / "run_portable.py")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    n_tests = len(harness.tests_of(test_core_portable))
    assert n_tests > 10
    assert proc.stdout.strip().splitlines()[-1] == "%d passed, 0 failed" % n_tests


def test_portable_suite_passes_under_cpython_harness(capsys):
    passed, failed = harness.run([test_core_portable])
    assert failed == 0 and passed == len(harness.tests_of(test_core_portable)) > 10
    assert capsys.readouterr().out.strip().endswith("%d passed, 0 failed" % passed)


def test_harness_reports_failures_and_errors_under_micropython(tmp_path):
    # the harness must be able to fail: one passing, one failing check, one raising test
    (tmp_path / "test_canary.py").write_text(
        "from harness import check\n"
        "def test_ok():\n    check('ok', 1 + 1 == 2)\n"
        "def test_bad_check():\n    check('wrong sum', 1 + 1 == 3)\n"
        "def test_raises():\n    raise ValueError('boom')\n"
    )
    proc = run_mp(HERE / "run_portable.py", "test_canary", add=[tmp_path / "test_canary.py"])
    assert proc.returncode == 1
    lines = proc.stdout.strip().splitlines()
    assert lines[-1] == "1 passed, 2 failed"
    assert any("test_bad_check" in ln and "wrong sum" in ln for ln in lines)
    assert any("test_raises" in ln and "ValueError" in ln for ln in lines)


def test_driver_exit_status_on_uncaught_exception(tmp_path):
    script = tmp_path / "boom.py"
    script.write_text("import hybridnav.core.ahrs9\nraise RuntimeError('uncaught here')\n")
    proc = run_mp(script)
    assert proc.returncode == 1
    assert "RuntimeError: uncaught here" in proc.stderr
    script.write_text("import sys\nprint('bye')\nsys.exit(0)\n")
    proc = run_mp(script)
    assert proc.returncode == 0 and proc.stdout == "bye\n"


def test_every_portable_module_imports_under_micropython(tmp_path):
    core = sorted(p.stem for p in (REPO / "src" / "hybridnav" / "core").glob("*.py") if p.stem != "__init__")
    protocols = sorted(p.stem for p in (REPO / "src" / "hybridnav" / "sensors" / "protocols").glob("*.py")
                       if p.stem != "__init__")
    board = sorted(p.stem for p in (REPO / "src" / "hybridnav" / "board").glob("*.py") if p.stem != "__init__")
    names = (["hybridnav", "hybridnav.core", "hybridnav.sensors", "hybridnav.sensors.records",
              "hybridnav.sensors.nmea", "hybridnav.sensors.imu_units", "hybridnav.sensors.fix_rules",
              "hybridnav.sensors.protocols"]
             + ["hybridnav.core." + n for n in core] + ["hybridnav.sensors.protocols." + n for n in protocols]
             + ["hybridnav.board"] + ["hybridnav.board." + n for n in board])
    script = tmp_path / "imports.py"
    script.write_text(
        "import sys\nfor n in %r:\n    __import__(n)\n    print('ok', n)\n"
        "import hybridnav.core._jit as j\nprint('jit', j.ENABLED)\n" % (names,)
    )
    proc = run_mp(script)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["ok " + n for n in names] + ["jit False"]


# ---------------------------------------------------------------------------
# the same inputs give the same numbers


def _pad(values, n):
    values = [float(v) for v in values]
    return values + [0.0] * (n - len(values))


def _predict_step(acc, euler, dt):
    return (fmt.KIND_PREDICT, *_pad(list(acc) + list(euler) + [dt], 19))


def _update_step(idx, y, r):
    m = len(idx)
    return (fmt.KIND_UPDATE, *_pad([m] + _pad(idx, 6) + _pad(y, 6) + _pad(r, 6), 19))


def _case_faithful_vectors():
    vec = json.loads(SHARED_VECTORS.read_text())
    q = np.diag(np.array(vec["Q"]))
    r = np.diag(np.array(vec["R"]))
    steps = []
    for step in vec["steps"]:
        if step["kind"] == "predict":
            steps.append(_predict_step(step["acc_b_mps2"], step["euler_rad"], step["dt_s"]))
        else:
            steps.append(_update_step(range(6), step["y"], r))
    prm = [vec["declination_rad"], vec["R_ew_m"], vec["R_ns_m"], THESIS_GRAVITY_MPS2] + list(q)
    return fmt.MODEL_FAITHFUL, prm, vec["x0"], np.array(vec["P0"]).ravel(), steps, vec


CORRECTED_ORIGIN = (math.radians(43.72), math.radians(10.40), 55.0)


def _generated_steps(rng, n_steps, model, x):
    steps = []
    for i in range(n_steps):
        if i % 25 == 24:
            # a fix: all six rows, position only, or position + horizontal velocity
            idx = [list(range(6)), [0, 1, 2], [0, 1, 2, 3, 4]][(i // 25) % 3]
            if model == fmt.MODEL_FAITHFUL:
                y = [x[0] + rng.gauss(0, 2e-7), x[1] + rng.gauss(0, 2e-7), x[2] + rng.gauss(0, 2.0),
                     8.0 + rng.gauss(0, 0.5), 3.0 + rng.gauss(0, 0.5), 0.0]
                r = [3e-14, 3e-14, 4.0, 9.0, 9.0, 0.2]
            else:
                # the fix a few metres off the offset track, given geodetic (the kernel converts it)
                offset = (rng.gauss(0, 3.0) + 0.16 * i, rng.gauss(0, 3.0) + 0.06 * i, rng.gauss(0, 2.0))
                y = list(geodetic_from_curvilinear_offset(*offset, *CORRECTED_ORIGIN))
                y += [8.0 + rng.gauss(0, 0.5), 3.0 + rng.gauss(0, 0.5), rng.gauss(0, 0.1)]
                r = [4.0, 4.0, 9.0, 0.25, 0.25, 0.2]
            steps.append(_update_step(idx, [y[j] for j in idx], [r[j] for j in idx]))
        elif i == 40:
            steps.append(_predict_step((math.nan, 0.0, -9.8), (0.0, 0.0, 0.0), 0.02))  # rejected sample
        else:
            acc = (rng.gauss(0.1, 0.5), rng.gauss(-0.1, 0.5), rng.gauss(-9.8, 0.3))
            euler = (rng.gauss(0.0, 0.05), rng.gauss(0.0, 0.05), 0.35 + 0.002 * i)
            steps.append(_predict_step(acc, euler, 0.02 + rng.uniform(-1e-3, 1e-3)))
    return steps


def _case_faithful_generated(seed):
    rng = random.Random(seed)
    x0 = [math.radians(43.72), math.radians(10.40), 15.0, 8.0, 3.0, 0.05, 0.02, -0.01, 0.003]
    prm = [0.0355, WGS84_A_M, WGS84_B_M, THESIS_GRAVITY_MPS2] + [0, 0, 0, 0.0324, 0.0324, 0.0324, 1e-8, 1e-8, 1e-8]
    P0 = np.diag([1e-10, 1e-10, 4.0, 1.0, 1.0, 1.0, 0.01, 0.01, 0.01]).ravel()
    return fmt.MODEL_FAITHFUL, prm, x0, P0, _generated_steps(rng, 150, fmt.MODEL_FAITHFUL, x0), None


def _case_corrected_generated(seed):
    rng = random.Random(seed)
    x0 = [0.0, 0.0, 0.0, 8.0, 3.0, 0.05, 0.02, -0.01, 0.003]
    prm = [0.0355, *CORRECTED_ORIGIN, 1.62, 5e-7] + [0.0] * 7
    P0 = np.diag([4.0, 4.0, 9.0, 1.0, 1.0, 1.0, 0.01, 0.01, 0.01]).ravel()
    return fmt.MODEL_CORRECTED, prm, x0, P0, _generated_steps(rng, 150, fmt.MODEL_CORRECTED, x0), None


def _pack(cases):
    out = [struct.pack("<i", len(cases))]
    for model, prm, x0, P0, steps, _ in cases:
        out.append(struct.pack(fmt.CASE_HEAD, model, len(steps), *_pad(prm, 13)))
        out.append(struct.pack("<9d", *x0))
        out.append(struct.pack("<81d", *P0))
        for st in steps:
            out.append(struct.pack(fmt.STEP, *st))
    return b"".join(out)


def _unpack_output(data):
    size = struct.calcsize(fmt.OUT_STEP)
    assert len(data) % size == 0
    rows = [struct.unpack_from(fmt.OUT_STEP, data, i) for i in range(0, len(data), size)]
    return [(r[0], np.array(r[1:10]), np.array(r[10:91])) for r in rows]


def _assert_same(name, got, ref):
    assert len(got) == len(ref), name
    for i, ((st_g, x_g, P_g), (st_r, x_r, P_r)) in enumerate(zip(got, ref)):
        assert st_g == st_r, "%s step %d: status %d vs %d" % (name, i, st_g, st_r)
        np.testing.assert_allclose(x_g, x_r, rtol=1e-12, atol=0, err_msg="%s step %d x" % (name, i))
        assert np.abs(P_g - P_r).max() <= 1e-9 * np.abs(P_r).max(), "%s step %d P" % (name, i)


def test_ahrs9_micropython_matches_cpython_numba_bytes(tmp_path):
    import mp_ahrs9_replay

    assert _jit.ENABLED or os.environ.get("HYBRIDNAV_NO_JIT"), "numba expected on CPython"
    cases = [_case_faithful_generated(11), _case_corrected_generated(12)]
    have_vectors = SHARED_VECTORS.is_file()
    if have_vectors:
        cases.insert(0, _case_faithful_vectors())
    data = _pack(cases)
    (tmp_path / "ahrs9_in.bin").write_bytes(data)
    out_dir = tmp_path / "out"
    proc = run_mp(HERE / "mp_ahrs9_replay.py", "/app/ahrs9_in.bin", "/out/ahrs9_out.bin",
                  add=[tmp_path / "ahrs9_in.bin"], out=out_dir)
    assert proc.returncode == 0, proc.stderr
    got = _unpack_output((out_dir / "ahrs9_out.bin").read_bytes())
    # CPython, numba-compiled kernels over numpy buffers (the same replay code, host buffers)
    ref_chunks = []
    mp_ahrs9_replay.replay(data, ref_chunks.append, new_buffer=np.array)
    ref = _unpack_output(b"".join(ref_chunks))
    assert hasattr(k.faithful_predict, "py_func") == _jit.ENABLED  # numba dispatchers when enabled
    n_steps = [len(c[4]) for c in cases]
    assert len(got) == sum(n_steps)
    start = 0
    for case, n in zip(cases, n_steps):
        name = ("faithful", "corrected")[case[0]]
        g = got[start:start + n]
        r = ref[start:start + n]
        _assert_same(name, g, r)
        statuses = [st for st, _, _ in g]
        if case[5] is None:
            # the generated sequences exercised a rejection and many accepted steps
            assert statuses.count(k.STATUS_NONFINITE_INPUT) == 1 and statuses.count(k.STATUS_OK) == n - 1
        else:
            # the shared vectors: MicroPython also matches the independent numpy computation
            for i, (step, (st, x, P)) in enumerate(zip(case[5]["steps"], g)):
                assert st == k.STATUS_OK
                np.testing.assert_allclose(x, step["x"], rtol=1e-12, atol=0, err_msg="vector step %d" % i)
                P_ref = np.array(step["P"]).ravel()
                assert np.abs(P - P_ref).max() <= 1e-9 * np.abs(P_ref).max(), "vector step %d P" % i
        start += n


def test_ins15_micropython_matches_cpython_numba_bytes(tmp_path):
    # the strapdown core (ins15, measurements, ekf) too: a fixed sequence of rate samples with a
    # GNSS position update and error injection every 50 steps, 15 and 21 states, and the
    # covariance gathered over 30 ms (flushed before each update), 15 with it and 18 with the mount
    # and time-offset states named by the layout word
    import mp_ins15_replay
    from hybridnav.core import ins15

    out_dir = tmp_path / "out"
    proc = run_mp(HERE / "mp_ins15_replay.py", "/out/ins15_out.bin", out=out_dir)
    assert proc.returncode == 0, proc.stderr
    got = (out_dir / "ins15_out.bin").read_bytes()
    ref_chunks = []
    mp_ins15_replay.replay(ref_chunks.append, new_buffer=np.array)
    ref = b"".join(ref_chunks)
    assert len(got) == len(ref)
    off = 0
    P_end = {}
    for n, n_steps, interval_s, blocks in mp_ins15_replay.CASES:
        fmt_step = "<i%dd%dd" % (ins15.NOM_SIZE, n * n)
        size = struct.calcsize(fmt_step)
        prev = None
        n_moved_by_update = 0
        n_pending = 0
        for s in range(n_steps):
            a = struct.unpack_from(fmt_step, got, off)
            b = struct.unpack_from(fmt_step, ref, off)
            off += size
            assert a[0] == b[0] == 0, "n=%d step %d: status %d vs %d" % (n, s, a[0], b[0])
            nom_a = np.array(a[1:1 + ins15.NOM_SIZE])
            nom_b = np.array(b[1:1 + ins15.NOM_SIZE])
            np.testing.assert_allclose(nom_a, nom_b, rtol=1e-12, atol=0, err_msg="n=%d step %d nominal" % (n, s))
            P_a = np.array(a[1 + ins15.NOM_SIZE:])
            P_b = np.array(b[1 + ins15.NOM_SIZE:])
            assert np.abs(P_a - P_b).max() <= 1e-9 * np.abs(P_b).max(), "n=%d step %d P" % (n, s)
            if s % mp_ins15_replay.UPDATE_EVERY == mp_ins15_replay.UPDATE_EVERY - 1:
                n_moved_by_update += int(not np.array_equal(nom_b[:3], prev[:3]))
                assert nom_b[ins15.NOM_COV_T] == 0.0  # flushed before the update
            n_pending += int(nom_b[ins15.NOM_COV_T] > 0.0)
            prev = nom_b
        assert n_moved_by_update == n_steps // mp_ins15_replay.UPDATE_EVERY  # the updates did act
        if blocks[2]:  # the GNSS updates reached the time offset (its nominal 0.02 s fed back)
            assert prev[ins15.NOM_TIME_OFFSET] != 0.02
        if len(blocks) > 3 and blocks[3]:  # the odometer updates (from the history, 0.3 s back) reached its scale
            assert prev[ins15.NOM_ODOMETER_SCALE] != 0.01
        # steps were gathered exactly when an interval is set (two of every three 10 ms steps)
        assert (n_pending > n_steps // 2) == (interval_s > 0.0), (n, interval_s, n_pending)
        P_end[(n, interval_s)] = P_b
    # and the gathered covariance is another one than the per-step one
    a, b = P_end[(ins15.N_STATE_BASE, 0.0)], P_end[(ins15.N_STATE_BASE, 0.03)]
    assert np.abs(a - b).max() > 1e-6 * np.abs(a).max()
