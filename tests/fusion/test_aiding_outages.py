"""Two claims of the aiding issue, on a simulated drive through the runner, against the simulator's truth.

(A) "Odometer aiding halves the 60 s outage drift on a simulated drive": the strapdown filter
    ``ins15`` with its defaults (NHC on) through a 60 s GNSS outage, with and without
    ``odometer = true``; the horizontal error 60 s into the outage, and its maximum over the
    outage, with the odometer at most half of that without.
(B) "AHRS-yaw aiding keeps ins15 heading inside the AHRS's stated accuracy through a 60 s
    outage": ``ahrs_aiding = "yaw"`` on the IMU's own AHRS yaw; the heading error stays within
    the stated accuracy throughout each outage, and is smaller than without the aiding.

**The stated accuracy.**  The simulator's presets (``hybridnav.sim.imu_errors``) cite no heading
accuracy for any device's AHRS, so the figure used is the one the scenario states about the AHRS,
``[imu.filter.ins15] ahrs_yaw_sigma_deg`` (3 deg, the schema's default, written out below): it is
the accuracy the filter is told the AHRS yaw has.  What the simulated AHRS (the Mahony filter of
``hybridnav.core.mahony`` on the preset's raw sensors) really does on this drive is measured here
too (``AhrsYaw``): within about 2 deg at rest, several degrees in and after the turns, where it
leans towards the apparent vertical (the seed's turn artefact, ``hybridnav.sim.ahrs``) and the
magnetic dip (60 deg here) turns that tilt error into a yaw error.

**The drive.**  Pisa, 2012-06-15 (WMM2010 declination 2.0 deg E, dip 59.9 deg).  30 s at rest
(static alignment), then 85 s with GNSS and four turns both ways and speed changes (heading,
biases), a first 60 s outage (S-bend, a 90 deg corner at 11 m/s, bends at 16 m/s), 77 s with GNSS
(two turns, 210 deg), a second 60 s outage (three 90 deg corners), 40 s with GNSS and a stop.
Speeds 10-16 m/s in the outages, 240 and 280 deg of turning in them.  The outages end 0.5 s after
the 60 s checkpoint, so the fix at 60 s is withheld (as the runner's outage schedule does).  GNSS
from the simulator (1 Hz, 1 m horizontal noise), no latency.  IMU: preset ``mti`` at 100 Hz
(``consumer`` was tried: with the schema's default noise figures the plain filter is
inconsistent there already before the outages, gate rejections and resets with GNSS on, so the
comparison would measure that and not the aiding; see the report of this file's author).

**Statistics.**  Each claim is judged on 6 seeds x 2 outages = 12 outages, each run three times on
the *same* simulated data (same seed: identical IMU, AHRS and odometer samples, checked), without
aiding, with the odometer, with the AHRS yaw: a paired comparison.  A single outage's error is
the length of a random vector (0.6 to 13 m over 16 seeds for the plain filter), so a per-outage
"half" is no claim anyone could hold; the RMS over the 12 outages is, and its sampling spread is
small next to the factor 2 claimed (over 16 seeds, the 6-seed ratios have a 5-95 % range of about
+-0.13 around their median).  Heading bounds are per outage (the claim says "stays").

Errors are recomputed here from ``solution_<imu>-ins15.csv`` and ``reference.csv`` with pymap3d
(and cross-checked against ``metrics.json``); the declination of the AHRS check comes from
pygeomag directly.
"""

import hashlib
import json
import math
from dataclasses import dataclass
from datetime import datetime, timezone

import numpy as np
import pymap3d
import pytest

from hybridnav.io.csv_formats import read_imu_csv, read_reference_csv, read_solution_csv
from hybridnav.runner import run_scenario
from hybridnav.scenario import load_scenario

SEEDS = (1, 2, 3, 4, 5, 6)
PRESET = "mti"
IMU_RATE_HZ = 100.0
T0_UTC = datetime(2012, 6, 15, 10, 0, 0, tzinfo=timezone.utc)
START = {"lat_deg": 43.70, "lon_deg": 10.40, "alt_hae_m": 50.0, "heading_deg": 30.0}
WAIT_S = 30.0
OUTAGE_LENGTH_S = 60.0
#: [start_s, end_s) from the run start; each ends 0.5 s after its 60 s checkpoint
OUTAGES_S = ((115.0, 175.5), (252.0, 312.5))
#: the AHRS yaw accuracy the scenario states (the schema's default, written out)
AHRS_YAW_SIGMA_DEG = 3.0
#: [imu.odometer] of the simulated wheel speed (the schema's defaults, written out)
ODOMETER_NOISE_MPS = 0.05
ODOMETER_SCALE_ERROR = 0.002
#: [imu.filter.ins15] of each run; everything else is the schema's default (NHC on)
CONFIGS = {
    "plain": {},
    "odometer": {"odometer": True},
    "ahrs_yaw": {"ahrs_aiding": "yaw", "ahrs_yaw_sigma_deg": AHRS_YAW_SIGMA_DEG},
}

