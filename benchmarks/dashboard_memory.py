"""The dashboard's page over a 2 h replay at ``--speed max``: browser memory and responsiveness.

The session: a simulated 2 h drive (laps of a 1.3 km block, 10 m/s, a wait at each corner's
end) as the device simulator sends it (:func:`hybridnav.live.device_sim.device_streams`: MTData2
frames of an MTi at 100 Hz and the GPS's RMC + GGA at 1 Hz), written straight into a session
folder as ``hybridnav live`` records it (``raw/*.hnraw``: a read of 50 ms of IMU frames per
chunk, one chunk per fix, stamped with the host clock = the scenario's UTC plus 5 ms; the
connections; GNSS updates switched off for 60 s and on again every 20 min, recorded controls).
No real-time wait: the 2 h are written in a minute.

The replay runs as a user starts it: ``hybridnav replay SESSION --dashboard --speed max
--start-from-page`` (a process); a real headless Chromium (Debian's, driven by Playwright, with
``--enable-precise-memory-info``) opens the page and presses start.  Every ``--every`` seconds
of wall time it samples, through the Chrome DevTools protocol (``Performance.getMetrics``), the
page's JS heap in use (``JSHeapUsedSize``) and its DOM node count (``Nodes``), and the data time
the page shows; every sample also times a control's round trip: a ``recording`` control sent
from the page (``window.hybridnavSend``, the buttons' path) until its reply is shown in the
page's message line (refused by a replay: the server's parse, the provider, the reply, the
page's handler; nothing changes).  Each heap sample is taken after a forced garbage collection
(``HeapProfiler.collectGarbage``), so it measures what the page keeps, not when V8 collects.

Printed: the replay's data and wall time; the heap and nodes at 25 % of the data and at the end,
their ratio (end / 25 %: the must-show is "flat within 20 %", a ratio within 0.8 .. 1.2); the
control round trip at the start and at the end (median of the first and the last three
samples) and its maximum.

Run from the repo root (about 5-10 min on 2 loaded cores)::

    .venv/bin/python benchmarks/dashboard_memory.py [--hours 2] [--every 5] [--keep DIR] [--json]

``--session DIR`` replays a session written before (``--keep``) instead of writing one (the figures
of docs/results.md: the same session replayed by two versions of the server and page).  A round
trip given up after 60 s (the replay ended, or the page is that far behind) is ``None``.
"""

import argparse
import json
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run", "--enable-precise-memory-info",
                 "--disable-renderer-backgrounding", "--disable-background-timer-throttling"]
IMU_RATE_HZ = 100.0
CHUNK_S = 0.05  # IMU frames per read: what a serial read returns at 100 Hz in about 50 ms
RX_LAG_S = 0.005  # host clock = the scenario's UTC + this (a receiver's UTC on a host kept on UTC)
OFF_EVERY_S, OFF_FOR_S = 1200.0, 60.0

SIM_TOML = """
[run]
name = "memory_drive"
seed = 21
t0_utc = 2024-06-15T08:00:00Z

[trajectory]
start = {{ lat_deg = 37.5245, lon_deg = 15.0710, alt_hae_m = 122.0, heading_deg = 90.0 }}
rate_hz = 100.0
laps = {laps}
segments = [
  {{ kind = "wait", duration_s = 10.0 }},
  {{ kind = "accelerate", speed_mps = 10.0, accel_mps2 = 1.0 }},
  {{ kind = "straight", duration_s = 25.0 }},
  {{ kind = "turn", angle_deg = 90.0, radius_m = 25.0 }},
  {{ kind = "straight", duration_s = 25.0 }},
  {{ kind = "turn", angle_deg = 90.0, radius_m = 25.0 }},
  {{ kind = "straight", duration_s = 25.0 }},
  {{ kind = "turn", angle_deg = 90.0, radius_m = 25.0 }},
  {{ kind = "straight", duration_s = 25.0 }},
  {{ kind = "turn", angle_deg = 90.0, radius_m = 25.0 }},
  {{ kind = "stop", decel_mps2 = 1.0 }},
  {{ kind = "wait", duration_s = 5.0 }},
]

[[imu]]
name = "mti"
preset = "mti"
rate_hz = 100.0

[gnss]
rate_hz = 1.0
latency_s = 0.0
"""

DEVICE_TOML = """
[run]
name = "memory_session"

[[imu]]
name = "mti"
source = "serial"
port = "/dev/null-mti"
protocol = "xsens"
rate_hz = 100.0
euler_convention = "nwu"
  [imu.filter]
  models = ["corrected"]
  convergence_s = 2.0
  levelling_s = 2.0

[gnss]
source = "serial"
port = "/dev/null-gps"
protocol = "nmea"
gnss_delay_s = 0.0
"""


