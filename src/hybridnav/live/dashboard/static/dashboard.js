// hybridnav dashboard: the WebSocket /ws stream drawn with plotly.js (scatter traces, no WebGL).
// Messages and controls: docs/formats.md, "Dashboard".  Memory is bounded: every time plot's trace
// keeps its newest MAX_POINTS points (Plotly.extendTraces maxPoints); the map keeps the whole
// track, every other point of a trace dropped each time it passes MAX_POINTS (so the older track
// is the coarser; its breaks and its newest point kept); the log at most LOG_LINES lines.  The
// messages' points are gathered and drawn every DRAW_EVERY_MS (one redraw per plot), so a slow
// machine draws less often rather than falling behind the stream.
"use strict";
(function () {
  // ?max_points=N (a positive integer) sets MAX_POINTS, for a test that wants the bound reached soon
  const ASKED_POINTS = Math.floor(Number(new URLSearchParams(location.search).get("max_points")));
  const MAX_POINTS = ASKED_POINTS > 0 ? ASKED_POINTS : 3000;
  const DRAW_EVERY_MS = 400;
  const LOG_LINES = 400;
  const COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2"];
  const FONT = {size: 12};
  const state = {
    ws: null, nextId: 1, t0: null, paused: false, windowS: 60, imus: [], solutions: [], colour: {},
    traces: {}, status: null, rawImu: null, show: "", recording: false, pending: {}, noAttitudeSigma: [],
    switchSent: {},  // switch name -> the id of its control not yet replied to (the box shows the user's click)
    closing: false,  // an update said the server is stopping: no tile requests, no reconnecting
    closingAcks: [],  // closing updates' seqs, acknowledged once the tile request in flight has its answer
  };
  const $ = (id) => document.getElementById(id);

  // ------------------------------------------------------------------ plots
  const PLOTS = {
    map: {title: "Map (east/north grid; ○ dead reckoning)", x: "east [m]", y: "north [m]", equal: true},
    vel: {title: "Velocity N (solid) / E (dash), ±1σ shaded", x: "time [s]", y: "velocity [m/s]"},
    acc: {title: "Acceleration north (solid) / east (dash)", x: "time [s]", y: "acceleration [m/s²]"},
    dist: {title: "Distance from the GPS fix", x: "time [s]", y: "distance [m]"},
    sigma: {title: "Position 1σ horizontal", x: "time [s]", y: "1σ [m]"},
    att: {title: "Roll (solid) / pitch (dash), ±1σ shaded", x: "time [s]", y: "angle [deg]"},
    yaw: {title: "Yaw, ±1σ shaded", x: "time [s]", y: "yaw [deg]"},
    raw: {title: "", x: "time [s]", y: "specific force [m/s²]", y2: "rate [deg/s]"},
  };

  function layout(key) {
    const p = PLOTS[key];
    const l = {
      title: {text: p.title, font: {size: 13}, x: 0.02, y: 0.98, yanchor: "top"},
      margin: {l: 52, r: p.y2 ? 48 : 8, t: p.title ? 26 : 8, b: 36}, font: FONT,
      xaxis: {title: {text: p.x, standoff: 2}, automargin: true},
      yaxis: {title: {text: p.y, standoff: 2}, automargin: true},
      showlegend: key === "map" || key === "raw",
      legend: {orientation: "h", y: -0.12, font: {size: 11}},
      uirevision: "keep", paper_bgcolor: "#fff", plot_bgcolor: "#fff",
    };
    if (key === "map") {
      l.yaxis.scaleanchor = "x";
      l.yaxis.scaleratio = 1;
      l.legend = {orientation: "h", y: -0.1, font: {size: 11}};
      l.xaxis.gridcolor = "#ccc";
      l.yaxis.gridcolor = "#ccc";
    }
    if (p.y2) l.yaxis2 = {title: {text: p.y2, standoff: 2}, overlaying: "y", side: "right"};
    return l;
  }

  function initPlots() {
    for (const key of Object.keys(PLOTS)) {
      state.traces[key] = {};
      Plotly.newPlot("plot-" + key, [], layout(key), {responsive: true, displaylogo: false, scrollZoom: true});
    }
    addTrace("map", "GPS fixes", {mode: "markers", marker: {color: "#000", size: 5, symbol: "cross"}});
    for (const [axis, dash, y2] of [["acc x", "solid", false], ["acc y", "dash", false], ["acc z", "dot", false],
                                    ["gyro x", "solid", true], ["gyro y", "dash", true], ["gyro z", "dot", true]]) {
      const colour = y2 ? "#d62728" : "#1f77b4";
      addTrace("raw", axis, {line: {dash: dash, color: colour, width: 1}, yaxis: y2 ? "y2" : "y"});
    }
  }

  function addTrace(plot, key, style) {
    const div = $("plot-" + plot);
    const trace = Object.assign({type: "scatter", mode: "lines", x: [], y: [], name: key, hoverlabel: {namelength: -1}},
                                style);
    Plotly.addTraces(div, trace);
    state.traces[plot][key] = div.data.length - 1;
  }

  const translucent = (hex) => "rgba(" + [1, 3, 5].map((i) => parseInt(hex.slice(i, i + 2), 16)).join(",") + ",0.18)";

  function ensureSolution(name) {
    if (state.solutions.includes(name)) return;
    const colour = COLOURS[state.solutions.length % COLOURS.length];
    state.solutions.push(name);
    state.colour[name] = colour;
    const line = (dash) => ({line: {color: colour, width: 1.5, dash: dash}, legendgroup: name});
    addTrace("map", name, line("solid"));
    addTrace("map", name + " dead reckoning", {mode: "markers", marker: {color: colour, size: 6, symbol: "circle-open"},
                                               legendgroup: name, showlegend: false});
    // a ±1σ band: the lower edge, then the upper edge filled down to it (drawn before the line)
    const band = (plot, key) => {
      const edge = {line: {width: 0, color: colour}, legendgroup: name, showlegend: false, hoverinfo: "skip"};
      addTrace(plot, key + " -1σ", edge);
      addTrace(plot, key + " +1σ", Object.assign({fill: "tonexty", fillcolor: translucent(colour)}, edge));
    };
    band("vel", name + " vN");
    band("vel", name + " vE");
    addTrace("vel", name + " vN", line("solid"));
    addTrace("vel", name + " vE", line("dash"));
    addTrace("acc", name + " aN", line("solid"));
    addTrace("acc", name + " aE", line("dash"));
    addTrace("dist", name, line("solid"));
    addTrace("sigma", name, line("solid"));
    band("att", name + " roll");
    band("att", name + " pitch");
    addTrace("att", name + " roll", line("solid"));
    addTrace("att", name + " pitch", line("dash"));
    band("yaw", name);
    addTrace("yaw", name, line("solid"));
    const key = document.createElement("span");
    key.className = "key";
    key.style.setProperty("--colour", colour);
    key.textContent = name;
    $("legend").appendChild(key);
    applyShow();
  }

  function extend(plot, series) {  // series: {traceKey: [xs, ys]}, drawn at the next draw()
    const pending = state.pending[plot] || (state.pending[plot] = {});
    for (const [key, xy] of Object.entries(series)) {
      if (!(key in state.traces[plot]) || !xy[0].length) continue;
      const p = pending[key] || (pending[key] = [[], []]);
      for (let i = 0; i < xy[0].length; i++) { p[0].push(xy[0][i]); p[1].push(xy[1][i]); }
    }
  }

  function draw() {
    const range = timeRange();
    for (const [plot, series] of Object.entries(state.pending)) {
      const idx = [], xs = [], ys = [];
      for (const [key, xy] of Object.entries(series)) {
        idx.push(state.traces[plot][key]);
        xs.push(xy[0]);
        ys.push(xy[1]);
      }
      const div = $("plot-" + plot);
      if (range && plot !== "map") {  // the scrolling window, in the same redraw as the points
        div.layout.xaxis.range = range;
        div.layout.xaxis.autorange = false;
        div.layout.yaxis.autorange = true;
      }
      if (!idx.length) continue;
      if (plot !== "map") {
        Plotly.extendTraces(div, {x: xs, y: ys}, idx, MAX_POINTS);
        continue;
      }
      Plotly.extendTraces(div, {x: xs, y: ys}, idx);
      for (const i of idx) {
        const d = div.data[i];
        if (d.x.length > MAX_POINTS) {
          let [kx, ky] = [d.x, d.y];
          while (kx.length > MAX_POINTS) {  // a burst (a page opened late) may need several halvings
            let [tx, ty] = thin(kx, ky);
            if (tx.length >= kx.length) {  // nothing left to thin (all breaks): the newest points
              [tx, ty] = [kx.slice(-MAX_POINTS), ky.slice(-MAX_POINTS)];
            }
            [kx, ky] = [tx, ty];
          }
          Plotly.restyle(div, {x: [kx], y: [ky]}, [i]);
        }
      }
    }
    if (state.pending.map) refreshTiles();
    state.pending = {};
    if (state.statusPending) {
      showStatus(state.statusPending);
      state.statusPending = null;
    }
  }

  // ------------------------------------------------------------------ map tiles
  // After the map is drawn, and after a zoom or pan, the page asks the server for the tiles under
  // its view (/map/tiles: layout images whose sources are the server's /map/tile/z/x/y.png, offered
  // only when the server could fetch the first of them).  Offline the map stays the east/north
  // metre grid and its title says so; the page asks again TILE_RETRY_MS later, whatever the view
  // does meanwhile.  The view is asked for in steps of a quarter of its span, so that the growing
  // track does not ask at every redraw.  With no tile server (--tiles none) the page never asks.
  const TILE_RETRY_MS = 30000;
  const tiles = {on: false, key: null, busy: false, again: false, triedAt: 0, shown: false};
  const mapTitle = (what) => "Map (" + what + "; ○ dead reckoning)";

  function refreshTiles() {
    const div = $("plot-map");
    const xr = div.layout.xaxis.range, yr = div.layout.yaxis.range;
    if (!tiles.on) return;
    if (tiles.busy) { tiles.again = true; return; }  // asked again once the answer is in
    if (!xr || !yr || !div.data.some((d) => d.x.length)) return;
    if (state.closing || !state.ws || state.ws.readyState !== WebSocket.OPEN) return;  // the server is going
    const step = Math.max(xr[1] - xr[0], yr[1] - yr[0], 1) / 4;
    const q = (v) => Math.round(v / step);
    const key = [xr[0], xr[1], yr[0], yr[1]].map(q).join(",") + "@" + Math.round(Math.log2(step));
    if (key === tiles.key && tiles.shown) return;
    if (!tiles.shown && tiles.key !== null && Date.now() - tiles.triedAt < TILE_RETRY_MS) return;  // offline
    tiles.busy = true;
    const query = new URLSearchParams({east_min_m: xr[0], east_max_m: xr[1], north_min_m: yr[0], north_max_m: yr[1]});
    const done = () => {
      tiles.busy = false;
      tiles.key = key;
      tiles.triedAt = Date.now();
      // the server waits for these before it stops: now nothing is asked of it
      for (const seq of state.closingAcks.splice(0)) ack(seq);
      if (tiles.again) { tiles.again = false; setTimeout(refreshTiles, 0); }  // the view changed meanwhile
    };
    fetch("map/tiles?" + query.toString(), {credentials: "same-origin"})
      .then((r) => (r.ok ? r.json() : Promise.reject(new Error("HTTP " + r.status))))
      .then((answer) => {
        done();
        if (state.closing) return;  // no tile images to load from a server that is stopping
        if (answer.images.length) {
          tiles.shown = true;
          Plotly.relayout(div, {images: answer.images, "title.text": mapTitle("tiles " + answer.attribution)});
        } else if (answer.reason) {
          tiles.shown = false;
          const what = answer.offline ? "no map tiles, offline" : answer.reason;
          Plotly.relayout(div, {images: [], "title.text": mapTitle("east/north grid: " + what)});
          if (answer.offline) console.info("hybridnav map: " + answer.reason);
        }
      })
      .catch(done);
  }

  function thin(xs, ys) {  // a map track with every other point dropped: its ends, breaks (one null) kept
    const kx = [], ky = [], n = xs.length;
    const gap = (i) => i < 0 || i >= n || xs[i] === null || ys[i] === null;
    for (let i = 0; i < n; i++) {
      if (gap(i)) {
        if (ky.length && ky[ky.length - 1] === null) continue;
        kx.push(null);
        ky.push(null);
      } else if (i % 2 === 0 || gap(i - 1) || gap(i + 1)) {
        kx.push(xs[i]);
        ky.push(ys[i]);
      }
    }
    return [kx, ky];
  }

  function rel(ts) {
    if (state.t0 === null && ts.length) state.t0 = ts[0];
    return ts.map((t) => t - state.t0);
  }

  function drawSolution(name, c) {
    ensureSolution(name);
    const t = rel(c.t_s);
    const dr = c.dead_reckoning.map((d, i) => (d ? c.east_m[i] : null));
    const drN = c.dead_reckoning.map((d, i) => (d ? c.north_m[i] : null));
    extend("map", {[name]: [c.east_m, c.north_m], [name + " dead reckoning"]: [dr, drN]});
    const lo = (v, sg) => v.map((x, i) => (x === null || sg[i] === null ? null : x - sg[i]));
    const hi = (v, sg) => v.map((x, i) => (x === null || sg[i] === null ? null : x + sg[i]));
    const withBand = (key, v, sg) => ({[key]: [t, v], [key + " -1σ"]: [t, lo(v, sg)], [key + " +1σ"]: [t, hi(v, sg)]});
    extend("vel", Object.assign(withBand(name + " vN", c.vel_north_mps, c.sigma_vel_north_mps),
                                withBand(name + " vE", c.vel_east_mps, c.sigma_vel_east_mps)));
    extend("acc", {[name + " aN"]: [t, c.acc_north_mps2], [name + " aE"]: [t, c.acc_east_mps2]});
    extend("dist", {[name]: [t, c.dist_from_fix_m]});
    const sig = c.sigma_north_m.map((s, i) => (s === null || c.sigma_east_m[i] === null ? null
      : Math.hypot(s, c.sigma_east_m[i])));
    extend("sigma", {[name]: [t, sig]});
    extend("att", Object.assign(withBand(name + " roll", c.roll_deg, c.sigma_roll_deg),
                                withBand(name + " pitch", c.pitch_deg, c.sigma_pitch_deg)));
    extend("yaw", withBand(name, c.yaw_deg, c.sigma_yaw_deg));
    if (c.sigma_yaw_deg.every((v) => v === null) && !state.noAttitudeSigma.includes(name)) noAttitudeSigma(name);
  }

  function noAttitudeSigma(name) {  // said on the attitude plots: this filter has no attitude state
    state.noAttitudeSigma.push(name);
    const text = "no σ: " + state.noAttitudeSigma.join(", ") + " (AHRS)";
    const note = [{text: text, xref: "paper", yref: "paper", x: 0.01, y: 0.02, xanchor: "left", yanchor: "bottom",
                   showarrow: false, font: {size: 10, color: "#444"}, bgcolor: "rgba(255,255,255,0.75)"}];
    for (const plot of ["att", "yaw"]) Plotly.relayout("plot-" + plot, {annotations: note});
  }

  function drawRaw(imu, c) {
    if (imu !== state.rawImu) return;
    const t = rel(c.t_s);
    extend("raw", {"acc x": [t, c.acc_x_mps2], "acc y": [t, c.acc_y_mps2], "acc z": [t, c.acc_z_mps2],
                   "gyro x": [t, c.gyro_x_degps], "gyro y": [t, c.gyro_y_degps], "gyro z": [t, c.gyro_z_degps]});
    const n = c.t_s.length - 1;
    const f = (v, d) => (v === null || v === undefined ? "–" : v.toFixed(d));
    $("raw-table").innerHTML = [
      ["specific force x y z [m/s²]", f(c.acc_x_mps2[n], 3) + "  " + f(c.acc_y_mps2[n], 3) + "  " + f(c.acc_z_mps2[n], 3)],
      ["rate x y z [deg/s]", f(c.gyro_x_degps[n], 2) + "  " + f(c.gyro_y_degps[n], 2) + "  " + f(c.gyro_z_degps[n], 2)],
      ["Euler (device) roll pitch yaw [deg]", f(c.roll_deg[n], 1) + "  " + f(c.pitch_deg[n], 1) + "  " + f(c.yaw_deg[n], 1)],
      ["magnetometer", "not in the pipeline's rows"],
    ].map(([k, v]) => "<tr><td>" + k + "</td><td class='num'>" + v + "</td></tr>").join("");
  }

  function timeRange() {
    if (state.paused || state.status === null || state.t0 === null || state.status.data_t_s === null) return null;
    const now = state.status.data_t_s - state.t0;
    return [Math.max(0, now - state.windowS), Math.max(now, 1)];
  }

  function scroll() {
    const range = timeRange();
    if (!range) return;
    for (const key of ["vel", "acc", "dist", "sigma", "att", "yaw", "raw"]) {
      Plotly.relayout("plot-" + key, {"xaxis.range": range, "yaxis.autorange": true});
    }
  }

  function applyShow() {
    for (const plot of Object.keys(PLOTS)) {
      const div = $("plot-" + plot);
      const idx = [], vis = [];
      div.data.forEach((tr, i) => {
        const sol = state.solutions.find((s) => tr.name === s || tr.name.startsWith(s + " "));
        if (!sol) return;
        idx.push(i);
        vis.push(!state.show || sol.startsWith(state.show + "-"));
      });
      if (idx.length) Plotly.restyle(div, {visible: vis}, idx);
    }
  }

  function clearGraphs() {
    for (const plot of Object.keys(PLOTS)) {
      const div = $("plot-" + plot);
      const n = div.data.length;
      if (n) Plotly.restyle(div, {x: Array.from({length: n}, () => []), y: Array.from({length: n}, () => [])});
    }
    state.t0 = null;
    state.pending = {};
  }

  // ------------------------------------------------------------------ panels
  const fmt = (v, d, unit) => (v === null || v === undefined ? "–" : Number(v).toFixed(d) + (unit || ""));
  const esc = (s) => String(s).replace(/[&<>"]/g, (ch) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"}[ch]));
  const rows = (pairs) => pairs.map(([k, v]) => "<tr><td>" + esc(k) + "</td><td class='num'>" + esc(v) + "</td></tr>").join("");

  function phaseText(s) {
    if (s.phase === "converging") return "waiting sensor convergence (" + Math.ceil(s.phase_remaining_s) + " s)";
    if (s.phase === "levelling") return "levelling (" + Math.ceil(s.phase_remaining_s) + " s)";
    return s.phase;
  }

  function showStatus(st) {
    state.status = st;
    window.hybridnavLastStatus = st;
    const upd = $("status-updates");
    upd.textContent = st.updates_enabled ? "GNSS updates on" : "GNSS updates off: dead reckoning";
    upd.className = "badge " + (st.updates_enabled ? "ok" : "warn");
    // a status sent before the server took a click in must not undo the click: the box waits for its reply
    if (!("updates_enabled" in state.switchSent)) $("ctl-updates").checked = !!st.updates_enabled;
    if (!("force_fix" in state.switchSent)) $("ctl-force-fix").checked = !!st.force_fix;
    const sols = Object.entries(st.solutions || {});
    const dr = sols.map(([, s]) => s.dead_reckoning_s).filter((v) => v !== null && v !== undefined);
    const drMax = dr.length ? Math.max(...dr) : null;
    const drBadge = $("status-dr");
    const inDr = !st.updates_enabled || (drMax !== null && drMax > 2);
    drBadge.textContent = inDr ? "dead reckoning " + fmt(drMax, 1, " s") : "dead reckoning –";
    drBadge.className = "badge " + (inDr ? "warn" : "");
    const phases = [...new Set(sols.map(([, s]) => phaseText(s)))];
    $("status-phase").textContent = phases.join(" · ") || "no solution yet";
    $("status-phase").className = "badge " + (phases.length === 1 && phases[0] === "running" ? "ok" : "warn");
    const g = st.gnss || {};
    const gps = $("status-gps");
    gps.textContent = g.lost ? "GPS lost" : "GPS q" + (g.quality ?? "–") + " · " + (g.satellites ?? "–") + " sats · age " +
      fmt(g.age_s, 1, " s");
    gps.className = "badge " + (g.lost ? "bad" : (g.quality ? "ok" : "warn"));
    $("status-time").textContent = "t " + fmt(st.run_t_s, 1, " s") + (st.finished ? " (finished)" : "");
    const p = st.parameters || {};
    const imu = $("ctl-imu-param").value;
    // the fields show the values in force, except one the operator is editing (until it is sent)
    const show = (id, v) => { if (v !== undefined && v !== null && !$(id).dataset.edited) $(id).value = v; };
    show("ctl-delay", p.gnss_delay_s);
    show("ctl-hcov", p.hcov_scale);
    if (imu && p.pcov_scale) show("ctl-pcov", p.pcov_scale[imu]);
    if (imu && p.vcov_scale) show("ctl-vcov", p.vcov_scale[imu]);
    $("imu-panels").innerHTML = sols.map(([name, s]) => {
      const v = s.vel_ned_mps || [null, null, null];
      const sg = s.sigma_ned_m || [null, null, null];
      const sv = s.sigma_vel_ned_mps || [null, null, null];
      const sa = s.sigma_att_deg || [null, null, null];
      return "<div class='panel imu-panel' data-solution='" + esc(name) + "'><h2 style='color:" +
        (state.colour[name] || "#000") + "'>" + esc(name) + "</h2><table>" + rows([
        ["status", phaseText(s) + (s.updates_enabled ? "" : ", updates off")],
        ["latitude [deg]", fmt(s.lat_deg, 7)], ["longitude [deg]", fmt(s.lon_deg, 7)],
        ["altitude HAE [m]", fmt(s.alt_hae_m, 2)],
        ["velocity N E D [m/s]", fmt(v[0], 2) + " " + fmt(v[1], 2) + " " + fmt(v[2], 2)],
        ["roll pitch yaw [deg]", fmt(s.roll_deg, 1) + " " + fmt(s.pitch_deg, 1) + " " + fmt(s.yaw_deg, 1)],
        ["1σ N E D [m]", fmt(sg[0], 2) + " " + fmt(sg[1], 2) + " " + fmt(sg[2], 2)],
        ["1σ velocity N E D [m/s]", fmt(sv[0], 2) + " " + fmt(sv[1], 2) + " " + fmt(sv[2], 2)],
        ["1σ roll pitch yaw [deg]", sa.every((x) => x === null) ? "none (AHRS)"
          : fmt(sa[0], 2) + " " + fmt(sa[1], 2) + " " + fmt(sa[2], 2)],
        ["from the GPS fix [m]", fmt(s.dist_from_fix_m, 2)],
        ["since last update [s]", fmt(s.dead_reckoning_s, 1)],
      ]) + "</table></div>";
    }).join("");
    $("gps-table").innerHTML = rows([
      ["state", g.lost ? "GPS lost" : "receiving"], ["fix quality", g.quality ?? "–"], ["satellites", g.satellites ?? "–"],
      ["HDOP", fmt(g.hdop, 1)], ["age [s]", fmt(g.age_s, 1)], ["fixes", g.fixes ?? 0], ["rejects", g.rejects ?? 0],
    ]);
    const conv = sols.filter(([, s]) => s.phase === "converging");
    $("status-table").innerHTML = rows([
      ["mode", st.mode || "–"], ["running", st.running ? "yes" : "no"],
      ["convergence", conv.length ? "waiting sensor convergence (" + Math.ceil(conv[0][1].phase_remaining_s) + " s)" : "done"],
      ["levelling", sols.some(([, s]) => s.phase === "levelling") ? "levelling" : "–"],
      ["GNSS updates", st.updates_enabled ? "on" : "off (dead reckoning)"], ["force fix", st.force_fix ? "on" : "off"],
      ["dead-reckoning time [s]", fmt(drMax, 1)], ["GNSS delay [s]", fmt(p.gnss_delay_s, 2)],
      ["Hcov factor", fmt(p.hcov_scale, 3)], ["recording", st.recording ? "on" : "off"],
    ]);
    $("devices-table").innerHTML = rows(Object.entries(st.devices || {}).map(([name, d]) =>
      [name, d.state + " · " + d.records + " rec · " + d.rejects + " rej · " + d.overflows + " ovf"]));
    $("ctl-record").textContent = st.recording ? "stop recording" : "start recording";
    state.recording = !!st.recording;
  }

  function addLog(lines) {
    const box = $("log");
    const atEnd = box.scrollTop + box.clientHeight >= box.scrollHeight - 4;
    for (const line of lines) {
      const div = document.createElement("div");
      const refused = line.kind === "control" && line.text.startsWith("refused");
      div.className = refused ? "refused" : line.kind;
      div.textContent = new Date(line.wall_time_s * 1000).toISOString().slice(11, 23) + " " + line.kind + " " + line.text;
      box.appendChild(div);
    }
    while (box.childElementCount > LOG_LINES) box.removeChild(box.firstChild);
    if (atEnd) box.scrollTop = box.scrollHeight;
  }

  function showMessage(text, ok) {
    const m = $("message");
    m.textContent = text;
    m.className = ok ? "ok" : "refused";
    m.title = text;
  }

  function settingsForm(settings) {
    const form = $("settings-form");
    form.innerHTML = (settings.devices || []).map((d) =>
      "<fieldset data-device='" + esc(d.device) + "'><legend>" + esc(d.device) + " (" + esc(d.kind) + ")</legend>" +
      "<label><input type='checkbox' name='enabled'" + (d.enabled ? " checked" : "") + "> enabled</label>" +
      "<label>port <input type='text' name='port' value='" + esc(d.port) + "'></label>" +
      "<label>baud <input type='number' name='baud' value='" + esc(d.baud) + "'></label>" +
      "<label>protocol <input type='text' name='protocol' value='" + esc(d.protocol) + "' size='8'></label>" +
      "<label>rate [Hz] <input type='number' name='rate_hz' step='any' value='" + esc(d.rate_hz) + "'></label>" +
      "<button type='button' class='device-apply'>apply</button></fieldset>").join("");
    form.querySelectorAll(".device-apply").forEach((b) => b.addEventListener("click", () => {
      const fs = b.closest("fieldset");
      const get = (n) => fs.querySelector("[name=" + n + "]");
      send({kind: "device_settings", device: fs.dataset.device, enabled: get("enabled").checked, port: get("port").value,
            baud: Number(get("baud").value), protocol: get("protocol").value, rate_hz: Number(get("rate_hz").value)});
    }));
    $("ctl-scenario").innerHTML = (settings.scenario_files || []).map((f) =>
      "<option" + (f === settings.scenario ? " selected" : "") + ">" + esc(f) + "</option>").join("");
  }

  // ------------------------------------------------------------------ the stream
  function onMessage(ev) {
    const msg = JSON.parse(ev.data);
    if (msg.type === "hello") {
      state.imus = msg.imus;
      for (const sel of ["ctl-imu-param", "ctl-raw-imu"]) {
        $(sel).innerHTML = msg.imus.map((i) => "<option>" + esc(i) + "</option>").join("");
      }
      $("ctl-show").innerHTML = "<option value=''>all IMUs</option>" +
        msg.imus.map((i) => "<option>" + esc(i) + "</option>").join("");
      state.rawImu = msg.imus[0] || null;
      tiles.on = msg.map_tiles === true;
      settingsForm(msg.settings);
      addLog(msg.log || []);
      showStatus(msg.status);
      return;
    }
    if (msg.type === "reply") {
      for (const [name, id] of Object.entries(state.switchSent)) if (id === msg.id) delete state.switchSent[name];
      showMessage((msg.ok ? "accepted: " + msg.message : "refused: " + msg.error), msg.ok);
      if (msg.status) showStatus(msg.status);
      return;
    }
    if (msg.type !== "update") return;
    if (msg.closing) state.closing = true;  // the server stops once this is acknowledged: ask it for nothing more
    for (const [name, cols] of Object.entries(msg.solutions || {})) drawSolution(name, cols);
    if (msg.fixes) extend("map", {"GPS fixes": [msg.fixes.east_m, msg.fixes.north_m]});
    for (const [imu, cols] of Object.entries(msg.imu || {})) drawRaw(imu, cols);
    if (msg.log) addLog(msg.log);
    if (msg.status) {
      state.statusPending = msg.status;
      state.status = msg.status;
      window.hybridnavLastStatus = msg.status;
    }
    document.body.dataset.seq = msg.seq;
    // taken in: the server sends this page at most two updates ahead of its acknowledgements; a closing
    // update only once no tile request is in flight (the server stops when it has the acknowledgement, and
    // a request it has not answered by then would meet a closed port)
    if (state.closing && tiles.busy) state.closingAcks.push(msg.seq);
    else ack(msg.seq);
  }

  function ack(seq) {
    if (state.ws && state.ws.readyState === WebSocket.OPEN) state.ws.send(JSON.stringify({type: "ack", seq: seq}));
  }

  function connect() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    const ws = new WebSocket(proto + "//" + location.host + "/ws" + location.search);
    state.ws = ws;
    ws.onopen = () => { $("connection").textContent = "connected"; $("connection").className = "badge ok"; };
    ws.onclose = () => {
      state.switchSent = {};  // no reply will come: the next status sets the boxes
      $("connection").textContent = state.closing ? "closed (the server ended)" : "disconnected";
      $("connection").className = "badge off";
      if (!state.closing) setTimeout(connect, 2000);
    };
    ws.onmessage = onMessage;
  }

  function send(control) {
    if (!state.ws || state.ws.readyState !== WebSocket.OPEN) {
      showMessage("refused: not connected", false);
      return;
    }
    const id = state.nextId++;
    state.ws.send(JSON.stringify({type: "control", id: id, control: control}));
    return id;
  }
  window.hybridnavSend = send;  // the same path as the page's buttons (tests, the console)
  window.hybridnavShowStatus = (st) => showStatus(st);  // as a status message does (tests, the console)
  function sendSwitch(name, value) {
    const id = send({kind: "switch", name: name, value: value});
    if (id !== undefined) state.switchSent[name] = id;
  }
  window.hybridnavSendRaw = (text) => state.ws.send(text);

  // ------------------------------------------------------------------ controls
  const number = (id) => { delete $(id).dataset.edited; return Number($(id).value); };
  function wire() {
    for (const id of ["ctl-delay", "ctl-pcov", "ctl-vcov", "ctl-hcov"]) {
      $(id).addEventListener("input", () => { $(id).dataset.edited = "1"; });
    }
    $("ctl-updates").addEventListener("change", (e) => sendSwitch("updates_enabled", e.target.checked));
    $("ctl-force-fix").addEventListener("change", (e) => sendSwitch("force_fix", e.target.checked));
    $("ctl-delay-set").addEventListener("click", () => send({kind: "parameter", name: "gnss_delay_s", value: number("ctl-delay")}));
    $("ctl-pcov-set").addEventListener("click", () =>
      send({kind: "parameter", name: "pcov_scale", value: number("ctl-pcov"), imu: $("ctl-imu-param").value}));
    $("ctl-vcov-set").addEventListener("click", () =>
      send({kind: "parameter", name: "vcov_scale", value: number("ctl-vcov"), imu: $("ctl-imu-param").value}));
    $("ctl-hcov-set").addEventListener("click", () => send({kind: "parameter", name: "hcov_scale", value: number("ctl-hcov")}));
    $("ctl-imu-param").addEventListener("change", () => {
      delete $("ctl-pcov").dataset.edited;
      delete $("ctl-vcov").dataset.edited;
      if (state.status) showStatus(state.status);
    });
    $("ctl-show").addEventListener("change", (e) => { state.show = e.target.value; applyShow(); });
    $("ctl-raw-imu").addEventListener("change", (e) => {
      state.rawImu = e.target.value;
      const div = $("plot-raw");
      Plotly.restyle(div, {x: div.data.map(() => []), y: div.data.map(() => [])});
    });
    $("ctl-window").addEventListener("change", () => { state.windowS = Math.max(5, number("ctl-window")); scroll(); });
    $("ctl-pause").addEventListener("click", () => {
      state.paused = !state.paused;
      $("ctl-pause").textContent = state.paused ? "resume" : "pause";
    });
    $("ctl-clear").addEventListener("click", clearGraphs);
    $("ctl-save").addEventListener("click", () => {
      for (const key of Object.keys(PLOTS)) {
        Plotly.downloadImage("plot-" + key, {format: "png", filename: "hybridnav-" + key, width: 1200, height: 800});
      }
    });
    $("ctl-record").addEventListener("click", () => send({kind: "recording", on: !state.recording}));
    $("ctl-scenario-set").addEventListener("click", () => send({kind: "scenario", file: $("ctl-scenario").value}));
    for (const action of ["connect", "start", "stop"]) {
      $("ctl-" + action).addEventListener("click", () => send({kind: "session", action: action}));
    }
  }

  initPlots();
  $("plot-map").on("plotly_relayout", (change) => {  // a zoom or pan (not the tiles' own relayout)
    if (Object.keys(change).some((k) => k.startsWith("xaxis") || k.startsWith("yaxis"))) refreshTiles();
  });
  wire();
  connect();
  setInterval(draw, DRAW_EVERY_MS);
})();
