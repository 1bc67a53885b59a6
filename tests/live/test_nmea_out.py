"""NMEA out (:mod:`hybridnav.live.nmea_out`): sentences against pynmeagps, the rate grid, dead
reckoning, the TCP server with a client that never reads, the pty transport, pacing, the
[nmea_out] scenario table."""

import math
import os
import select
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from device_sim_helpers import TCP_MTI_GPS_TOML
from pynmeagps import NMEAReader

from hybridnav.core.stream import ROW_ALT, ROW_LAT, ROW_LON, ROW_SIZE, ROW_T, ROW_UPDATE, ROW_VEL
from hybridnav.live.nmea_out import NmeaOut, RateGrid, epoch_fix, epoch_sentences
from hybridnav.runner.pacing import SLICE_S, Pacer
from hybridnav.scenario import ScenarioError, load_scenario

T0_S = 1781517600.0  # 2026-06-15T10:00:00Z
KNOT_MPS = 1852.0 / 3600.0


def _rows(t_s, lat_deg=45.0, lon_deg=7.0, vel_n=(3.0, 4.0, 0.0), update=None):
    t_s = np.asarray(t_s, dtype=float)
    rows = np.full((len(t_s), ROW_SIZE), np.nan)
    rows[:, ROW_T] = t_s
    rows[:, ROW_LAT] = lat_deg + 1e-5 * (t_s - T0_S)
    rows[:, ROW_LON] = lon_deg - 2e-5 * (t_s - T0_S)
    rows[:, ROW_ALT] = 250.0
    rows[:, ROW_VEL:ROW_VEL + 3] = vel_n
    rows[:, ROW_UPDATE] = 0.0 if update is None else update
    return rows


def _parse(data):
    return [NMEAReader.parse(line) for line in data.split(b"\r\n") if line]


@pytest.mark.parametrize("lat_deg, lon_deg", [(37.123456789, 15.987654321), (-33.8688, -151.2093),
                                              (0.0000004, -0.0000004), (89.9999999, 179.9999999),
                                              (-45.0, -179.99999999)])
def test_epoch_sentences_decode_in_pynmeagps(lat_deg, lon_deg):
    row = _rows([T0_S + 3723.45], vel_n=(-3.0, -4.0, 0.5))[0]
    row[ROW_LAT], row[ROW_LON] = lat_deg, lon_deg
    rmc, gga, vtg = _parse(epoch_sentences(epoch_fix(row, True, 9, 0.8)))
    assert (rmc.msgID, gga.msgID, vtg.msgID) == ("RMC", "GGA", "VTG")
    for msg in (rmc, gga):
        assert abs(msg.lat - lat_deg) < 1e-6 and abs(msg.lon - lon_deg) < 1e-6
        assert (msg.time.hour, msg.time.minute, msg.time.second, msg.time.microsecond) == (11, 2, 3, 450000)
    assert str(rmc.date) == "2026-06-15" and rmc.status == "A" and rmc.posMode == "E"
    assert rmc.spd == pytest.approx(5.0 / KNOT_MPS, abs=1e-3)
    assert rmc.cog == pytest.approx(math.degrees(math.atan2(-4.0, -3.0)) + 360.0, abs=0.01)
    assert (gga.quality, gga.numSV, gga.HDOP, gga.alt, gga.sep) == (6, 9, 0.8, 250.0, 0.0)
    assert vtg.cogt == rmc.cog and vtg.sogn == rmc.spd and vtg.sogk == pytest.approx(18.0, abs=1e-3)
    assert vtg.posMode == "E"
    assert all(len(line) + 2 <= 82 for line in epoch_sentences(epoch_fix(row, False)).split(b"\r\n") if line)


def test_gnss_epoch_is_quality_1_mode_a_without_satellites():
    rmc, gga, vtg = _parse(epoch_sentences(epoch_fix(_rows([T0_S])[0], False)))
    assert (rmc.posMode, gga.quality, vtg.posMode) == ("A", 1, "A")
    assert gga.numSV == "" and gga.HDOP == ""  # no fix known: empty fields


def test_rate_grid_picks_the_first_row_of_each_epoch_across_blocks():
    t_s = T0_S + 0.013 + np.arange(5000) * 0.02  # 50 Hz, off the whole second
    grid = RateGrid(5.0)
    picked = []
    start = 0
    for size in [1, 7, 300, 2, 1000, 3690]:
        picked += list(start + grid.pick(t_s[start:start + size]))
        start += size
    expect = [i for i in range(len(t_s)) if i == 0 or
              math.floor((t_s[i] - T0_S) * 5.0 + 1e-9) != math.floor((t_s[i - 1] - T0_S) * 5.0 + 1e-9)]
    assert picked == expect
    assert np.allclose(np.diff(t_s[picked]), 0.2, atol=1e-6)
    on_grid = RateGrid(5.0).pick(T0_S + np.arange(500) * 0.02)  # on the whole second: every 10th row
    assert list(on_grid) == list(range(0, 500, 10))


