"""The device simulator as a real process, for the live tests: started, its ports read, stopped.

``hybridnav simulate-devices SCENARIO --now --link-dir DIR`` prints one line per device
(``name: port (protocol, baud)``) once its ports are open; :func:`start_device_simulator` waits
for them and returns the process with the ports; :func:`stop_device_simulator` ends it with
SIGTERM and returns what it says it sent (its ``sent:`` line).
"""

import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SIM_SCENARIO = ROOT / "tests" / "data" / "scenario_short_run.toml"
#: A device scenario reading the simulator's MTi (MTData2) and GPS (NMEA) over TCP, the MTi's corrected
#: filter at 50 Hz and a 0.5 s GNSS delay: ``.format(name=..., mti="host:port", gps="host:port")``;
#: a test appends its own tables (``[nmea_out]``, ...).
TCP_MTI_GPS_TOML = """
[run]
name = "{name}"

[[imu]]
name = "mti"
source = "tcp"
port = "{mti}"
protocol = "xsens"
rate_hz = 50.0
euler_convention = "nwu"
  [imu.filter]
  models = ["corrected"]
  convergence_s = 1.0
  levelling_s = 1.0

[gnss]
source = "tcp"
port = "{gps}"
protocol = "nmea"
gnss_delay_s = 0.5
"""


def hybridnav_env():
    """The environment a ``python -m hybridnav`` child needs to import this checkout."""
    return dict(os.environ, PYTHONPATH=str(ROOT / "src"))


def hybridnav_process(*args, **kw):
    """``python -m hybridnav ARGS`` started in the repository root (``subprocess.Popen`` keywords)."""
    return subprocess.Popen([sys.executable, "-m", "hybridnav", *map(str, args)], env=hybridnav_env(), cwd=ROOT, **kw)


def start_device_simulator(links, *extra, scenario=SIM_SCENARIO, devices=3, timeout_s=120.0):
    """``simulate-devices SCENARIO --now --link-dir LINKS EXTRA...``, once it printed its ``devices``
    ports; returns ``(process, {device: port})``.  Fails the test when it prints none in time or ends."""
    proc = hybridnav_process("simulate-devices", scenario, "--now", "--link-dir", links, *extra,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    ports = {}
    deadline = time.monotonic() + timeout_s
    while len(ports) < devices:
        if not sel.select(max(0.0, deadline - time.monotonic())):
            proc.kill()
            pytest.fail("simulate-devices printed no ports within %g s" % timeout_s)
        line = proc.stdout.readline().decode()
        if not line:
            pytest.fail("simulate-devices ended: %s" % proc.stderr.read().decode())
        name, _, rest = line.strip().partition(": ")
        ports[name] = rest.split(" (")[0]
    return proc, ports


def stop_device_simulator(proc):
    """SIGTERM; its ``sent:`` line -> {device: items sent}."""
    proc.send_signal(signal.SIGTERM)
    try:
        _out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    sent_line = [ln for ln in err.decode().splitlines() if ln.startswith("sent: ")]
    assert sent_line, err.decode()
    out = {}
    for part in sent_line[0][len("sent: "):].split(", "):
        name, count = part.split()[:2]
        out[name] = int(count)
    return out