SEGMENTS = [
    ("wait", dict(duration_s=WAIT_S)),
    # with GNSS: 85 s, turns both ways, speed changes
    ("accelerate", dict(speed_mps=15.0, accel_mps2=1.5)),
    ("straight", dict(duration_s=10.0)),
    ("turn", dict(angle_deg=90.0, radius_m=80.0)),
    ("straight", dict(duration_s=8.0)),
    ("turn", dict(angle_deg=-90.0, radius_m=60.0)),
    ("accelerate", dict(speed_mps=12.0, accel_mps2=1.0)),
    ("turn", dict(angle_deg=-60.0, radius_m=50.0)),
    ("straight", dict(duration_s=8.0)),
    ("accelerate", dict(speed_mps=16.0, accel_mps2=1.0)),
    ("turn", dict(angle_deg=60.0, radius_m=100.0)),
    ("straight", dict(duration_s=20.0)),
    # outage 1 (115-175 s): S-bend, a corner at 11 m/s, bends at 16 m/s
    ("turn", dict(angle_deg=45.0, radius_m=80.0)),
    ("straight", dict(duration_s=6.0)),
    ("turn", dict(angle_deg=-45.0, radius_m=80.0)),
    ("accelerate", dict(speed_mps=11.0, accel_mps2=1.5)),
    ("straight", dict(duration_s=4.0)),
    ("turn", dict(angle_deg=90.0, radius_m=40.0)),
    ("accelerate", dict(speed_mps=16.0, accel_mps2=1.0)),
    ("straight", dict(duration_s=6.0)),
    ("turn", dict(angle_deg=-60.0, radius_m=90.0)),
    ("straight", dict(duration_s=6.0)),
    # with GNSS again (175.5-252 s)
    ("accelerate", dict(speed_mps=13.0, accel_mps2=1.0)),
    ("turn", dict(angle_deg=30.0, radius_m=80.0)),
    ("straight", dict(duration_s=15.0)),
    ("turn", dict(angle_deg=90.0, radius_m=60.0)),
    ("accelerate", dict(speed_mps=15.0, accel_mps2=1.0)),
    ("straight", dict(duration_s=10.0)),
    ("turn", dict(angle_deg=-120.0, radius_m=70.0)),
    ("straight", dict(duration_s=20.0)),
    # outage 2 (252-312 s): three corners
    ("accelerate", dict(speed_mps=10.0, accel_mps2=1.5)),
    ("turn", dict(angle_deg=-90.0, radius_m=30.0)),
    ("accelerate", dict(speed_mps=15.0, accel_mps2=1.0)),
    ("straight", dict(duration_s=10.0)),
    ("turn", dict(angle_deg=90.0, radius_m=80.0)),
    ("straight", dict(duration_s=8.0)),
    ("accelerate", dict(speed_mps=12.0, accel_mps2=1.5)),
    ("turn", dict(angle_deg=-90.0, radius_m=50.0)),
    # with GNSS to the end
    ("accelerate", dict(speed_mps=16.0, accel_mps2=1.0)),
    ("straight", dict(duration_s=25.0)),
    ("stop", dict(decel_mps2=1.5)),
    ("wait", dict(duration_s=3.0)),
]


# ---------------------------------------------------------------------------------------------
# the runs
# ---------------------------------------------------------------------------------------------

def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"%s"' % value
    return repr(float(value))


def _inline(table):
    return "{ %s }" % ", ".join("%s = %s" % (k, _toml_value(v)) for k, v in table.items())


