"""The sources of a run: every input a scenario can name, as IMU sample rows and GNSS fixes.

An IMU source (:class:`ImuSource`) yields blocks of IMU sample rows (``IM_*`` of
:mod:`hybridnav.core.stream`) in time order, in vehicle axes (the scenario's mounting and
misalignment applied to the rates, the specific force and the AHRS attitude), on the GNSS
clock (``time_offset_s`` added), with the odometer speed where there is one (a file, the log's
column, or the wheel vibration: :class:`VibrationOdometer`) and, when the
scenario asks for it or the seed's filter needs angles a raw IMU does not give, Euler angles
computed by our AHRS (the Mahony filter the simulator models: :mod:`hybridnav.core.mahony`).
Before any of that, every source's rows pass the scenario's data-quality policy
(``[imu.data_quality]``, :mod:`hybridnav.runner.quality`): bad times, gaps, non-finite,
out-of-range and stale samples, each counted with its first lines (:attr:`ImuSource.quality`).
Each source also iterates as :class:`~hybridnav.sensors.records.ImuSample` records
(:meth:`ImuSource.records`) for a consumer that takes one at a time.

+--------------------+------------------------------------------------------------------------+
| ``format``          | reader                                                                 |
+====================+========================================================================+
| ``generic``         | the generic IMU CSV in the user's units (:func:`hybridnav.io.csv_formats.iter_imu_csv`) |
| ``raw_timetag``     | a raw CSV + RTKLIB TIMETAG (:func:`hybridnav.sensors.imu_log.iter_imu_log`)   |
| ``rosbag``          | ``sensor_msgs/Imu`` of a ROS 1 / ROS 2 bag (:func:`hybridnav.sensors.rosbag.read_imu_topic`) |
| a ``preset``        | the simulator (raw and AHRS output at once)                             |
+--------------------+------------------------------------------------------------------------+

A GNSS source (:func:`read_gnss`) gives every fix of the log as records (GNSS-rate data is held
whole: about 1 MB per 10 min): an NMEA log (RMC speed and course are the velocity), a generic
GNSS CSV (positions only get the filters' documented default sigmas), an RTKLIB ``.pos``, a ROS
bag's ``NavSatFix`` (+ ``TwistStamped``), or the simulated receiver's NMEA text (decoded by our
own reader, as a real receiver's log would be).

Errors: :class:`RunError` names the scenario key, the file (and line) and why.
"""

import math

import numpy as np

from hybridnav.core.constants import STANDARD_GRAVITY_MPS2

from hybridnav.core import mahony
from hybridnav.core.rotation import EULER_CODES, dcm_from_euler, euler_device_to_ned, euler_from_dcm
from hybridnav.core.stream import IM_ACC, IM_EULER, IM_GYRO, IM_SIZE, IM_SPEED, IM_STALE, IM_T
from hybridnav.fusion.rows import imu_rows_from_columns
from hybridnav.io.csv_formats import (
    FormatError,
    CsvFormat,
    iter_imu_csv,
    last_imu_row_t_s,
    read_csv,
    read_gnss_csv,
)
from hybridnav.io.records_columns import gnss_columns_from_fixes, gnss_columns_from_pos, gnss_fixes_from_columns
from hybridnav.runner.quality import DataQualityError, StreamQuality, first_time_s
from hybridnav.sensors.imu_log import ImuLogError, iter_imu_log, mounting_angles_deg, mounting_dcm, read_imu_log
from hybridnav.sensors.nmea import NmeaError, decode_bytes
from hybridnav.sensors.records import ImuSample
from hybridnav.sensors.rtklib import RtklibFormatError, gpst_to_utc, iter_pos_fixes, read_pos
from hybridnav.sensors.sources import NmeaFileSource, SourceError
from hybridnav.sensors.time_offset import TimeOffsetError, estimate_time_offset
from hybridnav.sensors.wheel_vibration import (DEFAULT_WEIGHTS, TUNABLE_PARAMETERS, WheelVibrationError,
                                               WheelVibrationEstimator)

#: Rows per chunk of an IMU log read by a run (about 1 MB of rows).
CHUNK_ROWS = 8192
#: Largest |clock scale - 1| a run accepts between a raw log's counters and its TIMETAG (1 %).
MAX_CLOCK_SCALE_ERROR = 0.01
#: The odometer CSV: ``t_s`` and ``speed_mps``.
ODOMETER_CSV = CsvFormat("odometer CSV", required=("t_s", "speed_mps"), key=("t_s", "speed_mps"))


class RunError(ValueError):
    """An input of a run cannot be used; the message names the file (and line) and why."""


def count_lines(path, block_bytes=1 << 20):
    """The lines of a text file (``\\n``-ended; a last line without one counts), read in blocks of
    ``block_bytes``: a log's progress total before its chunks are read (one pass over the bytes,
    no parsing: docs/performance.md)."""
    n = 0
    last = b"\n"
    with open(path, "rb") as fh:
        while block := fh.read(block_bytes):
            n += block.count(b"\n")
            last = block[-1:]
    return n + (last != b"\n")


