"""What a run produces: the `RunResult`, the observers that record it, the summary file.

One result type and one summary format, both written only here.
"""

from __future__ import annotations

import array
import csv
import errno
import io
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence

from . import rules


@dataclass
class RunResult:
    """Outcome of `Execution.run()`. Times in s, `wall_time` in s of wall clock.

    `status` is 'completed', 'terminated' (a slave asked to end the run:
    `reason` names it and the time), 'failed' or 'interrupted' (by Ctrl-C or
    SIGTERM, see master/interrupts.py); `reason` says why a run failed,
    naming instance, FMI call or variable and simulation time (None when
    completed). `t_end` is the last communication point whose values were
    checked and handed to the observers; `counters` are the coupling
    algorithm's cost counters.
    """

    status: str
    reason: str | None
    start: float
    stop: float
    t_end: float
    step: float
    algorithm: str
    n_steps: int
    wall_time: float
    counters: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    """What observers noticed (an instability, a model outside its physics), each with its time."""
    stepping: dict[str, Any] = field(default_factory=dict)
    """Accepted/rejected steps, step sizes used [s], largest error indicator (stepcontrol.StepStatistics)."""
    output_errors: list[str] = field(default_factory=list)
    """Result files that could not be written (a full disk), each naming the file and why; not in the summary."""

    @property
    def ok(self) -> bool:
        """True if the run reached the stop time without a failure."""
        return self.status == "completed"


class Observer:
    """Base class of observers of an execution; override what you need.

    `columns` lists the (instance, variable) pairs the execution must read,
    check for NaN/inf and keep at every communication point; in `on_start`
    an observer gets a reader for them with `execution.reader(self.columns)`.
    `on_end` is called exactly once per run, also when it failed or was
    interrupted.
    """

    columns: Sequence[tuple[str, str]] = ()

    def on_start(self, execution) -> None:
        """After initialization and the initial exchange, at `execution.time` = start [s].

        An observer that notices something worth a warning calls `execution.warn(message)`.
        """

    def on_step(self, t: float) -> None:
        """Communication point `t` [s] reached and its values checked."""

    def on_end(self, result: RunResult) -> None:
        """The run is over; `result` says how it ended."""


class BlockObserver(Observer):
    """An observer that sees the accepted points in blocks instead of one by one.

    The execution keeps the points of up to `Execution.BLOCK` steps and hands them over
    with `on_block(times, rows)`: `times` [s] and, for each, the execution's sampled row,
    all its `columns` in the execution's order (`execution.positions(columns)` says where
    an observer's own are). A block is handed over when full, before any warning is
    recorded (so warnings keep the order of the times they refer to) and at the end of
    every run, failed or interrupted ones included, before `on_end`. Monitors that
    judge a run as a whole use it: one call per block, numpy on the columns, instead of a
    call per step. Recorders that must keep every row as it is computed (CsvRecorder)
    stay per point. `columns_for(algorithm)` may add columns once the run's coupling
    algorithm is built (the connected outputs, say), after `columns` has been checked.
    """

    def columns_for(self, algorithm) -> Sequence[tuple[str, str]]:
        """Columns to sample besides `columns`, given the run's coupling algorithm (default none)."""
        return ()

    def on_block(self, times: list[float], rows: list[list]) -> None:
        """The accepted points `times` [s] after those of the previous block, with their sampled rows."""


class OutputError(Exception):
    """A result file could not be written (a full disk, a file system gone read-only).

    The run stops there as a failure; what was written before stays, ending on a whole row.
    """


def describe_os_error(err: OSError) -> str:
    """What an OSError means for a file being written, in words (a full disk said as such)."""
    if err.errno == errno.ENOSPC:
        return f"{err.strerror} (the disk is full)"
    if err.errno == errno.EDQUOT:
        return f"{err.strerror} (the disk quota is used up)"
    return err.strerror or str(err)


