"""Iterative (strong) coupling: every communication step is repeated until the interface converges.

Each step from t over h starts from a `Snapshot` of every slave and of the algorithm. An
iteration sets every connected input to the mean over the step of the line between its
source's value at t and the latest iterate of the source's value at t + h (a slave that holds
its input over the step then takes in the trapezoidal integral of the input, which makes the
converged scheme second order), steps the slaves and reads their outputs at t + h. The
iterated values x are the sources' values at t + h that slaves are given before their source
has stepped in the iteration: all of them under Jacobi, the "late" ones (fed backwards in the
order) under Gauss-Seidel, whose other inputs come from the sources just stepped. Their image
G(x) is what the sources return. The step is accepted when

    max_i |G(x)_i - x_i| / (nominal_i + |x_i(t)|) <= iteration_tolerance

(`nominal_i` the output's declared nominal, 1 if it declares none), else every slave is rolled
back and the next iterate comes from the acceleration (master/acceleration.py: none, Aitken,
IQN-ILS) on the values divided by that same scale. The first iterate is the predictor: the
polynomial of the connection's extrapolation order through the source's latest points,
evaluated at t + h. A step that has not converged after `max_iterations` sweeps is rolled back
to t and raises `CouplingNotConverged`.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Mapping

import numpy as np

from .acceleration import ACCELERATIONS
from .algorithms import CouplingAlgorithm, _Inputs, _Node, derivative_weights, iteration_problems
from .loops import ITERATION_TOLERANCE, MAX_ITERATIONS, nominal
from .rollback import CouplingNotConverged, Snapshot, enable_rollback, missing_state_support
from .slave import ConfigurationError


@lru_cache(maxsize=64)
def _unit_end_weights(positions: tuple[float, ...]) -> list[float]:
    """Weights giving, from values at `positions` (in steps from the step's start), the polynomial's value one step on."""
    return derivative_weights(positions, 1.0)[0]


class IterativeCoupling(CouplingAlgorithm):
    """Base of the iterative algorithms; `jacobi` says whether all slaves step from the same iterate.

    `iteration_tolerance` [1] (relative to nominal + |value|), `max_iterations` (sweeps per
    step) and `acceleration` (a name in ACCELERATIONS) as in the module docstring. Every
    slave must declare canGetAndSetFMUstate.
    """

    name = "iterative"
    jacobi = True

    def __init__(self, slaves: Mapping, connections, order=None, extrapolation: int = 0, *,
                 iteration_tolerance: float = ITERATION_TOLERANCE, max_iterations: int = MAX_ITERATIONS,
                 acceleration: str = "none", **options):
        problems = []
        missing = missing_state_support(slaves)
        if missing:
            problems.append(f"{self.name} repeats each step from saved FMU states, but "
                            f"{', '.join(missing)} declare{'s' if len(missing) == 1 else ''} no "
                            f"canGetAndSetFMUstate; use jacobi or gauss-seidel")
        problems += iteration_problems(iteration_tolerance, max_iterations)
        if acceleration not in ACCELERATIONS:
            problems.append(f"acceleration: expected one of {', '.join(ACCELERATIONS)}, got {acceleration!r}")
        if problems:
            raise ConfigurationError(problems)
        super().__init__(slaves, connections, order, extrapolation, iteration_tolerance=iteration_tolerance,
                         max_iterations=max_iterations, **options)
        enable_rollback(slaves)
        self.acceleration = ACCELERATIONS[acceleration]()
        # One flat vector of every connected output; `_where` maps an input batch to its entries.
        self._flat = [(node, i) for node in self.nodes for i in range(len(node.out_names))]
        index = {(node.name, i): k for k, (node, i) in enumerate(self._flat)}
        self._offset = {node.name: index.get((node.name, 0)) for node in self.nodes}
        self._where: dict[int, list[int]] = {}
        for node in self.nodes:
            for inputs in (node.early, node.late):
                if inputs is not None:
                    self._where[id(inputs)] = [index[(src.name, i)] for src, i in inputs.sources]
        iterated = {k for node in self.nodes for inputs in ((node.early, node.late) if self.jacobi else (node.late,))
                    if inputs is not None for k in self._where[id(inputs)]}
        self._iterated = sorted(iterated)
        self._nominal = np.array([nominal(node.slave, node.out_names[i]) for node, i in self._flat])
        self._order = np.zeros(len(self._flat), int)
        nodes = {node.name: node for node in self.nodes}
        for c in self.connections:
            k = index[(c.src_instance, nodes[c.src_instance].out_names.index(c.src_variable))]
            self._order[k] = max(self._order[k], self.order_of(c))
        self._start = np.zeros(len(self._flat))
        self._end = np.zeros(len(self._flat))
        self.iterations_total = self.iterations_max = 0

    # -- one iteration --------------------------------------------------------

    def _line(self, inputs: _Inputs, a: float, b: float) -> list[float]:
        """Mean over [t + a h, t + b h] of each input's line from its start to its end value."""
        w = (a + b) / 2
        return [u0 + (u1 - u0) * w for u0, u1 in
                ((self._start[k], self._end[k]) for k in self._where[id(inputs)])]

    def _set_line(self, inputs: _Inputs | None, t: float, h: float, a: float, b: float) -> None:
        if inputs is None:
            return
        mean = self._line(inputs, a, b)
        self._given(inputs, mean)  # what the error indicators compare (algorithms, docstring 6)
        if not inputs.derivatives:
            inputs.slave.set_reals(inputs.handle, mean)
        else:  # the line itself: its value at t + a h and its slope
            ks = self._where[id(inputs)]
            inputs.slave.set_reals(inputs.handle, self._line(inputs, a, a))
            inputs.slave.set_real_input_derivatives(
                inputs.handle, 1, [(self._end[k] - self._start[k]) / h for k in ks])
        self.n_set += 1

    def _set_substep_inputs(self, node: _Node, t: float, h: float, a: float, b: float) -> None:
        self._set_line(node.early, t, h, a, b)
        self._set_line(node.late, t, h, a, b)

    def _settle(self, node: _Node) -> None:
        """Give node its inputs' end values, read its outputs at t + h, make them the end values."""
        for inputs in (node.early, node.late):
            if inputs is not None:
                inputs.slave.set_reals(inputs.handle, [self._end[k] for k in self._where[id(inputs)]])
                self.n_set += 1
        if node.out_handle is not None:
            self._read(node)
            self._take_end(node)
        if node.closes:  # the loops it closes solved at t + h, with the members' latest values
            self._close_loops(node)
            for _, members, _, _ in node.closes:
                for member in members:
                    self._take_end(member)

    def _take_end(self, node: _Node) -> None:
        k0 = self._offset[node.name]
        n = len(node.out_names)  # the values read along (read_along) follow these
        self._end[k0:k0 + n] = node.values[:n]

    def _sweep(self, t: float, h: float) -> None:
        """Step every slave once from t over h with the current end values; read them at t + h."""
        for node in self.nodes:
            self._set_substep_inputs(node, t, h, 0.0, 1.0)
            if self.jacobi:
                continue
            self._do_step(node, t, h)
            self._settle(node)
        if self.jacobi:
            for node in self.nodes:
                self._do_step(node, t, h)
            for node in self.nodes:
                self._settle(node)

    # -- one step --------------------------------------------------------------

    def _predict(self, t: float, h: float) -> None:
        """End values of the first iteration: each source's polynomial of its order, at t + h."""
        for k, (node, i) in enumerate(self._flat):
            order = self._order[k]
            if order and node.history:
                times, u = self._points(node, i, int(order))
                # As in CouplingAlgorithm._step_values: positions in steps, rounded, for the cache.
                w = _unit_end_weights(tuple(round((tp - t) / h, 12) for tp in times))
                self._end[k] = sum(wj * x for wj, x in zip(w, u))
            else:
                self._end[k] = node.values[i]

    def _step_impl(self, t: float, h: float) -> None:
        for k, (node, i) in enumerate(self._flat):
            self._start[k] = node.values[i]
        self._predict(t, h)
        it = self._iterated
        scale = self._nominal[it] + np.abs(self._start[it])
        snapshot = Snapshot(self.slaves, self)
        self.acceleration.start_step()
        try:
            for n in range(1, self.max_iterations + 1):
                x = self._end[it] / scale
                self._sweep(t, h)
                g = self._end[it] / scale
                residual = float(np.max(np.abs(g - x))) if len(it) else 0.0
                if residual <= self.iteration_tolerance:
                    break
                if n == self.max_iterations:
                    node, i = self._flat[it[int(np.argmax(np.abs(g - x)))]]
                    snapshot.restore()
                    raise CouplingNotConverged(t, h, n, residual,
                                               f"tolerance {self.iteration_tolerance:g}, largest change in "
                                               f"{node.name}.{node.out_names[i]}; {self.name}, "
                                               f"acceleration {self.acceleration.name}")
                snapshot.restore()
                self._end[it] = self.acceleration.next(x, g) * scale
        finally:
            snapshot.free()
        self.acceleration.converged()
        self.iterations_total += n
        self.iterations_max = max(self.iterations_max, n)
        # At the communication point every input holds its source's latest value.
        self._set_late_inputs()

    @property
    def counters(self) -> dict:
        """The base counters plus iterations per step: total, max and mean."""
        steps = max(self.n_steps, 1)
        return {**super().counters, "iterations_total": self.iterations_total,
                "iterations_max": self.iterations_max,
                "iterations_mean": self.iterations_total / steps}


class IterativeJacobi(IterativeCoupling):
    """Every slave steps from the same iterate of all interface values, until they converge."""

    name = "iterative-jacobi"
    jacobi = True


class IterativeGaussSeidel(IterativeCoupling):
    """Slaves step in order, each with the fresh outputs of those before it; the values fed
    backwards are iterated until they converge."""

    name = "iterative-gauss-seidel"
    jacobi = False

