"""Observers that watch a run and warn: a coupling that goes unstable, a model outside its physics.

They never stop a run (a heuristic must not throw away a result); their warnings go into the
RunResult, summary.json and the terminal, each with the time it refers to.
"""
from __future__ import annotations

from .results import Observer

#: The run is cut into this many windows (each at least MIN_WINDOW_STEPS steps long).
WINDOWS = 40
MIN_WINDOW_STEPS = 5
#: Growth in each of GROWTH_WINDOWS consecutive windows, by GROWTH_FACTOR in total.
GROWTH_WINDOWS = 5
GROWTH_FACTOR = 4.0


class DivergenceMonitor(Observer):
    """Warns when a connected output oscillates with a steadily growing amplitude.

    The run is cut into windows of max(MIN_WINDOW_STEPS steps, duration / WINDOWS); the
    amplitude of an output in a window is its range there. It warns (once per output) when
    that range grew in each of the last GROWTH_WINDOWS windows, by GROWTH_FACTOR or more in
    all, and is larger than the largest magnitude the output had before: how an explicit
    coupling past its stability limit looks, and what a smooth change (a ramp, a lift) does
    not do. Measured on the bridge (docs/fidelity.md): silent for Gauss-Seidel at every
    step up to 50 ms and for Jacobi up to 8 ms; it warns for Jacobi from 12 ms on.
    """

    def on_start(self, execution) -> None:
        self.execution = execution
        self.outputs = [(f"{inst}.{name}", values, i) for inst, names, values
                        in execution.algorithm.connected_outputs() for i, name in enumerate(names)]
        self.window = max(MIN_WINDOW_STEPS * execution.step, (execution.stop - execution.start) / WINDOWS)
        self.edge = execution.start + self.window
        now = [values[i] for _, values, i in self.outputs]
        self.lo, self.hi = list(now), list(now)
        self.peak = [abs(u) for u in now]  # largest magnitude before the current windows
        self.ranges: list[list[float]] = [[] for _ in self.outputs]
        self.window_peaks: list[list[float]] = [[] for _ in self.outputs]
        self.warned: set[str] = set()

    def on_step(self, t: float) -> None:
        lo, hi = self.lo, self.hi
        for k, (_, values, i) in enumerate(self.outputs):
            u = values[i]
            if u < lo[k]:
                lo[k] = u
            elif u > hi[k]:
                hi[k] = u
        if t >= self.edge - 1e-9 * self.window:
            self._close_window(t)

    def _close_window(self, t: float) -> None:
        n = GROWTH_WINDOWS
        for k, (name, values, i) in enumerate(self.outputs):
            ranges, peaks = self.ranges[k], self.window_peaks[k]
            ranges.append(self.hi[k] - self.lo[k])
            peaks.append(max(abs(self.hi[k]), abs(self.lo[k])))
            if len(ranges) > n and name not in self.warned:
                recent = ranges[-n - 1:]
                before = max(peaks[:-n - 1] or [0.0])
                if (all(b > a for a, b in zip(recent, recent[1:])) and recent[-1] >= GROWTH_FACTOR * recent[0]
                        and recent[-1] > before):
                    self.warned.add(name)
                    self.execution.warn(
                        f"coupling looks unstable: the oscillation of {name} grew in each of the last {n} "
                        f"windows of {self.window:g} s, x{recent[-1] / recent[0]:.3g} from "
                        f"t={t - n * self.window:g} s to t={t:g} s (range now {recent[-1]:.3g}); use a "
                        f"smaller step, gauss-seidel or input extrapolation")
            self.lo[k] = self.hi[k] = values[i]
        self.edge += self.window


class RegionMonitor(Observer):
    """Warns when the bridge model leaves its physics (p1 < 0, block past upright); see bridgelift.validity.

    `mechanics` and `hydraulics` name the instances; parameters are read from the mechanics
    slave after initialization.
    """

    def __init__(self, mechanics: str, hydraulics: str, slave):
        from ..validity import RegionCheck

        self.names = (mechanics, hydraulics)
        self.columns = [(hydraulics, "p1"), (mechanics, "psi"), (mechanics, "phi")]
        self._slave, self._check_class = slave, RegionCheck

    def on_start(self, execution) -> None:
        self.execution = execution
        self.check = self._check_class({"alpha3": self._slave.get("alpha3")})
        self.read = execution.reader(self.columns)
        self.on_step(execution.time)

    def on_step(self, t: float) -> None:
        self.check.update(t, *self.read())

    def on_end(self, result) -> None:
        if not hasattr(self, "check"):  # the run failed before its start
            return
        mechanics, hydraulics = self.names
        for message in self.check.messages(hydraulics=hydraulics, mechanics=mechanics):
            self.execution.warn(message)