def _median_rate_hz(t_s):
    t = np.asarray(t_s, dtype=float)
    t = t[np.isfinite(t)]
    if len(t) < 2:
        return None
    d = np.diff(t)
    d = d[d > 0]
    return None if not len(d) else float(1.0 / np.median(d))


class Mounting:
    """The IMU-to-vehicle rotation of a scenario IMU (``mounting_deg`` + ``misalignment_deg``, summed angle
    by angle as GNSS_IMU does: :func:`hybridnav.sensors.imu_log.mounting_angles_deg`)."""

    def __init__(self, imu):
        self.angles_deg = mounting_angles_deg(imu.mounting_deg, imu.misalignment_deg)
        self.identity = all(a == 0.0 for a in self.angles_deg)
        self.C_vehicle_imu = mounting_dcm(*self.angles_deg)

    def apply(self, rows, euler_convention):
        """Rows in vehicle axes (in place): rates and specific force ``C_vi v``, the AHRS attitude
        ``C_n,vehicle = C_n,imu C_vi^T`` (in the device's ``euler_convention``, kept)."""
        if self.identity:
            return rows
        c = self.C_vehicle_imu
        rows[:, IM_ACC:IM_ACC + 3] = rows[:, IM_ACC:IM_ACC + 3] @ c.T
        rows[:, IM_GYRO:IM_GYRO + 3] = rows[:, IM_GYRO:IM_GYRO + 3] @ c.T
        e = rows[:, IM_EULER:IM_EULER + 3]
        code = EULER_CODES[euler_convention]
        for i in np.flatnonzero(np.all(np.isfinite(e), axis=1)):
            r, p, y = euler_device_to_ned(code, *e[i])
            cn = np.array(dcm_from_euler(r, p, y)).reshape(3, 3) @ c.T
            e[i] = euler_device_to_ned(code, *euler_from_dcm(tuple(cn.ravel())))  # its own inverse: back
        return rows


class ComputedAhrs:
    """Our AHRS on a raw IMU's rows, streaming (the state carried across blocks): NED ZYX angles,
    magnetic yaw (:func:`hybridnav.core.mahony.mahony_run`); without a magnetometer the yaw is the
    gyro integrated from 0 at the first sample."""

    def __init__(self, kp_radps, ki_radps2):
        self.kp = float(kp_radps)
        self.ki = float(ki_radps2)
        self.state = np.zeros(mahony.STATE_SIZE)

    def restart(self):
        """Start again from the state of a first sample (a split of the log)."""
        self.state = np.zeros(mahony.STATE_SIZE)

    def apply(self, rows, mag):
        n = len(rows)
        t = np.ascontiguousarray(rows[:, IM_T])
        gyro = np.ascontiguousarray(rows[:, IM_GYRO:IM_GYRO + 3])
        acc = np.ascontiguousarray(rows[:, IM_ACC:IM_ACC + 3])
        m = np.full((n, 3), np.nan) if mag is None else np.ascontiguousarray(mag, dtype=float)
        out = np.full((n, 3), np.nan)
        mahony.mahony_run(self.state, t, gyro, acc, m, 0, n, self.kp, self.ki, 1.0, out)
        rows[:, IM_EULER:IM_EULER + 3] = out
        return rows


