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
too (``AhrsYaw``): its mean error at rest is within 2.1 deg, but in the outages it is 4.1-4.4 deg
RMS (first outage) and 9.6-9.7 deg RMS, 18 deg at worst (second, with its 30 m corner): in turns
it leans towards the apparent vertical (the seed's turn artefact, ``hybridnav.sim.ahrs``) and the
magnetic dip (60 deg here) turns that tilt error into a yaw error that lasts past the turn.

**The drive.**  Pisa, 2012-06-15 (WMM declination 2.0 deg E, dip 59.9 deg), 355 s.  30 s at rest
(static alignment), then 75 s with GNSS, 300 deg of turns both ways and speed changes (heading,
biases), a first 60 s outage (S-bend, a 90 deg corner at 11 m/s, bends at 16 m/s: 240 deg of
turns, 880 m), 76 s with GNSS (240 deg of turns), a second 60 s outage (three 90 deg corners at
10-15 m/s: 270 deg, 815 m), 40 s with GNSS and a stop.  The outages end 0.5 s after the 60 s
checkpoint, so the fix at 60 s is withheld (as the runner's outage schedule does).  GNSS from the
simulator (1 Hz, 1 m horizontal noise), no latency.  IMU: preset ``mti`` at 100 Hz.  (``consumer``
was tried: with the schema's current default noise figures for it, its preset's datasheet
densities, the plain filter is already inconsistent before the outages, with gate rejections and
re-acquisition resets while GNSS is on, so the comparison would measure that, not the aiding.)

**Statistics.**  Each claim is judged on 6 seeds x 2 outages = 12 outages, each run three times on
the *same* simulated data (same seed: identical IMU, AHRS and odometer samples, checked), without
aiding, with the odometer, with the AHRS yaw: a paired comparison.  A single outage's error is
the length of a random vector (0.6 to 13 m over 16 seeds for the plain filter), so a per-outage
"half" is no claim anyone could hold; the RMS over the 12 outages is.  Its spread, measured over
16 seeds (6-seed sets drawn from them): the odometer/plain ratio of the 60 s error 0.86 median,
0.72-0.97 (5-95 %); of the maximum over the outage 0.64, 0.46-0.80.  Heading bounds are per
outage (the claim says "stays"): 12 outages, each with 240-270 deg of turns.

Errors are recomputed here from ``solution_<imu>-ins15.csv`` and ``reference.csv`` with pymap3d
(and cross-checked against ``metrics.json``); the declination of the AHRS check comes from
pygeomag directly.
"""

import hashlib
import json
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


@dataclass(frozen=True)
class DriveSpec:
    """A simulated drive: its segments, its outages ``[start_s, end_s)`` from the run start (each
    ending 0.5 s after its 60 s checkpoint) and what the truth must show inside each outage."""

    segments: tuple
    outages_s: tuple
    min_speed_mps: float
    max_speed_mps: float
    min_turning_deg: float


WINDING = DriveSpec(segments=(
    ("wait", dict(duration_s=WAIT_S)),
    # with GNSS: 75 s of driving, 300 deg of turns both ways, speed changes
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
), outages_s=((115.0, 175.5), (252.0, 312.5)), min_speed_mps=10.0, max_speed_mps=16.0, min_turning_deg=200.0)

SWEEPING = DriveSpec(segments=(
    ("wait", dict(duration_s=WAIT_S)),
    # with GNSS: 70 s of driving, 300 deg of turns both ways
    ("accelerate", dict(speed_mps=15.0, accel_mps2=1.5)),
    ("straight", dict(duration_s=15.0)),
    ("turn", dict(angle_deg=90.0, radius_m=80.0)),
    ("straight", dict(duration_s=10.0)),
    ("turn", dict(angle_deg=-90.0, radius_m=80.0)),
    ("accelerate", dict(speed_mps=12.0, accel_mps2=1.0)),
    ("straight", dict(duration_s=10.0)),
    ("turn", dict(angle_deg=-120.0, radius_m=60.0)),
    # the outage (110-170 s): two long turns at 16 and 11 m/s
    ("accelerate", dict(speed_mps=16.0, accel_mps2=1.0)),
    ("straight", dict(duration_s=12.0)),
    ("turn", dict(angle_deg=90.0, radius_m=90.0)),
    ("straight", dict(duration_s=8.0)),
    ("accelerate", dict(speed_mps=11.0, accel_mps2=1.0)),
    ("turn", dict(angle_deg=100.0, radius_m=50.0)),
    ("accelerate", dict(speed_mps=15.0, accel_mps2=1.0)),
    ("straight", dict(duration_s=10.0)),
    # with GNSS to the end
    ("turn", dict(angle_deg=-90.0, radius_m=70.0)),
    ("straight", dict(duration_s=15.0)),
    ("stop", dict(decel_mps2=1.5)),
    ("wait", dict(duration_s=3.0)),
), outages_s=((110.0, 170.5),), min_speed_mps=11.0, max_speed_mps=16.0, min_turning_deg=180.0)

DRIVES = {"winding": WINDING, "sweeping": SWEEPING}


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


def scenario_text(spec, seed, ins15_keys):
    """The scenario of one run: drive ``spec``, one simulated IMU running ins15 with ``ins15_keys``."""
    segments = ",\n".join("  %s" % _inline(dict(kind=kind, **keys)) for kind, keys in spec.segments)
    ins15 = "\n".join("  %s = %s" % (k, _toml_value(v)) for k, v in ins15_keys.items())
    outages = "\n".join("[[outage]]\nstart_s = %r\nend_s = %r" % (a, b) for a, b in spec.outages_s)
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


def outage_errors(sol, ref, t0_s, outages_s):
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
    for start_s, _end_s in outages_s:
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
    """``{(drive, config, seed): Drive}`` for every drive, configuration and seed (36 runs through the runner)."""
    root = tmp_path_factory.mktemp("aiding_outages")
    out = {}
    for name, spec in DRIVES.items():
        for seed in SEEDS:
            for config, keys in CONFIGS.items():
                folder = root / ("%s_%s_%d" % (name, config, seed))
                folder.mkdir()
                path = folder / "scenario.toml"
                path.write_text(scenario_text(spec, seed, keys))
                run_dir = folder / "run"
                run_dir.mkdir()
                result = run_scenario(load_scenario(path), run_dir)
                sol = read_solution_csv(run_dir / "solution_imu-ins15.csv", strict=True).columns
                ref = read_reference_csv(run_dir / "reference.csv", strict=True).columns
                info = json.loads((run_dir / "run.json").read_text())
                out[(name, config, seed)] = Drive(
                    outages=outage_errors(sol, ref, info["t0_s"], spec.outages_s),
                    ins15_stats=info["stats"]["ins15"]["imu"], checkpoints=result.metrics["checkpoints"],
                    imu_digest=hashlib.sha256((run_dir / "imu_imu.csv").read_bytes()).hexdigest(), folder=run_dir)
    return out


def runs(drives, config):
    """``(drive name, seed, Drive)`` of one configuration, in a fixed order."""
    return [(name, seed, drives[(name, config, seed)]) for name in DRIVES for seed in SEEDS]


def _pooled(drives, config, field):
    """``field`` of every outage of every drive and seed of ``config`` (one array, fixed order)."""
    return np.array([getattr(o, field) for _name, _seed, d in runs(drives, config) for o in d.outages])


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
    """``{(drive, seed): AhrsYaw}`` from each IMU log (the AHRS angles in the device's convention)."""
    decl = declination_deg(START["lat_deg"], START["lon_deg"], START["alt_hae_m"], T0_UTC)
    out = {}
    for name, seed, drive in runs(drives, "plain"):
        info = json.loads((drive.folder / "run.json").read_text())
        convention = info["settings"]["euler_conventions"]["imu"]
        imu = read_imu_csv(drive.folder / "imu_imu.csv", strict=True).columns
        ref = read_reference_csv(drive.folder / "reference.csv", strict=True).columns
        assert np.allclose(imu["t_s"], ref["t_s"], rtol=0.0, atol=1e-5)  # one 100 Hz grid
        # NWU-reported ZYX angles of an attitude have the NED yaw negated (THESIS.md section 1)
        yaw_ned_deg = np.degrees(imu["yaw_rad"]) * (-1.0 if convention == "nwu" else 1.0)
        err = wrap_deg(yaw_ned_deg + decl - ref["yaw_deg"])
        t = ref["t_s"] - info["t0_s"]
        rest = (t >= 5.0) & (t < WAIT_S)
        inside = [(t >= a) & (t <= a + OUTAGE_LENGTH_S) for a, _b in DRIVES[name].outages_s]
        out[(name, seed)] = AhrsYaw(rest_mean_deg=float(np.mean(err[rest])),
                                    outage_rms_deg=tuple(rms(err[m]) for m in inside),
                                    outage_max_deg=tuple(float(np.abs(err[m]).max()) for m in inside))
    return out


# ---------------------------------------------------------------------------------------------
# the drive is a fair test
# ---------------------------------------------------------------------------------------------

def test_each_drive_has_turns_and_road_speeds_in_each_outage(drives):
    for name, spec in DRIVES.items():
        ref = read_reference_csv(drives[(name, "plain", SEEDS[0])].folder / "reference.csv").columns
        t = ref["t_s"] - ref["t_s"][0]
        speed = np.hypot(ref["vel_north_mps"], ref["vel_east_mps"])
        yaw = np.unwrap(np.radians(ref["yaw_deg"]))
        assert np.all(speed[t < WAIT_S - 0.5] < 1e-6)  # at rest for the alignment
        for start_s, _end_s in spec.outages_s:
            inside = (t >= start_s) & (t <= start_s + OUTAGE_LENGTH_S)
            assert spec.min_speed_mps - 1e-6 <= speed[inside].min(), (name, start_s)
            assert speed[inside].max() <= spec.max_speed_mps + 1e-6, (name, start_s)
            turned_deg = np.degrees(np.sum(np.abs(np.diff(yaw[inside]))))
            assert turned_deg > spec.min_turning_deg, (name, start_s, turned_deg)


def test_each_seed_feeds_the_three_filters_the_same_samples_and_each_aiding_is_used(drives):
    for name in DRIVES:
        for seed in SEEDS:
            digests = {drives[(name, c, seed)].imu_digest for c in CONFIGS}
            assert len(digests) == 1, "%s, seed %d: the configurations did not see the same simulated IMU" % (
                name, seed)
            plain, odo, ahrs = (drives[(name, c, seed)].ins15_stats for c in CONFIGS)
            assert plain["odometer_updates"] == 0 and plain["attitude_updates"] == 0
            # every constraint epoch while moving (10 Hz, 170 s or more) also takes the wheel speed
            assert odo["odometer_updates"] == odo["nhc_updates"] > 1700
            # the 1 s AHRS grid from the first sample on, less the gate's rejections
            assert ahrs["attitude_updates"] > 150


def test_the_plain_filter_has_converged_before_each_outage(drives):
    """GNSS on: no resets, no gate rejections, position and heading close to the truth in the 15 s
    before each outage; the checkpoints of metrics.json are the errors computed here."""
    for name, seed, drive in runs(drives, "plain"):
        assert drive.ins15_stats["resets"] == 0 and drive.ins15_stats["gate_rejections"] == 0, (name, seed)
        for k, o in enumerate(drive.outages):
            assert o.before_horizontal_max_m < 3.0, (name, seed, k, o)
            assert o.before_heading_max_deg < 1.5, (name, seed, k, o)
    for config in CONFIGS:
        for name, seed, drive in runs(drives, config):
            got = sorted((c["outage_index"], c["horizontal_m"]) for c in drive.checkpoints)
            assert [k for k, _h in got] == list(range(len(DRIVES[name].outages_s)))
            mine = [o.end_horizontal_m for o in drive.outages]
            assert [h for _k, h in got] == pytest.approx(mine, abs=1e-3), (name, config, seed)


# ---------------------------------------------------------------------------------------------
# (A) the odometer
# ---------------------------------------------------------------------------------------------

def _drift_table(drives, field):
    return "; ".join("%s s%d: %s" % (name, seed, ", ".join(
        "%.1f->%.1f" % (getattr(p, field), getattr(q, field))
        for p, q in zip(drive.outages, drives[(name, "odometer", seed)].outages)))
        for name, seed, drive in runs(drives, "plain"))


def test_odometer_aiding_halves_the_60_s_outage_drift(drives):
    """Claim (A): RMS over the 18 outages of the horizontal error 60 s in, and of its maximum over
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
    parts = []
    for name, spec in DRIVES.items():
        for k in range(len(spec.outages_s)):
            rms_k = [ahrs_yaw[(name, seed)].outage_rms_deg[k] for seed in SEEDS]
            max_k = [ahrs_yaw[(name, seed)].outage_max_deg[k] for seed in SEEDS]
            parts.append("%s outage %d: RMS %.1f..%.1f deg, max %.1f deg" % (name, k, min(rms_k), max(rms_k),
                                                                            max(max_k)))
    return ("the simulated AHRS's own true-yaw error: at rest %+.1f..%+.1f deg (mean per seed); %s"
            % (min(rest), max(rest), "; ".join(parts)))


def test_the_simulated_ahrs_yaw_meets_the_stated_accuracy_at_rest(ahrs_yaw):
    """At rest the AHRS yaw is the magnetometer's heading: its mean error (after 5 s) is within the
    stated 3 deg (measured: 2.1 deg at worst).  In the turns it is not (the numbers are in the module
    docstring and the messages below): those driving errors are what claim B has to survive."""
    for key, a in ahrs_yaw.items():
        assert abs(a.rest_mean_deg) < AHRS_YAW_SIGMA_DEG, (key, a)


def _aided_heading_table(drives):
    return "; ".join("%s s%d: %s" % (name, seed, ", ".join(
        "%.2f (%.2f without)" % (o.heading_max_deg, p.heading_max_deg)
        for o, p in zip(drive.outages, drives[(name, "plain", seed)].outages)))
        for name, seed, drive in runs(drives, "ahrs_yaw"))


def test_ahrs_yaw_aiding_keeps_the_heading_within_the_stated_accuracy_through_each_outage(drives, ahrs_yaw):
    """Claim (B), first part: with ``ahrs_aiding = "yaw"`` the heading error stays within
    ``ahrs_yaw_sigma_deg`` at every epoch of every outage (18 outages), and below the AHRS's own
    error (RMS, per outage): the filter does better than its aiding source."""
    for name, seed, drive in runs(drives, "ahrs_yaw"):
        for k, o in enumerate(drive.outages):
            assert o.heading_rms_deg < ahrs_yaw[(name, seed)].outage_rms_deg[k], (name, seed, k, o)
    worst = max((o.heading_max_deg, name, seed, k) for name, seed, drive in runs(drives, "ahrs_yaw")
                for k, o in enumerate(drive.outages))
    beyond = sum(o.heading_max_deg > AHRS_YAW_SIGMA_DEG for o in
                 (o for _n, _s, drive in runs(drives, "ahrs_yaw") for o in drive.outages))
    assert worst[0] <= AHRS_YAW_SIGMA_DEG, (
        "with AHRS-yaw aiding the heading error leaves the stated %.1f deg in %d of %d outages, up to %.2f deg "
        "(%s drive, seed %d, outage %d); maximum heading error per outage with the aiding: %s; %s"
        % (AHRS_YAW_SIGMA_DEG, beyond, len(_pooled(drives, "ahrs_yaw", "heading_max_deg")), worst[0], worst[1],
           worst[2], worst[3], _aided_heading_table(drives), _ahrs_summary(ahrs_yaw)))


@pytest.mark.xfail(strict=True, reason=(
    "measured: AHRS-yaw aiding makes the ins15 heading worse on this drive, pooled RMS heading error 0.78 deg "
    "with it and 0.42 deg without (6 seeds x 2 outages; 1.46 vs 0.82 deg for the per-outage maxima): the "
    "simulated AHRS yaw is off by 4-10 deg RMS in the outages, correlated over the turns, and the filter takes "
    "it every 1 s as white noise of ahrs_yaw_sigma_deg = 3 deg (with 10 deg: 0.43 deg, still no better)"))
def test_ahrs_yaw_aiding_gives_a_better_heading_than_no_aiding(drives, ahrs_yaw):
    """Claim (B), second part: the pooled RMS heading error over the 18 outages is smaller with the
    aiding than without."""
    plain = rms(_pooled(drives, "plain", "heading_rms_deg"))
    aided = rms(_pooled(drives, "ahrs_yaw", "heading_rms_deg"))
    assert aided < plain, (
        "AHRS-yaw aiding does not improve the heading in the outages: RMS %.2f deg with it, %.2f deg "
        "without; %s" % (aided, plain, _ahrs_summary(ahrs_yaw)))
