"""NMEA out: one fused solution served as a GPS (RMC + GGA + VTG) on TCP and/or a serial port.

A sink of the one pipeline (:mod:`hybridnav.fusion.pipeline`: ``write(solution_name, rows)``):
:class:`NmeaOut` takes the rows of the solution it serves, keeps one row per epoch of the rate
grid and sends each epoch as RMC, GGA and (optionally) VTG, written by the project's NMEA writer
(:func:`hybridnav.sensors.nmea.rmc_sentence`, :func:`~hybridnav.sensors.nmea.gga_sentence`,
:func:`~hybridnav.sensors.nmea.vtg_sentence`).  docs/formats.md, "NMEA out", is the user's view.

Epochs
    Solution time is POSIX UTC (conventions in :mod:`hybridnav`).  The grid is ``k / rate_hz``
    POSIX seconds (so on the whole second for a rate dividing 1 s); an epoch sends the first solution row at or after its grid
    time (within :data:`GRID_TOLERANCE_S`), stamped with that row's own time (NMEA's millisecond
    resolution).  Rows of a 50 Hz IMU on the whole second land exactly on a 5 Hz grid.
Fields
    Latitude and longitude with :data:`MINUTE_DECIMALS` decimals of minutes (1e-5 min =
    1.7e-7 deg, within NMEA's 82 characters); speed over ground and true course from the NED
    velocity (``hypot(vn, ve)``, ``atan2(ve, vn)``); GGA altitude above MSL is the ellipsoidal
    height minus the geoid separation, and the project has no geoid model, so the separation is
    written as 0.000 m (the GGA says so in its field) and the altitude field holds the height
    above the WGS-84 ellipsoid.
Dead reckoning
    A row is dead reckoning when the filter has had no GNSS update (the ``update`` column) for
    longer than ``dead_reckoning_after_s`` (2 s by default: two missed 1 Hz fixes), or never
    since it started: then GGA quality 6 and RMC / VTG mode ``E`` (status ``A``, as u-blox
    dead-reckoning receivers write); quality 1 and mode ``A`` otherwise.  An outage window or
    GNSS updates switched off stops the updates, so both show as dead reckoning after that time.
Satellites and HDOP
    From the last GNSS fix at or before the row (while dead reckoning: at or before the last
    update) among those the sink has: a log's, all given at once (:meth:`NmeaOut.add_fixes`), or
    a live session's, each as it arrives (:meth:`NmeaOut.fix_arrived`); the receiver's own
    values (a GGA's satellites and HDOP as received), empty when there is no such fix or it
    gives none.
Transports (threads, not asyncio)
    The pipeline is synchronous and runs in the caller's thread; every output (each TCP client,
    the serial port) has a bounded queue of epochs and its own sending thread, so a slow or gone
    reader never blocks :meth:`NmeaOut.write`: when its queue is full the epoch is dropped for
    that output and counted (``dropped_epochs``).  The TCP server is the standard library's
    :class:`socketserver.ThreadingTCPServer` (a thread per client); the serial port is pyserial's
    (a real port at ``baud``, or a pseudo-terminal).  :meth:`NmeaOut.close` stops both and joins
    every thread.
"""

import math
import queue
import socket
import socketserver
import threading
from bisect import bisect_right

import numpy as np
import serial

from hybridnav.board import nmea_epochs
from hybridnav.board.nmea_epochs import (  # noqa: F401  (the one set of epoch rules, shared with the board)
    GEOID_SEPARATION_M,
    GRID_TOLERANCE_S,
    MINUTE_DECIMALS,
    QUALITY_DEAD_RECKONING,
    QUALITY_GPS,
    split_tod,
)
from hybridnav.core.stream import ROW_LAT, ROW_LON, ROW_SIZE, ROW_T, ROW_UPDATE

SEND_BUFFER_BYTES = 16384  # kernel send buffer per TCP client: with the queue, what a client may hold back
STOP_POLL_S = 0.2  # how often an idle sending thread looks for the stop


class NmeaOutError(RuntimeError):
    """An output cannot start (address in use, no such serial port ...)."""


