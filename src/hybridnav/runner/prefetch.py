"""Make an IMU source's next block while the filters run the current one.

A log's blocks cost two kinds of work: the source's (reading, the data-quality policy, mounting, our
AHRS, the wheel-vibration speedometer's spectra and tracker) and the pipeline's (the filters'
compiled loops, the sinks). They are independent from block to block: the source never reads what
the pipeline does with a block it has yielded, and the pipeline takes the blocks in order.
:class:`Prefetched` runs the source's generator in a worker thread, one block ahead, so the two
overlap on two cores. The compiled kernels release the GIL (``nogil``, :mod:`hybridnav.core._jit`)
and numpy's FFT does, so the overlap is real; the blocks, their order and everything computed
from them are the same as when the generator runs in the caller's thread.

Used by :func:`hybridnav.runner.run_scenario` (``source_thread``, default on; a sweep's workers
turn it off: they already fill the cores) for runs that may use two CPUs or more
(:func:`usable_cpus`: one CPU would only share itself between the threads), that are not paced to
the wall clock (a paced run's sources wait on the clock anyway) and whose loops are compiled
(interpreted, the two threads would take turns at the GIL, and a cold cache's first run shares the
machine with the background compilation). The generator runs only in the worker: it starts at the
first ``next()`` (so two sources taken one after the other never run at the same time, and a
simulated source's random draws keep their order) and an exception it raises is raised again in
the caller at the block where it happened, with its traceback.
"""

import os
import queue
import threading

#: How many blocks the worker may have ready: one is enough to overlap, and bounds the memory.
DEPTH = 1

_DONE = object()


def usable_cpus():
    """The CPUs this process may use (its affinity: ``taskset``, a container's cpuset), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # no affinity on this platform
        return max(1, os.cpu_count() or 1)


class Prefetched:
    """Iterate ``iterable`` (a generator of blocks) in a worker thread, :data:`DEPTH` items ahead.

    ``close()`` (the run calls it at the end and on any exception) stops the worker after the item
    it is making and closes the generator there.
    """

    def __init__(self, iterable, name="hybridnav-source"):
        self._iterable = iterable
        self._name = name
        self._queue = queue.Queue(maxsize=DEPTH)
        self._stop = threading.Event()
        self._thread = None
        self._finished = False

    def __iter__(self):
        return self

    def __next__(self):
        if self._finished:
            raise StopIteration
        if self._thread is None:
            self._thread = threading.Thread(target=self._work, name=self._name, daemon=True)
            self._thread.start()
        kind, value = self._queue.get()
        if kind is _DONE:
            self._finished = True
            self._thread.join()
            if value is not None:
                raise value
            raise StopIteration
        return value

    def _put(self, item):
        """Hand ``item`` over; False once the caller has closed (the worker then stops)."""
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _work(self):
        iterator = iter(self._iterable)
        error = None
        try:
            for item in iterator:
                if not self._put((None, item)):
                    break
        except BaseException as exc:  # raised again in the caller's thread (__next__)
            error = exc
        finally:
            close = getattr(iterator, "close", None)
            if close is not None:
                try:
                    close()
                except BaseException as exc:  # pragma: no cover - a generator's own cleanup failing
                    error = error or exc
        self._put((_DONE, error))

    def close(self):
        """Stop the worker (after the item it is making) and wait for it; idempotent."""
        self._finished = True
        self._stop.set()
        if self._thread is not None:
            while self._thread.is_alive():
                try:
                    self._queue.get(timeout=0.1)
                except queue.Empty:
                    pass
            self._thread.join()
