"""Error-controlled communication step: a PI controller, rejected steps rolled back and retried.

`StepControl` holds the settings (`tolerance`, `step_min`, `step_max`, the error
indicator); `AdaptiveLoop` is the loop `Execution.run` uses when it has one:

- each step is taken from a `rollback.Snapshot` of every FMU and of the algorithm;
- the indicator (master/indicators.py) divided by the tolerance is the error `err`;
- err <= 1: the step is accepted, its snapshot freed (one snapshot lives at a time, so
  the memory of saved states is bounded by one FMU state per slave);
- err > 1, or the algorithm raised `CouplingNotConverged`, or a connected output is not
  finite: the snapshot is restored and the step retried with a smaller one;
- at `step_min` a step is accepted whatever its error, and counted; when an FMU cannot
  save its state every step is accepted, counted when over tolerance, with one warning.

The controller is Gustafsson's PI controller (as in Hairer & Wanner II, IV.2, and
Kyllingstad et al. 2024 for co-simulation): the next step is
h * SAFETY * err^(-PI_ALPHA/q) * err_prev^(PI_BETA/q), clipped to [MIN_SHRINK, MAX_GROWTH],
where q is the indicator's order in h; the first step and every retry use the plain
I controller h * SAFETY * err^(-1/q), and a step accepted after a rejection never grows.
Steps are integer ticks of 1 ns and are cut to land exactly on event times and the stop.
"""
from __future__ import annotations

import math
import time as wallclock
from dataclasses import dataclass

from .indicators import single_attempt
from .rollback import CouplingNotConverged, Snapshot, enable_rollback, missing_state_support
from .timegrid import PROGRESS_INTERVAL, TICKS_PER_SECOND, NonFiniteError, to_ticks

SAFETY = 0.9
MAX_GROWTH = 2.0
MIN_SHRINK = 0.2
PI_ALPHA = 0.7
PI_BETA = 0.4
ERR_FLOOR = 1e-4
"""A previous error below this counts as this in the PI term (Hairer's `facold`)."""
DEFAULT_STEP_MIN = 1e-6
"""Smallest step [s] the controller takes when the scenario gives no step_min."""


@dataclass(frozen=True)
class StepControl:
    """Settings of an error-controlled run: `tolerance` [1], steps [s], the indicator's name.

    `step_max` None means the whole run; `check_every` n > 1 takes n - 1 plain steps of the
    controlled size between two estimates (step doubling: the estimate is then that of the
    whole step, not of its halves); `power_bond` names the two work outputs ((instance, output), (instance, output))
    the energy indicator compares.
    """

    tolerance: float
    step_min: float | None = None
    step_max: float | None = None
    indicator: str = "doubling"
    power_bond: tuple | None = None
    check_every: int = 1
    """Estimate the error on every n-th step only (step doubling); the steps between keep the step."""


class PIController:
    """Next step size from the error of the latest attempt; see the module docstring."""

    def __init__(self, order: int):
        self.q = max(int(order), 1)
        self.previous = None  # err of the latest accepted step

    def factor(self, err: float, accepted: bool, after_rejection: bool) -> float:
        """Ratio of the next step to the one that gave `err` (clipped, never > 1 after a rejection)."""
        if not math.isfinite(err):
            f = MIN_SHRINK
        elif err == 0.0:
            f = MAX_GROWTH
        elif accepted and self.previous is not None:
            f = SAFETY * err ** (-PI_ALPHA / self.q) * self.previous ** (PI_BETA / self.q)
        else:
            f = SAFETY * err ** (-1.0 / self.q)
        f = min(max(f, MIN_SHRINK), MAX_GROWTH)
        if accepted:
            self.previous = max(err, ERR_FLOOR)
            if after_rejection:
                f = min(f, 1.0)
        return f


class StepStatistics:
    """Accepted and rejected steps, the step sizes used [s] and the largest indicator."""

    def __init__(self):
        self.accepted = self.rejected = self.over_tolerance = 0
        self.h_min = math.inf
        self.h_max = 0.0
        self.h_sum = 0.0
        self.indicator_max = 0.0
        self.indicator_time = None

    def accept(self, t_end: float, h: float, indicator: float) -> None:
        """A step of h [s] ending at t_end [s] with this indicator value was accepted."""
        self.accepted += 1
        self.h_min, self.h_max = min(self.h_min, h), max(self.h_max, h)
        self.h_sum += h
        if not indicator <= self.indicator_max:
            self.indicator_max, self.indicator_time = indicator, t_end

    def summary(self) -> dict:
        """The summary.json keys."""
        n = self.accepted
        return {"steps_accepted": n, "steps_rejected": self.rejected,
                "steps_over_tolerance": self.over_tolerance,
                "step_min_used": self.h_min if n else None, "step_max_used": self.h_max if n else None,
                "step_mean": self.h_sum / n if n else None,
                "error_indicator_max": self.indicator_max if n else None,
                "error_indicator_max_time": self.indicator_time}


