"""Step policies: how `Execution.run` steps, fixed or error-controlled with rollback.

A step policy (`step_policy` picks one) has `start(tick)`, `step(tick) -> (end tick,
values)` (one accepted step, ticks of 1 ns), `finish()`, `stats` (a StepStatistics) and
`summary_keys`. `FixedStep` takes the time grid's steps. `ErrorControlled` is the
error-controlled communication step, a PI controller with rejected steps rolled back and
retried; `StepControl` holds its settings (`tolerance`, `step_min`, `step_max`, the error
indicator):

- each step is taken from a `rollback.Snapshot` of every FMU and of the algorithm;
- the indicator (master/indicators.py) divided by the tolerance is the error `err`;
- err <= 1: the step is accepted, its snapshot freed (one snapshot lives at a time, so
  the memory of saved states is bounded by one FMU state per slave);
- err > 1, or the algorithm raised `CouplingNotConverged`, or a connected output is not
  finite: the snapshot is restored and the step retried with a smaller one;
- the slope test (master/discontinuity.py) saw an output jump, or an FMU discarded the step
  (fmi2Discard without a terminate request): the step is restored and halved; a jump still
  seen at `step_min` is located there, a Discard there ends the run (StepDiscarded);
- at `step_min` a step is accepted whatever its error, and counted; when an FMU cannot
  save its state every step is accepted, counted when over tolerance, with one warning;
- every accepted step the tolerance was not kept in (over it at step_min, without rollback,
  a jump that could not be retried) makes `tolerance_met` false, with its time, and the run
  warns once at its end.

The controller is Gustafsson's PI controller (as in Hairer & Wanner II, IV.2, and
Kyllingstad et al. 2024 for co-simulation): the next step is
h * SAFETY * err^(-PI_ALPHA/q) * err_prev^(PI_BETA/q), clipped to [MIN_SHRINK, MAX_GROWTH],
where q is the indicator's order in h; the first step and every retry use the plain
I controller h * SAFETY * err^(-1/q), and a step accepted after a rejection never grows.
Steps are integer ticks of 1 ns and are cut to land exactly on event times, on the time events
slaves announce (`next_event_time()`, Model Exchange) and on the stop.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from typing import Callable, Mapping, Sequence

from .discontinuity import SlopeTest
from .indicators import ConnectionDefect, EnergyResidual, StepDoubling, single_attempt
from . import rules
from .indicators import CalibratedDoubling
from .rollback import CouplingNotConverged, Snapshot, enable_rollback, missing_state_support
from .slave import ConfigurationError, EventReached, FmuError, UnknownVariableError, format_time
from .timegrid import TICKS_PER_SECOND, NonFiniteError, TimeGrid, to_ticks

SAFETY = 0.9
MAX_GROWTH = 2.0
MIN_SHRINK = 0.2
PI_ALPHA = 0.7
PI_BETA = 0.4
ERR_FLOOR = 1e-4
"""A previous error below this counts as this in the PI term (Hairer's `facold`)."""
DEFAULT_STEP_MIN = 1e-6
"""Smallest step [s] the controller takes when the scenario gives no step_min."""
FIXED_STEP_WARNING = 0.05
"""A fixed-step run warns once its connection defect (master/indicators.py), relative to
the values' scale, passes this: the inputs a step used were 5 % off what the sources did."""
UNMET_TIMES = 100
"""summary.json lists the ends of the first this many steps the tolerance was not kept in
(and of the discontinuities located); `tolerance_unmet_steps` counts them all."""
JUMP_SHARE = 0.1
"""Of the tolerance, what one discontinuity located to within step_min may add to the outputs'
error (step doubling's estimate of that step, in absolute terms)."""
DISCARD = 2
"""fmi2Discard and fmi3Discard: the FMU could not take the step (and asks no termination)."""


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
    slope_test: bool = True
    """The second test (master/discontinuity.py): halve a step in which an output jumped."""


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
    """Accepted and rejected steps, the step sizes used [s] and the largest indicator; `recent`
    holds (end [s], indicator) of the latest RECENT accepted steps (for the divergence monitor)."""

    RECENT = 2048
    """Steps `recent` keeps: more than the points an execution hands its block observers at once."""

    def __init__(self):
        self.accepted = self.rejected = self.over_tolerance = 0
        self.h_min = math.inf
        self.h_max = 0.0
        self.h_sum = 0.0
        self.indicator_max = 0.0
        self.indicator_time = None
        self.recent: deque[tuple[float, float]] = deque(maxlen=self.RECENT)
        self._keep = self.recent.append

    def accept(self, t_end: float, h: float, indicator: float) -> None:
        """A step of h [s] ending at t_end [s] with this indicator value was accepted."""
        self.accepted += 1
        self._keep((t_end, indicator))
        if h < self.h_min:  # min() and max() without the calls: a per-step path
            self.h_min = h
        if h > self.h_max:
            self.h_max = h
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


class FixedStep:
    """The step policy of a run without a tolerance: the steps of the time grid, all accepted.

    Each step is measured and accepted by `indicator` (a ConnectionDefect's `advance`); the first one above
    FIXED_STEP_WARNING gives one warning through `warn(message)`. `sample(t)` reads the
    observed values at `t` [s] (NonFiniteError if one is not finite).
    """

    summary_keys: dict = {}
    """What this policy adds to the summary's stepping keys: nothing."""

    def __init__(self, grid: TimeGrid, algorithm, indicator, sample: Callable[[float], list],
                 warn: Callable[[str], None]):
        self.step_ticks, self.stop = grid.step, grid.stop
        self.algorithm, self.indicator, self.sample, self.warn = algorithm, indicator, sample, warn
        self.stats = StepStatistics()
        self.warned = False
        # What a step calls, looked up once (a per-step path).
        self._calls = (algorithm.step, sample, indicator.advance, self.stats.accept)

    def start(self, tick: int) -> None:
        """Initialization is done; the run starts at `tick` [ns]."""
        self.indicator.start(tick / TICKS_PER_SECOND)

    def step(self, tick: int) -> tuple[int, list]:
        """Take the grid's step from `tick` [ns]; (its end tick, the values sampled there)."""
        take, sample, advance, accept = self._calls
        end = tick + self.step_ticks
        if end > self.stop:
            end = self.stop
        t, h, t_end = tick / TICKS_PER_SECOND, (end - tick) / TICKS_PER_SECOND, end / TICKS_PER_SECOND
        take(t, h)
        values = sample(t_end)
        d = advance(t, h, t_end)
        accept(t_end, h, d)
        if not d <= FIXED_STEP_WARNING and not self.warned:
            self.warned = True
            c = self.indicator.worst
            self.warn(f"coupling error: at t={format_time(t_end)} s the value {c.dst_instance}.{c.dst_variable} "
                      f"was given over the step differs from what {c.src_instance}.{c.src_variable} did by "
                      f"{d:.3g} of its scale (warning above {FIXED_STEP_WARNING:g}); use a "
                      f"smaller step, input extrapolation or --tolerance")
        return end, values

    def finish(self) -> None:
        """The last step is done (nothing to add)."""


class ErrorControlled:
    """The step policy of an error-controlled run (see the module docstring).

    `control` holds the settings; `grid` gives the start, the first step and the stop;
    `slaves` and `algorithm` are the execution's (their states are saved and restored);
    `indicator` measures a step; `sample(t)` reads the observed values at `t` [s]; `warn`
    records a warning; each of `limits(tick)` gives a later tick [ns] a step must land on
    (a manipulator's `next_tick`), or None.
    """

    def __init__(self, control: StepControl, grid: TimeGrid, slaves: Mapping, algorithm, indicator,
                 sample: Callable[[float], list], warn: Callable[[str], None],
                 limits: Sequence[Callable[[int], int | None]] = ()):
        self.control, self.slaves, self.algorithm, self.indicator = control, slaves, algorithm, indicator
        self.sample, self.warn, self.limits = sample, warn, list(limits)
        self.stop = grid.stop
        self.h_min = max(to_ticks(control.step_min if control.step_min is not None else DEFAULT_STEP_MIN), 1)
        self.h_max = to_ticks(control.step_max) if control.step_max is not None else grid.stop - grid.start
        self.h = min(max(grid.step, self.h_min), self.h_max)
        self.stats = StepStatistics()
        self.controller = PIController(indicator.order)
        self.no_states = missing_state_support(slaves)
        self.rollback = not self.no_states
        self.attempt = getattr(indicator, "attempt", None) or single_attempt(indicator, algorithm)
        self.every, self.since_check = max(int(control.check_every), 1), 0
        self.slope = SlopeTest(algorithm) if control.slope_test else None
        # The slaves that announce their next time event (Model Exchange instances).
        self.announced = [f for s in slaves.values() if (f := getattr(s, "next_event_time", None)) is not None]
        self.unmet: list[float] = []  # ends [s] of the accepted steps the tolerance was not kept in
        self.located: list[float] = []  # ends [s] of the steps a discontinuity was located in
        self.n_unmet = 0

    @property
    def summary_keys(self) -> dict:
        """What this policy adds to the summary's stepping keys: the tolerance, the indicator and
        whether the tolerance was kept (`tolerance_met`, and where not: `tolerance_unmet_times` [s],
        the first UNMET_TIMES of them), the discontinuities located (`discontinuities` [s])."""
        return {"tolerance": self.control.tolerance, "error_indicator": self.control.indicator,
                "slope_test": self.slope is not None, "tolerance_met": not self.n_unmet,
                "tolerance_unmet_steps": self.n_unmet, "tolerance_unmet_times": self.unmet,
                "discontinuities": self.located}

    def start(self, tick: int) -> None:
        """Initialization is done; the run starts at `tick` [ns]."""
        tol = self.control.tolerance
        if self.rollback:
            enable_rollback(self.slaves)
            for s in self.slaves.values():
                if hasattr(s, "stop_at_events"):  # FMI 3.0: steps then end at its events
                    s.stop_at_events = True
        else:
            self.warn(f"error control without rollback: {', '.join(self.no_states)} cannot save its FMU "
                      f"state (canGetAndSetFMUstate false), so steps above the tolerance are accepted "
                      f"and counted (steps_over_tolerance)")
        if self.indicator.order == 1:
            # Measured on the default lift at tolerance 1e-4: 689k steps (48 s) with
            # zero-order hold against 5580 (0.7 s) with extrapolation 2.
            self.warn(f"error control with zero-order hold (extrapolation 0): the coupling is first "
                      f"order in the step, so tolerance {tol:g} may need very small steps; "
                      f"extrapolation 1 or 2 makes it second order and the steps far longer")
        self.indicator.start(tick / TICKS_PER_SECOND)
        if self.slope is not None:
            self.slope.start(tick / TICKS_PER_SECOND)

    def step(self, tick: int) -> tuple[int, list]:
        """Take one accepted step from `tick` [ns], retried smaller while rejected; (its end tick, the
        values sampled there). Raises what a fixed step would (FmuError, ...) when it cannot retry."""
        tps, tol, stats, algorithm, slope = TICKS_PER_SECOND, self.control.tolerance, self.stats, self.algorithm, self.slope
        limit = self.stop
        for next_tick in self.limits:
            n = next_tick(tick)
            if n is not None and n < limit:
                limit = n
        event = None  # the tick of the next event a slave announced or returned early at
        for announced in self.announced:
            t_event = announced()
            # Compared in seconds first: an FMU may announce a time far past what ticks hold.
            if t_event is not None and t_event < limit / tps and tick < (n := to_ticks(t_event)):
                limit = event = n
        h = self.h
        rejected_here = False
        checking = self.since_check == 0
        s = 0.0
        while True:
            h_try = min(h, limit - tick)
            t, dt = tick / tps, h_try / tps
            snapshot = Snapshot(self.slaves, algorithm) if self.rollback else None
            retry = snapshot is not None and h_try > self.h_min
            try:
                try:
                    if checking:
                        err = self.attempt(t, dt, snapshot) / tol
                    else:
                        algorithm.step(t, dt)
                        err = None
                    if err is not None and not err <= 1.0 and retry:
                        raise _Retry(err)
                    if slope is not None:
                        s = slope.measure(t, dt)
                        # A jump at an event the step ends on is located already.
                        if not s <= slope.limit and retry and tick + h_try != event:
                            raise _Retry(None)
                    values = self.sample((tick + h_try) / tps)
                except EventReached as e:
                    # A slave handled an event inside the step: take the step again, to end there.
                    snapshot.restore()
                    stats.rejected += 1
                    limit = event = min(limit, max(to_ticks(e.time), tick + 1))
                    continue
                except (CouplingNotConverged, NonFiniteError, _Retry, FmuError) as e:
                    discarded = isinstance(e, FmuError) and discarded_step(e)
                    if isinstance(e, FmuError) and not discarded:
                        raise
                    if not retry:
                        if discarded and snapshot is not None:
                            raise StepDiscarded(e, self.h_min / tps) from None
                        raise
                    snapshot.restore()
                    stats.rejected += 1
                    rejected_here = checking = True
                    if isinstance(e, _Retry) and e.err is not None:
                        h = round(h_try * self.controller.factor(e.err, False, True))
                    elif discarded or isinstance(e, _Retry):
                        # The FMU asked for a shorter step, or an output jumped inside this one:
                        # neither says by how much, so halve (bisection locates a jump).
                        h = h_try // 2
                    else:
                        h = round(h_try * self.controller.factor(math.inf, False, True))
                    h = max(self.h_min, h)
                    continue
            finally:
                if snapshot is not None:
                    snapshot.free()
            break
        end = tick + h_try
        t_end = end / tps
        stats.accept(t_end, dt, 0.0 if err is None else err * tol)
        self.indicator.accept(t_end)
        over = unmet = err is not None and not err <= 1.0
        if slope is not None:
            if not s <= slope.limit:
                if self.rollback:  # halved down to step_min (or ending on an event): located there
                    if len(self.located) < UNMET_TIMES:
                        self.located.append(t_end)
                    slope.restart(t_end)
                    algorithm.restart_extrapolation()
                    if over and self._within_jump_share(err, dt):
                        over = unmet = False
                else:  # could not retry: the jump's error is unknown
                    unmet = True
                    slope.accept(t_end)
            else:
                slope.accept(t_end)
        if over:
            stats.over_tolerance += 1
        if unmet:
            self.n_unmet += 1
            if len(self.unmet) < UNMET_TIMES:
                self.unmet.append(t_end)
        self.since_check = 0 if rejected_here else (self.since_check + 1) % self.every
        if err is not None:
            factor = self.controller.factor(err, True, rejected_here)
            proposal = min(max(round(h_try * factor), self.h_min), self.h_max)
            # A step cut short to land on an event or the stop says little about the next.
            h = max(proposal, h) if h_try < h and err <= 1.0 else proposal
        self.h = h
        return end, values

    def _within_jump_share(self, err: float, h: float) -> bool:
        # A jump located to within step_min adds a local error that does not shrink with the step,
        # so the per-unit-step indicator always exceeds the tolerance there; step doubling's
        # estimate in absolute terms (relative to the scale, not per unit step) is what it adds
        # to the outputs' error, and it gets JUMP_SHARE of the tolerance.
        indicator = self.indicator
        if not isinstance(indicator, StepDoubling):
            return False
        return err * max(h, indicator.h_ref) / indicator.span <= JUMP_SHARE

    def finish(self) -> None:
        """The last step is done: one warning if the tolerance was not kept everywhere."""
        stats, tol = self.stats, self.control.tolerance
        if not self.n_unmet:
            return
        over, flagged = stats.over_tolerance, self.n_unmet - stats.over_tolerance
        why = []
        if over:
            why.append(f"{over} accepted step{'s' if over != 1 else ''} above it (largest indicator "
                       f"{stats.indicator_max:.3g} at t={stats.indicator_time:g} s), "
                       + (f"at step_min {self.h_min / TICKS_PER_SECOND:g} s" if self.rollback else
                          "which without rollback could not be retried"))
        if flagged:
            why.append(f"{flagged} step{'s' if flagged != 1 else ''} in which an output jumped "
                       f"(slope test) that without rollback could not be retried")
        times = ", ".join(f"{t:g}" for t in self.unmet[:5]) + (", ..." if self.n_unmet > 5 else "")
        self.warn(f"tolerance {tol:g} not met: {'; '.join(why)}; at t = {times} s (summary.json "
                  f"tolerance_unmet_times)")


class _Retry(Exception):
    """The step's error `err` is above the tolerance (None: an output jumped): roll back and retry."""

    def __init__(self, err: float | None):
        self.err = err


def discarded_step(error: FmuError) -> bool:
    """True if `error` is a DoStep that returned Discard (a terminate request raises TerminateRequest)."""
    return error.status == DISCARD and error.call.endswith("DoStep")


class StepDiscarded(FmuError):
    """An FMU discarded the step even at step_min [s]: the error-controlled run ends there."""

    def __init__(self, error: FmuError, step_min: float):
        super().__init__(error.instance, error.call, error.time, error.status, error.log)
        self.args = (f"{error}; the step was retried smaller down to step_min {step_min:g} s",)


def step_policy(control: StepControl | None, grid: TimeGrid, slaves: Mapping, algorithm,
                sample: Callable[[float], list], warn: Callable[[str], None],
                limits: Sequence[Callable[[int], int | None]] = ()):
    """The step policy of a run: FixedStep without `control`, else ErrorControlled with its indicator.

    ConfigurationError lists every problem of `control` (tolerance, step bounds, an FMU that
    cannot change its step, the indicator and its power bond); the step-doubling indicator
    falls back, with a warning, to the connection defect when an FMU cannot save its state.
    """
    if control is None:
        return FixedStep(grid, algorithm, ConnectionDefect(algorithm), sample, warn)
    # The rules the scenario readers apply, here for an Execution built in code.
    problems = [*rules.tolerance(control.tolerance, "tolerance"),
                *rules.step_range(control.step_min, control.step_max, "step_min"),
                *rules.error_control([n for n, s in slaves.items() if getattr(s, "fixed_step", False)],
                                     "tolerance"),
                *rules.error_indicator(control.indicator, "error indicator", control.power_bond, "power_bond")]
    if not problems and control.indicator == "energy":
        for inst, var in control.power_bond:
            try:
                slaves[inst].variable(var)
            except (KeyError, UnknownVariableError) as e:
                problems.append(f"power bond: {e}")
    if problems:
        raise ConfigurationError(problems)
    span = grid.stop / TICKS_PER_SECOND - grid.start / TICKS_PER_SECOND  # stop - start [s], as given
    indicator = ConnectionDefect(algorithm)
    if control.indicator == "energy":
        indicator = EnergyResidual(slaves, control.power_bond, span, indicator.order)
    elif control.indicator == "doubling":
        if not missing_state_support(slaves):
            h_ref = grid.step / TICKS_PER_SECOND
            # check_every n > 1: doubling on every n-th step; else doubling calibrates a cheap estimate.
            indicator = (StepDoubling(algorithm, span, whole=True, h_ref=h_ref) if control.check_every > 1
                         else CalibratedDoubling(algorithm, span, h_ref))
        else:
            warn(f"step doubling needs every FMU's state ({', '.join(missing_state_support(slaves))} "
                 f"cannot save it): the connection-defect indicator is used instead")
    return ErrorControlled(control, grid, slaves, algorithm, indicator, sample, warn, limits)
