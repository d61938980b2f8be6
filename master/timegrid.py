"""Simulation time as integer ticks of 1 ns, and the error of a checked value that is not finite.

Shared by the fixed-step loop (master/execution.py) and the error-controlled one
(master/stepcontrol.py). Integer ticks, like libcosim's, let n steps of h land exactly on the
stop time without drift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .slave import ConfigurationError, format_time

TICKS_PER_SECOND = 1_000_000_000
PROGRESS_INTERVAL = 0.5
"""Least wall-clock time [s] between two calls of the progress callback."""


def to_ticks(t: float) -> int:
    """Simulation time `t` [s] as an integer number of 1 ns ticks."""
    return round(t * TICKS_PER_SECOND)


@dataclass(frozen=True)
class TimeGrid:
    """Communication points start, start + step, ... up to stop, in ticks.

    If the interval is not a whole number of steps the last step is shorter.
    """

    start: int
    step: int
    stop: int

    @classmethod
    def from_seconds(cls, start: float, step: float, stop: float) -> TimeGrid:
        """The grid for `start`, `step`, `stop` in s (step at least 1 ns)."""
        if not all(math.isfinite(x) for x in (start, step, stop)):
            raise ConfigurationError([f"start {start!r}, step {step!r}, stop {stop!r} must be finite"])
        grid = cls(to_ticks(start), to_ticks(step), to_ticks(stop))
        if grid.step <= 0:
            raise ConfigurationError([f"step {step!r} s must be at least 1 ns"])
        if grid.stop <= grid.start:
            raise ConfigurationError([f"stop time {stop!r} s must be after start time {start!r} s"])
        return grid

    @property
    def n_steps(self) -> int:
        """Number of steps from start to stop."""
        return -((self.start - self.stop) // self.step)

    def tick(self, n: int) -> int:
        """Tick of communication point `n`."""
        return min(self.start + n * self.step, self.stop)

    def time(self, n: int) -> float:
        """Time [s] of communication point `n`."""
        return self.tick(n) / TICKS_PER_SECOND

    def index_at_or_after(self, t: float) -> int:
        """Index of the first communication point at or after time `t` [s] (negative before start)."""
        return -((self.start - to_ticks(t)) // self.step)


class NonFiniteError(ArithmeticError):
    """A checked output became NaN or infinite."""

    def __init__(self, instance: str, variable: str, value: float, t: float):
        self.instance, self.variable, self.value, self.time = instance, variable, value, t
        super().__init__(f"{instance}.{variable} is {value} at t={format_time(t)} s")
