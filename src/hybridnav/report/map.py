"""``map.html``: an interactive map of the run's tracks (plotly, plotly.js embedded in the file).

The page carries plotly.js from the installed plotly package (``include_plotlyjs=True``), so it
needs no network.  Why not plotly's ``scattermap`` traces: their map library (MapLibre, inside
plotly.js) starts a module web worker from a ``blob:`` URL, which Chromium refuses for a page
opened from a file (``file://``, an opaque origin), so a map saved to disk draws nothing.  The
tracks are therefore ordinary scatter traces (SVG) in local Web Mercator metres, east and north
of the map origin (the Mercator scale at the origin removed, so the axes read as metres), with
equal axis scales.  Under them, one layout image per map tile (``{z}/{x}/{y}`` raster tiles,
the OpenStreetMap slippy-map scheme, in the same coordinates: :mod:`hybridnav.io.map_tiles`): online the tiles show, offline
their requests fail and the tracks still draw on the plain background.  A button switches the
tiles off.  Colours are the report's (:mod:`hybridnav.report.run_data`).  The tracks drawn are
:meth:`hybridnav.report.run_data.RunData.tracks`: each within 0.5 m of every sample of its file
(Douglas-Peucker), the GNSS fixes whole; every dead-reckoning window is a wide band in its
kind's shade, named in the legend.
"""

import numpy as np
import plotly.graph_objects as go

from hybridnav.io.csv_formats import write_atomic_text
from hybridnav.io.map_tiles import TILE_ATTRIBUTION, LocalMercator, tile_images
from hybridnav.report.run_data import OUTAGE_COLOR

MAP_DIV_ID = "hybridnav-map"


def _hover(run, t):
    return ["t = %.1f s" % v for v in run.rel(t)]


def _rgba(hex_rgb, alpha):
    h = hex_rgb.lstrip("#")
    return "rgba(%d,%d,%d,%.2f)" % (int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16), alpha)


def map_figure(run):
    """The plotly Figure of the map: GNSS-denied stretches, reference, GNSS fixes, solutions, DR starts."""
    from hybridnav.report.figures import origin, reference_label, window_color, window_label

    org = origin(run)
    proj = LocalMercator(org[0], org[1])
    fig = go.Figure()

    def add(lat, lon, t, **style):
        east, north = proj.east_north(lat, lon)
        # 1 cm: far below the tracks' 0.5 m tolerance, and a third of the page's bytes.
        east, north = np.round(east, 2), np.round(north, 2)
        text = None
        if t is not None:
            text = ["t = %.1f s<br>%.7f° N, %.7f° E" % (tr, la, lo) for tr, la, lo in zip(run.rel(t), lat, lon)]
        fig.add_trace(go.Scatter(x=east, y=north, text=text, hoverinfo="text+name" if text else "skip", **style))

    tracks = {track.name: track for track in run.tracks()}
    base = tracks.get("reference", tracks.get("gnss"))
    if base is not None:
        c = base.columns
        seen = set()
        t = c["t_s"]
        for start, end, kind in run.windows:
            lo, hi = max(start, t[0]), min(end, t[-1])
            if len(t) and lo < hi:
                # The window's ends on the track (within its 0.5 m), and the vertices between.
                ts = np.concatenate(([lo], t[(t > lo) & (t < hi)], [hi]))
                lat, lon = np.interp(ts, t, c["lat_deg"]), np.interp(ts, t, c["lon_deg"])
                add(lat, lon, None, mode="lines", name=window_label(kind),
                    line=dict(width=14, color=_rgba(window_color(kind), 0.45)), legendgroup=kind,
                    showlegend=kind not in seen)
                seen.add(kind)
    for key, name, style in (("reference", reference_label(run), dict(mode="lines", line=dict(width=2))),
                             ("gnss", "GNSS fixes", dict(mode="markers", marker=dict(size=5)))):
        if key in tracks:
            c = tracks[key].columns
            style = {k: dict(v, color=run.color(key)) if isinstance(v, dict) else v for k, v in style.items()}
            add(c["lat_deg"], c["lon_deg"], c["t_s"], name=name, **style)
    for name in run.solutions:
        c = tracks[name].columns
        add(c["lat_deg"], c["lon_deg"], c["t_s"], mode="lines", name=name, line=dict(width=3, color=run.color(name)))
    markers = run.markers()
    if markers:
        add(np.array([m.lat_deg for m in markers]), np.array([m.lon_deg for m in markers]),
            np.array([m.t_s for m in markers]), mode="markers", name="dead-reckoning start",
            marker=dict(size=16, symbol="star", color=OUTAGE_COLOR, line=dict(width=1, color="black")))
    xs = np.concatenate([np.asarray(tr.x, dtype=float) for tr in fig.data]) if fig.data else np.zeros(1)
    ys = np.concatenate([np.asarray(tr.y, dtype=float) for tr in fig.data]) if fig.data else np.zeros(1)
    tiles = tile_images(proj, xs, ys)
    fig.update_layout(
        title="%s: tracks (map tiles when online, plain background offline)" % run.name,
        images=tiles, plot_bgcolor="#f4f4f0", paper_bgcolor="white", hovermode="closest",
        xaxis=dict(title="east of %.6f° E [m]" % org[1], showgrid=False, zeroline=False,
                   range=[float(np.nanmin(xs)) - 20, float(np.nanmax(xs)) + 20]),
        yaxis=dict(title="north of %.6f° N [m]" % org[0], showgrid=False, zeroline=False, scaleanchor="x", scaleratio=1,
                   range=[float(np.nanmin(ys)) - 20, float(np.nanmax(ys)) + 20]),
        margin=dict(l=60, r=10, t=50, b=110),
        legend=dict(orientation="h", x=0.0, y=-0.1, yanchor="top", bgcolor="rgba(255,255,255,0.85)"),
        annotations=[dict(text=TILE_ATTRIBUTION, xref="paper", yref="paper", x=1.0, y=0.0, xanchor="right",
                          yanchor="bottom", showarrow=False, font=dict(size=10, color="#555"),
                          bgcolor="rgba(255,255,255,0.7)")],
        updatemenus=[dict(type="buttons", direction="left", x=1.0, xanchor="right", y=1.06, yanchor="bottom",
                          buttons=[dict(label="tiles", method="relayout", args=[{"images": tiles}]),
                                   dict(label="plain", method="relayout", args=[{"images": []}])])],
    )
    return fig


def write_map(run, path):
    """Write ``map.html`` (plotly.js embedded; atomic).  Returns the path."""
    fig = map_figure(run)
    html = fig.to_html(include_plotlyjs=True, full_html=True, div_id=MAP_DIV_ID, default_height="94vh",
                       config={"scrollZoom": True, "displaylogo": False})
    write_atomic_text(path, html)
    return path
