"""What the dashboard server asks of a session: the provider interface, and the one of a paced run.

The server (:mod:`hybridnav.live.dashboard.server`) needs only a provider with

``feed``
    a :class:`hybridnav.live.dashboard.feed.DashboardFeed` that is one of the pipeline's sinks
    (and is told of the fixes, the IMU read-outs and the log lines where the session has them);
``controls``
    the pipeline's :class:`hybridnav.fusion.pipeline.Controls`;
``status()``
    a plain JSON-able dict (docs/formats.md, "Dashboard": the ``status`` object);
``settings()``
    the device settings and the scenario file as the page's forms show them;
``imu_names()``, ``running()``
    the IMUs a control may name; whether switches and parameters can be changed now;
``request(control)``
    the controls that are not the pipeline's (recording, device settings, the scenario file,
    connect / start / stop): returns the log line or raises
    :class:`hybridnav.live.dashboard.controls.ControlRefused`.

:class:`DashboardProvider` holds what every provider shares and refuses every ``request``;
:class:`PacedRunProvider` is the one of ``hybridnav run --realtime --dashboard`` (a simulated or
recorded scenario paced on the wall clock): its status comes from the pipeline and the rows.
"""

import threading
import time
from pathlib import Path

from hybridnav.fusion.pipeline import PARAMETERS
from hybridnav.live.dashboard.controls import ChooseScenario, ControlRefused, DeviceSettings, Session, SetRecording
from hybridnav.live.dashboard.feed import DashboardFeed


class DashboardProvider:
    """The provider interface (module docstring) with no session behind it: every request refused."""

    def __init__(self, controls, feed=None):
        self.controls = controls
        self.feed = DashboardFeed() if feed is None else feed

    def imu_names(self):
        return []

    def running(self):
        return False

    def status(self):
        return {}

    def settings(self):
        return {"devices": [], "scenario": None, "scenario_files": [], "editable": False}

    def request(self, control):
        raise ControlRefused("%s: not possible in this session" % control.kind)


