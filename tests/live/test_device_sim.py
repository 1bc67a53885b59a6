"""The device simulator as a user runs it: ``python -m hybridnav simulate-devices`` in a real
subprocess, its pseudo-terminals opened with pyserial (its TCP port with a socket), the bytes
decoded with the project's decoders and compared with the scenario's simulation done here.

References: the samples of :func:`hybridnav.scenario.simulated_inputs` (the same seed), converted
to each protocol's units by the formulas of its manual written out here (float32 for MTData2, mg,
deg/s and mGauss integers for the iNEMO, 5-decimal NMEA minutes), and the wall clock: arrivals
must follow the scenario time / speed (the fitted rate within 10 %, over 2-3 s of stream).
"""

import copy
import math
import os
import selectors
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from hybridnav.scenario import load_scenario, simulated_inputs
from hybridnav.sensors.nmea import decode_bytes
from hybridnav.sensors.protocols import inemo, xsens
from hybridnav.sim.simulate import imu_samples

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "tests" / "data" / "scenario_short_run.toml"
SPEED = 4.0
READ_WALL_S = 2.5
G_MPS2 = 9.80665  # standard gravity: the iNEMO's mg


def _start(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    return subprocess.Popen([sys.executable, "-m", "hybridnav", "simulate-devices", str(SCENARIO), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=ROOT,
                            bufsize=0)  # unbuffered: select() sees each printed line


def _port_lines(proc, count, timeout_s=180.0):
    """The first ``count`` stdout lines: ``name: port (protocol...)`` -> {name: (port, rest)}."""
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    lines = []
    deadline = time.monotonic() + timeout_s
    while len(lines) < count:
        if not sel.select(max(0.0, deadline - time.monotonic())):
            proc.kill()
            pytest.fail("simulate-devices printed %d of %d port lines in %g s" % (len(lines), count, timeout_s))
        line = proc.stdout.readline().decode()
        if not line:
            pytest.fail("simulate-devices ended: %s" % proc.stderr.read().decode())
        lines.append(line.strip())
    out = {}
    for line in lines:
        name, _, rest = line.partition(": ")
        port, _, info = rest.partition(" (")
        out[name] = (port, info.rstrip(")"))
    return out


def _stop(proc):
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()


def _read_all(handles, wall_s):
    """Read every handle (pyserial, timeout 0) for ``wall_s``: name -> list of (arrival, bytes)."""
    got = {name: [] for name in handles}
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        for name, h in handles.items():
            data = h.read(65536)
            if data:
                got[name].append((time.monotonic(), data))
        time.sleep(0.002)
    return got


def _feed(decoder, chunks):
    """Decode chunk by chunk: [(arrival, record)]."""
    return [(t, rec) for t, data in chunks for rec in decoder.feed(data)]


def _rate_slope(arrival_s, scenario_s, stretches=5):
    """Scenario seconds per wall second, fitted through the least-delayed arrival of each of
    ``stretches`` equal runs of arrivals.  A sample can arrive late (a loaded machine holds up the
    simulator or this reader, and the simulator then catches up on its own clock) but never before
    its time, so the earliest arrivals trace the pacing itself; a fit over all of them is pulled
    down by one stall.  Through a steady stream of any speed the picks lie on its line."""
    wall_s = np.asarray(arrival_s, dtype=float) - arrival_s[0]
    sent_s = np.asarray(scenario_s, dtype=float)
    lag_s = wall_s - sent_s / SPEED
    picks = [run[np.argmin(lag_s[run])] for run in np.array_split(np.arange(len(wall_s)), stretches)]
    return np.polyfit(wall_s[picks], sent_s[picks], 1)[0]


def _f32(v):
    return float(np.float32(v))


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@pytest.fixture(scope="module")
def sim():
    scenario = load_scenario(SCENARIO)
    result = simulated_inputs(scenario)
    return scenario, result


@pytest.fixture(scope="module")
def played():
    """Run the simulator on ptys, open all three, start the iNEMO, read ~2.5 s; then SIGTERM."""
    proc = _start("--speed", str(SPEED))
    try:
        ports = _port_lines(proc, 3)
        handles = {name: serial.Serial(port, 115200, timeout=0) for name, (port, _info) in ports.items()}
        mode = inemo.output_mode_for_rate(50.0)
        handles["inemo"].write(inemo.start_commands(mode))
        got = _read_all(handles, READ_WALL_S)
        for h in handles.values():
            h.close()
        code = _stop(proc)
        stderr = proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            proc.kill()
    return {"ports": ports, "got": got, "mode": mode, "code": code, "stderr": stderr}


def test_ports_are_printed_one_line_per_device_and_closed_on_sigterm(played):
    ports = played["ports"]
    assert sorted(ports) == ["gps", "inemo", "mti"]
    assert ports["gps"][1] == "nmea, 9600 baud"
    assert ports["mti"][1] == "xsens, 115200 baud"
    assert ports["inemo"][1] == "inemo, 115200 baud"
    assert all(port.startswith("/dev/pts/") for port, _ in ports.values())
    assert played["code"] == 0, played["stderr"]
    for port, _ in ports.values():  # the ptys are gone with the process
        with pytest.raises(serial.SerialException):
            serial.Serial(port, timeout=0)


def test_gps_sends_the_simulated_fixes_in_real_time(played, sim):
    scenario, result = sim
    chunks = played["got"]["gps"]
    fixes, stats = decode_bytes(b"".join(data for _t, data in chunks))
    assert stats.total_rejected() == 0 and stats.rejected == {}
    assert len(fixes) >= 6  # ~10 fixes in 2.5 s at 4x
    expected = {round(f.tod_s, 3): f for f in result.gnss_fixes}
    tods = [round(f.tod_s, 3) for f in fixes]
    assert np.allclose(np.diff(tods), 1.0)  # consecutive epochs, no gaps
    for fix in fixes:
        ref = expected[round(fix.tod_s, 3)]
        assert fix.lat_deg == pytest.approx(ref.lat_deg, abs=2e-7)  # 5 decimals of minutes
        assert fix.lon_deg == pytest.approx(ref.lon_deg, abs=2e-7)
        assert fix.fix_quality == ref.fix_quality
    # one line pair per fix, sent at its epoch: the arrival times of the RMC lines
    arrivals, epochs = [], []
    decoded = 0
    for t, data in chunks:
        for _ in range(data.count(b"RMC,")):
            arrivals.append(t)
            epochs.append(tods[decoded])
            decoded += 1
    assert _rate_slope(arrivals, epochs) == pytest.approx(SPEED, rel=0.1)


def test_mti_sends_mtdata2_of_the_simulated_samples(played, sim):
    scenario, result = sim
    dec = xsens.XbusDecoder()
    got = _feed(dec, played["got"]["mti"])
    assert dict(dec.stats["rejected"]) == {}
    msgs = [(t, m) for t, m in got if isinstance(m, xsens.MtData2)]
    assert len(msgs) > 300  # 2.5 s at 4 x 50 Hz: ~500
    refs = imu_samples(result.imu["mti"])
    convention = result.imu["mti"]["euler_convention"]
    t0 = scenario.run.t0_posix_s
    first = msgs[0][1].packet_counter
    for k, (_t, msg) in enumerate(msgs):
        ref = refs[first + k]  # the simulator's counter is the sample index: consecutive, no gaps
        assert msg.packet_counter == (first + k) & 0xFFFF
        assert msg.orientation_frame == convention
        assert msg.sample_time_fine == round((ref.t_s - t0) * 10000.0)
        # S axes are forward-left-up: FRD (x, -y, -z), each value a float32
        assert msg.acc_mps2 == (_f32(ref.acc_x_mps2), _f32(-ref.acc_y_mps2), _f32(-ref.acc_z_mps2))
        assert msg.gyro_radps == (_f32(ref.gyro_x_radps), _f32(-ref.gyro_y_radps), _f32(-ref.gyro_z_radps))
        rec = xsens.to_imu_sample(msg)
        for got_rad, ref_rad in ((rec.roll_rad, ref.roll_rad), (rec.pitch_rad, ref.pitch_rad),
                                 (rec.yaw_rad, ref.yaw_rad)):
            assert abs(_wrap(got_rad - ref_rad)) < 1e-6  # float32 degrees
    arrivals = [t for t, _m in msgs]
    scenario_s = [m.sample_time_fine / 10000.0 for _t, m in msgs]
    assert _rate_slope(arrivals, scenario_s) == pytest.approx(SPEED, rel=0.1)


def test_inemo_answers_the_start_commands_then_streams_the_samples(played, sim):
    scenario, result = sim
    dec = inemo.InemoDecoder(played["mode"])
    got = _feed(dec, played["got"]["inemo"])
    assert dict(dec.stats["rejected"]) == {}
    replies = [r for _t, r in got if isinstance(r, inemo.InemoReply)]
    assert [(r.kind, r.msg_id) for r in replies] == [
        ("ack", inemo.MSG_CONNECT), ("ack", inemo.MSG_SET_OUTPUT_MODE), ("ack", inemo.MSG_START_ACQUISITION)]
    data = [(t, s) for t, s in got if isinstance(s, inemo.InemoSample)]
    assert len(data) > 300
    refs = imu_samples(result.imu["inemo"])
    first = data[0][1].counter
    for k, (_t, s) in enumerate(data):
        ref = refs[first + k]
        assert s.counter == (first + k) & 0xFFFF  # consecutive: no gaps
        # UM1744: board axes forward-left-up; mg, deg/s, mGauss integers (1 G = 100 uT)
        acc = (ref.acc_x_mps2, -ref.acc_y_mps2, -ref.acc_z_mps2)
        gyro = (ref.gyro_x_radps, -ref.gyro_y_radps, -ref.gyro_z_radps)
        mag = (ref.mag_x_ut, -ref.mag_y_ut, -ref.mag_z_ut)
        assert np.all(np.abs(np.subtract(s.acc_mg, [v / G_MPS2 * 1000.0 for v in acc])) <= 0.5 + 1e-9)
        assert np.all(np.abs(np.subtract(s.gyro_dps, [math.degrees(v) for v in gyro])) <= 0.5 + 1e-9)
        assert np.all(np.abs(np.subtract(s.mag_mgauss, [v * 10.0 for v in mag])) <= 0.5 + 1e-9)
        assert s.euler_deg == pytest.approx([_f32(math.degrees(v)) for v in (ref.roll_rad, ref.pitch_rad,
                                                                             ref.yaw_rad)], abs=1e-9)
    arrivals = [t for t, _s in data]
    counters = [s.counter / 50.0 for _t, s in data]
    assert _rate_slope(arrivals, counters) == pytest.approx(SPEED, rel=0.1)


def test_tcp_mode_serves_one_device_and_ends_with_the_duration(sim):
    scenario, result = sim
    proc = _start("--tcp", "--speed", str(SPEED), "--duration", "12")
    try:
        ports = _port_lines(proc, 3)
        assert ports["mti"][1] == "xsens"
        host, _, port = ports["mti"][0].rpartition(":")
        got = []
        with socket.create_connection((host, int(port)), timeout=5) as sock:
            sock.settimeout(0.05)
            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                try:
                    data = sock.recv(65536)
                except socket.timeout:
                    continue
                if not data:
                    break
                got.append((time.monotonic(), data))
        code = proc.wait(timeout=30)  # 12 s of scenario at 4x: it ends by itself
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == 0, proc.stderr.read().decode()
    dec = xsens.XbusDecoder()
    msgs = [m for _t, m in _feed(dec, got) if isinstance(m, xsens.MtData2)]
    assert dict(dec.stats["rejected"]) == {}
    assert len(msgs) > 200
    counters = [m.packet_counter for m in msgs]
    assert counters == list(range(counters[0], counters[0] + len(counters)))
    assert max(m.sample_time_fine for m in msgs) <= 12 * 10000
    refs = imu_samples(result.imu["mti"])
    assert msgs[-1].acc_mps2[0] == _f32(refs[counters[-1]].acc_x_mps2)


# -- in-process: each protocol's stream, and the boards' answers on a real pty ------------------

SMALL = {"run": {"name": "small", "seed": 5},
         "trajectory": {"start": {"lat_deg": 45.0, "lon_deg": 7.6, "heading_deg": 10.0}, "rate_hz": 100.0,
                        "segments": [{"kind": "wait", "duration_s": 2.0},
                                     {"kind": "accelerate", "speed_mps": 5.0, "accel_mps2": 2.0},
                                     {"kind": "turn", "angle_deg": 45.0, "radius_m": 30.0}]},
         "imu": [{"name": "mti", "preset": "mti", "rate_hz": 50.0},
                 {"name": "vn", "preset": "consumer", "rate_hz": 50.0},
                 {"name": "hobby", "preset": "tactical", "rate_hz": 25.0, "protocol": "line"}],
         "gnss": {"latency_s": 0.2}}


@pytest.fixture(scope="module")
def small():
    from hybridnav.scenario import scenario_from_dict

    scenario = scenario_from_dict(SMALL, check_files=False)
    return scenario, simulated_inputs(scenario)


def test_every_stream_decodes_to_its_samples_in_time_order(small):
    from hybridnav.core.rotation import EULER_CODES, euler_device_to_ned
    from hybridnav.live.device_sim import LINE_FIELDS, device_streams
    from hybridnav.sensors.protocols import imu_lines, vectornav

    scenario, result = small
    streams = {s.name: s for s in device_streams(scenario, result)}
    assert [s for s in streams] == ["gps", "mti", "vn", "hobby"]
    assert [streams[n].protocol for n in streams] == ["nmea", "xsens", "vectornav", "line"]
    t0 = scenario.run.t0_posix_s
    for stream in streams.values():
        times = [t for t, _b in stream.chunks()]
        assert times == sorted(times)
    # the GPS: each fix sent at its stamp (the receiver stamps whole UTC seconds, 0.2 s after measuring)
    fixes, stats = decode_bytes(b"".join(b for _t, b in streams["gps"].chunks()))
    assert stats.total_rejected() == 0 and len(fixes) == len(result.gnss_fixes)
    assert streams["gps"].times_s[0] == pytest.approx(result.gnss_fixes[0].t_s - t0)
    assert np.allclose((streams["gps"].times_s + t0) % 1.0, 0.0, atol=1e-6)
    assert np.allclose(streams["gps"].times_s, [f.t_s - t0 for f in result.gnss_fixes])
    # VectorNav: NED angles, the field widths of the VN-100 (3 decimals of m/s^2, 6 of rad/s)
    dec = vectornav.VectorNavDecoder()
    msgs = [m for _t, b in streams["vn"].chunks() for m in dec.feed(b)]
    refs = imu_samples(result.imu["vn"])
    assert dict(dec.stats["rejected"]) == {} and len(msgs) == len(refs)
    code = EULER_CODES[result.imu["vn"]["euler_convention"]]
    for msg, ref in zip(msgs, refs):
        rec = vectornav.to_imu_sample(msg)
        assert rec.acc_z_mps2 == pytest.approx(ref.acc_z_mps2, abs=5e-4)
        assert rec.gyro_z_radps == pytest.approx(ref.gyro_z_radps, abs=5e-7)
        ned = euler_device_to_ned(code, ref.roll_rad, ref.pitch_rad, ref.yaw_rad)
        assert abs(_wrap(rec.yaw_rad - ned[2])) < math.radians(5e-4)
    # the line protocol: 6 significant digits
    dec = imu_lines.ImuLineDecoder(LINE_FIELDS, checksum="required")
    recs = [r for _t, b in streams["hobby"].chunks() for r in dec.feed(b)]
    refs = imu_samples(result.imu["hobby"])
    assert dict(dec.stats["rejected"]) == {} and len(recs) == len(refs)
    assert [r.counter for r in recs] == [r.counter for r in refs]
    assert np.allclose([r.acc_x_mps2 for r in recs], [r.acc_x_mps2 for r in refs], rtol=1e-5, atol=1e-9)


def _read_for(handle, wall_s):
    data = bytearray()
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        data += handle.read(65536)
        time.sleep(0.005)
    return bytes(data)


def test_the_boards_answer_their_host_commands_on_a_pty(small):
    import threading

    from hybridnav.live.device_sim import device_streams, open_ports, play

    scenario, result = small
    streams = [s for s in device_streams(scenario, result) if s.name == "mti"]
    doc = copy.deepcopy(SMALL)
    doc["imu"] = [{"name": "nemo", "preset": "inemo", "rate_hz": 50.0}]
    from hybridnav.scenario import scenario_from_dict

    nemo_scenario = scenario_from_dict(doc, check_files=False)
    streams += [s for s in device_streams(nemo_scenario) if s.name == "nemo"]
    ports = open_ports(streams)
    stop = threading.Event()
    player = threading.Thread(target=play, args=(streams, ports),
                              kwargs={"speed": 1.0, "loop": True, "stop": stop.is_set})
    player.start()
    try:
        mti = serial.Serial(ports[0].name, timeout=0)
        nemo = serial.Serial(ports[1].name, timeout=0)
        # Xsens: measurement mode on connection; GoToConfig stops it with its ack
        assert len(_read_for(mti, 0.5)) > 0
        mti.write(xsens.encode_go_to_config())
        first = _read_for(mti, 0.3)
        dec = xsens.XbusDecoder()
        kinds = [m.mid if isinstance(m, xsens.XbusMessage) else "data" for m in dec.feed(first)]
        assert xsens.MID_GO_TO_CONFIG_ACK in kinds
        assert kinds[kinds.index(xsens.MID_GO_TO_CONFIG_ACK) + 1:] == []  # nothing after the ack
        assert _read_for(mti, 0.3) == b""
        mti.write(xsens.encode_go_to_measurement())
        again = dec.feed(_read_for(mti, 0.5))
        assert isinstance(again[0], xsens.XbusMessage) and again[0].mid == xsens.MID_GO_TO_MEASUREMENT_ACK
        assert sum(isinstance(m, xsens.MtData2) for m in again) > 10
        # iNEMO: silent until started; a mode it cannot send is NACKed, start before connect too
        assert _read_for(nemo, 0.3) == b""
        mode = inemo.output_mode_for_rate(50.0, mag=False)
        nemo.write(inemo.command(inemo.MSG_START_ACQUISITION)
                   + inemo.set_output_mode_command(inemo.output_mode_for_rate(10.0))
                   + inemo.command(inemo.MSG_GET_FW_VERSION))
        dec = inemo.InemoDecoder(mode)
        replies = dec.feed(_read_for(nemo, 0.3))
        assert [(r.kind, r.msg_id, r.error) for r in replies] == [
            ("nack", inemo.MSG_START_ACQUISITION, 5), ("nack", inemo.MSG_SET_OUTPUT_MODE, 2),
            ("nack", inemo.MSG_GET_FW_VERSION, 1)]
        nemo.write(inemo.start_commands(mode))
        got = dec.feed(_read_for(nemo, 0.6))
        data = [s for s in got if isinstance(s, inemo.InemoSample)]
        assert dict(dec.stats["rejected"]) == {} and len(data) > 15
        assert all(s.mag_mgauss is None and s.acc_mg is not None for s in data)  # the mode the host set
        nemo.write(inemo.stop_commands())
        tail = dec.feed(_read_for(nemo, 0.3))
        assert [(r.kind, r.msg_id) for r in tail if isinstance(r, inemo.InemoReply)] == [
            ("ack", inemo.MSG_STOP_ACQUISITION), ("ack", inemo.MSG_DISCONNECT)]
        mti.close()
        nemo.close()
    finally:
        stop.set()
        player.join(timeout=10)
        for port in ports:
            port.close()
    assert not player.is_alive()
