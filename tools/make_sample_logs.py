"""Generate the bundled vendor-style logs of ``src/hybridnav/data/sample_logs/``.

The logs a user brings look like this: an IMU CSV with the device's own column names and units
(time in milliseconds, specific force in g, rates in deg/s, the device's AHRS Euler angles in
degrees) and the receiver's NMEA log.  They are made here by the project's simulator (a drive
near Pisa with a consumer-grade MEMS IMU at 50 Hz and a 1 Hz receiver: 20 s parked, then two
laps of a 120 m by 60 m block, 125 s in all), written in those units, so that the two
scenarios reading them (``scenarios/vendor-csv-ins15.toml``: the strapdown INS on the raw
columns; ``scenarios/vendor-csv-ahrs9.toml``: the seed's filters on the Euler columns) have a
truth to be judged against (``reference.csv``).

Deterministic (fixed seed): ``python tools/make_sample_logs.py`` writes the same bytes again;
``tests/test_sample_logs.py`` checks that, and that the scenarios run.
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

from hybridnav.core.constants import STANDARD_GRAVITY_MPS2, rad_to_deg
from hybridnav.io.csv_formats import read_imu_csv
from hybridnav.runner import simulate_scenario
from hybridnav.scenario import scenario_from_dict

OUT_DIR = Path(__file__).resolve().parents[1] / "src" / "hybridnav" / "data" / "sample_logs"
IMU_FILE = "vendor_imu.csv"
#: the vendor's header, and each column's source (canonical column, scale, printf format)
VENDOR_COLUMNS = (
    ("time_ms", "t_s", 1000.0, "%.0f"),
    ("ax_g", "acc_x_mps2", 1.0 / STANDARD_GRAVITY_MPS2, "%.6f"),
    ("ay_g", "acc_y_mps2", 1.0 / STANDARD_GRAVITY_MPS2, "%.6f"),
    ("az_g", "acc_z_mps2", 1.0 / STANDARD_GRAVITY_MPS2, "%.6f"),
    ("wx_dps", "gyro_x_radps", rad_to_deg(1.0), "%.5f"),
    ("wy_dps", "gyro_y_radps", rad_to_deg(1.0), "%.5f"),
    ("wz_dps", "gyro_z_radps", rad_to_deg(1.0), "%.5f"),
    ("roll_deg", "roll_rad", rad_to_deg(1.0), "%.4f"),
    ("pitch_deg", "pitch_rad", rad_to_deg(1.0), "%.4f"),
    ("yaw_deg", "yaw_rad", rad_to_deg(1.0), "%.4f"),
)


def scenario_document():
    """The simulated drive (a scenario document, as TOML would give it)."""
    lap = [
        {"kind": "accelerate", "speed_mps": 12.0, "accel_mps2": 1.5},
        {"kind": "straight", "length_m": 120.0},
        {"kind": "turn", "angle_deg": -90.0, "radius_m": 15.0},
        {"kind": "straight", "length_m": 60.0},
        {"kind": "turn", "angle_deg": -90.0, "radius_m": 15.0},
        {"kind": "straight", "length_m": 120.0},
        {"kind": "turn", "angle_deg": -90.0, "radius_m": 15.0},
        {"kind": "straight", "length_m": 60.0},
        {"kind": "turn", "angle_deg": -90.0, "radius_m": 15.0},
    ]
    return {
        "run": {"name": "sample_logs", "seed": 17, "t0_utc": "2024-05-17T12:00:00Z"},
        "trajectory": {"start": {"lat_deg": 43.7160, "lon_deg": 10.3990, "alt_hae_m": 60.0, "heading_deg": 90.0},
                       "rate_hz": 200.0,
                       "segments": [{"kind": "wait", "duration_s": 20.0}] + lap + lap
                       + [{"kind": "stop", "decel_mps2": 2.0}, {"kind": "wait", "duration_s": 5.0}]},
        "imu": [{"name": "imu", "preset": "consumer", "rate_hz": 50.0, "filter": {"models": ["corrected"]}}],
        "gnss": {"source": "sim", "rate_hz": 1.0, "latency_s": 0.0, "noise_h_m": 0.8, "noise_v_m": 1.5,
                 "geoid_sep_m": 47.3},
        "evaluation": {"reference": "sim"},
    }


def write_vendor_imu_csv(canonical_csv, path):
    """The simulator's generic IMU CSV rewritten with the vendor's header, units and digits."""
    table = read_imu_csv(canonical_csv)
    cols = [np.asarray(table[src], dtype=float) * scale for _name, src, scale, _fmt in VENDOR_COLUMNS]
    line = ",".join(fmt for *_, fmt in VENDOR_COLUMNS) + "\n"
    with open(path, "w", encoding="utf-8", newline="\n") as out:
        out.write(",".join(name for name, *_ in VENDOR_COLUMNS) + "\n")
        for row in zip(*cols):
            out.write(line % row)


def main(out_dir=OUT_DIR):
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scenario = scenario_from_dict(scenario_document(), check_files=False)
    with tempfile.TemporaryDirectory() as tmp:
        simulate_scenario(scenario, tmp)
        write_vendor_imu_csv(Path(tmp) / "imu_imu.csv", out_dir / IMU_FILE)
        for name in ("gnss.nmea", "reference.csv"):
            (out_dir / name).write_bytes((Path(tmp) / name).read_bytes())
    return [out_dir / IMU_FILE, out_dir / "gnss.nmea", out_dir / "reference.csv"]


if __name__ == "__main__":
    for written in main(sys.argv[1] if len(sys.argv) > 1 else OUT_DIR):
        print(written)