class ImuSource:
    """What every IMU source has: ``name``, ``euler_convention`` of its angles, ``has_ahrs`` (the
    rows carry AHRS angles), ``ahrs_computed``, ``rate_hz``, ``t_first_s``, ``t_last_s`` (from the
    file's tail until read, then the last sample's), ``max_rows`` (a bound on the rows it yields,
    known before they are read: the progress total of a run), ``blocks()`` and :meth:`stats`."""

    #: The source's samples are lines of a text file (data-quality findings name lines, else sample indices).
    has_lines = False

    def __init__(self, scenario, k, imu):
        self.k = k
        self.imu = imu
        self.name = imu.name
        self.euler_convention = imu.euler_convention
        self.mounting = Mounting(imu)
        self.ahrs_computed = False
        self.device_euler_convention = None  # set when our AHRS replaces the device's angles
        self.odometer = None
        if imu.odometer.file is not None:
            self.odometer = _read_odometer(scenario, k, imu)
        self.wheel_speed = None  # the vibration speedometer (made at the first rows: it needs rate_hz)
        self._ahrs = None
        self.n_rows = 0
        self.quality = None  # the data-quality policy on the stream (blocks())
        self.path = None

    def _wants_ahrs(self, has_device_ahrs):
        """Decide where the angles come from (``imu.ahrs``); True when ours must compute them."""
        mode = self.imu.ahrs
        need = bool(self.imu.filter.ahrs9_models) or self.imu.filter.ins15.ahrs_aiding != "off"
        if mode == "computed" or (mode == "auto" and need and not has_device_ahrs):
            self._ahrs = ComputedAhrs(self.imu.ahrs_kp_radps, self.imu.ahrs_ki_radps2)
            self.ahrs_computed = True
            self.device_euler_convention = self.euler_convention  # the angles a saved log holds
            self.euler_convention = "ned"
            return True
        return False

    def _check_gravity(self, acc_mps2):
        """The first chunk of a log whose units the user states: the median specific-force magnitude
        must be of gravity's order (0.5 to 2 g), else the accelerations are in another unit."""
        f = np.linalg.norm(acc_mps2, axis=1)
        f = f[np.isfinite(f)]
        if not len(f):
            return
        med = float(np.median(f))
        if not 0.5 * STANDARD_GRAVITY_MPS2 <= med <= 2.0 * STANDARD_GRAVITY_MPS2:
            hint = ("read in g? the file's accelerations look like m/s^2: units = { acc = \"mps2\" }"
                    if med > 2.0 * STANDARD_GRAVITY_MPS2 else
                    "the file's accelerations look like g: units = { acc = \"g\" } (or name the columns acc_*_g)")
            raise RunError("imu[%d].file: %s: the median specific force of the first %d samples is %.3g m/s^2, "
                           "expected about %.2f (gravity): %s" % (self.k, self.path, len(f), med,
                                                                  STANDARD_GRAVITY_MPS2, hint))

    def _finish_rows(self, rows, mag=None):
        rows = self.mounting.apply(rows, self.euler_convention)
        if self._ahrs is not None:
            if not self.mounting.identity and mag is not None:
                mag = mag @ self.mounting.C_vehicle_imu.T
            self._ahrs.apply(rows, mag)
        if self.odometer is not None:
            t_odo, v_odo = self.odometer
            i = np.searchsorted(t_odo, rows[:, IM_T], side="right") - 1
            ok = (i >= 0)
            age = np.where(ok, rows[:, IM_T] - t_odo[np.maximum(i, 0)], np.inf)
            use = ok & (age <= self.imu.odometer.max_age_s)
            rows[:, IM_SPEED] = np.where(use, v_odo[np.maximum(i, 0)], np.nan)
        self.n_rows += len(rows)
        if self.imu.odometer.source == "vibration":
            if self.wheel_speed is None:
                self.wheel_speed = VibrationOdometer(self.imu, self.rate_hz, self.k)
            rows = self.wheel_speed.fill(rows)
        return rows

    def _angles_used(self):
        """The filters use the rows' angles from the device (not ours): a non-finite one is a bad sample."""
        used = bool(self.imu.filter.ahrs9_models) or self.imu.filter.ins15.ahrs_aiding != "off"
        return self.has_ahrs and not self.ahrs_computed and used

    def _raw_blocks(self):
        """``(rows, indices, rejected)`` in file order: rows ``(N, IM_SIZE [+ 3 magnetometer])`` before
        mounting, their 1-based file lines (or 0-based sample indices), the reader's rejected
        lines since the last block as ``(line, rule, detail)``."""
        raise NotImplementedError

    def blocks(self):
        """Blocks of IMU sample rows, the data-quality policy applied (:mod:`hybridnav.runner.quality`),
        in vehicle axes, with the AHRS and the odometer (:meth:`segments` without the segment)."""
        for rows, _segment in self.segments():
            yield rows

    def segments(self):
        """``(rows, segment)``: the blocks of :meth:`blocks` cut at the splits of the log
        (``gap_action = "split"``, :meth:`hybridnav.runner.quality.StreamQuality.segments`), ``segment``
        0, 1, ...; our AHRS starts again at each split, as at the first sample."""
        where = "imu[%d].file: %s" % (self.k, self.path) if self.path is not None else "imu[%d] (%s)" % (
            self.k, self.name)
        self.quality = StreamQuality(self.imu.data_quality, 1.0 / self.rate_hz, where,
                                     "imu[%d].data_quality" % self.k, self._angles_used(), self.has_lines)
        segment = 0
        try:
            for rows, k in self.quality.segments(self._raw_blocks()):
                if k != segment and self._ahrs is not None:
                    self._ahrs.restart()
                if k != segment and self.wheel_speed is not None:
                    held = self.wheel_speed.flush()
                    if len(held):
                        yield held, segment
                    self.wheel_speed.estimator.restart()
                segment = k
                mag = np.ascontiguousarray(rows[:, IM_SIZE:]) if rows.shape[1] > IM_SIZE else None
                out = self._finish_rows(np.ascontiguousarray(rows[:, :IM_SIZE]), mag)
                if len(out):
                    self.t_last_s = float(out[-1, IM_T])
                    yield out, segment
            if self.wheel_speed is not None:
                held = self.wheel_speed.flush()
                if len(held):
                    self.t_last_s = float(held[-1, IM_T])
                    yield held, segment
        except DataQualityError as exc:
            raise RunError(str(exc)) from None

    def records(self):
        """The rows as :class:`ImuSample` records (``device`` the IMU name), one at a time."""
        for rows in self.blocks():
            for r in rows:
                def v(x):
                    return None if not math.isfinite(x) else float(x)
                yield ImuSample(t_s=v(r[IM_T]), acc_x_mps2=v(r[IM_ACC]), acc_y_mps2=v(r[IM_ACC + 1]),
                                acc_z_mps2=v(r[IM_ACC + 2]), gyro_x_radps=v(r[IM_GYRO]),
                                gyro_y_radps=v(r[IM_GYRO + 1]), gyro_z_radps=v(r[IM_GYRO + 2]),
                                roll_rad=v(r[IM_EULER]), pitch_rad=v(r[IM_EULER + 1]), yaw_rad=v(r[IM_EULER + 2]),
                                speed_mps=v(r[IM_SPEED]), stale=bool(r[IM_STALE] == 1.0), device=self.name)

    def stats(self):
        """``(run.json stats key, entry)``."""
        return None, None

    def wheel_vibration_stats(self):
        """The vibration speedometer's counts (run.json ``stats.wheel_vibration``), None without one."""
        return None if self.wheel_speed is None else self.wheel_speed.stats()

    def notes(self):
        """Remarks for run.json about how the samples were made."""
        out = []
        odo = self.imu.odometer
        if odo.source == "vibration":
            delay_s = 0.5 * (round(odo.vibration_window_s * self.rate_hz) - 1) / self.rate_hz
            head = ("imu %s: odometer from the wheel vibration (circumference %g m, windows of %g s every %g s; "
                    "stats.wheel_vibration): " % (self.name, odo.wheel_circumference_m, odo.vibration_window_s,
                                                  odo.vibration_hop_s))
            if odo.vibration_stamp == "centre":
                out.append(head + "each estimate on the row at its window's centre, the rows held back %.3f s "
                                  "(the filter reads the IMU that far ahead; odometer delay 0)" % delay_s)
            else:
                out.append(head + "each estimate describes its window's centre, %.3f s before the row it is "
                                  "used on (the odometer's delay)" % delay_s)
        if self.ahrs_computed:
            out.append("imu %s: AHRS angles computed by our AHRS (Mahony, kp %g rad/s, ki %g rad/s^2)%s"
                       % (self.name, self.imu.ahrs_kp_radps, self.imu.ahrs_ki_radps2,
                          "" if self.has_mag else ", without a magnetometer: the yaw is the gyro integrated from 0 "
                          "at the first sample (no true heading for the seed's filter)"))
        return out