class CsvRecorder(Observer):
    """Writes `time` and one column `<instance>.<variable>` per recorded variable.

    One row per communication point, floats at full precision (repr: the shortest text that
    reads back as the same float), String values quoted as the csv module does, each row
    written as a whole as soon as it is computed, so that a failed or killed run keeps every row computed
    before the failure. When a row cannot be written (the disk is full) the
    file is cut back to the last whole row and OutputError stops the run. At
    the end the last row is the run's `t_end`: a row of a step the run did not
    complete (an interrupt between this recorder and the rest of the step) is
    taken back.
    """

    def __init__(self, path: str | Path, columns: Sequence[tuple[str, str]]):
        self.path = Path(path)
        self.columns = list(columns)
        self._file = None
        self._read = None
        self._size = 0      # bytes of whole rows written
        self._rows = []     # (time [s], offset where its row starts) of the last two rows

    def on_start(self, execution) -> None:
        self._read = execution.reader(self.columns)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # Unbuffered: one write per row, so nothing computed waits in a buffer and a
        # write that fails is known at once, with the offset of the last whole row.
        self._file = open(self.path, "wb", buffering=0)
        self._size = 0
        # Rows are formatted in memory, then written. Numbers need no quoting: str joined by
        # commas is what the csv module writes for them (str of a float is its repr), at half
        # the cost; a String column needs the csv module's quoting.
        self._line = io.StringIO()
        self._writer = csv.writer(self._line, lineterminator="\n")
        self._numbers = bool(self.columns) and "String" not in {
            execution.slaves[i].variable(v).type for i, v in self.columns}
        self._write(self._quoted(["time"] + [f"{i}.{v}" for i, v in self.columns]), None)
        self.on_step(execution.time)

    def on_step(self, t: float) -> None:
        if self._numbers:  # f"{t}" is str(t)
            self._write(f"{t},{','.join(map(str, self._read()))}\n".encode(), t)
        else:
            self._write(self._quoted([t, *self._read()]), t)

    def _quoted(self, row: list) -> bytes:
        self._line.seek(0)
        self._line.truncate()
        self._writer.writerow(row)
        return self._line.getvalue().encode()

    def _write(self, line: bytes, t: float | None) -> None:
        start, size = self._size, len(line)
        try:
            written = self._file.write(line)
            while written < size:  # a short write: the rest, or the error that stopped it
                written += self._file.write(line[written:])
        except OSError as err:
            self._cut(start)
            what = "the header" if t is None else f"the row of t={t!r} s"
            raise OutputError(f"{self.path}: cannot write {what}: {describe_os_error(err)}; the file "
                              f"ends with the last whole row") from None
        self._size = start + size
        if t is not None:
            self._rows = [*self._rows[-1:], (t, start)]

    def _cut(self, size: int) -> None:
        # Truncating frees space, so it works on a full disk too.
        try:
            self._file.truncate(size)
            self._file.seek(size)
        except OSError:
            pass
        self._size = size

    def on_end(self, result: RunResult) -> None:
        if self._file is None:
            return
        while self._rows and self._rows[-1][0] > result.t_end:
            self._cut(self._rows.pop()[1])
        try:
            self._file.close()
        except OSError:
            pass
        self._file = None


class EveryInterval(Observer):
    """Hands `observer` (a recorder) one communication point per `interval` [s] instead of all.

    It sees the start, the first point at or after each later multiple of `interval` after
    the start (to 1 ns), and the last point the run reached, also when the run failed: a
    long run's results.csv at a coarser spacing, the same rows otherwise.
    """

    def __init__(self, observer: Observer, interval: float):
        problems = rules.record_interval(interval, "record interval")
        if problems:
            raise ValueError(problems[0])
        self.observer, self.interval = observer, interval
        self.columns = observer.columns
        self._start = 0.0
        self._due = -math.inf  # time [s] from which the next point is handed on
        self._passed: float | None = None  # the latest point not handed on

    def on_start(self, execution) -> None:
        self._start = execution.time
        self._advance(execution.time)
        self.observer.on_start(execution)

    def _advance(self, t: float) -> None:
        # Due from the next multiple of the interval after t; 1 ns of slack for rounding in t.
        k = math.floor((t - self._start + 1e-9) / self.interval) + 1
        self._due = self._start + k * self.interval - 1e-9
        self._passed = None

    def on_step(self, t: float) -> None:
        if t < self._due:
            self._passed = t
            return
        self._advance(t)
        self.observer.on_step(t)

    def on_end(self, result: RunResult) -> None:
        # The values the recorder reads are still those of the last point.
        if self._passed is not None:
            self.observer.on_step(self._passed)
        self.observer.on_end(result)