def scenario_text(seed, ins15_keys):
    """The scenario of one run: the drive above, one simulated IMU running ins15 with ``ins15_keys``."""
    segments = ",\n".join("  %s" % _inline(dict(kind=kind, **keys)) for kind, keys in SEGMENTS)
    ins15 = "\n".join("  %s = %s" % (k, _toml_value(v)) for k, v in ins15_keys.items())
    outages = "\n".join("[[outage]]\nstart_s = %r\nend_s = %r" % (a, b) for a, b in OUTAGES_S)
    return f"""
[run]
name = "aiding_outages"
seed = {seed}
t0_utc = {T0_UTC.strftime("%Y-%m-%dT%H:%M:%SZ")}

[trajectory]
start = {_inline(START)}
rate_hz = 200.0
segments = [
{segments},
]

[[imu]]
name = "imu"
preset = "{PRESET}"
rate_hz = {IMU_RATE_HZ}
  [imu.odometer]
  noise_mps = {ODOMETER_NOISE_MPS}
  scale_error = {ODOMETER_SCALE_ERROR}
  [imu.filter]
  models = ["ins15"]
  [imu.filter.ins15]
{ins15}

[gnss]
latency_s = 0.0
gnss_delay_s = 0.0
noise_h_m = 1.0

{outages}

[evaluation]
checkpoints_s = [{OUTAGE_LENGTH_S}]
"""


@dataclass
class OutageErrors:
    """Errors of one solution over one outage (solution minus truth)."""

    end_horizontal_m: float  # 60 s into the outage
    max_horizontal_m: float  # over [start, start + 60 s]
    heading_rms_deg: float
    heading_max_deg: float
    speed_rms_mps: float  # horizontal speed error
    before_horizontal_max_m: float  # the 15 s before the outage, GNSS on
    before_heading_max_deg: float


@dataclass
class Drive:
    """One run: its outages' errors, the filter's counters, the checkpoints and the simulated inputs' digest."""

    outages: list
    ins15_stats: dict
    checkpoints: list
    imu_digest: str
    folder: object


def _matched(sol, ref):
    """Indices (i_sol, i_ref) of the reference epochs that have a solution row at the same time."""
    t_sol, t_ref = sol["t_s"], ref["t_s"]
    i = np.clip(np.searchsorted(t_sol, t_ref), 1, len(t_sol) - 1)
    i = np.where(np.abs(t_sol[i - 1] - t_ref) < np.abs(t_sol[i] - t_ref), i - 1, i)
    ok = np.abs(t_sol[i] - t_ref) < 1e-4
    return i[ok], np.flatnonzero(ok)


def wrap_deg(angle_deg):
    return (np.asarray(angle_deg) + 180.0) % 360.0 - 180.0


def outage_errors(sol, ref, t0_s):
    """:class:`OutageErrors` of each outage, from the solution and reference columns (pymap3d)."""
    i, j = _matched(sol, ref)
    t = ref["t_s"][j] - t0_s
    north, east, _down = pymap3d.geodetic2ned(sol["lat_deg"][i], sol["lon_deg"][i], sol["alt_hae_m"][i],
                                              ref["lat_deg"][j], ref["lon_deg"][j], ref["alt_hae_m"][j])
    horizontal = np.hypot(north, east)
    heading = np.abs(wrap_deg(sol["yaw_deg"][i] - ref["yaw_deg"][j]))
    speed = (np.hypot(sol["vel_north_mps"][i], sol["vel_east_mps"][i])
             - np.hypot(ref["vel_north_mps"][j], ref["vel_east_mps"][j]))
    out = []
    for start_s, _end_s in OUTAGES_S:
        inside = (t >= start_s - 1e-6) & (t <= start_s + OUTAGE_LENGTH_S + 1e-6)
        before = (t >= start_s - 15.0) & (t < start_s)
        k = int(np.argmin(np.abs(t - (start_s + OUTAGE_LENGTH_S))))
        out.append(OutageErrors(
            end_horizontal_m=float(horizontal[k]),
            max_horizontal_m=float(horizontal[inside].max()),
            heading_rms_deg=float(np.sqrt(np.mean(heading[inside] ** 2))),
            heading_max_deg=float(heading[inside].max()),
            speed_rms_mps=float(np.sqrt(np.mean(speed[inside] ** 2))),
            before_horizontal_max_m=float(horizontal[before].max()),
            before_heading_max_deg=float(heading[before].max())))
    return out


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    """``{(config, seed): Drive}`` for every configuration and seed (18 runs through the runner)."""
    root = tmp_path_factory.mktemp("aiding_outages")
    out = {}
    for seed in SEEDS:
        for config, keys in CONFIGS.items():
            folder = root / ("%s_%d" % (config, seed))
            folder.mkdir()
            path = folder / "scenario.toml"
            path.write_text(scenario_text(seed, keys))
            run_dir = folder / "run"
            run_dir.mkdir()
            result = run_scenario(load_scenario(path), run_dir)
            sol = read_solution_csv(run_dir / "solution_imu-ins15.csv", strict=True).columns
            ref = read_reference_csv(run_dir / "reference.csv", strict=True).columns
            info = json.loads((run_dir / "run.json").read_text())
            out[(config, seed)] = Drive(
                outages=outage_errors(sol, ref, info["t0_s"]), ins15_stats=info["stats"]["ins15"]["imu"],
                checkpoints=result.metrics["checkpoints"],
                imu_digest=hashlib.sha256((run_dir / "imu_imu.csv").read_bytes()).hexdigest(), folder=run_dir)
    return out


