"""The real car drive replayed N times back to back, as log files ``hybridnav run`` reads.

The drive (``../shared/data/gnss_imu/drive_0708``, 9.1 min at 100 Hz) starts and ends parked at
the same spot (1.5 m apart), so passes laid end to end make a plausible long log: a car doing the
same loop N times.  Written here:

``imu.csv``
    The raw 7-column IMU CSV, pass ``k`` with its counter advanced by ``k * P``
    (``P`` = counter span of one pass plus one median step); the values are the original text.
``imu.csv.tag``
    The TIMETAG of the original with the same start; its last ms value stretched so the IMU
    clock scale (GPST seconds per counter second) stays the original's.
``gnss.pos``
    The RTKLIB solution, pass ``k`` shifted by ``k * P * scale`` (rounded to 1 ms) in GPST; the
    epochs past the IMU's span (the last one or two of a pass) are left out before the next pass.
``scenario.toml``
    ``scenarios/car-drive-15s.toml`` pointed at these files.

The seam is not seamless in heading: the car ends parked facing about 60 deg and starts facing
about 0 deg (the filter's yaw on the single drive), a turn the IMU never saw.  After each seam the
filter keeps the old heading until GNSS velocity corrects it; an outage that starts in the
standstill after a seam (outage #12 of a 2-pass replay) then reaches 22 m at 15 s and is
followed by re-acquisitions.  A memory and speed replay, not an accuracy one.

Used by ``benchmarks/throughput.py`` (peak RSS of ``hybridnav run`` on a 1-pass and a 13-pass
replay).  Run alone: ``.venv/bin/python benchmarks/replay_drive.py OUT_DIR PASSES``.
"""

import datetime
import struct
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DRIVE = ROOT / ".." / "shared" / "data" / "gnss_imu" / "drive_0708"
SCENARIO = ROOT / "src" / "hybridnav" / "data" / "scenarios" / "car-drive-15s.toml"
_TAG_FIXED = 60 + 4 + 4 + 8


def _imu_lines(path):
    """(value text before the counter, counter) of every line with 7 fields and an integer counter."""
    heads, counters = [], []
    for line in path.read_text().splitlines():
        parts = line.rsplit(",", 1)
        if len(parts) != 2 or line.count(",") != 6 or not parts[1].strip().isdigit():
            continue
        heads.append(parts[0])
        counters.append(int(parts[1]))
    return heads, np.array(counters, dtype=np.int64)


def write_replay(out_dir, passes):
    """Write the ``passes``-fold replay into ``out_dir``; returns the scenario path and the facts."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    heads, ms = _imu_lines(DRIVE / "imu_1934.csv")
    step = int(np.median(np.diff(ms)))
    period_ms = int(ms[-1] - ms[0]) + step
    with open(out / "imu.csv", "w") as fh:
        for k in range(passes):
            off = k * period_ms
            fh.write("".join("%s,%d\n" % (h, c + off) for h, c in zip(heads, ms.tolist())))
    raw = (DRIVE / "imu_1934.csv.tag").read_bytes()
    fixed = raw[:_TAG_FIXED]
    pairs = np.frombuffer(raw[_TAG_FIXED:len(raw) - (len(raw) - _TAG_FIXED) % 8], dtype="<u4").reshape(-1, 2)
    scale = float(pairs[-1, 0]) / float(ms[-1] - ms[0])  # tag ms per counter ms over one pass
    span_new = int(ms[-1] + (passes - 1) * period_ms - ms[0])
    new_pairs = pairs.astype(np.int64).copy()
    new_pairs[-1, 0] = int(round(scale * span_new))
    (out / "imu.csv.tag").write_bytes(fixed + new_pairs.astype("<u4").tobytes())
    shift_ms = [int(round(k * period_ms * scale)) for k in range(passes + 1)]
    header, data = [], []
    for line in (DRIVE / "gnss_1934_sf.pos").read_text().splitlines():
        (header if line.startswith("%") else data).append(line)
    fmt = "%Y/%m/%d %H:%M:%S.%f"
    parsed = []
    for line in data:
        d, t, rest = line.split(None, 2)
        parsed.append((datetime.datetime.strptime(d + " " + t, fmt), rest))
    # the GNSS log runs 0.26 s past the IMU's last row: each pass's epochs stop before the next
    # pass's first one, so the times keep increasing
    t_first = parsed[0][0]
    with open(out / "gnss.pos", "w") as fh:
        fh.write("\n".join(header) + "\n")
        for k in range(passes):
            dt = datetime.timedelta(milliseconds=shift_ms[k])
            stop = t_first + datetime.timedelta(milliseconds=shift_ms[k + 1] - shift_ms[k]) if k + 1 < passes else None
            fh.write("".join("%s %s\n" % ((when + dt).strftime(fmt)[:-3], rest) for when, rest in parsed
                             if stop is None or when < stop))
    text = SCENARIO.read_text()
    text = text.replace('name = "car_drive_15s"', 'name = "car_drive_replay_%d"' % passes)
    text = text.replace('data_dir = "../../../../../shared/data/gnss_imu/drive_0708"', 'data_dir = "%s"' % out.resolve())
    text = text.replace('file = "imu_1934.csv"', 'file = "imu.csv"').replace('file = "gnss_1934_sf.pos"', 'file = "gnss.pos"')
    assert 'file = "imu.csv"' in text and 'file = "gnss.pos"' in text and str(out.resolve()) in text
    path = out / "scenario.toml"
    path.write_text(text)
    return path, {"passes": passes, "imu_rows": len(ms) * passes, "minutes": passes * period_ms * scale / 60000.0,
                  "imu_csv_mb": (out / "imu.csv").stat().st_size / 1e6}


if __name__ == "__main__":
    p, facts = write_replay(sys.argv[1], int(sys.argv[2]))
    print(p, facts)
