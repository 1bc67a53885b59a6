"""File names inside a run folder (docs/formats.md, "Run folder").

A run folder holds everything later tools (the report) need: a copy of the scenario, the GNSS
fixes the run used (as a GNSS CSV), the reference trajectory when known, one solution file per
IMU and filter model, ``metrics.json``, ``run.json`` (time base, windows, counted rejections)
and, for simulated runs, the IMU logs.  ``hybridnav.runner`` writes it.
"""

from pathlib import Path

from hybridnav.fusion.config import solution_name  # noqa: F401  (one implementation, re-exported)

SCENARIO_FILE = "scenario.toml"
GNSS_FILE = "gnss.csv"
REFERENCE_FILE = "reference.csv"
METRICS_FILE = "metrics.json"
RUN_INFO_FILE = "run.json"
NMEA_FILE = "gnss.nmea"  # written by `hybridnav sim` (the simulated receiver's log), not by a run


def imu_file_name(imu_name):
    """``imu_<name>.csv``: an IMU log (generic IMU CSV) as `hybridnav sim` and a simulated run write it."""
    return "imu_%s.csv" % imu_name


def solution_file(run_dir, name):
    """Path of ``solution_<name>.csv`` in a run folder."""
    return Path(run_dir) / ("solution_%s.csv" % name)