def test_quality_6_after_updates_stop_and_before_the_first():
    t_s = T0_S + np.arange(0, 3000) * 0.01  # 100 Hz, 30 s
    rel = t_s - T0_S
    update = ((np.abs(rel - np.round(rel)) < 1e-6) & (rel >= 3.0) & ((rel < 10.0) | (rel >= 20.0))).astype(float)
    rows = _rows(t_s, update=update)
    sink = NmeaOut("imu-corrected", 5.0, record=True, dead_reckoning_after_s=2.5)
    sink.write("other-corrected", rows)  # another solution: ignored
    for a in range(0, len(rows), 333):
        sink.write("imu-corrected", rows[a:a + 333])
    quality = {round(t - T0_S, 3): q for t, _la, _lo, q in sink.epochs}
    assert len(quality) == 150
    for rel_s, q in quality.items():
        dead_reckoning = rel_s < 3.0 or 11.5 < rel_s < 20.0  # the last update at 9 s, 2.5 s allowed
        assert q == (6 if dead_reckoning else 1), rel_s


def _connect(port, rcvbuf=None):
    sock = socket.socket()
    if rcvbuf is not None:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.connect(("127.0.0.1", port))
    return sock


def _wait(condition, what, timeout_s=20.0):
    end = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < end, what
        time.sleep(0.01)


def test_tcp_client_that_never_reads_does_not_block_the_pipeline():
    epochs, batch = 4000, 40
    t_s = T0_S + np.arange(epochs) * 0.2
    rows = _rows(t_s)
    with NmeaOut("imu-corrected", 5.0, tcp=("127.0.0.1", 0), queue_epochs=50) as sink:
        stuck = _connect(sink.tcp.port, rcvbuf=4096)
        reader = _connect(sink.tcp.port)
        _wait(lambda: len(sink.tcp.clients()) == 2, "two clients")
        received = bytearray()
        for a in range(0, epochs, batch):
            sink.write("imu-corrected", rows[a:a + batch])  # returns although one client never reads
            want = a + batch
            while received.count(b"$GPVTG") < want:  # the reading client keeps up with each batch
                received += reader.recv(65536)
        reader_label = "tcp 127.0.0.1:%d" % reader.getsockname()[1]

        def reader_sent():  # the sending thread counts an epoch once its send returned: after the bytes arrived
            return {c["output"]: c for c in sink.tcp.clients()}[reader_label]["sent_epochs"]

        _wait(lambda: reader_sent() == epochs, "the reader's last epoch counted")
        by_label = {c["output"]: c for c in sink.tcp.clients()}
        stuck_stats = by_label["tcp 127.0.0.1:%d" % stuck.getsockname()[1]]
        reader_stats = by_label[reader_label]
    assert reader_stats["dropped_epochs"] == 0 and reader_stats["sent_epochs"] == epochs
    assert stuck_stats["dropped_epochs"] > 0
    # every epoch is sent, dropped, queued (at most 50) or inside the one send that blocks
    assert epochs - 51 <= stuck_stats["dropped_epochs"] + stuck_stats["sent_epochs"] <= epochs
    gga = [m for m in _parse(bytes(received)) if m.msgID == "GGA"]
    assert [round(m.lat, 6) for m in gga] == [round(x, 6) for x in rows[:, ROW_LAT]]
    stuck.close()
    reader.close()


def test_pty_transport_through_pyserial():
    master, slave = os.openpty()
    try:
        t_s = T0_S + np.arange(100) * 0.1
        rows = _rows(t_s)
        received = bytearray()
        with NmeaOut("imu-corrected", 2.0, serial_port=os.ttyname(slave), baud=115200) as sink:
            sink.write("imu-corrected", rows)
            end = time.monotonic() + 20.0
            while received.count(b"$GPVTG") < 20 and time.monotonic() < end:
                if select.select([master], [], [], 0.5)[0]:
                    received += os.read(master, 65536)
        # after close (the sender thread joined): the count of an epoch comes after its bytes are written,
        # so a count read as soon as the bytes arrive can lag by one
        stats = sink.stats()["outputs"][0]
    finally:
        os.close(master)
        os.close(slave)
    msgs = _parse(bytes(received))  # CR LF as written: pyserial puts the pty in raw mode
    assert [m.msgID for m in msgs] == ["RMC", "GGA", "VTG"] * 20  # 10 s at 2 Hz
    assert [m.lat for m in msgs if m.msgID == "GGA"] == pytest.approx(rows[::5, ROW_LAT], abs=1e-6)
    assert stats["sent_epochs"] == 20 and stats["dropped_epochs"] == 0


