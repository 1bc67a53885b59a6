"""JIT shim: the one core module allowed to import anything but math.

``jit(fn)`` compiles ``fn`` with ``numba.njit(cache=True, nogil=True)`` when
numba is importable and ``HYBRIDNAV_NO_JIT`` is unset (or "0"); otherwise it
returns ``fn`` unchanged.  ``nogil``: a compiled loop releases the GIL while it
runs, so a source's worker thread (``hybridnav.runner.prefetch``) makes the
next block meanwhile.  Under MicroPython ``os`` has no ``environ`` and numba does
not exist, so kernels run as plain Python there.

Cache invalidation: numba checks only the source file of the compiled function,
so a kernel that calls a changed function in another core file would be served
stale machine code.  The cache therefore lives in a folder named after a stamp
of every ``core/*.py`` file (size and modification time): any edit to the core
starts a fresh cache.  The base folder is ``NUMBA_CACHE_DIR`` when set, else
``core/__pycache__/numba`` beside this file.
"""

ENABLED = False
_numba = None
#: the stamped folder numba caches in (None: not compiling, or no writable folder)
CACHE_FOLDER = None
_decorated = [0]  # kernels decorated for compilation so far (see disable)

try:
    import os

    _no_jit = os.environ.get("HYBRIDNAV_NO_JIT", "") not in ("", "0")
except (ImportError, AttributeError):  # MicroPython: no os.environ
    _no_jit = True

if not _no_jit:
    try:
        import numba as _numba

        ENABLED = True
    except ImportError:
        _numba = None


def _core_stamp(core_dir):
    """Size and mtime of every core source, folded into a short hex stamp."""
    stamp = 0
    for name in sorted(os.listdir(core_dir)):
        if name.endswith(".py"):
            st = os.stat(os.path.join(core_dir, name))
            stamp = (stamp * 1000003 + st.st_size * 7919 + st.st_mtime_ns) % (1 << 64)
    return "%016x" % stamp


def _use_stamped_cache_dir():
    core_dir = os.path.dirname(os.path.abspath(__file__))
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(core_dir, "__pycache__", "numba")
    path = os.path.join(base, "core-" + _core_stamp(core_dir))
    try:
        os.makedirs(path, exist_ok=True)
        probe = os.path.join(path, ".writable")
        with open(probe, "w") as handle:
            handle.write("")
    except OSError:
        return None  # read-only install: numba falls back to its own per-user cache
    _numba.config.CACHE_DIR = path
    return path


if ENABLED:
    CACHE_FOLDER = _use_stamped_cache_dir()


def enabled():
    """True while kernels are compiled (numba present, ``HYBRIDNAV_NO_JIT`` unset, not :func:`disable` d)."""
    return ENABLED


def cache_folder():
    """The folder numba caches in (:data:`CACHE_FOLDER`; None when not compiling or not writable)."""
    return CACHE_FOLDER


def _marker(name):
    return os.path.join(CACHE_FOLDER, "warm-" + name) if CACHE_FOLDER is not None else None


def is_warm(name):
    """True when the kernels of ``name`` (``"ahrs9"``, ``"ins15"``) have been compiled into this
    core's cache folder (:func:`mark_warm`); False when not compiling."""
    path = _marker(name)
    return path is not None and os.path.exists(path)


def mark_warm(name):
    """Record that a run compiled the kernels of ``name`` into the cache folder (no-op when not compiling)."""
    path = _marker(name)
    if path is not None and ENABLED:
        try:
            with open(path, "w") as handle:
                handle.write("")
        except OSError:
            pass


def disable():
    """Run this process interpreted: kernels decorated from now on stay plain Python.

    Only before any kernel module is imported (a kernel already compiled-decorated cannot be
    undone): raises RuntimeError otherwise.
    """
    global ENABLED
    if _decorated[0]:
        raise RuntimeError("hybridnav.core._jit.disable: %d kernels are already decorated for numba; "
                           "call it before importing them" % _decorated[0])
    ENABLED = False


def _unliteral_call_template(dispatcher):
    """Make ``dispatcher`` compile one specialisation per argument *type*, not per constant.

    Called from another compiled function with a constant argument (``all_finite(work, 0, 3)``),
    numba types that argument as a literal and compiles a separate specialisation of the callee
    for each literal value (the 15-state run had 120 compilations for 60 functions).  The kernels
    never need literal arguments, so the call's argument types are widened to their non-literal
    types before the dispatcher compiles and resolves the call.
    """
    types = _numba.core.types
    base = type(dispatcher).get_call_template

    def get_call_template(args, kws):
        args = tuple(types.unliteral(a) for a in args)
        kws = {key: types.unliteral(v) for key, v in kws.items()}
        return base(dispatcher, args, kws)

    dispatcher.get_call_template = get_call_template
    return dispatcher


def jit(fn):
    """Compile ``fn`` with numba when enabled (one specialisation per argument types), else return it."""
    if ENABLED:
        _decorated[0] += 1
        return _unliteral_call_template(_numba.njit(cache=True, nogil=True)(fn))
    return fn
