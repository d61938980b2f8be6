"""Coupling-error indicators: how far the inputs a step used were from what the sources did.

Both need no FMU internals and, for `ConnectionDefect`, no FMU call either: they work on
the values the coupling algorithm has already read.

`ConnectionDefect` (the default). Over a step [t, t + h] each destination held, for each
connected input, a value u_given: the source's value held, or the mean over the step of the
extrapolation polynomial (`algorithms`, module docstring 4 and 5). Once the step is done
the source's actual output at t + h is known, so the same mean can be taken of the
interpolating polynomial through the source's points up to t + h, of order max(k, 1) for a
connection of extrapolation order k: u_corrected. The defect is

    d_c = |u_given - u_corrected| / (nominal_c + |y_c|)

with y_c the source's value at t + h and nominal_c the variable's declared `nominal` (or
the connection's own, from the scenario). A variable that declares none has FMI's default
nominal 1, raised to the largest magnitude it has had in the run so far: a force of 5e5 N
that crosses zero is not measured against 1 N there. Divided by a tolerance TOL it is the
familiar |e| / (atol + rtol |y|) with atol = TOL nominal and rtol = TOL. Since the FMUs
hold their inputs over a step, d_c h is the error of the impulse a step passed on.

The scalar over connections is the maximum, not the RMS: a tolerance then bounds every
connection's defect, whatever the number of connections (an RMS over n connections lets
one of them reach sqrt(n) times the tolerance while the others are exact, which is the
common case: in a Gauss-Seidel step the interpolated connections have no defect at all).

`StepDoubling` (`doubling`, with `check_every` n > 1 on every n-th step): each step H is taken
twice from the same saved state, once whole and once as two halves; the connected outputs
y at its end differ by (2^p - 1) times the local error of the halves, for a coupling of
global order p in the step (1 with zero-order hold, 2 with extrapolation or converged
iteration). The indicator is that local error, relative to nominal + |y| as above (but
the largest |y| fades, `PEAK_MEMORY`), per unit of step relative to the whole run:
est / (max(H, H_0) / T), H_0 the first step: a step shorter than that is judged per step,
not per unit step, since at the start of a run (the
extrapolations have no history yet, the coupling is of order 1) the error per unit step
would drive the step to step_min. Summed over a run, local errors so
bounded stay below the tolerance times the scale, which is what makes a tolerance say
something about the outputs themselves: the two indicators above look only at the
inputs' means over a step, and miss what an FMU holding its inputs constant does
within the step (measured on the bridge: docs/scenarios.md). It costs three steps per
two and needs canGetAndSetFMUstate.

`CalibratedDoubling` (`doubling`, the default of error-controlled runs): step doubling on
every CHECK_EVERY-th step, and between those checks a cheap estimate that needs no extra
FMU step (the outputs' change over the step), scaled by the ratio doubling/cheap the latest
checks measured; step doubling on every step where that ratio does not hold (its docstring).

`EnergyResidual` (selectable): on a power bond, two work outputs W_a, W_b that are equal in
the exact coupled solution (the bridge's W_n and W_psi), the residual of one step
|delta(W_a - W_b)| / (|delta W_a| + |delta W_b| + E h / T), with E the work's nominal (as
above) and T the run's length, so that a step is given its share of it.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Sequence

from .algorithms import CouplingAlgorithm, _unit_mean_weights
from .timegrid import TICKS_PER_SECOND, to_ticks


CHECK_EVERY = 12
"""Steps between two step-doubling checks of a calibrated run (`CalibratedDoubling`)."""
TRACK_UNDER = 2.0
"""A check agrees when the calibrated cheap estimate is no more than this many times below doubling's..."""
TRACK_OVER = 10.0
"""... and no more than this many times above it (too high costs steps, too low costs accuracy)."""
AGREEMENTS = 1
"""Checks in a row that must agree before the cheap estimate is used (again, after one that did not)."""
RATIOS_KEPT = 2
"""The cheap estimate is scaled by the largest ratio of the latest this many checks."""
STEP_DRIFT = 2.0
"""A step more than this many times longer or shorter than the latest check's is a check."""
PEAK_MEMORY = 0.05
"""Step doubling's scale of an output without a nominal forgets its largest magnitude with this
time constant, as a share of the run's length (1 s of a 20 s run; see StepDoubling)."""