class RateGrid:
    """Picks one row per epoch of a ``rate_hz`` grid from rows in time order, across blocks.

    Parameters
    ----------
    rate_hz : float
        Epochs per second of solution time (> 0).
    """

    def __init__(self, rate_hz):
        if not rate_hz > 0:
            raise ValueError("rate_hz: %r, expected > 0" % (rate_hz,))
        self.rate_hz = float(rate_hz)
        self._last_epoch = None

    def pick(self, t_s):
        """Indices of the rows of ``t_s`` (seconds, increasing) that open a new epoch."""
        t_s = np.asarray(t_s, dtype=float)
        if not len(t_s):
            return np.zeros(0, dtype=np.int64)
        epoch = np.floor((t_s + GRID_TOLERANCE_S) * self.rate_hz).astype(np.int64)
        previous = np.empty_like(epoch)
        previous[0] = epoch[0] - 1 if self._last_epoch is None else self._last_epoch
        previous[1:] = epoch[:-1]
        self._last_epoch = int(epoch[-1])
        return np.flatnonzero(epoch > previous)


def epoch_fix(row, dead_reckoning, num_sats=None, hdop=None):
    """The :class:`~hybridnav.sensors.records.GnssFix` one solution row (``ROW_SIZE`` array) is sent
    as: :func:`hybridnav.board.nmea_epochs.epoch_fix` (quality 6, mode ``E``, when ``dead_reckoning``;
    ``num_sats``, ``hdop`` of the last GNSS fix)."""
    values = [float(v) for v in row]
    return nmea_epochs.epoch_fix(values, 0, values[ROW_T], dead_reckoning, num_sats, hdop)


def epoch_sentences(fix, vtg=True, talker="GP"):
    """RMC + GGA (+ VTG, by default here) of one epoch, as the bytes sent
    (:func:`hybridnav.board.nmea_epochs.epoch_sentences`)."""
    return nmea_epochs.epoch_sentences(fix, vtg, talker)


class Outlet:
    """One reader's bounded queue of epochs and the loop that sends them.

    :meth:`offer` never blocks: a full queue drops the epoch and counts it.  :meth:`pump` runs in
    the reader's own thread until :meth:`stop` or a send error (the reader is gone).
    """

    def __init__(self, label, queue_epochs):
        self.label = label
        self._queue = queue.Queue(maxsize=queue_epochs)
        self._stopping = threading.Event()
        self.sent_epochs = 0
        self.dropped_epochs = 0
        self.error = None

    @property
    def open(self):
        return not self._stopping.is_set()

    def offer(self, data):
        """Queue one epoch's bytes; False (counted) when the queue is full or the reader is gone."""
        if not self.open:
            self.dropped_epochs += 1
            return False
        try:
            self._queue.put_nowait(data)
        except queue.Full:
            self.dropped_epochs += 1
            return False
        return True

    def pump(self, send):
        """Send queued epochs with ``send(bytes)`` until stopped or ``send`` raises OSError."""
        while not self._stopping.is_set():
            try:
                data = self._queue.get(timeout=STOP_POLL_S)
            except queue.Empty:
                continue
            try:
                send(data)
            except (OSError, serial.SerialException) as exc:
                self.error = str(exc)
                self._stopping.set()
                return
            self.sent_epochs += 1

    def stop(self):
        self._stopping.set()

    def stats(self):
        return {"output": self.label, "sent_epochs": self.sent_epochs, "dropped_epochs": self.dropped_epochs,
                "error": self.error}


class _ClientHandler(socketserver.BaseRequestHandler):
    def handle(self):
        self.server.serve_client(self.request, self.client_address)


