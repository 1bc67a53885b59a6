"""Heading alignment from GNSS positions alone at 0.2-2 m/s, and a drive on an NMEA log alone (docs/results.md).

Two simulated experiments, each a scenario written here and run through ``run_scenario`` as
``hybridnav run`` does, the errors against the simulator's truth:

1. **Positions only** (a slow robot, a walker): 1 Hz fixes with ``NOISE_M`` of white noise per
   horizontal axis and HDOP ``HDOP`` (no velocity used, ``gnss_velocity = false``; no receiver
   sigmas: the filter takes HDOP x 4 m), the ``consumer`` IMU preset (BMI160 data sheet), NHC on,
   ZUPT/ZARU off (the simulated IMU has no vibration, so the IMU-only stationary detector cannot
   tell a smooth 0.2 m/s from rest), a route of straights and 90 deg turns at each speed; GNSS
   withheld in windows of 10, 30 and 60 s.  Printed per speed: when the heading was first known
   after moving off, the horizontal RMS with GNSS (after alignment, outside the windows) against
   the fixes' own RMS, and the error at the end of each window (median, max).
2. **NMEA alone** (RMC speed and course the only velocity, GGA HDOP the only sigma): a 10 m/s drive
   with the ``consumer`` preset and a 40 s tunnel (GNSS withheld), ins15 and the seed's corrected
   filter (on the simulated device AHRS): the error at the tunnel's end and at the first three
   fixes after it.  ins15 there estimates the preset's scale factors and the gyro's coupling to the
   z rate (``TUNNEL_ERROR_STATES``, 23 states; ``--tunnel-15-states``: the 15 states alone).

Usage: ``.venv/bin/python benchmarks/slow_alignment.py [--seeds N] [--only robot|tunnel] [--preset P]
[--speeds S ...] [--windows W ...] [--per-seed] [--tunnel-15-states] [--set KEY=VALUE ...]`` (``--per-seed``: also a row per seed, after each
table row, with that seed's figures: the robot's seeds are 100.., the tunnel's 300..)
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from hybridnav.evaluation import errors_from_columns
from hybridnav.io.csv_formats import read_gnss_csv, read_reference_csv, read_solution_csv
from hybridnav.runner import load_scenario_for_run, run_scenario

NOISE_M = 2.0
HDOP = 0.5  # the filter's sigma: HDOP x the 4 m UERE = 2 m, the noise
SPEEDS_MPS = (0.2, 0.5, 1.0, 2.0)
WINDOWS_S = (10.0, 30.0, 60.0)
WAIT_S = 20.0

ROBOT = """
[run]
name = "slow_robot"
seed = {seed}
t0_utc = 2024-06-15T10:00:00Z

[trajectory]
start = {{ lat_deg = 45.0, lon_deg = 7.6, alt_hae_m = 250.0, heading_deg = {heading} }}
rate_hz = 100.0
segments = [
  {{ kind = "wait", duration_s = {wait} }},
  {{ kind = "accelerate", speed_mps = {speed}, accel_mps2 = 0.2 }},
  {{ kind = "straight", duration_s = 80.0 }},
  {{ kind = "turn", angle_deg = 90.0, rate_degps = 10.0 }},
  {{ kind = "straight", duration_s = 80.0 }},
  {{ kind = "turn", angle_deg = 90.0, rate_degps = 10.0 }},
  {{ kind = "straight", duration_s = 80.0 }},
  {{ kind = "turn", angle_deg = -90.0, rate_degps = 10.0 }},
  {{ kind = "straight", duration_s = 80.0 }},
  {{ kind = "turn", angle_deg = -90.0, rate_degps = 10.0 }},
  {{ kind = "straight", duration_s = 80.0 }},
  {{ kind = "stop", decel_mps2 = 0.2 }},
]

[[imu]]
name = "imu"
preset = "{preset}"
rate_hz = 100.0
  [imu.filter]
  models = ["ins15"]
  [imu.filter.ins15]
  gnss_velocity = false
  zupt = false
  zaru = false
  static_gyro_mean_max_radps = 0.1  # above the BMI160 turn-on gyro bias (1 deg/s sigma) ...
  static_acc_tol_mps2 = 0.6  # ... and |f| off gravity by its 13 mg bias and 1 % scale factor: the detector must see rest

[gnss]
source = "sim"
rate_hz = 1.0
latency_s = 0.0
noise_h_m = {noise}
noise_v_m = 4.0
hdop = {hdop}

[outage_schedule]
first_start_after_first_epoch_s = 100.0
period_s = {period}
length_s = {length}
end_margin_s = 5.0

[evaluation]
checkpoints_s = [{length}]
reference = "sim"
"""

TUNNEL = """
[run]
name = "nmea_tunnel"
seed = {seed}
t0_utc = 2024-06-15T10:00:00Z