class VibrationOdometer:
    """``[imu.odometer] source = "vibration"``: the wheel-vibration speedometer
    (:class:`hybridnav.sensors.wheel_vibration.WheelVibrationEstimator`) on the rows in vehicle axes.
    Each estimate fills ``IM_SPEED`` for one constraint interval (``[imu.filter.ins15]
    constraint_interval_s``: the ins15 filter reads the speed on its constraint grid, so each
    estimate meets one grid sample), NaN elsewhere, from the row given by ``vibration_stamp``:

    - ``"available"``: the row that completes its window (causal; the speed is ``delay_s`` old);
    - ``"centre"``: the row at its window's centre, the time it describes: the rows are held back
      by ``delay_s`` (plus two sample periods) until the windows centred on them are done, so the
      filter sees each sample with the IMU's next ``delay_s`` already read (a log run: no clock).

    :meth:`fill` returns the rows to pass on, :meth:`flush` the rows still held (at a split, at the end)."""

    def __init__(self, imu, rate_hz, k=0):
        odo = imu.odometer
        settings = {name: getattr(odo, "vibration_" + name) for name in TUNABLE_PARAMETERS}
        if settings["weights"] is None:
            settings["weights"] = DEFAULT_WEIGHTS
        try:
            self.estimator = WheelVibrationEstimator(odo.wheel_circumference_m, rate_hz, **settings)
        except WheelVibrationError as exc:
            key = exc.parameter if exc.parameter == "wheel_circumference_m" else "vibration_" + exc.parameter
            message = str(exc)
            message = message[len(exc.parameter):] if message.startswith(exc.parameter) else ": " + message
            raise RunError("imu[%d].odometer.%s%s (the IMU at %g Hz)" % (k, key, message, rate_hz)) from None
        self.hold_s = float(imu.filter.ins15.constraint_interval_s)
        self.at_centre = odo.vibration_stamp == "centre"
        self._lookback_s = self.estimator.delay_s + 2.0 / float(rate_hz)
        self._held_rows = np.zeros((0, IM_SIZE))
        self._held = None  # (t_from_s, speed_mps) of the last estimate

    @property
    def delay_s(self):
        """How much older than the row it is on an estimate is: half a window with ``"available"``, 0
        with ``"centre"`` [s]."""
        return 0.0 if self.at_centre else self.estimator.delay_s

    def fill(self, rows):
        """The rows to pass on, ``IM_SPEED`` filled: each estimate on the rows in [its row, + hold_s)."""
        est = self.estimator.push(rows)
        rows[:, IM_SPEED] = np.nan
        if self.at_centre:
            rows = np.vstack([self._held_rows, rows])
        t = rows[:, IM_T]
        t_from = est.t_centre_s if self.at_centre else est.t_available_s
        held = [self._held] if self._held is not None else []
        for t_from_s, speed_mps in held + list(zip(t_from, est.speed_mps)):
            use = (t >= t_from_s) & (t < t_from_s + self.hold_s)
            rows[use, IM_SPEED] = speed_mps
        if len(est):
            self._held = (float(t_from[-1]), float(est.speed_mps[-1]))
        if not self.at_centre or not len(rows):
            return rows
        # a later window's centre is after the last row minus the lookback: the rows before it are done
        keep = t >= t[-1] - self._lookback_s
        self._held_rows = rows[keep]
        return rows[~keep]

    def flush(self):
        """The rows still held back (``"centre"``), to pass on at a split or at the end."""
        rows, self._held_rows = self._held_rows, np.zeros((0, IM_SIZE))
        return rows

    def stats(self):
        out = self.estimator.stats()
        out["stamp"] = "centre" if self.at_centre else "available"
        out["odometer_delay_s"] = self.delay_s
        return out


