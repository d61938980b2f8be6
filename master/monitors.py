"""An observer that watches a run and warns when a coupling goes unstable (`DivergenceMonitor`).

Monitors never stop a run (a heuristic must not throw away a result); their warnings go into the
RunResult, summary.json and the terminal, each with the time it refers to.
"""
from __future__ import annotations

import math
from operator import itemgetter

import numpy as np

from .results import BlockObserver

#: A run of at least GROWTH_SWINGS swings, each larger than the one before, that grew by
#: GROWTH_FACTOR or more in all, makes an oscillation look unstable.
GROWTH_SWINGS = 6
GROWTH_FACTOR = 4.0
#: Swings smaller than this fraction of the largest magnitude the signal has had are noise.
SIGNIFICANT = 1e-3
#: Growing swings are the coupling's only if the step policy's error indicator (a fixed step's
#: connection defect, an error-controlled step's estimate) reached this during the growth:
#: an output that grows because its inputs do, with the coupling resolving it, has a small
#: indicator; a coupling past its stability limit has the inputs it gives off by a good part
#: of their scale. Measured at the warnings: 0.10-0.16 for Jacobi on the lift at 12 and 16 ms,
#: 0.45 for the toy pair at 0.2 s; the whole default lift stays below 6.5e-3, the growing
#: sinusoid of tests/test_error_promise.py (Gauss-Seidel, 1 ms) below 1.6e-3.
UNSTABLE_INDICATOR = 0.02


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

    def update_many(self, times: list[float], u) -> list[tuple[int, float, str]]:
        """`update` of each value of `u` (a float64 array) at `times` [s] in turn, the
        extrema found with numpy and only those taken one by one: for every point at which
        `update` would have described a growth, (its index, the time [s] the growth began,
        the description)."""
        n = len(u)
        if not n:
            return []
        before = np.empty(n)
        before[0], before[1:] = self.u, u[:-1]
        du = u - before
        moving = np.flatnonzero(du != 0.0)
        found = []
        if len(moving):
            directions = np.where(du[moving] > 0.0, 1, -1)
            previous = np.empty(len(moving), dtype=directions.dtype)
            previous[0], previous[1:] = self.direction, directions[:-1]
            # NaN never raises the peak in `update`; fmax skips it the same way.
            peaks = np.fmax.accumulate(np.abs(u))
            peak0 = self.peak
            for k in moving[directions == -previous].tolist():  # u[k - 1] was an extremum
                if k:
                    t, value, peak = times[k - 1], float(u[k - 1]), float(peaks[k - 1])
                    self.peak = peak if peak > peak0 else peak0
                    description = self._extremum(t, value)
                else:
                    description = self._extremum(self.t, self.u)
                if description is not None:
                    found.append((k, self.run_start[0], description))
            self.direction = int(directions[-1])
            last = float(peaks[-1])
            self.peak = last if last > peak0 else peak0
        self.t, self.u = times[-1], float(u[-1])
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


class DivergenceMonitor(BlockObserver):
    """Warns (once per output) when a connected output oscillates with a steadily growing amplitude
    that the coupling causes.

    How an explicit coupling past its stability limit looks, judged by each output's swings
    between extrema (see SwingTracker), and only where the step policy's error indicator
    reached UNSTABLE_INDICATOR during the growth: physics that oscillates with a growing
    amplitude (an input that grows on purpose) and that the coupling resolves is not flagged.
    The advice names what this run can change (`advice`). Measured on the bridge
    (docs/fidelity.md): silent for Gauss-Seidel at every step up to 50 ms and for Jacobi up to
    8 ms; it warns for Jacobi from 12 ms on. It sees the points in blocks
    (results.BlockObserver), each output's block as one numpy array.
    """

    def columns_for(self, algorithm) -> list[tuple[str, str]]:
        """The connected outputs: the signals it watches."""
        return [(inst, name) for inst, names, _ in algorithm.connected_outputs() for name in names]

    def on_start(self, execution) -> None:
        self.execution = execution
        columns = self.columns_for(execution.algorithm)
        self.names = [f"{inst}.{name}" for inst, name in columns]
        self.picks = [itemgetter(i) for i in execution.positions(columns)]
        start = execution.reader(columns)()
        self.trackers = [SwingTracker(execution.time, u) for u in start]
        # (end [s], indicator) of the latest steps; a step policy that keeps none: swings alone.
        self.recent = getattr(getattr(execution.policy, "stats", None), "recent", None)
        self.advice = advice(execution)
        self.warned: set[str] = set()
        self.regions: list[dict] = []
        """{"what", "from", "to"} [s]: where each warned output's swings grew (for the figures)."""

    def on_block(self, times: list[float], rows: list[list]) -> None:
        n = len(rows)
        found = []  # (point, output, growth's start [s], description), sorted: the order of a point-wise pass
        for j, (tracker, pick) in enumerate(zip(self.trackers, self.picks)):
            u = np.fromiter(map(pick, rows), dtype=np.float64, count=n)
            found += [(k, j, t0, what) for k, t0, what in tracker.update_many(times, u)]
        for k, j, t0, what in sorted(found):
            name = self.names[j]
            if name not in self.warned:
                indicator = self._indicator(t0, times[k])
                if not indicator >= UNSTABLE_INDICATOR:
                    continue  # the coupling resolves it: the physics grows
                self.warned.add(name)
                self.regions.append({"what": f"{name} unstable", "from": t0, "to": times[k]})
                seen = f" and the coupling error indicator reached {indicator:.3g}" if math.isfinite(indicator) else ""
                self.execution.warn(f"coupling looks unstable: {name} oscillates with a growing "
                                    f"amplitude ({what}){seen}; {self.advice}")

    def _indicator(self, t0: float, t1: float) -> float:
        """The largest error indicator of the steps ending in [t0, t1] [s] still kept (0 if none)."""
        if self.recent is None:
            return math.inf
        return max((v for t, v in self.recent if t0 <= t <= t1), default=0.0)


def advice(execution) -> str:
    """What a run of `execution` (an Execution) that went unstable can change, in its own terms."""
    algorithm = execution.algorithm
    name = algorithm.name
    controlled = hasattr(execution.policy, "control")
    options = ["a smaller tolerance or step_max" if controlled else "a smaller step (or a tolerance)"]
    if name in ("jacobi", "iterative-jacobi"):
        options.append(name.replace("jacobi", "gauss-seidel"))
    order = max((algorithm.order_of(c) for c in algorithm.connections), default=0)
    if order:
        options.append(f"a lower extrapolation order than {order} (extrapolation narrows the stable steps "
                       f"of a stiff coupling)")
    if not name.startswith("iterative"):
        options.append(f"iterative-{name}")
    return "try " + ", ".join(options[:-1]) + f" or {options[-1]}" if len(options) > 1 else "try " + options[0]