class AdaptiveLoop:
    """The error-controlled stepping of one Execution (see the module docstring)."""

    def __init__(self, execution, control: StepControl, indicator):
        self.ex, self.control, self.indicator = execution, control, indicator
        self.tps = TICKS_PER_SECOND
        self.span = to_ticks(execution.stop) - to_ticks(execution.start)
        self.h_min = max(to_ticks(control.step_min if control.step_min is not None else DEFAULT_STEP_MIN), 1)
        self.h_max = to_ticks(control.step_max) if control.step_max is not None else self.span
        self.h0 = min(max(to_ticks(execution.step), self.h_min), self.h_max)
        events: dict[int, list] = {}
        for e in execution.event_list:
            events.setdefault(to_ticks(e.time), []).append(e)
        self.events = dict(sorted(events.items()))
        self.stats = StepStatistics()
        self.controller = PIController(indicator.order)
        self.no_states = missing_state_support(execution.slaves)

    def _apply_events(self, tick: int) -> None:
        for e in self.events.pop(tick, ()):
            self.ex.slaves[e.instance].set(e.variable, e.value)

    def run(self, wall_start: float) -> None:
        """Step from start to stop; raises what the fixed-step loop would (FmuError, ...)."""
        ex, stats, indicator, tol = self.ex, self.stats, self.indicator, self.control.tolerance
        algorithm, sampler = ex.algorithm, ex._sampler
        rollback = not self.no_states
        attempt = getattr(indicator, "attempt", None)
        if attempt is None:
            attempt = single_attempt(indicator, algorithm)
        if rollback:
            enable_rollback(ex.slaves)
        else:
            ex.warn(f"error control without rollback: {', '.join(self.no_states)} cannot save its FMU "
                    f"state (canGetAndSetFMUstate false), so steps above the tolerance are accepted "
                    f"and counted (steps_over_tolerance)")
        if indicator.order == 1:
            # Measured on the default lift at tolerance 1e-4: 689k steps (48 s) with
            # zero-order hold against 5580 (0.7 s) with extrapolation 2.
            ex.warn(f"error control with zero-order hold (extrapolation 0): the coupling is first "
                    f"order in the step, so tolerance {tol:g} may need very small steps; "
                    f"extrapolation 1 or 2 makes it second order and the steps far longer")
        tick, stop = to_ticks(ex.start), to_ticks(ex.stop)
        indicator.start(tick / self.tps)
        h = self.h0
        every, since_check = max(int(self.control.check_every), 1), 0
        next_progress = wall_start + PROGRESS_INTERVAL
        while tick < stop:
            self._apply_events(tick)
            limit = min(stop, next(iter(self.events), stop))
            rejected_here = False
            checking = since_check == 0
            while True:
                h_try = min(h, limit - tick)
                t, dt = tick / self.tps, h_try / self.tps
                snapshot = Snapshot(ex.slaves, algorithm) if rollback else None
                try:
                    try:
                        if checking:
                            err = attempt(t, dt, snapshot) / tol
                        else:
                            algorithm.step(t, dt)
                            err = None
                        if err is not None and not err <= 1.0 and rollback and h_try > self.h_min:
                            raise _Retry(err)
                        values = sampler.sample((tick + h_try) / self.tps)
                    except (CouplingNotConverged, NonFiniteError, _Retry) as e:
                        if snapshot is None or h_try <= self.h_min:
                            raise
                        err = e.err if isinstance(e, _Retry) else math.inf
                        snapshot.restore()
                        stats.rejected += 1
                        rejected_here = checking = True
                        h = max(self.h_min, round(h_try * self.controller.factor(err, False, True)))
                        continue
                finally:
                    if snapshot is not None:
                        snapshot.free()
                break
            stats.accept((tick + h_try) / self.tps, dt, 0.0 if err is None else err * tol)
            indicator.accept((tick + h_try) / self.tps)
            since_check = 0 if rejected_here else (since_check + 1) % every
            if err is not None:
                if not err <= 1.0:
                    stats.over_tolerance += 1
                factor = self.controller.factor(err, True, rejected_here)
                proposal = min(max(round(h_try * factor), self.h_min), self.h_max)
                # A step cut short to land on an event or the stop says little about the next.
                h = max(proposal, h) if h_try < h and err <= 1.0 else proposal
            tick += h_try
            ex._values = values
            ex.time = tick / self.tps
            for observer in ex.observers:
                observer.on_step(ex.time)
            if ex.progress is not None and wallclock.perf_counter() >= next_progress:
                ex.progress(ex.time, ex.start, ex.stop)
                next_progress = wallclock.perf_counter() + PROGRESS_INTERVAL
        if stats.over_tolerance:
            ex.warn(f"{stats.over_tolerance} accepted steps were above the tolerance {tol:g} "
                    f"(largest indicator {stats.indicator_max:.3g} at t={stats.indicator_time:g} s)"
                    + ("" if rollback else "; without rollback they could not be retried")
                    + (f"; the step was at step_min {self.h_min / self.tps:g} s" if rollback else ""))


class _Retry(Exception):
    """The step's error `err` is above the tolerance: roll back and retry."""

    def __init__(self, err: float):
        self.err = err