def lap_s():
    """Seconds of one lap of SIM_TOML (accelerate 10 s, four 25 s straights, four quarter turns of
    25 m radius at 10 m/s, stop 10 s, wait 5 s)."""
    return 10.0 + 4 * 25.0 + 4 * (0.5 * np.pi * 25.0 / 10.0) + 10.0 + 5.0


def write_session(folder, hours):
    """A session folder of ``hours`` of the simulated drive (module docstring); returns its data seconds."""
    from hybridnav.live.device_sim import device_streams
    from hybridnav.live.devices import device_specs
    from hybridnav.live.recording import CONTROLS_NAME, KIND_CONTROL, KIND_DATA, KIND_EVENT, RecordingWriter, recording_file
    from hybridnav.live.session import RAW_DIR, SESSION_FILE, SESSION_FORMAT
    from hybridnav.scenario import load_scenario

    folder = Path(folder)
    raw = folder / RAW_DIR
    raw.mkdir(parents=True)
    laps = int(np.ceil((hours * 3600.0 - 10.0) / lap_s()))
    sim_path = folder.parent / "memory_drive_sim.toml"
    sim_path.write_text(SIM_TOML.format(laps=laps))
    streams = {s.name: s for s in device_streams(load_scenario(sim_path))}
    (folder / "scenario.toml").write_text(DEVICE_TOML)
    scenario = load_scenario(folder / "scenario.toml")
    specs = device_specs(scenario)
    t0 = load_scenario(sim_path).run.t0_posix_s
    end_s = hours * 3600.0
    # (t_rx_s, device, payload): the IMU's frames in reads of CHUNK_S, one read per fix
    reads = []
    imu = streams["mti"]
    t = imu.times_s
    slots = np.floor(t / CHUNK_S).astype(np.int64)
    cuts = np.flatnonzero(np.diff(slots)) + 1
    for a, b in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [len(t)]])):
        if t[b - 1] > end_s:
            break
        reads.append((t0 + t[b - 1] + RX_LAG_S, "mti", b"".join(imu.encode(imu.items[i]) for i in range(a, b))))
    gps = streams["gps"]
    for ti, item in zip(gps.times_s, gps.items):
        if ti <= end_s:
            reads.append((t0 + ti + RX_LAG_S, "gps", gps.encode(item)))
    reads.sort(key=lambda r: r[0])
    writers = {s.name: RecordingWriter(recording_file(raw, s.name)) for s in specs}
    controls = RecordingWriter(recording_file(raw, CONTROLS_NAME))
    seq = 0
    for name in writers:
        seq += 1
        writers[name].append_json(KIND_EVENT, seq, t0, {"event": "connected", "port": "/dev/null-" + name})
    switches = sorted([(t0 + k * OFF_EVERY_S, False) for k in range(1, int(end_s // OFF_EVERY_S) + 1)]
                      + [(t0 + k * OFF_EVERY_S + OFF_FOR_S, True) for k in range(1, int(end_s // OFF_EVERY_S) + 1)])
    for t_rx, name, payload in reads:
        while switches and switches[0][0] <= t_rx:
            t_sw, on = switches.pop(0)
            seq += 1
            controls.append_json(KIND_CONTROL, seq, t_sw, {"switch": "updates_enabled", "value": on, "imu": None,
                                                           "t_s": t_sw})
        seq += 1
        writers[name].append(KIND_DATA, seq, t_rx, payload)
    for w in list(writers.values()) + [controls]:
        w.close()
    (raw / SESSION_FILE).write_text(json.dumps({
        "format": SESSION_FORMAT, "version": 1, "started_s": t0, "data_dir": str(folder), "scenario": "scenario.toml",
        "devices": [dict(s.as_dict(), file=recording_file("", s.name).name) for s in specs],
        "controls": recording_file("", CONTROLS_NAME).name}, indent=2))
    return min(end_s, float(t[-1]))


ROUND_TRIP_JS = """() => new Promise((resolve) => {
    const box = document.getElementById('message');
    const t0 = performance.now();
    const seen = new MutationObserver(() => { seen.disconnect(); resolve(performance.now() - t0); });
    seen.observe(box, {childList: true, characterData: true, subtree: true});
    setTimeout(() => { seen.disconnect(); resolve(null); }, 60000);  // the replay ended meanwhile: no reply
    window.hybridnavSend({kind: 'recording', on: true});
})"""


def measure(hours, every_s, keep=None, session=None):
    from playwright.sync_api import sync_playwright

    tmp = Path(keep or tempfile.mkdtemp(prefix="hn-dashmem-"))
    started = time.perf_counter()
    if session is None:
        session = tmp / "session"
        data_s = write_session(session, hours)
    else:  # a session this script wrote before (--keep): its data span
        from hybridnav.live.session import read_session

        records = read_session(session)[1]["mti"]
        data_s = records[-1].t_rx_s - records[0].t_rx_s
    write_s = time.perf_counter() - started
    out = tmp / ("replay-%d" % int(time.time()))
    proc = subprocess.Popen([sys.executable, "-m", "hybridnav", "replay", str(session), "--out",
                             str(out), "--dashboard", "--port", "0", "--start-from-page"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines, url = [], None
    for line in proc.stderr:
        lines.append(line)
        found = re.search(r"dashboard: (http://\S+)", line)
        if found:
            url = found.group(1)
            break
    threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True).start()
    if url is None:
        sys.exit("no dashboard address:\n" + "".join(lines))
    samples = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1366, "height": 768})
        page.set_default_timeout(300_000)
        cdp = page.context.new_cdp_session(page)
        cdp.send("Performance.enable")
        page.goto(url)
        page.wait_for_function("document.getElementById('log').textContent.includes('ready: press start')")
        page.click("#ctl-start")
        wall0 = time.perf_counter()
        t_first = None
        while True:
            finished = proc.poll() is not None
            cdp.send("HeapProfiler.collectGarbage")
            metrics = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}
            status = page.evaluate("window.hybridnavLastStatus || {}")
            rtt_ms = None if finished else page.evaluate(ROUND_TRIP_JS)
            t_data = status.get("data_t_s")
            if t_first is None and t_data is not None:
                t_first = t_data - (status.get("run_t_s") or 0.0)
            samples.append({"wall_s": time.perf_counter() - wall0, "heap_mb": metrics["JSHeapUsedSize"] / 1e6,
                            "nodes": int(metrics["Nodes"]), "run_t_s": status.get("run_t_s"), "rtt_ms": rtt_ms})
            if finished:
                break
            time.sleep(every_s)
        browser.close()
    wall_s = samples[-1]["wall_s"]
    if proc.returncode not in (0, 3):
        sys.exit("the replay failed:\n" + "".join(lines))
    return summarise(samples, data_s, wall_s, write_s, hours)


def summarise(samples, data_s, wall_s, write_s, hours):
    seen = [s for s in samples if s["run_t_s"] is not None]
    quarter = min(seen, key=lambda s: abs(s["run_t_s"] - 0.25 * data_s))
    end = samples[-1]
    rtts = [s["rtt_ms"] for s in samples if s["rtt_ms"] is not None]
    return {
        "hours": hours, "data_s": data_s, "session_write_s": write_s, "replay_wall_s": wall_s,
        "speedup": data_s / wall_s, "samples": len(samples),
        "heap_at_25pct_mb": quarter["heap_mb"], "heap_at_25pct_run_t_s": quarter["run_t_s"],
        "heap_end_mb": end["heap_mb"], "heap_ratio_end_over_25pct": end["heap_mb"] / quarter["heap_mb"],
        "heap_max_mb": max(s["heap_mb"] for s in samples),
        "nodes_at_25pct": quarter["nodes"], "nodes_end": end["nodes"],
        "rtt_start_ms": float(np.median(rtts[:3])) if rtts else None,
        "rtt_end_ms": float(np.median(rtts[-3:])) if rtts else None,
        "rtt_max_ms": max(rtts) if rtts else None,
        "trace": [[round(s["wall_s"], 1), s["run_t_s"], round(s["heap_mb"], 2), s["nodes"], s["rtt_ms"]]
                  for s in samples],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--every", type=float, default=5.0, help="wall seconds between samples")
    ap.add_argument("--keep", help="write the session and the replay here (default: a temporary folder)")
    ap.add_argument("--session", help="replay this session (one written before with --keep) instead of writing one")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    r = measure(args.hours, args.every, args.keep, args.session and Path(args.session))
    if args.json:
        print(json.dumps(r, indent=1))
        return
    print("session: %.2f h of data (%.0f s), written in %.0f s; replay at --speed max with the page open: %.0f s "
          "wall (%.0fx real time), %d samples" % (r["data_s"] / 3600, r["data_s"], r["session_write_s"],
                                                 r["replay_wall_s"], r["speedup"], r["samples"]))
    print("JS heap in use (after a GC): %.1f MB at 25 %% of the data (run t %.0f s), %.1f MB at the end: ratio %.2f "
          "(max %.1f MB)" % (r["heap_at_25pct_mb"], r["heap_at_25pct_run_t_s"], r["heap_end_mb"],
                             r["heap_ratio_end_over_25pct"], r["heap_max_mb"]))
    print("DOM nodes: %d at 25 %%, %d at the end" % (r["nodes_at_25pct"], r["nodes_end"]))
    if r["rtt_start_ms"] is not None:
        print("control round trip (page -> server -> page's message line): %.0f ms at the start, %.0f ms at the end "
              "(median of 3), max %.0f ms" % (r["rtt_start_ms"], r["rtt_end_ms"], r["rtt_max_ms"]))
    print("trace (wall s, run t s, heap MB, nodes, round trip ms):")
    for row in r["trace"]:
        print("  %s" % row)


if __name__ == "__main__":
    main()
