"""The sinks of a run: where the pipeline's solution rows go.

:class:`RunFolderSink` is the run folder: each solution streams into its own
:class:`SolutionSink` (the solution CSV written chunk by chunk by
:class:`hybridnav.io.csv_formats.CsvWriter`, and the evaluation sampling it at the reference
epochs as it goes, :class:`hybridnav.evaluation.SolutionSampler`), so no solution is held whole.
:class:`RecordSink` keeps every solution's rows as :class:`~hybridnav.sensors.records.NavSolution`
records (a consumer that wants records).  A sink is any object with ``write(solution_name, rows)``
(:mod:`hybridnav.fusion.pipeline`).
"""

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from hybridnav.core.stream import ROW_SIZE
from hybridnav.evaluation import SolutionSampler
from hybridnav.fusion.rows import solution_columns, solutions_from_rows
from hybridnav.io.csv_formats import SOLUTION_CSV, CsvWriter, read_solution_csv
from hybridnav.io.run_folder import solution_file


class SolutionSink:
    """One solution of a run, streamed into ``solution_<name>.csv`` (when the scenario writes
    solutions; with its ``segment`` column when ``segmented``: the IMU's log may be split) and into
    the evaluation (when there is a reference)."""

    def __init__(self, name, out_dir, write_file, reference, lever_arm_b_m, compressed=False, segmented=False):
        self.name = name
        self.path = solution_file(out_dir, name, compressed)
        self.segmented = bool(segmented)
        names = SOLUTION_CSV.required + (("segment",) if self.segmented else ())
        self.writer = CsvWriter(self.path, SOLUTION_CSV, names) if write_file else None
        self.sampler = None if reference is None else SolutionSampler(reference, lever_arm_b_m=lever_arm_b_m)
        self.n_rows = 0

    def write(self, rows):
        columns = solution_columns(rows, segment=self.segmented)
        if self.writer is not None:
            self.writer.write(columns)
        if self.sampler is not None:
            self.sampler.push(columns)
        self.n_rows += len(rows)

    def close(self):
        """Finish the file (a solution with no row leaves none); returns ``(file or None, errors or None)``."""
        path = None
        if self.writer is not None:
            if self.n_rows:
                self.writer.close()
                path = self.path
            else:
                self.writer.abort()
        errors = self.sampler.errors() if (self.sampler is not None and self.sampler.n_samples) else None
        return path, errors

    def abort(self):
        if self.writer is not None:
            self.writer.abort()


class RunFolderSink:
    """Every solution of a run into its :class:`SolutionSink` (made on the first rows of a name)."""

    def __init__(self, out_dir, write_files, reference, lever_arms, compressed=False, segmented=()):
        self.out_dir = Path(out_dir)
        self.segmented = set(segmented)  # IMU names whose logs may be split: their files get `segment`
        self.write_files = write_files
        self.compressed = compressed  # solution_<name>.csv.gz ([output] compress)
        self.reference = reference
        self.lever_arms = lever_arms  # solution name -> evaluation lever arm (IMU - reference point), or None
        self.sinks = {}

    def write(self, name, rows):
        sink = self.sinks.get(name)
        if sink is None:
            imu = name.split("-", 1)[0]
            sink = self.sinks[name] = SolutionSink(name, self.out_dir, self.write_files, self.reference,
                                                    self.lever_arms.get(imu), self.compressed,
                                                    imu in self.segmented)
        sink.write(rows)

    def abort(self):
        for sink in self.sinks.values():
            sink.abort()


class RecordSink:
    """Keeps every solution's rows; :meth:`solutions` gives them as NavSolution records, :meth:`rows` as one array."""

    def __init__(self):
        self.blocks = {}

    def write(self, name, rows):
        self.blocks.setdefault(name, []).append(np.array(rows))

    def rows(self, name):
        blocks = self.blocks.get(name, [])
        return np.concatenate(blocks) if blocks else np.zeros((0, ROW_SIZE))

    def solutions(self, name):
        return solutions_from_rows(self.rows(name), name)





class SolutionFile(Mapping):
    """The columns of a solution CSV in the run folder, read on first use (a streamed solution is not
    kept in memory; :attr:`hybridnav.runner.RunResult.solutions` gives it through this mapping)."""

    def __init__(self, path):
        self.path = Path(path)
        self._columns = None

    def _load(self):
        if self._columns is None:
            self._columns = read_solution_csv(self.path).columns
        return self._columns

    def __getitem__(self, name):
        return self._load()[name]

    def __iter__(self):
        return iter(self._load())

    def __len__(self):
        return len(self._load())
