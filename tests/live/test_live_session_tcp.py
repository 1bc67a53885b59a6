"""LiveSession in-process on TCP devices, steered through its controls, and replayed.

The device simulator plays in a thread on TCP ports (its own sockets, as a network IMU or a
ser2net bridge would serve them); the session reads them with ``source = "tcp"``.  While it
runs, GNSS updates are switched off and on again through ``session.controls`` (what the keys
and the dashboard call, from another thread).  References: the solution files (no update row
while updates were off, updates before and after), the recorded control changes, and the
replay's files byte for byte.
"""

import threading

import numpy as np
import pytest
from device_sim_helpers import SIM_SCENARIO, TCP_MTI_GPS_TOML

from hybridnav.io.csv_formats import read_solution_csv
from hybridnav.live.device_sim import device_streams, open_ports, play
from hybridnav.live.session import LiveSession, read_session, replay_session
from hybridnav.scenario import load_scenario



@pytest.fixture(scope="module")
def steered(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tcp")
    sim_scenario = load_scenario(SIM_SCENARIO)
    streams = [s for s in device_streams(sim_scenario) if s.name in ("gps", "mti")]
    ports = open_ports(streams, tcp=True)
    stop = []
    player = threading.Thread(target=play, args=(streams, ports), daemon=True,
                              kwargs={"stop": lambda: bool(stop), "clock_now": True})
    player.start()
    path = tmp / "live.toml"
    path.write_text(TCP_MTI_GPS_TOML.format(name="live_tcp", **{s.name: p.name for s, p in zip(streams, ports)}))
    scenario = load_scenario(path)
    session = LiveSession(scenario, tmp / "session", duration_s=12.0)
    try:
        session.start()
        changes = {}
        while not session.wait(timeout_s=0.05):
            sol = session.status()["solutions"]["mti-corrected"]
            now = session.status()["data_t_s"]
            if "off" not in changes and sol.get("last_update_t_s") is not None and sol["rows"] > 100:
                session.controls.set_updates_enabled(False)
                changes["off"] = now
            elif "off" in changes and "on" not in changes and now is not None and now > changes["off"] + 4.0:
                session.controls.set_updates_enabled(True)
                changes["on"] = now
        result = session.close()
    finally:
        stop.append(True)
        player.join(timeout=10)
        for port in ports:
            port.close()
    replay_session(tmp / "session", tmp / "replay")
    return {"out": tmp / "session", "replay": tmp / "replay", "result": result, "changes": changes}


def test_updates_switched_off_and_on_through_the_controls_are_recorded_and_obeyed(steered):
    assert set(steered["changes"]) == {"off", "on"}
    log = steered["result"]["live"]["controls"]
    assert [(switch, value) for _t, switch, value, _imu in log] == [("updates_enabled", False),
                                                                     ("updates_enabled", True)]
    off_s, on_s = log[0][0], log[1][0]
    assert on_s - off_s > 3.5
    _manifest, _recordings, controls, _infos = read_session(steered["out"])
    assert [(c.json()["switch"], c.json()["value"], c.json()["t_s"]) for c in controls] == [
        ("updates_enabled", False, off_s), ("updates_enabled", True, on_s)]
    cols = read_solution_csv(steered["out"] / "solution_mti-corrected.csv").columns
    t, update = cols["t_s"], cols["update"]
    assert np.any(update[t < off_s] == 1)
    assert not np.any(update[(t > off_s + 1.0) & (t < on_s)] == 1)  # a fix measured before the switch may land
    assert np.any(update[t > on_s] == 1)
    devices = steered["result"]["live"]["devices"]
    assert devices["mti"]["records"] > 400 and devices["gps"]["records"] >= 9
    assert devices["mti"]["overflows"] == 0 and devices["mti"]["rejects"] == 0


def test_the_replay_applies_the_changes_where_the_session_did(steered):
    for name in ("solution_mti-corrected.csv", "gnss.csv"):
        assert (steered["replay"] / name).read_bytes() == (steered["out"] / name).read_bytes(), name