def _read_odometer(scenario, k, imu):
    path = scenario.resolve_path(imu.odometer.file)
    try:
        table = read_csv(path, ODOMETER_CSV)
    except FormatError as exc:
        raise RunError("imu[%d].odometer.file: %s" % (k, exc)) from None
    return np.asarray(table.columns["t_s"], dtype=float), np.asarray(table.columns["speed_mps"], dtype=float)


class SimImuSource(ImuSource):
    """A simulated IMU: the simulator's columns (raw rates, specific force, magnetometer and the device's
    AHRS angles in its convention, the odometer when the scenario asks for one)."""

    def __init__(self, scenario, k, imu, columns):
        super().__init__(scenario, k, imu)
        self.columns = columns
        self.euler_convention = columns["euler_convention"]
        self.has_mag = True
        self.has_ahrs = True
        self._wants_ahrs(True)
        self.rate_hz = imu.nominal_rate_hz
        self.t_first_s = float(columns["t_s"][0])
        self.t_last_s = float(columns["t_s"][-1])
        self.max_rows = len(columns["t_s"])

    def _raw_blocks(self):
        n = len(self.columns["t_s"])
        for a in range(0, n, 65536):
            cols = {key: v[a:a + 65536] for key, v in self.columns.items() if isinstance(v, np.ndarray)}
            rows = imu_rows_from_columns(cols)
            if self._ahrs is not None:
                rows = np.column_stack([rows] + [cols["mag_%s_ut" % ax] for ax in "xyz"])
            yield rows, np.arange(a, a + len(rows)), ()