class ConnectionDefect:
    """The defect of every connection over the latest step (see the module docstring).

    A connection's own `nominal` wins over its source variable's. Call `start()` once after the initial
    exchange, then per step `measure(t, h)` (pure: a rejected step leaves no trace) and,
    once a step is accepted, `accept(t + h)`.
    """

    name = "connections"

    def __init__(self, algorithm: CouplingAlgorithm):
        self.algorithm = algorithm
        nodes = {n.name: n for n in algorithm.nodes}
        # Terms grouped by (source, points used), so that the weights are computed once per group.
        groups: dict[tuple[str, int], list] = {}
        self.order = None
        depth = {}
        for dst in algorithm.nodes:
            for position, c in enumerate(dst.incoming):
                src = nodes[c.src_instance]
                k = max(algorithm.order_of(c), 1)
                declared = c.nominal
                if declared is None:
                    declared = getattr(src.slave.variable(c.src_variable), "nominal", None)
                # [connection, output index, dst held list, position, nominal, largest |y| so far]
                groups.setdefault((src.name, k), []).append(
                    [c, src.out_names.index(c.src_variable), dst.held, position, declared, 1.0])
                depth[src.name] = max(depth.get(src.name, 0), k)
                order = algorithm.order_of(c) + 1
                self.order = order if self.order is None else min(self.order, order)
        self.order = self.order or 1
        """Order in h of the defect of the lowest-order connection: the controller's exponent."""
        self.history = {name: deque(maxlen=k) for name, k in depth.items()}
        self.sources = {name: nodes[name] for name in depth}
        self.groups = [(nodes[name], k, self.history[name], k < depth[name], terms)
                       for (name, k), terms in groups.items()]
        # What accept() walks through once per step, flat.
        self._kept = [(past.append, self.sources[name]) for name, past in self.history.items()]
        self._terms = [(src, term) for src, _, _, _, terms in self.groups for term in terms]
        self.worst = None
        """The connection with the largest defect in the latest `measure`."""
        self._weights: dict[tuple, list[float]] = {}  # mean weights by the older points' positions

    def start(self, t: float) -> None:
        """Remember the sources' values at the start time `t` [s]."""
        self.accept(t)

    def accept(self, t: float) -> None:
        """The step to `t` [s] is accepted: its source values become history."""
        for append, src in self._kept:
            append((t, tuple(src.values)))
        for src, term in self._terms:
            y = abs(src.values[term[1]])
            if y > term[5]:
                term[5] = y

    def measure(self, t: float, h: float) -> float:
        """The largest normalized defect over the step from `t` over `h` [s] just taken."""
        return self._measure(t, h, None)

    def advance(self, t: float, h: float, t_end: float) -> float:
        """`measure(t, h)` then `accept(t_end)` in one pass, for a step accepted whatever its
        defect (a fixed step) and ending at `t_end` [s]; the defect."""
        largest = self._measure(t, h, t_end)
        for append, src in self._kept:
            append((t_end, tuple(src.values)))
        return largest

    def _measure(self, t: float, h: float, t_end: float | None) -> float:
        # With t_end, the step is accepted too: each term's largest |y| is raised after its
        # defect is taken (what accept() would do after it), and measure() leaves no trace.
        keep = t_end is not None
        worst, largest = None, 0.0
        for src, k, past, fewer, terms in self.groups:
            if fewer:
                past = list(past)[-k:]
            values = src.values
            if len(past) == 1 and past[0][0] == t:
                # The line through (t, u(t)) and (t + h, y): its mean is the midpoint, at any step.
                (_, v0), = past
                for term in terms:
                    c, i, held, position, nominal, peak = term
                    y = values[i]
                    ay = abs(y)
                    # max(peak, ay) without the call (same value, NaN included)
                    scale = (nominal if nominal is not None else ay if ay > peak else peak) + ay
                    d = abs(held[position] - 0.5 * (v0[i] + y)) / scale
                    if not d <= largest:  # NaN counts as the largest
                        worst, largest = c, d
                    if keep and ay > peak:
                        term[5] = ay
                continue
            if past[-1][0] == t:  # positions relative to the step: only the older points vary
                key = tuple([round((past[j][0] - t) / h, 12) for j in range(len(past) - 1)])
                w = self._weights.get(key)
                if w is None:
                    w = self._weights[key] = _unit_mean_weights(key + (0.0, 1.0))
            else:
                w = _unit_mean_weights(tuple([round((tp - t) / h, 12) for tp, _ in past]) + (1.0,))
            w_end = w[-1]
            for term in terms:
                c, i, held, position, nominal, peak = term
                y = values[i]
                corrected = w_end * y
                for wj, (_, v) in zip(w, past):
                    corrected += wj * v[i]
                scale = (nominal if nominal is not None else max(peak, abs(y))) + abs(y)
                d = abs(held[position] - corrected) / scale
                if not d <= largest:
                    worst, largest = c, d
                if keep and abs(y) > peak:
                    term[5] = abs(y)
        self.worst = worst
        return largest