class PacedRunProvider(DashboardProvider):
    """A paced ``hybridnav run``: the pipeline's status, the feed's rows, the scenario's devices.

    Give :attr:`feed` and this object to :func:`hybridnav.runner.run_scenario` as sinks with
    ``fixes_on_arrival=True`` and the same :attr:`controls`: the run calls :meth:`started` with its
    pipeline, and :meth:`fix_arrived` / :meth:`imu_arrived` go to the feed.
    """

    def __init__(self, scenario, controls, feed=None, clock=time.time, wait_for_start=False):
        super().__init__(controls, feed)
        self.scenario = scenario
        self.pipeline = None
        self.finished = False
        self._clock = clock
        #: set when the run may start (at once, or by the page's start button with ``wait_for_start``)
        self.start_requested = threading.Event()
        if not wait_for_start:
            self.start_requested.set()
        self.feed.log("message", "scenario %s: %d IMU(s), GNSS %s" % (
            scenario.run.name, len(scenario.imus), scenario.gnss.source))

    # ------------------------------------------------------------------ the run's hooks
    def started(self, pipeline):
        """The run's pipeline, before its first block (run_scenario calls this on every sink that has it);
        with ``wait_for_start`` it returns when the page's start button is pressed."""
        if not self.start_requested.is_set():
            self.feed.log("message", "ready: press start")
            self.start_requested.wait()
        self.pipeline = pipeline
        self.feed.log("message", "run started: solutions %s" % ", ".join(pipeline.solution_names))

    def write(self, solution_name, rows):
        """Solution rows: nothing (the feed, a sink of its own, keeps them)."""

    def finish(self):
        self.finished = True
        self.feed.log("message", "run finished")

    # ------------------------------------------------------------------ the interface
    def imu_names(self):
        return [imu.name for imu in self.scenario.imus]

    def running(self):
        return self.pipeline is not None and not self.finished

    def request(self, control):
        if isinstance(control, SetRecording):
            raise ControlRefused("recording: a paced run has no recorder (its run folder is its record)")
        if isinstance(control, (DeviceSettings, ChooseScenario)):
            raise ControlRefused("%s: a paced run reads its scenario's files; settings cannot change while it runs"
                                 % control.kind)
        if isinstance(control, Session):
            if control.action == "start" and not self.start_requested.is_set():
                self.start_requested.set()
                return "start: the paced run starts"
            if control.action == "start":
                raise ControlRefused("session start: the run has started already")
            raise ControlRefused("session %s: a paced run has no devices to connect and stops at the end of its data"
                                 % control.action)
        return super().request(control)

    def settings(self):
        devices = []
        for imu in self.scenario.imus:
            devices.append({"device": imu.name, "kind": "imu", "enabled": imu.enabled,
                            "port": imu.port or (imu.file or "simulated (%s)" % imu.preset),
                            "baud": imu.device_baud, "protocol": imu.device_protocol or "-",
                            "rate_hz": imu.rate_hz or imu.nominal_rate_hz})
        g = self.scenario.gnss
        devices.append({"device": "gnss", "kind": "gnss", "enabled": g.enabled,
                        "port": g.port or (g.file or "simulated receiver"), "baud": g.baud or 9600,
                        "protocol": g.protocol, "rate_hz": g.rate_hz})
        name = None if self.scenario.path is None else Path(self.scenario.path).name
        return {"devices": devices, "scenario": name, "scenario_files": [] if name is None else [name],
                "editable": False}

    def status(self):
        """The ``status`` object of docs/formats.md, "Dashboard"."""
        pipe = self.pipeline
        controls = self.controls
        now = controls.now_s
        out = {"wall_time_s": self._clock(), "data_t_s": now, "running": self.running(), "finished": self.finished,
               "recording": False, "mode": "paced run",
               "waiting_for_start": not self.start_requested.is_set()}
        out["run_t_s"] = None if (pipe is None or now is None or pipe.t0_s is None) else now - pipe.t0_s
        state = controls.state_at(float("inf") if now is None else now)
        out["updates_enabled"] = state["updates_enabled"]
        out["force_fix"] = state["force_fix"]
        out["parameters"] = self._parameters(now)
        feed = self.feed
        devices = {}
        for name in self.imu_names():
            devices[name] = {"kind": "imu", "state": "playing" if self.running() else "idle",
                             "records": feed.imu_rows_seen.get(name, 0), "rejects": 0, "overflows": 0, "bytes": None}
        gnss = feed.gnss_readout(now)
        devices["gnss"] = {"kind": "gnss", "state": "playing" if self.running() else "idle",
                           "records": gnss["fixes"], "rejects": 0, "overflows": 0, "bytes": None}
        out["devices"] = devices
        gnss["rejects"] = 0 if pipe is None else sum(v for k, v in pipe.fix_counts.items() if k != "received")
        gnss["lost"] = False
        out["gnss"] = gnss
        solutions = {}
        if pipe is not None:
            for runner in pipe.runners():
                phase, remaining = runner.phase()
                entry = {"imu": runner.imu_name, "model": runner.config.model, "phase": phase,
                         "phase_remaining_s": remaining, "initialised": bool(runner.initialised),
                         "updates_enabled": controls.state_at(float("inf") if now is None else now,
                                                              runner.imu_name)["updates_enabled"]}
                entry.update(feed.solution_readout(runner.name, now if now is not None else 0.0) or {})
                solutions[runner.name] = entry
        out["solutions"] = solutions
        return out

    def _parameters(self, now):
        t = float("inf") if now is None else now
        out = {}
        for name, (_low, _high, per_imu) in PARAMETERS.items():
            if per_imu:
                out[name] = {imu: self.controls.parameters_at(t, imu)[name] for imu in self.imu_names()}
            else:
                out[name] = self.controls.parameters_at(t)[name]
        if out["gnss_delay_s"] is None:
            out["gnss_delay_s"] = self.scenario.gnss.gnss_delay_s
        return out


class LiveSessionProvider(PacedRunProvider):
    """``hybridnav live --dashboard``: a :class:`hybridnav.live.session.LiveSession` behind the page.

    Give :attr:`feed` to the session as a sink, start the session, then :meth:`attach` it.  The
    switches and parameters go through the session's controls (numbered with the devices' chunks,
    recorded in ``raw/controls.hnraw``: its replay applies them where the session did); the device
    rows of the status are the readers' (connected, lost, bytes, records, rejects, overflows).
    """

    def __init__(self, scenario, feed=None, clock=time.time):
        from hybridnav.fusion.pipeline import Controls

        super().__init__(scenario, Controls(), feed, clock)
        self.session = None

    def attach(self, session):
        """The started session: its controls and pipeline from now on."""
        self.session = session
        self.controls = session.controls
        self.pipeline = session.output.pipeline
        self.feed.log("message", "live session: devices %s" % ", ".join(s.name for s in session.specs))

    def running(self):
        return self.session is not None and self.session.output is not None and not self.session.stopping

    def request(self, control):
        if isinstance(control, SetRecording):
            if control.on:
                return "recording: on (a live session records every device's bytes in raw/)"
            raise ControlRefused("recording: a live session always records (its replay needs raw/)")
        if isinstance(control, (DeviceSettings, ChooseScenario)):
            raise ControlRefused("%s: the devices are open; stop the session and edit the scenario to change them"
                                 % control.kind)
        if isinstance(control, Session):
            if control.action == "stop" and self.running():
                self.session.stop()
                return "stop: the session ends (the folder is finished and moved into place)"
            raise ControlRefused("session %s: the session is %s" % (
                control.action, "running" if self.running() else "not running"))
        return DashboardProvider.request(self, control)

    def status(self):
        out = super().status()
        out["mode"] = "live"
        out["recording"] = True
        if self.session is not None:  # the switches as last asked for (the consumer applies them a moment later)
            out["updates_enabled"] = self.controls.requested["updates_enabled"]
            out["force_fix"] = self.controls.requested["force_fix"]
        live = self.session.status() if self.session is not None else {}
        devices = {}
        for name, d in live.get("devices", {}).items():
            devices[name] = {"kind": d["kind"], "state": d["state"], "records": d["records"], "rejects": d["rejects"],
                             "overflows": d["overflows"], "bytes": d["bytes"], "reconnects": d["reconnects"],
                             "error": d["error"]}
        out["devices"] = devices
        gps = [d for d in devices.values() if d["kind"] == "gnss"]
        out["gnss"]["lost"] = bool(gps) and gps[0]["state"] != "connected"
        out["gnss"]["rejects"] = sum(d["rejects"] for d in gps)
        out["finished"] = self.session is not None and self.session.result is not None
        return out