class TcpServer(socketserver.ThreadingTCPServer):
    """NMEA to every TCP client that connects (a thread and an :class:`Outlet` each).

    Parameters
    ----------
    address : tuple
        ``(host, port)``; port 0 takes a free port (:attr:`port` tells which).
    queue_epochs : int
        Epochs queued per client before new ones are dropped for it.
    """

    allow_reuse_address = True
    daemon_threads = False
    block_on_close = True  # server_close() joins the client threads

    def __init__(self, address, queue_epochs):
        self.queue_epochs = queue_epochs
        self._lock = threading.Lock()
        self._clients = {}  # socket -> Outlet
        self.finished = []  # stats of the clients gone
        try:
            super().__init__(address, _ClientHandler)
        except OSError as exc:
            raise NmeaOutError("nmea_out.tcp: cannot listen on %s:%d: %s" % (address[0], address[1],
                                                                               exc.strerror or exc)) from None
        self._thread = threading.Thread(target=self.serve_forever, kwargs={"poll_interval": STOP_POLL_S},
                                        name="nmea-out-tcp", daemon=True)
        self._thread.start()

    @property
    def port(self):
        return self.server_address[1]

    def serve_client(self, sock, client_address):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
        outlet = Outlet("tcp %s:%d" % client_address[:2], self.queue_epochs)
        with self._lock:
            self._clients[sock] = outlet
        try:
            outlet.pump(sock.sendall)
        finally:
            with self._lock:
                del self._clients[sock]
                self.finished.append(outlet.stats())

    def offer(self, data):
        with self._lock:
            outlets = list(self._clients.values())
        for outlet in outlets:
            outlet.offer(data)

    def clients(self):
        """Stats of the clients connected now."""
        with self._lock:
            return [o.stats() for o in self._clients.values()]

    def close(self):
        """Stop accepting, end every client (a sender blocked on a full socket too), join the threads."""
        self.shutdown()
        with self._lock:
            items = list(self._clients.items())
        for sock, outlet in items:
            outlet.stop()
            try:
                sock.shutdown(socket.SHUT_RDWR)  # unblocks a sendall to a client that does not read
            except OSError:
                pass
        self.server_close()
        self._thread.join()


class SerialOutput:
    """NMEA to a serial port or pseudo-terminal (pyserial), from its own thread.

    Parameters
    ----------
    port : str
        ``/dev/ttyUSB0``, ``/dev/pts/7`` or a pyserial URL.
    baud : int
    queue_epochs : int
    """

    def __init__(self, port, baud, queue_epochs):
        try:
            # blocking writes in the output's own thread; close() cancels one blocked on a reader that stopped
            self._port = serial.serial_for_url(port, baudrate=baud, write_timeout=None)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise NmeaOutError("nmea_out.serial: cannot open %r: %s" % (port, exc)) from None
        self.outlet = Outlet("serial %s" % port, queue_epochs)
        self._thread = threading.Thread(target=self.outlet.pump, args=(self._port.write,),
                                        name="nmea-out-serial", daemon=True)
        self._thread.start()

    def offer(self, data):
        self.outlet.offer(data)

    def close(self):
        self.outlet.stop()
        if hasattr(self._port, "cancel_write"):
            self._port.cancel_write()
        self._thread.join()
        self._port.close()


