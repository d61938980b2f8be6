"""The error-controlled step's second test: discontinuities inside a step that the estimate misses.

Step doubling (master/indicators.py) compares a step with its two halves. When an output
of an FMU steps inside the FMU (a valve command at a time only the FMU knows) in the second
half of a step, the whole step and both halves hold the same inputs and agree: the step is
accepted, however long, and the destination held the old value up to its end (issue 21:
29 times the tolerance on a valve that steps at 2 s after a quiet stretch).

`SlopeTest` is MasterSim's slope test, on the values the coupling algorithm has already
read (no FMU call): at the end of a step from t over h, each connected output y is compared
with the line through its last two accepted points, extended to t + h (with one point, its
value held):

    s = |y(t + h) - y_line(t + h)| / (nominal + |y|)

with the scale of the indicators (declared nominal, else FMI's 1 raised to the largest |y|
so far). A smooth output departs from the line by about |y''| h^2 / 2, which a step short
enough makes as small as wanted; an output that jumps by J departs by J whatever the step.
A step with s above `limit` is rejected and halved (ErrorControlled), so a jump is located to
within step_min; a smooth output only ever limits the step. Measured (docs/scenarios.md):
on the 20 s lift and its three variants the largest s is 5.7e-4 at tolerance 1e-4 and 5.2e-3
at 1e-3, so the limit 0.05 flags none of their steps; the valve steps of
tests/test_error_promise.py give s of about 0.5, and every one is located.

After a located discontinuity `restart(t)` forgets the points before it: the line through
the jump would predict a slope of J / step_min afterwards.
"""
from __future__ import annotations

SLOPE_LIMIT = 0.05
"""Largest relative departure s of an output from its line over one step; above it, the step halves."""


class SlopeTest:
    """The slope test on every connected output of `algorithm` (see the module docstring).

    `start(t)` after the initial exchange, `measure(t, h)` after a step from `t` over `h` [s]
    (pure), `accept(t)` once the step to `t` [s] is accepted, `restart(t)` instead after a
    discontinuity. `worst` names the output with the largest s of the latest `measure`.
    """

    def __init__(self, algorithm, limit: float = SLOPE_LIMIT):
        self.limit = limit
        self.outputs = algorithm.connected_outputs()
        slaves = algorithm.slaves
        self.nominals = [[slaves[inst].variable(n).nominal for n in names] for inst, names, _ in self.outputs]
        self.peaks = [[1.0] * len(names) for _, names, _ in self.outputs]
        self.points: list[tuple[float, list[list[float]]]] = []  # the last two accepted (t, values)
        self.worst = None

    def start(self, t: float) -> None:
        """Remember the outputs at the start time `t` [s]."""
        self.accept(t)

    def accept(self, t: float) -> None:
        """The step to `t` [s] is accepted: its values become the newest point."""
        values = [list(v[:len(names)]) for _, names, v in self.outputs]
        for peaks, row in zip(self.peaks, values):
            for i, y in enumerate(row):
                if abs(y) > peaks[i]:
                    peaks[i] = abs(y)
        self.points = [*self.points[-1:], (t, values)]

    def restart(self, t: float) -> None:
        """A discontinuity was located in the step to `t` [s]: keep only that point."""
        self.points = []
        self.accept(t)

    def measure(self, t: float, h: float) -> float:
        """The largest s over the connected outputs for the step from `t` over `h` [s] just taken."""
        largest, worst = 0.0, None
        if len(self.points) == 2:
            (t0, older), (t1, newer) = self.points
            w = (t + h - t1) / (t1 - t0)
        else:
            (_, newer), = self.points
            older, w = newer, 0.0
        for (inst, names, values), a, b, nominals, peaks in zip(self.outputs, older, newer,
                                                                 self.nominals, self.peaks):
            for i, name in enumerate(names):
                y = values[i]
                line = b[i] + w * (b[i] - a[i])
                nominal = nominals[i] if nominals[i] is not None else max(peaks[i], abs(y))
                s = abs(y - line) / (nominal + abs(y))
                if not s <= largest:
                    largest, worst = s, f"{inst}.{name}"
        self.worst = worst
        return largest