class ArrayRecorder(Observer):
    """Keeps the rows `CsvRecorder` would write, in memory; `data()` gives them as a numpy structured array.

    Fields `time` and `<instance>.<variable>`, float64 for Real (and FMI 3.0's Float32),
    Python str for String, uint64 for UInt64, int64 for the other integer and Boolean
    types, holding exactly the values the CSV file would show. The rows are kept as they
    come in chunks of CHUNK_ROWS rows of that type, 8 bytes a value (a String's the
    reference to its str): memory grows by a chunk at a time, never by copying what is kept.
    """

    CHUNK_ROWS = 4096

    def __init__(self, columns: Sequence[tuple[str, str]]):
        self.columns = list(columns)
        self._names = ["time"] + [f"{i}.{v}" for i, v in self.columns]
        self._types = ["Real", *["Real"] * len(self.columns)]
        self._chunks = []  # full chunks, structured arrays of CHUNK_ROWS rows
        self._values = array.array("d")  # the rows since the last chunk, all-float columns
        self._block = None  # the chunk being filled, other columns
        self._filled = 0  # rows in _block
        self._read = None

    def on_start(self, execution) -> None:
        import numpy as np

        self._read = execution.reader(self.columns)
        self._chunks, self._values, self._block, self._filled = [], array.array("d"), None, 0
        self._types = ["Real", *(execution.slaves[i].variable(v).type for i, v in self.columns)]
        self._dtype = _dtype(self._names, self._types)
        # All columns floats (the common case): the rows go into a flat array of doubles, a
        # chunk's worth at a time; else into a structured chunk, a row at a time (an Integer
        # may not fit a double, a String is no number).
        if set(self._types) <= _FLOATS:
            self._limit = self.CHUNK_ROWS * len(self._names)
            self.on_step = self._store_floats
        else:
            self._block = np.empty(self.CHUNK_ROWS, self._dtype)
            self.on_step = self._store_row
        self.on_step(execution.time)

    def _store_floats(self, t: float) -> None:
        values = self._values
        values.append(t)
        values.fromlist(self._read())  # twice as fast as extend
        if len(values) >= self._limit:
            self._chunks.append(self._floats())
            self._values = array.array("d")

    def _floats(self):
        import numpy as np

        return np.array(self._values, dtype=np.float64).view(self._dtype)  # a copy: the array goes on

    def _store_row(self, t: float) -> None:
        self._block[self._filled] = (t, *self._read())
        self._filled += 1
        if self._filled == self.CHUNK_ROWS:
            import numpy as np

            self._chunks.append(self._block)
            self._block = np.empty(self.CHUNK_ROWS, self._dtype)
            self._filled = 0

    on_step = _store_row  # replaced in on_start; defined here so that the execution calls it

    def data(self):
        """The rows recorded so far as a structured array (no rows: an empty one)."""
        import numpy as np

        if self._read is None:  # never started
            return records(self._names, [], self._types)
        rest = self._floats() if self._block is None else self._block[:self._filled]
        return np.concatenate([*self._chunks, rest])


_FLOATS = {"Real", "Float32"}
"""The master's types whose values are Python floats (ArrayRecorder stores them as doubles)."""


def records(names: Sequence[str], rows, types: Sequence[str] | None = None):
    """A numpy structured array of `rows` (tuples) with fields `names`, typed by the master's type
    names `types` (default all Real): see ArrayRecorder."""
    import numpy as np

    return np.array(list(rows), dtype=_dtype(names, types or ["Real"] * len(names)))


def _dtype(names: Sequence[str], types: Sequence[str]):
    """The numpy structured dtype of rows with fields `names` of the master's types `types`."""
    import numpy as np

    kind = {"Real": np.float64, "Float32": np.float64, "String": object, "UInt64": np.uint64}
    return np.dtype([(n, kind.get(t, np.int64)) for n, t in zip(names, types)])


_SUMMARY_KEYS = ("status", "reason", "warnings", "algorithm", "start", "stop", "t_end", "step",
                 "steps", "wall_time", "counters")


def summary(result: RunResult, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The summary as a dict: the result's fields (`n_steps` as `steps`) then `extra`."""
    data = asdict(result)
    data["steps"] = data.pop("n_steps")
    stepping = data.pop("stepping")
    data = {k: data[k] for k in _SUMMARY_KEYS}
    data.update(stepping)
    clash = set(data) & set(extra or {})
    if clash:
        raise ValueError(f"extra summary keys {sorted(clash)} would overwrite the result's")
    data.update(extra or {})
    return data


def write_summary(path: str | Path, result: RunResult, extra: dict[str, Any] | None = None) -> None:
    """Write `summary(result, extra)` as JSON to `path` (Paths and such are written as strings).

    Written whole or not at all (through a temporary file); OutputError if it cannot be
    written, such as on a full disk.
    """
    path = Path(path)
    text = json.dumps(summary(result, extra), indent=2, default=str) + "\n"
    partial = path.with_name(f".{path.name}.partial")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial.write_text(text)
        os.replace(partial, path)
    except OSError as err:
        try:
            partial.unlink(missing_ok=True)
        except OSError:
            pass
        raise OutputError(f"{path}: not written: {describe_os_error(err)}") from None
