"""JIT shim: the one core module allowed to import anything but math.

``jit(fn)`` compiles ``fn`` with ``numba.njit(cache=True)`` when numba is
importable and ``HYBRIDNAV_NO_JIT`` is unset (or "0"); otherwise it returns
``fn`` unchanged.  Under MicroPython ``os`` has no ``environ`` and numba does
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
        return  # read-only install: numba falls back to its own per-user cache
    _numba.config.CACHE_DIR = path


if ENABLED:
    _use_stamped_cache_dir()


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
        return _unliteral_call_template(_numba.njit(cache=True)(fn))
    return fn


def jit_inline(fn):
    """:func:`jit`, and inlined into its compiled callers at numba's IR level.

    For the steps of a compiled loop: numba compiles every called function into a module of
    its own and re-optimises the code of every function it calls, transitively, when it links
    them into the caller, so a deep chain of small steps costs its depth in compile time
    (measured on the strapdown loop: 43 s on a cold cache).  An inlined step is typed and
    optimised once, inside the loop that calls it; called from Python it still compiles on its
    own.  Without numba it is ``fn`` itself.
    """
    if ENABLED:
        return _unliteral_call_template(_numba.njit(cache=True, inline="always")(fn))
    return fn
