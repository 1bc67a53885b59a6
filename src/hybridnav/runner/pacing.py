"""Pacing: IMU blocks against the wall clock, so a log or a simulated scenario plays like live devices.

``hybridnav run --realtime [--speed X]`` feeds the pipeline through one :class:`Pacer`: each block is
cut into slices of at most :data:`SLICE_S` of data time, the slices of every IMU are merged in
time order (:meth:`Pacer.interleaved`: the IMUs play side by side, as live devices do), and a
slice goes on no earlier than its first sample's time after the run start divided by ``speed``, on
one wall clock for the whole run.  A slice already late goes on at once.
"""

import heapq
import time

import numpy as np

from hybridnav.core.stream import IM_T

SLICE_S = 0.05  # data time per paced slice: a 5 Hz output lags its wall-clock time by at most this / speed


class Pacer:
    """Data time ``t0_s`` at the first slice's wall-clock time; then ``speed`` data seconds per second.

    Parameters
    ----------
    t0_s : float
        The run start (POSIX seconds of data time).
    speed : float
        Data seconds per wall-clock second (> 0).
    clock, sleep : callable
        The wall clock (seconds) and how to wait.
    """

    def __init__(self, t0_s, speed=1.0, clock=time.monotonic, sleep=time.sleep):
        if not speed > 0:
            raise ValueError("speed: %r, expected > 0" % (speed,))
        self.t0_s = float(t0_s)
        self.speed = float(speed)
        self._clock = clock
        self._sleep = sleep
        self._wall0 = None

    def slices(self, blocks):
        """``(first time, name, rows, *rest)`` slices of ``blocks`` (``(imu name, IM_* rows, *rest)``: what
        follows the rows, such as their segment, goes with every slice), each at most :data:`SLICE_S` of
        data time, in the blocks' order (no waiting)."""
        for name, rows, *rest in blocks:
            t_s = rows[:, IM_T]
            starts = np.flatnonzero(np.diff(np.floor((t_s - self.t0_s) / SLICE_S), prepend=-np.inf) > 0)
            for a, b in zip(starts, list(starts[1:]) + [len(rows)]):
                yield (float(t_s[a]), name, rows[a:b], *rest)

    def paced(self, blocks):
        """Yield ``(name, rows)`` slices of ``blocks`` (``(imu name, IM_* rows)``) no earlier than their time."""
        return self._waited(self.slices(blocks))

    def interleaved(self, sources_blocks):
        """:meth:`paced` over several IMUs' block iterators at once: their slices merged by time, so
        every IMU plays on the wall clock side by side (one block per IMU held at a time)."""
        merged = heapq.merge(*(self.slices(blocks) for blocks in sources_blocks), key=lambda s: s[0])
        return self._waited(merged)

    def _waited(self, slices):
        for t_first_s, *block in slices:
            if self._wall0 is None:
                self._wall0 = self._clock() - (t_first_s - self.t0_s) / self.speed
            wait_s = self._wall0 + (t_first_s - self.t0_s) / self.speed - self._clock()
            if wait_s > 0:
                self._sleep(wait_s)
            yield tuple(block)
