"""``hybridnav devices --probe`` and ``hybridnav live`` ended by SIGTERM, as real processes on the
simulator's pseudo-terminals; ``live.probe.identify`` on bytes made by each protocol's encoder.

References: each protocol's own encoder (the bytes a device sends), the simulator's ports (what
it says each device speaks), the session folder a SIGTERM leaves (finished, in place).
"""

import json
import math
import signal
import subprocess
import sys

import pytest
from device_sim_helpers import ROOT, hybridnav_env, start_device_simulator

from hybridnav.io.run_folder import check_run_folder
from hybridnav.live.devices import DEFAULT_LINE_FIELDS
from hybridnav.live.probe import identify
from hybridnav.sensors.nmea import format_sentence
from hybridnav.sensors.protocols import imu_lines, inemo, ubx, vectornav, xsens
from hybridnav.sensors.records import ImuSample



def _sample(k):
    return ImuSample(acc_x_mps2=0.1, acc_y_mps2=-0.2, acc_z_mps2=-9.8, gyro_x_radps=0.01, gyro_y_radps=0.0,
                     gyro_z_radps=-0.02, mag_x_ut=20.0, mag_y_ut=1.0, mag_z_ut=40.0, roll_rad=0.01,
                     pitch_rad=-0.02, yaw_rad=1.0, counter=k, t_device_s=k / 50.0)


def _streams():
    mode = inemo.output_mode_for_rate(50.0)
    nmea = b"".join(format_sentence("GP", "GGA", ["120000.00", "3730.0000", "N", "01505.0000", "E", 1, 8, 1.0,
                                                  100.0, "M", 0.0, "M", "", ""]).encode() for _ in range(3))
    pvt = ubx.NavPvt.from_payload(bytes(ubx.NAV_PVT_BYTES))
    return {
        "nmea": nmea,
        "ubx": ubx.nav_pvt_frame(pvt) * 3,
        "xsens": b"".join(xsens.encode_imu_sample(_sample(k), frame="nwu") for k in range(3)),
        "vectornav": b"".join(vectornav.encode_vnymr(_sample(k)) for k in range(3)),
        "inemo": b"".join(inemo.encode_sample(mode, inemo.board_sample(_sample(k), mode)) for k in range(3)),
        "line": b"".join(imu_lines.encode_line(_sample(k), DEFAULT_LINE_FIELDS) for k in range(3)),
    }


@pytest.mark.parametrize("protocol", ["nmea", "ubx", "xsens", "vectornav", "inemo", "line"])
def test_identify_names_the_protocol_of_its_own_encoders_bytes(protocol):
    data = _streams()[protocol]
    assert data, protocol
    found = identify(data)
    assert found.get(protocol, 0) >= 2, found
    assert max(found, key=found.get) == protocol, found


def test_identify_finds_nothing_in_noise():
    import random

    rng = random.Random(13)
    noise = bytes(rng.randrange(256) for _ in range(20000))
    assert identify(noise) == {}


@pytest.fixture(scope="module")
def simulator(tmp_path_factory):
    proc, ports = start_device_simulator(tmp_path_factory.mktemp("links"), "--loop")
    yield ports
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)


def test_devices_probe_says_what_each_port_speaks(simulator):
    args = [sys.executable, "-m", "hybridnav", "devices", "--probe", "--seconds", "1.5",
            "--port", simulator["gps"], "--port", simulator["mti"]]
    result = subprocess.run(args, env=hybridnav_env(), cwd=ROOT, capture_output=True, timeout=120)
    assert result.returncode == 0, result.stderr.decode()
    lines = {ln.split("\t")[0]: ln for ln in result.stdout.decode().splitlines()}
    assert "115200 baud: nmea " in lines[simulator["gps"]]
    assert "115200 baud: xsens " in lines[simulator["mti"]]


def test_sigterm_ends_a_session_cleanly(simulator, tmp_path):
    toml = tmp_path / "live.toml"
    toml.write_text('[run]\nname = "sigterm"\n[[imu]]\nname = "mti"\nsource = "serial"\nport = "%s"\n'
                    'protocol = "xsens"\nrate_hz = 50.0\neuler_convention = "nwu"\n[gnss]\nsource = "serial"\n'
                    'port = "%s"\nprotocol = "nmea"\ngnss_delay_s = 0.5\n' % (simulator["mti"], simulator["gps"]))
    out = tmp_path / "session"
    live = subprocess.Popen([sys.executable, "-m", "hybridnav", "live", str(toml), "--out", str(out), "--status-json",
                             "--status-every", "0.25"], env=hybridnav_env(), cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    for line in live.stdout:
        status = json.loads(line)
        if status["devices"]["mti"]["records"] > 50:
            break
    live.send_signal(signal.SIGTERM)
    _rest, stderr = live.communicate(timeout=60)
    assert live.returncode in (0, 3), stderr.decode()  # 3: finished with a warning (a filter not yet started)
    info = json.loads((out / "run.json").read_text())
    check_run_folder(out, info)  # in place, complete, every listed file as written
    assert info["live"]["devices"]["mti"]["records"] > 50
    assert (out / "raw" / "mti.hnraw").stat().st_size > 0
    assert "session folder: %s" % out in stderr.decode()
    assert not math.isnan(info["live"]["ended_s"] - info["live"]["started_s"])
    assert not any(p.name.startswith(".session.hybridnav-tmp-") for p in tmp_path.iterdir())