class NmeaOut:
    """The sink: one solution's rows -> NMEA epochs on TCP and/or a serial port.

    Parameters
    ----------
    solution : str
        The solution served (``"<imu>-<model>"``); rows of other solutions are ignored.
    rate_hz : float
    tcp : tuple or None
        ``(host, port)`` to listen on.
    serial_port : str or None
    baud : int
    vtg : bool
        Send VTG after RMC and GGA.
    dead_reckoning_after_s : float
        Longest time without a GNSS update that is still a GNSS fix (quality 1).
    queue_epochs : int
        Per output.
    record : bool
        Keep every epoch sent as :attr:`epochs` (``(t_s, lat_deg, lon_deg, quality)``), for a check.

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, solution, rate_hz=5.0, tcp=None, serial_port=None, baud=4800, vtg=True,
                 dead_reckoning_after_s=2.0, queue_epochs=50, record=False):
        self.solution = solution
        self.vtg = vtg
        self.dead_reckoning_after_s = float(dead_reckoning_after_s)
        self.grid = RateGrid(rate_hz)
        self._last_update_t_s = -math.inf
        self._fix_t_s = []
        self._fix_sats_hdop = []
        self.epochs = [] if record else None
        self.epoch_count = 0
        self.tcp = None
        self.serial = None
        self._closed = False
        try:
            if tcp is not None:
                self.tcp = TcpServer(tcp, queue_epochs)
            if serial_port is not None:
                self.serial = SerialOutput(serial_port, baud, queue_epochs)
        except NmeaOutError:
            self.close()
            raise

    @classmethod
    def from_scenario(cls, settings, record=False):
        """From the scenario's ``[nmea_out]`` table (:class:`hybridnav.scenario.NmeaOut`)."""
        return cls(settings.solution, settings.rate_hz, settings.tcp_address, settings.serial, settings.baud,
                   settings.vtg, settings.dead_reckoning_after_s, settings.queue_epochs, record)

    def add_fixes(self, fixes):
        """GNSS fixes (any order; those without time are skipped): their satellites and HDOP go out."""
        timed = sorted((f.t_s, f.num_sats, f.hdop) for f in fixes if f.t_s is not None)
        self._fix_t_s = [t for t, _n, _h in timed]
        self._fix_sats_hdop = [(n, h) for _t, n, h in timed]

    def fix_arrived(self, fix):
        """One GNSS fix as it arrives (a live session, a paced run): its satellites and HDOP go out
        with the epochs at and after its time.  Fixes older than the last one at or before the
        last update are let go (no later epoch asks for them), so the table stays short."""
        if fix.t_s is None:
            return
        k = bisect_right(self._fix_t_s, fix.t_s)
        if k and self._fix_t_s[k - 1] == fix.t_s:  # already known (a paced run gives the log's fixes first too)
            self._fix_sats_hdop[k - 1] = (fix.num_sats, fix.hdop)
        else:
            self._fix_t_s.insert(k, fix.t_s)
            self._fix_sats_hdop.insert(k, (fix.num_sats, fix.hdop))
        unused = bisect_right(self._fix_t_s, self._last_update_t_s) - 1
        if unused > 0:
            del self._fix_t_s[:unused]
            del self._fix_sats_hdop[:unused]

    def _sats_hdop_before(self, t_s):
        k = bisect_right(self._fix_t_s, t_s)
        return self._fix_sats_hdop[k - 1] if k else (None, None)

    def write(self, solution_name, rows):
        """The pipeline's sink call: send an epoch for every grid time the rows reach."""
        if solution_name != self.solution:
            return
        rows = np.asarray(rows).reshape(-1, ROW_SIZE)
        t_s = rows[:, ROW_T]
        updated_t_s = np.where(rows[:, ROW_UPDATE] == 1.0, t_s, -math.inf)
        last_update_t_s = np.maximum.accumulate(np.maximum(updated_t_s, self._last_update_t_s))
        for i in self.grid.pick(t_s):
            self._send(rows[i], float(last_update_t_s[i]))
        if len(rows):
            self._last_update_t_s = float(last_update_t_s[-1])

    def _send(self, row, last_update_t_s):
        if not (math.isfinite(row[ROW_LAT]) and math.isfinite(row[ROW_LON])):
            return
        t_s = float(row[ROW_T])
        dead_reckoning = t_s - last_update_t_s > self.dead_reckoning_after_s
        num_sats, hdop = self._sats_hdop_before(last_update_t_s if dead_reckoning else t_s)
        fix = epoch_fix(row, dead_reckoning, num_sats, hdop)
        data = epoch_sentences(fix, self.vtg)
        self.epoch_count += 1
        if self.epochs is not None:
            self.epochs.append((t_s, fix.lat_deg, fix.lon_deg, fix.fix_quality))
        for output in (self.tcp, self.serial):
            if output is not None:
                output.offer(data)

    def stats(self):
        """``{"epochs": n, "outputs": [per output: sent_epochs, dropped_epochs, error]}``."""
        outputs = []
        if self.tcp is not None:
            outputs += self.tcp.finished + self.tcp.clients()
        if self.serial is not None:
            outputs.append(self.serial.outlet.stats())
        return {"epochs": self.epoch_count, "outputs": outputs}

    def close(self):
        """Stop every output and join its threads (epochs still queued are not sent); once."""
        if self._closed:
            return
        self._closed = True
        if self.tcp is not None:
            self.tcp.close()
        if self.serial is not None:
            self.serial.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