[trajectory]
start = {{ lat_deg = 45.0, lon_deg = 7.6, alt_hae_m = 250.0, heading_deg = 75.0 }}
rate_hz = 100.0
segments = [
  {{ kind = "wait", duration_s = 20.0 }},
  {{ kind = "accelerate", speed_mps = 10.0, accel_mps2 = 1.0 }},
  {{ kind = "straight", length_m = 400.0 }},
  {{ kind = "turn", angle_deg = 90.0, radius_m = 30.0 }},
  {{ kind = "straight", length_m = 300.0 }},
  {{ kind = "turn", angle_deg = -60.0, radius_m = 40.0 }},
  {{ kind = "straight", length_m = 600.0 }},
  {{ kind = "turn", angle_deg = 45.0, radius_m = 50.0 }},
  {{ kind = "straight", length_m = 300.0 }},
  {{ kind = "stop", decel_mps2 = 1.0 }},
]

[[imu]]
name = "imu"
preset = "consumer"
rate_hz = 100.0
  [imu.filter]
  models = ["corrected", "ins15"]
  update_qualities = "any_valid"
  [imu.filter.ins15]
  static_gyro_mean_max_radps = 0.1
  static_acc_tol_mps2 = 0.6
{tunnel_error_states}

[gnss]
source = "sim"
rate_hz = 1.0
latency_s = 0.0
noise_h_m = 1.5
noise_v_m = 3.0
hdop = 0.8

[[outage]]
start_s = {tunnel_start}
end_s = {tunnel_end}