class EnergyResidual:
    """The interface energy residual of the latest step on the power bond `works` = (a, b).

    `works` are two (instance, output) pairs whose values are equal in the exact
    coupled solution; `span` [s] is the run's length. Reads both outputs once per
    `measure` (one get per instance).
    """

    name = "energy"

    def __init__(self, slaves, works: Sequence[tuple[str, str]], span: float, order: int = 1):
        (ia, va), (ib, vb) = works
        self.slaves, self.works, self.span = slaves, ((ia, va), (ib, vb)), span
        self.order = order
        nominal = slaves[ia].variable(va).nominal
        self.nominal = nominal
        self.peak = 0.0
        self.last = None
        self.worst = f"{ia}.{va} - {ib}.{vb}"

    def _read(self) -> tuple[float, float]:
        (ia, va), (ib, vb) = self.works
        return self.slaves[ia].get(va), self.slaves[ib].get(vb)

    def start(self, t: float) -> None:
        """Remember both works at the start time `t` [s]."""
        self.accept(t)

    def accept(self, t: float) -> None:
        """The step to `t` [s] is accepted."""
        self.last = self._read()
        self.peak = max(self.peak, abs(self.last[0]))

    def measure(self, t: float, h: float) -> float:
        """Normalized energy residual of the step from `t` over `h` [s] just taken."""
        a, b = self._read()
        da, db = a - self.last[0], b - self.last[1]
        energy = self.nominal if self.nominal is not None else max(self.peak, abs(a))
        scale = abs(da) + abs(db) + energy * h / self.span
        return abs(da - db) / scale if scale > 0.0 else 0.0