def test_pacing_waits_for_each_slice_on_the_wall_clock():
    from hybridnav.core.stream import IM_SIZE, IM_T

    now = [100.0]
    slept = []

    def sleep(s):
        slept.append(s)
        now[0] += s

    rows = np.zeros((200, IM_SIZE))
    rows[:, IM_T] = T0_S + np.arange(200) * 0.01
    out = []
    pacer = Pacer(T0_S, speed=4.0, clock=lambda: now[0], sleep=sleep)
    for _name, part in pacer.paced([("imu", rows[:120]), ("imu", rows[120:])]):
        out.append(part)
        assert now[0] - 100.0 == pytest.approx((part[0, IM_T] - T0_S) / 4.0, abs=1e-9)
    assert np.array_equal(np.vstack(out), rows)
    assert all(p[-1, IM_T] - p[0, IM_T] < SLICE_S for p in out) and len(out) == 40  # 2 s in 0.05 s slices
    wall_end = now[0]
    second = list(pacer.paced([("other", rows)]))  # a second IMU on the same clock: already late, no wait
    assert now[0] == wall_end and np.array_equal(np.vstack([p for _n, p in second]), rows)


def test_two_imus_play_side_by_side_on_one_clock():
    from hybridnav.core.stream import IM_SIZE, IM_T

    now = [100.0]

    def sleep(s):
        now[0] += s

    a = np.zeros((200, IM_SIZE))
    a[:, IM_T] = T0_S + np.arange(200) * 0.01  # 100 Hz for 2 s
    b = np.zeros((100, IM_SIZE))
    b[:, IM_T] = T0_S + 0.005 + np.arange(100) * 0.02  # 50 Hz, offset
    pacer = Pacer(T0_S, speed=2.0, clock=lambda: now[0], sleep=sleep)
    out = list(pacer.interleaved([[("a", a[:150]), ("a", a[150:])], [("b", b)]]))
    firsts = [rows[0, IM_T] for _n, rows in out]
    assert firsts == sorted(firsts)  # time order across the IMUs
    assert {n for n, _r in out[:4]} == {"a", "b"}  # b is not left until a has finished
    assert np.array_equal(np.vstack([r for n, r in out if n == "a"]), a)
    assert np.array_equal(np.vstack([r for n, r in out if n == "b"]), b)
    assert now[0] - 100.0 == pytest.approx((firsts[-1] - T0_S) / 2.0, abs=1e-9)  # one wall clock, no catch-up burst


SCENARIO = """
[run]
name = "x"
t0_utc = 2026-06-15T10:00:00Z
[trajectory]
start = { lat_deg = 37.5, lon_deg = 15.08, alt_hae_m = 100.0, heading_deg = 30.0 }
rate_hz = 100.0
segments = [{ kind = "wait", duration_s = 8.0 }]
[[imu]]
name = "mti"
preset = "mti"
rate_hz = 50.0
[nmea_out]
"""


@pytest.mark.parametrize("table, key, words", [
    ('solution = "mti-ins15"\ntcp = "127.0.0.1:10110"', "nmea_out.solution", "mti-corrected"),
    ('solution = "mti-corrected"\ntcp = "localhost"', "nmea_out.tcp", "host:port"),
    ('solution = "mti-corrected"\ntcp = "127.0.0.1:70000"', "nmea_out.tcp", "0-65535"),
    ('solution = "mti-corrected"\nrate_hz = 0\ntcp = ":1"', "nmea_out.rate_hz", "greater than 0"),
    ('solution = "mti-corrected"', "nmea_out", "transport"),
])
def test_scenario_table_errors_name_the_key(tmp_path, table, key, words):
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO + table + "\n")
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert any(k == key and words in m for k, m in err.value.problems), err.value.problems


def test_scenario_table_as_written_in_the_issue(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO + 'solution = "mti-corrected"\nrate_hz = 5.0\ntcp = "127.0.0.1:10110"\n'
                    'serial = "/dev/pts/7"\n')
    out = load_scenario(path).nmea_out
    assert (out.solution, out.rate_hz, out.tcp_address, out.serial, out.baud) == (
        "mti-corrected", 5.0, ("127.0.0.1", 10110), "/dev/pts/7", 4800)