class ReplayProvider(PacedRunProvider):
    """``hybridnav replay SESSION --dashboard``: a session's recordings replayed behind the page.

    Give this object and :attr:`feed` to :func:`hybridnav.live.session.replay_session` as sinks,
    with ``controls=`` :attr:`controls`: the replay calls :meth:`started` with its pipeline (with
    ``wait_for_start`` it waits there for the page's start button), :meth:`control_replayed` for
    each control change the session recorded (a line of the page's log) and :meth:`device_event`
    for each recorded connection and loss (the devices' rows and "GPS lost", as the session
    saw them).  The page's own switches and parameters act on the replay as on a paced run, from
    the latest replayed sample on (then its solutions are the session's with those changes).
    """

    def __init__(self, scenario, session_dir, manifest, feed=None, clock=time.time, wait_for_start=False):
        from hybridnav.live.session import SessionControls

        super().__init__(scenario, SessionControls(), feed, clock, wait_for_start)
        self.session_dir = Path(session_dir)
        #: device -> ``{"kind", "state"}``: the recording's devices, their state as last replayed
        self.device_states = {d["name"]: {"kind": d.get("kind", "imu"), "state": "not connected", "reconnects": 0}
                              for d in manifest["devices"]}
        self.feed.log("message", "replay of the session %s" % self.session_dir.name)

    # ------------------------------------------------------------------ the replay's hooks
    def control_replayed(self, change):
        """A control change of the session, applied by the replay (the recorded ``{switch | parameter,
        value, imu, t_s}``)."""
        name = change.get("switch", change.get("parameter"))
        self.feed.log("control", "replayed from the session: %s = %s%s from data time %.3f s" % (
            name, change["value"], "" if change.get("imu") is None else " (imu %s)" % change["imu"], change["t_s"]))

    def device_event(self, device, t_rx_s, event):
        """A recorded ``connected`` or ``lost`` event of ``device``."""
        entry = self.device_states.setdefault(device, {"kind": "imu", "state": "not connected", "reconnects": 0})
        kind = event.get("event")
        if kind == "connected":
            if entry["state"] == "lost":
                entry["reconnects"] += 1
            entry["state"] = "connected"
        elif kind == "lost":
            entry["state"] = "lost"
        self.feed.log("message", "replayed from the session: %s %s%s" % (
            device, kind, "" if not event.get("error") else " (%s)" % event["error"]))

    # ------------------------------------------------------------------ the interface
    def request(self, control):
        if isinstance(control, SetRecording):
            raise ControlRefused("recording: a replay records nothing (the session's raw/ is its recording)")
        if isinstance(control, (DeviceSettings, ChooseScenario)):
            raise ControlRefused("%s: a replay reads the session's recordings with its scenario" % control.kind)
        if isinstance(control, Session) and control.action != "start":
            raise ControlRefused("session %s: a replay has no devices and stops at the end of the recordings"
                                 % control.action)
        return super().request(control)

    def status(self):
        out = super().status()
        out["mode"] = "replay"
        devices = {}
        for name, d in self.device_states.items():
            state = d["state"] if self.running() or d["state"] != "connected" else "idle"
            if d["kind"] == "gnss":
                records = out["gnss"]["fixes"]
            else:
                records = self.feed.imu_rows_seen.get(name, 0)
            devices[name] = {"kind": d["kind"], "state": state, "records": records, "rejects": 0, "overflows": 0,
                             "bytes": None, "reconnects": d["reconnects"]}
        out["devices"] = devices
        gps = [d for d in self.device_states.values() if d["kind"] == "gnss"]
        out["gnss"]["lost"] = bool(gps) and gps[0]["state"] == "lost"
        return out