class StepDoubling:
    """Local error of the connected outputs by step doubling (see the module docstring).

    The scale of an output without a nominal is 1 raised to its largest magnitude, which fades
    by exp(-dt / (PEAK_MEMORY T)) over accepted time: the scale of a force that swings through
    zero, not of a peak long past (paper_table1: F_n and psi_dot at a quarter of their peaks
    for seconds, psi 2.6 tolerances off with the run's peak, 1.7 with the fading one).

    `attempt(t, h, snapshot)` takes the step from `t` over `h` [s] twice from `snapshot`
    (a rollback.Snapshot of that point) and leaves the slaves at the end of the two halves;
    it returns the indicator. `span` [s] is the run's length; a step shorter than `h_ref` [s]
    (the first step) is judged as if it were that long. With `whole` the estimate is
    that of the whole step (2^p times the halves'), for runs that take plain steps of that size.
    """

    name = "doubling"

    def __init__(self, algorithm: CouplingAlgorithm, span: float, whole: bool = False, h_ref: float = 0.0):
        self.algorithm, self.span, self.h_ref = algorithm, span, h_ref
        self.whole = whole
        self.outputs = algorithm.connected_outputs()
        self.nominals = [[algorithm.slaves[inst].variable(n).nominal for n in names]
                         for inst, names, _ in self.outputs]
        self.peaks = [[1.0] * len(names) for _, names, _ in self.outputs]
        self.t_accepted = None  # the latest accepted point [s], from which the peaks fade
        # Held inputs limit every explicit scheme to order 2; zero-order hold makes it order 1.
        # An algorithm may say its own order (`coupling_order`); converged iteration, whose
        # inputs are means over the step of a line, is order 2 whatever the extrapolation.
        extrapolating = all(algorithm.order_of(c) > 0 for c in algorithm.connections)
        iterative = algorithm.name.startswith("iterative")
        self.p = getattr(algorithm, "coupling_order", None) or (2 if extrapolating or iterative else 1)
        self.order = self.p
        """Order in h of the indicator (local error per unit step): the controller's exponent."""
        self.worst = None
        self.whole_values, self.full = None, False

    def start(self, t: float) -> None:
        """Note the magnitudes of the outputs at the start time `t` [s]."""
        self.accept(t)

    def accept(self, t: float) -> None:
        """The step to `t` [s] is accepted."""
        # The value lists may go on past the connected outputs (values read along): not those.
        last = self.t_accepted
        fade = 1.0 if last is None else math.exp((last - t) / (PEAK_MEMORY * self.span))
        self.t_accepted = t
        for peaks, (_, names, values) in zip(self.peaks, self.outputs):
            for i in range(len(names)):
                peak = max(peaks[i] * fade, 1.0)
                peaks[i] = abs(values[i]) if abs(values[i]) > peak else peak  # a NaN is not a peak

    def _full(self) -> bool:
        # Until every extrapolation has its points (the first steps) the scheme is not yet of
        # order p, the whole step's error does not scale as assumed: judge the halves taken.
        return all(n.history is None or len(n.history) == n.history.maxlen for n in self.algorithm.nodes)

    def attempt(self, t: float, h: float, snapshot) -> float:
        """Step from `t` over `h` [s] as one step and as two halves; the indicator. Leaves the
        whole step's connected outputs in `whole_values` and whether the scheme had its order in `full`."""
        algorithm = self.algorithm
        algorithm.step(t, h)
        whole = [list(values) for _, _, values in self.outputs]
        snapshot.restore()
        # In whole ticks of 1 ns, as the execution keeps time.
        tick, ticks = to_ticks(t), to_ticks(h)
        half = ticks // 2
        algorithm.step(t, half / TICKS_PER_SECOND)
        algorithm.step((tick + half) / TICKS_PER_SECOND, (ticks - half) / TICKS_PER_SECOND)
        largest, worst = 0.0, None
        self.whole_values = whole
        full = self.full = self._full()
        per = max(h, self.h_ref) / self.span
        factor = (2 ** self.p if self.whole and full else 1.0) / ((2 ** self.p - 1) * per)
        for (inst, names, values), big, nominals, peaks in zip(self.outputs, whole, self.nominals, self.peaks):
            for i in range(len(names)):
                y = values[i]
                nominal = nominals[i] if nominals[i] is not None else max(peaks[i], abs(y))
                e = abs(y - big[i]) * factor / (nominal + abs(y))
                if not e <= largest:
                    largest, worst = e, f"{inst}.{names[i]}"
        self.worst = worst
        return largest