def _pooled(drives, config, field):
    return np.array([getattr(o, field) for seed in SEEDS for o in drives[(config, seed)].outages])


def rms(values):
    return float(np.sqrt(np.mean(np.square(values))))


# ---------------------------------------------------------------------------------------------
# the simulated AHRS's own yaw error
# ---------------------------------------------------------------------------------------------

def declination_deg(lat_deg, lon_deg, alt_hae_m, when):
    """WMM declination [deg, east +] from pygeomag (independent of hybridnav's own WMM call)."""
    from pygeomag import GeoMag

    year_start = datetime(when.year, 1, 1, tzinfo=timezone.utc)
    year_end = datetime(when.year + 1, 1, 1, tzinfo=timezone.utc)
    decimal_year = when.year + (when - year_start).total_seconds() / (year_end - year_start).total_seconds()
    return GeoMag(base_year=when.year).calculate(glat=lat_deg, glon=lon_deg, alt=alt_hae_m / 1000.0,
                                                 time=decimal_year, allow_date_outside_lifespan=True).d


@dataclass
class AhrsYaw:
    """The device AHRS's true-yaw error [deg] on one seed's drive."""

    rest_mean_deg: float  # the initial standstill, after 5 s of convergence
    outage_rms_deg: tuple  # per outage
    outage_max_deg: tuple


@pytest.fixture(scope="module")
def ahrs_yaw(drives):
    """``{seed: AhrsYaw}`` from each seed's IMU log (the AHRS angles in the device's convention)."""
    decl = declination_deg(START["lat_deg"], START["lon_deg"], START["alt_hae_m"], T0_UTC)
    out = {}
    for seed in SEEDS:
        run_dir = drives[("plain", seed)].folder
        info = json.loads((run_dir / "run.json").read_text())
        convention = info["settings"]["euler_conventions"]["imu"]
        imu = read_imu_csv(run_dir / "imu_imu.csv", strict=True).columns
        ref = read_reference_csv(run_dir / "reference.csv", strict=True).columns
        assert np.allclose(imu["t_s"], ref["t_s"], rtol=0.0, atol=1e-5)  # one 100 Hz grid
        # NWU-reported ZYX angles of an attitude have the NED yaw negated (THESIS.md section 1)
        yaw_ned_deg = np.degrees(imu["yaw_rad"]) * (-1.0 if convention == "nwu" else 1.0)
        err = wrap_deg(yaw_ned_deg + decl - ref["yaw_deg"])
        t = ref["t_s"] - info["t0_s"]
        rest = (t >= 5.0) & (t < WAIT_S)
        inside = [(t >= a) & (t <= a + OUTAGE_LENGTH_S) for a, _b in OUTAGES_S]
        out[seed] = AhrsYaw(rest_mean_deg=float(np.mean(err[rest])),
                            outage_rms_deg=tuple(rms(err[m]) for m in inside),
                            outage_max_deg=tuple(float(np.abs(err[m]).max()) for m in inside))
    return out


# ---------------------------------------------------------------------------------------------
# the drive is a fair test
# ---------------------------------------------------------------------------------------------

def test_the_drive_has_turns_and_road_speeds_in_each_outage(drives):
    ref = read_reference_csv(drives[("plain", SEEDS[0])].folder / "reference.csv").columns
    t = ref["t_s"] - ref["t_s"][0]
    speed = np.hypot(ref["vel_north_mps"], ref["vel_east_mps"])
    yaw = np.unwrap(np.radians(ref["yaw_deg"]))
    assert np.all(speed[t < WAIT_S - 0.5] < 1e-6)  # at rest for the alignment
    for start_s, _end_s in OUTAGES_S:
        inside = (t >= start_s) & (t <= start_s + OUTAGE_LENGTH_S)
        assert 10.0 - 1e-6 <= speed[inside].min() and speed[inside].max() <= 16.0 + 1e-6
        turned_deg = np.degrees(np.sum(np.abs(np.diff(yaw[inside]))))
        assert turned_deg > 200.0