class CsvImuSource(ImuSource):
    """A generic IMU CSV (``imu.file``) in the user's units (``imu.columns``, ``imu.units``), read in chunks
    of :data:`CHUNK_ROWS` rows; the first chunk at once (``t_first_s``, the rate from its median
    step when ``imu.rate_hz`` is not given), ``t_last_s`` from the file's tail."""

    has_lines = True

    def __init__(self, scenario, k, imu, chunk_rows=None):
        super().__init__(scenario, k, imu)
        self.path = path = scenario.resolve_path(imu.file)
        try:
            self._chunks = iter_imu_csv(path, chunk_rows=chunk_rows or CHUNK_ROWS, columns=imu.columns or None,
                                        units=imu.units or None, time_offset_s=float(imu.time_offset_s),
                                        time_rule=False)  # the data-quality policy judges the times
            names = self._chunks.names
            self._first = next((c for c in self._chunks if len(c)), None)
            last = last_imu_row_t_s(path, imu.columns or None, imu.units or None, float(imu.time_offset_s))
        except FormatError as exc:
            raise RunError("imu[%d].file: %s" % (k, exc)) from None
        if self._first is None:
            raise RunError("imu[%d].file: %s: no usable IMU rows (%s)" % (k, path, self._chunks.report.summary()))
        c = self._first.columns
        self._check_gravity(np.column_stack([c["acc_%s_mps2" % a] for a in "xyz"]))
        self.has_ahrs = all(c in names for c in ("roll_rad", "pitch_rad", "yaw_rad"))
        self.has_mag = all(("mag_%s_ut" % a) in names for a in "xyz")
        self._wants_ahrs(self.has_ahrs)
        if imu.ahrs == "device" and not self.has_ahrs:
            raise RunError("imu[%d].file: %s: ahrs = 'device' but the file has no roll_rad, pitch_rad, yaw_rad "
                           "columns (docs/formats.md, generic IMU CSV)" % (k, path))
        if imu.filter.ahrs9_models and not (self.has_ahrs or self.ahrs_computed):
            raise RunError("imu[%d].file: %s: no AHRS angles for the seed's filter" % (k, path))
        t = self._first.columns["t_s"]
        self.rate_hz = imu.rate_hz if imu.rate_hz is not None else (_median_rate_hz(t) or 50.0)
        self.t_first_s = first_time_s(t, imu.data_quality.outlier_lookahead,
                                      imu.data_quality.max_gap_periods / self.rate_hz)
        if self.t_first_s is None:
            raise RunError("imu[%d].file: %s: no sample time in the first %d rows" % (k, path, len(t)))
        self._n_rejected_seen = 0
        self.t_last_s = float(last) if last is not None else float(t[-1])
        self.max_rows = count_lines(path) - 1  # the header; blank and rejected lines make it a bound

    def _reader_rejected(self):
        """The reader's rejected lines since the last call, as ``(line, rule, detail)``."""
        new = self._chunks.report.rejected[self._n_rejected_seen:]
        self._n_rejected_seen += len(new)
        return [(r.line, "nonfinite" if r.reason == "non_finite" else "unreadable",
                 "%s: %s" % (r.reason.replace("_", " "), r.detail)) for r in new]

    def _raw_blocks(self):
        try:
            chunk, self._first = self._first, None
            while chunk is not None:
                if len(chunk):
                    cols = dict(chunk.columns)
                    if self._ahrs is not None:
                        for c in ("roll_rad", "pitch_rad", "yaw_rad"):
                            cols.pop(c, None)
                    rows = imu_rows_from_columns(cols)
                    if self._ahrs is not None and self.has_mag:
                        rows = np.column_stack([rows] + [cols["mag_%s_ut" % a] for a in "xyz"])
                    yield rows, chunk.lines, self._reader_rejected()
                chunk = next(self._chunks, None)
        except FormatError as exc:
            raise RunError("imu[%d].file: %s" % (self.k, exc)) from None
        yield np.empty((0, IM_SIZE)), np.empty(0, dtype=np.int64), self._reader_rejected()

    def stats(self):
        report = self._chunks.report
        return "imu_csv", {
            "file": str(self.path), "rows": report.n_rows, "accepted": report.n_accepted,
            "rejected": {r: n for r, n in report.counts.items() if n},
            "first_rejected": [{"line": r.line, "reason": r.reason, "detail": r.detail} for r in report.rejected[:20]],
            "summary": report.summary(), "rate_hz": self.rate_hz, "ahrs_computed": self.ahrs_computed,
        }


class RawImuSource(ImuSource):
    """A raw IMU CSV + TIMETAG (``format = "raw_timetag"``) in chunks of :data:`CHUNK_ROWS` rows; stale rows
    flagged.  ``time_offset_s = "estimate"`` (:func:`hybridnav.sensors.time_offset.estimate_time_offset`,
    yaw rate against the GNSS course rate of ``gnss_fixes``) reads the whole log at once."""

    has_lines = True

    def __init__(self, scenario, k, imu, gnss_fixes, chunk_rows=None):
        super().__init__(scenario, k, imu)
        self.path = scenario.resolve_path(imu.file)
        tag = None if imu.tag_file is None else scenario.resolve_path(imu.tag_file)
        self.has_ahrs = False
        self.has_mag = False
        self._wants_ahrs(False)
        self.estimate = None
        angles = self.mounting.angles_deg
        try:
            if imu.time_offset_s == "estimate":
                log = read_imu_log(self.path, tag, time_offset_s=0.0, time_rule=False)
                gyro_z = log.mounted(*angles).gyro_radps[:, 2]
                t_g, vn, ve = _gnss_velocity_columns(gnss_fixes)
                try:
                    est = estimate_time_offset(log.t_s, gyro_z, t_g, vn, ve, imu_valid=~log.stale)
                except TimeOffsetError as exc:
                    raise RunError("imu[%d].time_offset_s = 'estimate': %s" % (k, exc)) from None
                log.t_s = log.t_s + est.offset_s
                self.estimate = est
                self.offset_s = est.offset_s
                self._first, self._rest = log, iter(())
                self.max_rows = len(log)
                self.report = log.report
                self.t_last_s = float(log.t_s[-1])
            else:
                self.offset_s = float(imu.time_offset_s)
                chunks = iter_imu_log(self.path, tag, time_offset_s=self.offset_s,
                                      chunk_rows=chunk_rows or CHUNK_ROWS, time_rule=False)  # the policy's
                self.report = chunks.report
                self._first = next(chunks)
                self._rest = chunks
                self.max_rows = count_lines(self.path)  # no header; bad lines make it a bound
                self.t_last_s = float(gpst_to_utc(self.report.tag_end_gpst_s)) + self.offset_s
        except ImuLogError as exc:
            raise RunError("imu[%d].file: %s" % (k, exc)) from None
        scale = self.report.clock_scale
        if not abs(scale - 1.0) <= MAX_CLOCK_SCALE_ERROR:
            # two clocks differ by ppm (the drive: 257 ppm); a large stretch means the CSV was cut
            # short or the tag is another log's, and every time of the run would be wrong
            raise RunError("imu[%d].file: %s: the CSV's counters and the TIMETAG %s disagree about the log's length "
                           "(clock scale %.6f, more than %g %% from 1): the CSV is cut short or the tag belongs to "
                           "another log" % (k, self.path, self.report.tag_path, scale, 100 * MAX_CLOCK_SCALE_ERROR))
        self.t_first_s = float(self._first.t_s[0])
        self.rate_hz = imu.rate_hz if imu.rate_hz is not None else (_median_rate_hz(self._first.t_s) or 100.0)

    def _rows(self, log):
        rows = np.full((len(log), IM_SIZE), np.nan)
        rows[:, IM_T] = log.t_s
        rows[:, IM_ACC:IM_ACC + 3] = log.acc_mps2
        rows[:, IM_GYRO:IM_GYRO + 3] = log.gyro_radps
        rows[:, IM_STALE] = log.stale
        return rows, log.line, self._reader_rejected()

    def _reader_rejected(self):
        """The reader's bad lines since the last call, as ``(line, rule, detail)`` (read without its counter
        rule: the policy judges the times)."""
        new = self.report.bad_lines[self._n_bad_seen:]
        self._n_bad_seen += len(new)
        return [(b.line, "nonfinite" if b.reason == "non_finite" else "unreadable", b.reason.replace("_", " "))
                for b in new]

    def _raw_blocks(self):
        self._n_bad_seen = 0
        try:
            first, self._first = self._first, None
            yield self._rows(first)
            for log in self._rest:
                yield self._rows(log)
        except ImuLogError as exc:
            raise RunError("imu[%d].file: %s" % (self.k, exc)) from None
        yield np.empty((0, IM_SIZE)), np.empty(0, dtype=np.int64), self._reader_rejected()

    def stats(self):
        rep = self.report
        entry = {
            "file": str(self.path), "tag_file": str(rep.tag_path), "lines": rep.lines, "rows": rep.rows,
            "bad_lines": len(rep.bad_lines),
            "first_bad_lines": [{"line": b.line, "reason": b.reason} for b in rep.bad_lines[:20]],
            "stale_rows": rep.stale_count, "time_jumps": len(rep.time_jumps),
            "first_time_jumps": [{"line": ln, "dt_s": dt} for ln, dt in rep.time_jumps[:20]],
            "median_dt_s": rep.median_dt_s, "clock_scale": rep.clock_scale, "time_offset_s": self.offset_s,
        }
        if self.estimate is not None:
            est = self.estimate
            entry["time_offset_estimate"] = {"offset_s": est.offset_s, "r": est.r, "windows": est.n_samples}
        return "imu_log", entry


