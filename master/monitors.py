"""An observer that watches a run and warns when a coupling goes unstable (`DivergenceMonitor`).

Monitors never stop a run (a heuristic must not throw away a result); their warnings go into the
RunResult, summary.json and the terminal, each with the time it refers to.
"""
from __future__ import annotations

from .results import Observer

#: A run of at least GROWTH_SWINGS swings, each larger than the one before, that grew by
#: GROWTH_FACTOR or more in all, makes an oscillation look unstable.
GROWTH_SWINGS = 6
GROWTH_FACTOR = 4.0
#: Swings smaller than this fraction of the largest magnitude the signal has had are noise.
SIGNIFICANT = 1e-3


class SwingTracker:
    """The swings of one signal (the change between consecutive extrema) and whether they grow.

    Fed the signal at every communication point, `update(t, u)` returns a description once
    the swings have grown without a break for at least GROWTH_SWINGS swings, by GROWTH_FACTOR
    or more since that run began, to more than any swing before it and to more than
    SIGNIFICANT of the signal's largest magnitude; else None. A monotone signal (a ramp, an
    acceleration from rest, the block falling over) has no extrema and never looks
    unstable; an oscillation riding on an offset is seen by its swings, whatever the offset.
    """

    __slots__ = ("t", "u", "direction", "extremum", "last", "run", "run_start", "largest_before", "peak")

    def __init__(self, t: float, u: float):
        self.t, self.u, self.direction = t, u, 0
        self.extremum: float | None = None
        self.last = 0.0             # the latest swing
        self.run = 0                # swings in the current run of growth
        self.run_start = (t, 0.0)   # (time [s], size) of the swing before that run
        self.largest_before = 0.0   # the largest swing before that run
        self.peak = abs(u)

    def update(self, t: float, u: float) -> str | None:
        """Take the value u at time t [s]; a description of the growth once it looks unstable."""
        found = None
        du = u - self.u
        if du != 0.0:
            direction = 1 if du > 0.0 else -1
            if direction == -self.direction:  # self.u was an extremum
                found = self._extremum(self.t, self.u)
            self.direction = direction
        self.t, self.u = t, u
        if abs(u) > self.peak:
            self.peak = abs(u)
        return found

    def _extremum(self, t: float, u: float) -> str | None:
        previous, self.extremum = self.extremum, u
        if previous is None:
            return None
        swing = abs(u - previous)
        if swing > self.last:
            self.run += 1
        else:
            self.largest_before = max(self.largest_before, self.run_start[1], self.last)
            self.run, self.run_start = 0, (t, swing)
        self.last = swing
        t0, first = self.run_start
        if (self.run >= GROWTH_SWINGS and swing >= GROWTH_FACTOR * first and swing > self.largest_before
                and swing > SIGNIFICANT * self.peak):
            return (f"{self.run} swings in a row, each larger than the one before, grew from "
                    f"{first:.3g} to {swing:.3g} between t={t0:g} s and t={t:g} s")
        return None


class DivergenceMonitor(Observer):
    """Warns (once per output) when a connected output oscillates with a steadily growing amplitude.

    How an explicit coupling past its stability limit looks, judged by each output's swings
    between extrema (see SwingTracker). Physics that really oscillates with a growing
    amplitude is flagged too; the warning says what was seen, the user judges. Measured on
    the bridge (docs/fidelity.md): silent for Gauss-Seidel at every step up to 50 ms and for
    Jacobi up to 8 ms; it warns for Jacobi from 12 ms on.
    """

    def on_start(self, execution) -> None:
        self.execution = execution
        self.outputs = [(f"{inst}.{name}", values, i) for inst, names, values
                        in execution.algorithm.connected_outputs() for i, name in enumerate(names)]
        self.trackers = [SwingTracker(execution.time, values[i]) for _, values, i in self.outputs]
        self.warned: set[str] = set()
        self.regions: list[dict] = []
        """{"what", "from", "to"} [s]: where each warned output's swings grew (for the figures)."""
        self._watched = [(tracker.update, values, i, tracker, name)
                         for tracker, (name, values, i) in zip(self.trackers, self.outputs)]

    def on_step(self, t: float) -> None:
        for update, values, i, tracker, name in self._watched:
            found = update(t, values[i])
            if found is not None and name not in self.warned:
                self.warned.add(name)
                self.regions.append({"what": f"{name} unstable", "from": tracker.run_start[0], "to": t})
                self.execution.warn(f"coupling looks unstable: {name} oscillates with a growing "
                                    f"amplitude ({found}); use a smaller step, gauss-seidel or input "
                                    f"extrapolation")