def test_each_seed_feeds_the_three_filters_the_same_samples_and_each_aiding_is_used(drives):
    for seed in SEEDS:
        digests = {drives[(c, seed)].imu_digest for c in CONFIGS}
        assert len(digests) == 1, "seed %d: the configurations did not see the same simulated IMU" % seed
        plain, odo, ahrs = (drives[(c, seed)].ins15_stats for c in CONFIGS)
        assert plain["odometer_updates"] == 0 and plain["attitude_updates"] == 0
        # every constraint epoch while moving (10 Hz, about 320 s) also takes the wheel speed
        assert odo["odometer_updates"] == odo["nhc_updates"] > 3000
        assert ahrs["attitude_updates"] > 250  # the 1 s AHRS grid, over the ~320 s after the first heading


def test_the_plain_filter_has_converged_before_each_outage(drives):
    """GNSS on: no resets, no gate rejections, position and heading close to the truth in the 15 s
    before each outage; the checkpoints of metrics.json are the errors computed here."""
    for seed in SEEDS:
        drive = drives[("plain", seed)]
        assert drive.ins15_stats["resets"] == 0 and drive.ins15_stats["gate_rejections"] == 0
        for k, o in enumerate(drive.outages):
            assert o.before_horizontal_max_m < 3.0, (seed, k, o)
            assert o.before_heading_max_deg < 1.5, (seed, k, o)
        for config in CONFIGS:
            got = sorted((c["outage_index"], c["horizontal_m"]) for c in drives[(config, seed)].checkpoints)
            assert [k for k, _h in got] == [0, 1]
            mine = [o.end_horizontal_m for o in drives[(config, seed)].outages]
            assert [h for _k, h in got] == pytest.approx(mine, abs=1e-3)


# ---------------------------------------------------------------------------------------------
# (A) the odometer
# ---------------------------------------------------------------------------------------------

def _drift_table(drives, field):
    return "; ".join("s%d: %s" % (seed, ", ".join(
        "%.1f->%.1f" % (getattr(p, field), getattr(q, field))
        for p, q in zip(drives[("plain", seed)].outages, drives[("odometer", seed)].outages))) for seed in SEEDS)


def test_odometer_aiding_halves_the_60_s_outage_drift(drives):
    """Claim (A): RMS over the 12 outages of the horizontal error 60 s in, and of its maximum over
    the outage, with the odometer <= half that without."""
    end_plain, end_odo = rms(_pooled(drives, "plain", "end_horizontal_m")), rms(_pooled(drives, "odometer",
                                                                                       "end_horizontal_m"))
    max_plain, max_odo = rms(_pooled(drives, "plain", "max_horizontal_m")), rms(_pooled(drives, "odometer",
                                                                                       "max_horizontal_m"))
    speed = [rms(_pooled(drives, c, "speed_rms_mps")) for c in ("plain", "odometer")]
    heading = [rms(_pooled(drives, c, "heading_rms_deg")) for c in ("plain", "odometer")]
    why = ("in the outages the speed error falls from %.2f to %.3f m/s RMS but the heading error stays %.2f -> "
           "%.2f deg RMS, and the heading's part of the drift is not observed by a wheel speed; per seed and "
           "outage (without -> with), end %s; max %s" % (speed[0], speed[1], heading[0], heading[1],
                                                        _drift_table(drives, "end_horizontal_m"),
                                                        _drift_table(drives, "max_horizontal_m")))
    failures = ["%s: RMS %.2f m without, %.2f m with (ratio %.2f > 0.5)" % (what, plain, odo, odo / plain)
                for what, plain, odo in (("60 s into the outage", end_plain, end_odo),
                                         ("maximum over the outage", max_plain, max_odo))
                if not odo <= 0.5 * plain]
    assert not failures, "odometer aiding does not halve the 60 s outage drift: %s; %s" % ("; ".join(failures), why)