class RosbagImuSource(ImuSource):
    """``sensor_msgs/Imu`` messages of a ROS bag (``format = "rosbag"``, ``topic``): FRD specific force and
    rates, the orientation as NED angles where the messages carry one."""

    def __init__(self, scenario, k, imu):
        from hybridnav.sensors.rosbag import RosbagError, read_imu_topic

        super().__init__(scenario, k, imu)
        self.path = scenario.resolve_path(imu.file)
        try:
            cols, self.report = read_imu_topic(self.path, imu.topic, time_rule=False)  # the policy judges times
        except RosbagError as exc:
            raise RunError("imu[%d].file: %s" % (k, exc)) from None
        if not len(cols["t_s"]):
            raise RunError("imu[%d].file: %s: topic %r has no usable message" % (k, self.path, imu.topic))
        t = np.asarray(cols["t_s"], dtype=float) + float(imu.time_offset_s)
        cols = dict(cols, t_s=t)
        self.columns = cols
        self.euler_convention = "ned"
        self.has_ahrs = bool(np.all(np.isfinite(cols["roll_rad"])))
        self.has_mag = False
        self._wants_ahrs(self.has_ahrs)
        if imu.filter.ahrs9_models and not (self.has_ahrs or self.ahrs_computed):
            raise RunError("imu[%d].file: %s: topic %r has no orientation for the seed's filter" % (k, self.path, imu.topic))
        self.rate_hz = imu.rate_hz if imu.rate_hz is not None else (_median_rate_hz(t) or 100.0)
        self.t_first_s = first_time_s(t, imu.data_quality.outlier_lookahead,
                                      imu.data_quality.max_gap_periods / self.rate_hz)
        self.t_last_s = float(t[-1])
        self.max_rows = len(t)

    def _raw_blocks(self):
        from hybridnav.sensors.rosbag import KEPT_REASONS

        for reason, count in self.report["rejected"].items():
            if reason in KEPT_REASONS:
                continue  # the message is kept without the field (an orientation: the nonfinite rule sees it)
            first = [r["index"] for r in self.report["first_rejected"] if r["reason"] == reason]
            self.quality.reader_counted("nonfinite" if reason == "nonfinite" else "unreadable", count, first,
                                        reason.replace("_", " "))
        cols = dict(self.columns)
        index = cols.pop("message_index").astype(np.int64)
        if self._ahrs is not None:
            for c in ("roll_rad", "pitch_rad", "yaw_rad"):
                cols.pop(c, None)
        n = len(cols["t_s"])
        for a in range(0, n, 65536):
            rows = imu_rows_from_columns({key: v[a:a + 65536] for key, v in cols.items()})
            yield rows, index[a:a + 65536], ()

    def stats(self):
        return "rosbag_imu", dict(self.report)