[evaluation]
checkpoints_s = [10.0, 20.0, 30.0, 40.0]
reference = "sim"
"""
#: ins15's error states on the tunnel (``--tunnel-15-states``: none of them): the consumer preset's 1 % scale
#: factors and its 0.01 rad cross-axis terms, the gyro's coupling to the z rate (21 + 2 states; docs/results.md,
#: "The gyro's coupling to the turn rate as states"), the errors of the IMU the simulator draws
TUNNEL_ERROR_STATES = """  scale_factors = true
  gyro_coupling_sigma_rad = 0.01"""
TUNNEL_START_S = 110.0
TUNNEL_S = 40.0


#: ``hybridnav run --set`` overrides given on the command line (``--set``), applied to every run
OVERRIDES = []


def run_text(text, work, name):
    path = work / (name + ".toml")
    path.write_text(text)
    scenario, body = load_scenario_for_run(path, overrides=OVERRIDES)
    return run_scenario(scenario, work / name, scenario_text=body, overrides=OVERRIDES, overwrite=True)


def errors_of(result, solution):
    ref = dict(read_reference_csv(result.out_dir / "reference.csv").columns)
    return errors_from_columns(dict(read_solution_csv(result.solutions[solution].path).columns), ref), ref


def fix_rms_m(result):
    """Horizontal RMS of the GNSS fixes against the truth (the noise the filter is held to), at the fixes'
    own epochs: the 100 Hz truth is sampled at each fix (the fixes as the reference). The other way
    round, the 1 Hz fixes interpolated to the truth's epochs, averages neighbouring fixes' independent
    noise and reads sqrt(2/3) of it (2.31 m for 2.83 m: the figure these tables showed until 2026-12-25)."""
    fixes = dict(read_gnss_csv(result.out_dir / "gnss.csv").columns)
    ref = dict(read_reference_csv(result.out_dir / "reference.csv").columns)
    e = errors_from_columns(ref, {k: fixes[k] for k in ("t_s", "lat_deg", "lon_deg", "alt_hae_m")})
    ok = e["valid"] & np.isfinite(e["horizontal_m"])
    return float(np.sqrt(np.mean(e["horizontal_m"][ok] ** 2)))


def robot(seeds, work, preset="consumer", speeds=SPEEDS_MPS, windows=WINDOWS_S, per_seed=False):
    print("Positions only, 1 Hz, %.1f m noise per axis, HDOP %.1f (sigma %.1f m), %s IMU, NHC"
          % (NOISE_M, HDOP, HDOP * 4.0, preset))
    print("| speed [m/s] | window [s] | runs | aligned after moving off [s] (median / max) | "
          "GNSS-on RMS [m] / fixes' RMS [m] | end error median [m] | end error max [m] | n windows | mean NEES | the filter's own drms at the end, median [m] |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for speed in speeds:
        for length in windows:
            align, rms, fixes, ends, seed_rows, nees, drms = [], [], [], [], [], [], []
            for seed in range(seeds):
                text = ROBOT.format(preset=preset, speed=speed, seed=100 + seed, heading=(37.0 * seed) % 360.0, wait=WAIT_S,
                                    noise=NOISE_M, hdop=HDOP, period=length + 60.0, length=length)
                result = run_text(text, work, "robot")
                st = result.stats["ins15"]["imu"]
                t_move = result.t0_s + WAIT_S
                t_head = st["heading_init_t_s"]
                align.append(np.inf if t_head is None else t_head - t_move)
                err, _ref = errors_of(result, "imu-ins15")
                ok = err["valid"] & np.isfinite(err["horizontal_m"])
                if t_head is not None:
                    ok &= err["t_s"] >= t_head
                for a, b, _ in result.windows:
                    ok &= ~((err["t_s"] >= a) & (err["t_s"] < b))
                rms.append(float(np.sqrt(np.mean(err["horizontal_m"][ok] ** 2))))
                fixes.append(fix_rms_m(result))
                nees.append(result.metrics["summary"]["imu-ins15"]["nees_horizontal_mean"])
                # the error at each window's end (the last solution epoch inside it: metrics.json leaves
                # out checkpoints below its direction-of-travel speed, and 0.2 m/s is below it)
                good = err["valid"] & np.isfinite(err["horizontal_m"])
                seed_ends, seed_drms = [], []
                for a, b, _ in result.windows:
                    inside = np.flatnonzero(good & (err["t_s"] >= a) & (err["t_s"] < b))
                    seed_ends.append(float(err["horizontal_m"][inside[-1]]))
                    seed_drms.append(float(np.hypot(err["sigma_north_m"][inside[-1]], err["sigma_east_m"][inside[-1]])))
                ends += seed_ends
                drms += seed_drms
                seed_rows.append("| %.1f, seed %d | %.0f | 1 | %.0f | %.2f / %.2f | %.2f | %.2f | %d | %.2f | %.2f |" % (
                    speed, 100 + seed, length, align[-1], rms[-1], fixes[-1], np.median(seed_ends),
                    max(seed_ends), len(seed_ends), nees[-1], np.median(seed_drms)))
            ends = np.array(ends)
            print("| %.1f | %.0f | %d | %.0f / %.0f | %.2f / %.2f | %.2f | %.2f | %d | %.2f | %.2f |" % (
                speed, length, seeds, np.median(align), np.max(align), np.mean(rms), np.mean(fixes),
                np.median(ends), ends.max(), len(ends), np.mean(nees), np.median(drms)), flush=True)
            if per_seed:
                print("\n".join(seed_rows), flush=True)


def tunnel(seeds, work, per_seed=False, error_states=True):
    print("NMEA alone (RMC speed/course, GGA HDOP 0.8), 10 m/s, consumer IMU, a %.0f s tunnel at %.0f s"
          % (TUNNEL_S, TUNNEL_START_S))
    print("| solution | runs | error at the tunnel's end [m] (median / max) | "
          "after 1 / 2 / 3 fixes [m] (max over runs) |")
    print("|---|---|---|---|")
    rows = {}
    for seed in range(seeds):
        text = TUNNEL.format(seed=300 + seed, tunnel_start=TUNNEL_START_S, tunnel_end=TUNNEL_START_S + TUNNEL_S,
                             tunnel_error_states=TUNNEL_ERROR_STATES if error_states else "")
        result = run_text(text, work, "tunnel")
        fixes = dict(read_gnss_csv(result.out_dir / "gnss.csv").columns)["t_s"]
        a, b, _ = result.windows[0]
        after = fixes[fixes >= b][:3]
        for name in result.solutions:
            err, _ref = errors_of(result, name)
            ok = err["valid"] & np.isfinite(err["horizontal_m"])
            t = err["t_s"][ok]
            h = err["horizontal_m"][ok]
            end = float(np.interp(b - 1e-3, t, h))
            post = [float(h[np.searchsorted(t, tf + 1e-3)]) for tf in after]  # just after each fix
            rows.setdefault(name, []).append([end] + post)
    for name, values in rows.items():
        v = np.array(values)
        print("| %s | %d | %.2f / %.2f | %.2f / %.2f / %.2f |" % (
            name, len(v), np.median(v[:, 0]), v[:, 0].max(), v[:, 1].max(), v[:, 2].max(), v[:, 3].max()))
        if per_seed:
            for seed, row in enumerate(v):
                print("| %s, seed %d | 1 | %.2f | %.2f / %.2f / %.2f |" % ((name, 300 + seed) + tuple(row)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--only", choices=("robot", "tunnel"))
    ap.add_argument("--preset", default="consumer", help="the robot's IMU preset")
    ap.add_argument("--speeds", type=float, nargs="+", default=SPEEDS_MPS)
    ap.add_argument("--windows", type=float, nargs="+", default=WINDOWS_S)
    ap.add_argument("--per-seed", action="store_true", help="also a row per seed after each table row")
    ap.add_argument("--tunnel-15-states", action="store_true",
                    help="the tunnel's ins15 without the scale-factor and gyro coupling states")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override for every run (repeatable), e.g. imu.filter.ins15.gyro_misalignment_rad=0.01")
    args = ap.parse_args(argv)
    OVERRIDES[:] = args.set
    with tempfile.TemporaryDirectory() as tmp:
        if args.only != "tunnel":
            robot(args.seeds, Path(tmp), args.preset, args.speeds, args.windows, args.per_seed)
        if args.only != "robot":
            tunnel(args.seeds, Path(tmp), args.per_seed, error_states=not args.tunnel_15_states)


if __name__ == "__main__":
    main()