class CalibratedDoubling(StepDoubling):
    """Step doubling on every CHECK_EVERY-th step, a cheap estimate calibrated on it between.

    `span` [s] is the run's length, `h_ref` [s] the first step (as for StepDoubling).

    The cheap estimate of a step of h needs no extra FMU step: the largest relative change of
    a connected output over the step, v = max |y(t + h) - y(t)| / (nominal + |y|), times
    (h / T)^(p - 1), which scales in h as step doubling's indicator does (a held input that
    drifts by v over a step makes a local error of order h v per unit step; how much of it
    reaches the outputs depends on the FMUs' dynamics, which the calibration measures). A
    check (a step-doubling step) measures the ratio doubling / cheap on the same whole step;
    between checks the indicator is the cheap estimate times the largest ratio of the latest
    RATIOS_KEPT checks. A check agrees when that prediction was at most TRACK_UNDER times
    below doubling and TRACK_OVER times above; the cheap estimate is used only once AGREEMENTS
    checks in a row agreed (`calibrated`), so that a run whose cheap estimate does not track
    doubling, or where doubling sees no error to calibrate on, is a step-doubling run. A check
    is also taken when the step is more than STEP_DRIFT times off the latest check's, and to
    retry a step the cheap estimate rejected (the retry of a check's rejection uses the ratio
    that check just measured). The calibration is to doubling's estimate of the whole step
    (2^p times that of the halves, which a check keeps), since the steps between checks are
    whole steps: calibrated to the halves it missed paper_table1 by 21 tolerances of psi at
    1e-4, and the lift by 1.6 (docs/performance.md). `checks` lists the checks that measured
    a ratio: (t [s], h [s], doubling's estimate of the whole step, the prediction or None).
    """

    name = "doubling"

    def __init__(self, algorithm: CouplingAlgorithm, span: float, h_ref: float = 0.0):
        super().__init__(algorithm, span, h_ref=h_ref)
        self.every = max(int(CHECK_EVERY), 1)
        self.previous = None  # the connected outputs at the last accepted point
        self.ratios = deque(maxlen=RATIOS_KEPT)  # doubling / cheap at the latest checks
        self.agreed = 0  # checks in a row whose prediction agreed
        self.since = 0  # accepted steps since the latest check
        self.h_check = None  # the latest check's step [s]
        self.t_tried = None  # start of the latest attempt [s], to see a retry
        self.checked = False  # the latest attempt was a check
        self.checks: list[tuple] = []

    @property
    def calibrated(self) -> bool:
        """The cheap estimate is used between checks."""
        return self.agreed >= AGREEMENTS

    def start(self, t: float) -> None:
        """Note the outputs at the start time `t` [s]."""
        super().start(t)
        self.previous = [list(values) for _, _, values in self.outputs]

    def accept(self, t: float) -> None:
        """The step to `t` [s] is accepted."""
        super().accept(t)
        self.previous = [list(values) for _, _, values in self.outputs]
        if not self.checked:
            self.since += 1
        self.t_tried = None

    def _cheap(self, h: float, values_now) -> tuple[float, str | None]:
        # The largest relative change of a connected output over the step, scaled to order p.
        largest, worst = 0.0, None
        for (inst, names, _), now, old, nominals, peaks in zip(self.outputs, values_now, self.previous,
                                                               self.nominals, self.peaks):
            for i in range(len(names)):
                y = now[i]
                nominal = nominals[i] if nominals[i] is not None else max(peaks[i], abs(y))
                v = abs(y - old[i]) / (nominal + abs(y))
                if not v <= largest:
                    largest, worst = v, f"{inst}.{names[i]}"
        return largest * (h / self.span) ** (self.order - 1), worst

    def _check_due(self, h: float) -> bool:
        return (not self.calibrated or self.since + 1 >= self.every
                or not self.h_check / STEP_DRIFT <= h <= self.h_check * STEP_DRIFT)

    def attempt(self, t: float, h: float, snapshot) -> float:
        """Step from `t` over `h` [s], as step doubling or as one plain step; the indicator."""
        # A cheap estimate's rejection is checked; a check's was just calibrated where it stands.
        doubt, self.t_tried = t == self.t_tried and not self.checked, t
        if not doubt and not self._check_due(h):
            self.algorithm.step(t, h)
            cheap, self.worst = self._cheap(h, [values for _, _, values in self.outputs])
            self.checked = False
            return max(self.ratios) * cheap
        e = super().attempt(t, h, snapshot)
        self.checked, self.since = True, 0
        cheap, _ = self._cheap(h, self.whole_values)
        if not (self.full and cheap > 0.0 and e > 0.0):
            self.agreed = 0
            self.ratios.clear()
            return e
        # The steps between checks are whole steps, whose local error is 2^p times that of the
        # two halves a check keeps: calibrated to the halves, paper_table1 missed by 21 TOL.
        e_whole = e * 2 ** self.p
        predicted = max(self.ratios) * cheap if self.ratios else None
        agrees = predicted is not None and e_whole / TRACK_UNDER <= predicted <= e_whole * TRACK_OVER
        self.agreed = self.agreed + 1 if agrees else 0
        self.checks.append((t, h, e_whole, predicted))
        self.ratios.append(e_whole / cheap)
        self.h_check = h
        return e


def single_attempt(indicator, algorithm: CouplingAlgorithm):
    """`attempt(t, h, snapshot)` for an indicator measured on one plain step."""
    def attempt(t: float, h: float, snapshot) -> float:
        algorithm.step(t, h)
        return indicator.measure(t, h)
    return attempt


INDICATORS = {"doubling": StepDoubling, "connections": ConnectionDefect, "energy": EnergyResidual}
"""The error indicators by the name `[simulation] error_indicator` gives them."""


def describe(value: float) -> str:
    """An indicator value for a message."""
    return "not finite" if not math.isfinite(value) else f"{value:.3g}"