def imu_source(scenario, k, imu, gnss_fixes, sim=None):
    """The :class:`ImuSource` of ``scenario.imus[k]``."""
    if imu.preset is not None:
        return SimImuSource(scenario, k, imu, sim.imu[imu.name])
    if imu.format == "raw_timetag":
        return RawImuSource(scenario, k, imu, gnss_fixes)
    if imu.format == "rosbag":
        return RosbagImuSource(scenario, k, imu)
    return CsvImuSource(scenario, k, imu)


def _gnss_velocity_columns(fixes):
    rows = [(f.t_s, f.vel_north_mps, f.vel_east_mps) for f in fixes if f.t_s is not None]
    a = np.array([[np.nan if v is None else v for v in r] for r in rows]).reshape(-1, 3)
    return a[:, 0], a[:, 1], a[:, 2]


class FixRecords:
    """The fixes of a long log as a sequence that makes its records while it is iterated (RTKLIB
    ``.pos``: a 4 Hz log holds 14,400 fixes an hour, about 1 kB each as records), re-iterable,
    with a length."""

    def __init__(self, make_iter, n):
        self.make_iter = make_iter
        self.n = int(n)

    def __iter__(self):
        return iter(self.make_iter())

    def __len__(self):
        return self.n


class GnssLog:
    """The fixes of a run: ``fixes`` (records), ``columns`` (the GNSS CSV of ``gnss.csv``), ``t_s`` (fix
    times, for the outage schedule), ``skipped`` (fixes without time or position left out of the
    columns), ``stats`` (``(run.json key, entry)`` pairs)."""

    def __init__(self, fixes, columns, skipped, stats):
        self.fixes = fixes
        self.columns = columns
        self.skipped = skipped
        self.stats = stats
        self.t_s = np.array([f.t_s for f in fixes if f.t_s is not None], dtype=float)


def read_gnss(scenario, sim=None):
    """The :class:`GnssLog` of a scenario's ``[gnss]``."""
    if scenario.gnss.source == "sim":
        fixes, nmea_stats = decode_bytes(sim.nmea.encode("ascii"))
        columns, skipped = gnss_columns_from_fixes(fixes)
        return GnssLog(fixes, columns, skipped, [("nmea", dict(nmea_stats.as_dict(), file=None))])
    path = scenario.resolve_path(scenario.gnss.file)
    kind = scenario.gnss.file_kind
    if kind == "pos":
        try:
            pos = read_pos(path)
        except (RtklibFormatError, OSError) as exc:
            raise RunError("gnss.file: %s" % exc) from None
        entry = {"file": str(path), "epochs": len(pos), "bad_lines": len(pos.bad_lines),
                 "first_bad_lines": [{"line": b.line, "reason": b.reason} for b in pos.bad_lines[:20]]}
        return GnssLog(FixRecords(lambda: iter_pos_fixes(pos), len(pos)), gnss_columns_from_pos(pos), 0,
                       [("rtklib_pos", entry)])
    if kind == "csv":
        try:
            table = read_gnss_csv(path)
        except FormatError as exc:
            raise RunError("gnss.file: %s" % exc) from None
        report = table.report
        entry = {"file": str(path), "rows": report.n_rows, "accepted": report.n_accepted,
                 "rejected": {r: n for r, n in report.counts.items() if n},
                 "first_rejected": [{"line": r.line, "reason": r.reason, "detail": r.detail}
                                    for r in report.rejected[:20]],
                 "summary": report.summary()}
        fixes = gnss_fixes_from_columns(table.columns)
        columns, skipped = gnss_columns_from_fixes(fixes)
        return GnssLog(fixes, columns, skipped, [("gnss_csv", entry)])
    if kind == "rosbag":
        from hybridnav.sensors.rosbag import RosbagError, read_gnss_topics

        try:
            fixes, report = read_gnss_topics(path, scenario.gnss.topic, scenario.gnss.velocity_topic,
                                             scenario.gnss.velocity_frame)
        except RosbagError as exc:
            raise RunError("gnss.file: %s" % exc) from None
        columns, skipped = gnss_columns_from_fixes(fixes)
        return GnssLog(fixes, columns, skipped, [("rosbag_gnss", dict(report))])
    try:
        source = NmeaFileSource(path)
        with source:
            fixes = list(source)
    except (SourceError, NmeaError) as exc:
        raise RunError("gnss.file: %s" % exc) from None
    columns, skipped = gnss_columns_from_fixes(fixes)
    return GnssLog(fixes, columns, skipped, [("nmea", dict(source.stats.as_dict(), file=str(path)))])
