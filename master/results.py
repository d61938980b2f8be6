"""What a run produces: the `RunResult`, the observers that record it, the summary file.

One result type and one summary format, both written only here.
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Sequence, TextIO


@dataclass
class RunResult:
    """Outcome of `Execution.run()`. Times in s, `wall_time` in s of wall clock.

    `status` is 'completed', 'terminated' (a slave asked to end the run:
    `reason` names it and the time) or 'failed'; `reason` says why a run
    failed, naming instance, FMI call or variable and simulation time (None
    when completed). `t_end` is the last communication point whose values were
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


class CsvRecorder(Observer):
    """Writes `time` and one column `<instance>.<variable>` per recorded variable.

    One row per communication point, floats at full precision (repr), String
    values quoted as the csv module does, each row flushed as it is written so
    that a failed or killed run keeps every row computed before the failure.
    """

    def __init__(self, path: str | Path, columns: Sequence[tuple[str, str]]):
        self.path = Path(path)
        self.columns = list(columns)
        self._file: TextIO | None = None
        self._read = None

    def on_start(self, execution) -> None:
        self._read = execution.reader(self.columns)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # Line buffering: one write per row, so nothing computed is lost.
        self._file = open(self.path, "w", buffering=1, newline="")
        # str(float) is repr(float): full precision.
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._writer.writerow(["time"] + [f"{i}.{v}" for i, v in self.columns])
        self.on_step(execution.time)

    def on_step(self, t: float) -> None:
        self._writer.writerow([t, *self._read()])

    def on_end(self, result: RunResult) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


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
    """Write `summary(result, extra)` as JSON to `path` (Paths and such are written as strings)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary(result, extra), indent=2, default=str) + "\n")