def test_odometer_aiding_removes_the_speed_error_not_the_heading_error(drives):
    """What the odometer does observe.  Its speed carries 0.2 % scale error (0.03 m/s at 16 m/s) and
    0.05 m/s white noise at 10 Hz updates, so the filter's speed error in the outage should be a few
    cm/s: bound 0.1 m/s RMS, and at most a quarter of the plain filter's.  The heading is not
    observed by it: the heading error stays that of the plain filter within 25 % (RMS, pooled)."""
    speed_plain, speed_odo = rms(_pooled(drives, "plain", "speed_rms_mps")), rms(_pooled(drives, "odometer",
                                                                                       "speed_rms_mps"))
    assert speed_odo < 0.1, speed_odo
    assert speed_odo < 0.25 * speed_plain, (speed_plain, speed_odo)
    heading_plain = rms(_pooled(drives, "plain", "heading_rms_deg"))
    heading_odo = rms(_pooled(drives, "odometer", "heading_rms_deg"))
    assert heading_odo == pytest.approx(heading_plain, rel=0.25)


# ---------------------------------------------------------------------------------------------
# (B) the AHRS yaw
# ---------------------------------------------------------------------------------------------

def _ahrs_summary(ahrs_yaw):
    rest = [a.rest_mean_deg for a in ahrs_yaw.values()]
    rms_all = [r for a in ahrs_yaw.values() for r in a.outage_rms_deg]
    max_all = [m for a in ahrs_yaw.values() for m in a.outage_max_deg]
    return ("the simulated AHRS's own true-yaw error: at rest %+.1f..%+.1f deg (mean per seed), in the outages "
            "RMS %.1f..%.1f deg, max %.1f deg" % (min(rest), max(rest), min(rms_all), max(rms_all), max(max_all)))


def test_the_simulated_ahrs_yaw_meets_the_stated_accuracy_at_rest(ahrs_yaw):
    """At rest the AHRS yaw is the magnetometer's heading: its mean error is within the stated 3 deg
    (the gyro-bias residual of the Mahony filter's integral term; the declination is the same WMM's).
    In the turns it is not (the numbers are in the messages below; the driving errors are what
    claim B has to survive)."""
    for seed, a in ahrs_yaw.items():
        assert abs(a.rest_mean_deg) < AHRS_YAW_SIGMA_DEG, (seed, a)


def test_ahrs_yaw_aiding_keeps_the_heading_within_the_stated_accuracy_through_each_outage(drives, ahrs_yaw):
    """Claim (B), first part: with ``ahrs_aiding = "yaw"`` the heading error stays within
    ``ahrs_yaw_sigma_deg`` at every epoch of every outage (12 outages), and below the AHRS's own
    error (RMS, per outage): the filter does better than its aiding source."""
    worst = max(((o.heading_max_deg, seed, k) for seed in SEEDS
                 for k, o in enumerate(drives[("ahrs_yaw", seed)].outages)))
    assert worst[0] <= AHRS_YAW_SIGMA_DEG, (
        "with AHRS-yaw aiding the heading error reaches %.2f deg (seed %d, outage %d), beyond the stated "
        "%.1f deg; %s" % (worst[0], worst[1], worst[2], AHRS_YAW_SIGMA_DEG, _ahrs_summary(ahrs_yaw)))
    for seed in SEEDS:
        for k, o in enumerate(drives[("ahrs_yaw", seed)].outages):
            assert o.heading_rms_deg < ahrs_yaw[seed].outage_rms_deg[k], (seed, k, o, ahrs_yaw[seed])


@pytest.mark.xfail(strict=True, reason=(
    "measured: AHRS-yaw aiding makes the ins15 heading worse on this drive (pooled RMS heading error "
    "about 0.8 deg with it, 0.5 deg without, 6 seeds x 2 outages): the simulated AHRS yaw is off by "
    "4.2 deg RMS (up to ~10 deg) in and after the turns, time-correlated, while the filter takes it every "
    "1 s as white noise of ahrs_yaw_sigma_deg = 3 deg; with 10 deg it is about 0.43 deg"))
def test_ahrs_yaw_aiding_gives_a_better_heading_than_no_aiding(drives, ahrs_yaw):
    """Claim (B), second part: the pooled RMS heading error over the outages is smaller with the
    aiding than without."""
    plain = rms(_pooled(drives, "plain", "heading_rms_deg"))
    aided = rms(_pooled(drives, "ahrs_yaw", "heading_rms_deg"))
    assert aided < plain, (
        "AHRS-yaw aiding does not improve the heading in the outages: RMS %.2f deg with it, %.2f deg "
        "without; %s" % (aided, plain, _ahrs_summary(ahrs_yaw)))