def test_a_paced_run_plays_both_imus_side_by_side_and_gives_the_unpaced_run_folder(tmp_path):
    """Interleaved on the wall clock, every IMU's samples still reach its own filters in order:
    the solutions are the unpaced run's, byte for byte."""
    from hybridnav.runner import load_scenario_for_run, run_scenario

    short = Path(__file__).resolve().parents[1] / "data" / "scenario_short_run.toml"
    scenario, text = load_scenario_for_run(short)
    paced = run_scenario(scenario, tmp_path / "paced", scenario_text=text, realtime_speed=400.0)
    plain = run_scenario(scenario, tmp_path / "plain", scenario_text=text)
    assert list(paced.solutions) == list(plain.solutions) == ["mti-faithful", "mti-corrected", "inemo-corrected"]
    for name in plain.solutions:
        assert (tmp_path / "paced" / ("solution_%s.csv" % name)).read_bytes() == \
            (tmp_path / "plain" / ("solution_%s.csv" % name)).read_bytes()
    assert paced.warnings == [] and paced.stats["pipeline"]["inemo"]["imu"]["inemo"]["rejected_time_backwards"] == 0


LIVE_TOML = TCP_MTI_GPS_TOML.format(name="nmea_out_live", mti="127.0.0.1:1", gps="127.0.0.1:2") + """
[nmea_out]
solution = "mti-corrected"
rate_hz = 5.0
tcp = "127.0.0.1:0"
# the test pushes 30 s of data at once, far faster than real time: with the default 50 epochs a
# client's queue may fill before it is read and the epochs beyond it are dropped for it (counted)
queue_epochs = 1000
"""


def test_a_live_sessions_gga_carries_the_satellites_and_hdop_of_the_latest_fix_as_received(tmp_path):
    """The simulated receiver's NMEA bytes (satellites and HDOP varying; the first fixes' GGA
    without them) and the MTi's MTData2 bytes, decoded and pushed as a live session does
    (:class:`~hybridnav.live.session.SessionOutput`, which tells its sinks of each fix as it
    arrives), with the session's NMEA out on TCP: each GGA a client reads carries the satellites
    and HDOP of the last fix decoded at or before its epoch, empty while that fix has none."""
    from hybridnav.live.device_sim import device_streams
    from hybridnav.live.devices import DeviceDecoder, device_specs
    from hybridnav.live.session import SessionOutput

    sim = load_scenario(Path(__file__).resolve().parents[1] / "data" / "scenario_short_run.toml")
    streams = {s.name: s for s in device_streams(sim) if s.name in ("gps", "mti")}
    for k, fix in enumerate(streams["gps"].items):
        fix.num_sats, fix.hdop = (None, None) if k < 12 else (4 + k % 9, round(0.6 + 0.1 * (k % 7), 1))
    path = tmp_path / "live.toml"
    path.write_text(LIVE_TOML)
    scenario = load_scenario(path)
    decoders = {s.name: DeviceDecoder(s) for s in device_specs(scenario)}
    chunks = sorted((t, i, name, data) for name, s in streams.items() for i, (t, data) in enumerate(s.chunks())
                    if t < 30.0)
    received = bytearray()
    fixes = []
    with NmeaOut.from_scenario(scenario.nmea_out) as nmea:
        client = _connect(nmea.tcp.port)
        _wait(lambda: len(nmea.tcp.clients()) == 1, "the client")
        (tmp_path / "session").mkdir()
        output = SessionOutput(scenario, tmp_path / "session", sinks=[nmea])
        for t, _i, name, data in chunks:
            for record in decoders[name].feed(sim.run.t0_posix_s + t + 0.002, data):
                if name == "gps":
                    fixes.append(record)
                output.push(record)
        client.settimeout(5.0)
        while received.count(b"$GPVTG") < nmea.epoch_count:
            received += client.recv(65536)
        client.close()
    gga = [m for m in _parse(bytes(received)) if m.msgID == "GGA"]
    gga = [m for m in gga if m.quality == 1]  # dead reckoning before the first update: the rule of its own test
    assert len(gga) > 100
    fix_t_s = np.array([f.t_s for f in fixes])
    day_s = math.floor(fixes[0].t_s / 86400.0) * 86400.0
    seen = set()
    for m in gga:
        t_s = day_s + m.time.hour * 3600 + m.time.minute * 60 + m.time.second + m.time.microsecond * 1e-6
        last = fixes[int(np.searchsorted(fix_t_s, t_s + 5e-4, side="right")) - 1]  # GGA time: milliseconds
        if last.num_sats is None:
            assert (m.numSV, m.HDOP) == ("", "")
        else:
            assert (m.numSV, m.HDOP) == (last.num_sats, last.hdop)
        seen.add((m.numSV, m.HDOP))
    assert ("", "") in seen and len(seen) > 10  # empty while unknown, then the receiver's values as they change
