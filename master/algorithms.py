"""Coupling algorithms: in which order slaves step and how values cross connections.

A coupling algorithm is a strategy object. The contract, for a subclass of
`CouplingAlgorithm`:

1. The constructor takes `slaves` (instance name -> slave), `connections` and
   an optional explicit `order`. The base class validates the connections,
   fixes the order (see `dependency_order`) and builds the exchange plan: per
   slave one batched get of its connected outputs and at most two batched sets
   of its connected inputs, "early" ones (whose source comes before it in the
   order) and "late" ones (source after it, or itself).
2. A subclass implements `_step_impl(t, h)`: call `self._do_step(node, t, h)`
   for every node of `self.nodes` and, when it returns, every connected input
   must hold a value consistent with the outputs at t + h. The building blocks
   are `_set_inputs(node.early | node.late)`, `_read(node)` and `_exchange()`.
3. The public `initialize()` (initial exchange) and `step(t, h)` own the
   bookkeeping: `n_steps`, `n_do_step_calls`, `n_get`, `n_set` (batched FMI
   get/set calls, the initial exchange included).
4. At a communication point every input holds its source's latest output
   value (`_input_values`), so that recorded outputs that feed through are
   consistent. Over a step, a connection of extrapolation order k > 0 is
   instead set to `_step_values`: the mean over the step [t, t + h] of the
   polynomial through the source's latest value and its k previous
   communication points (fewer at the start of the run), because a slave
   that holds its input constant over the step then receives the same
   integral of the input as from the polynomial itself. For a source that has
   already stepped (Gauss-Seidel) the latest point is t + h, so the
   polynomial interpolates. A destination that declares
   `canInterpolateInputs` gets the polynomial's value and derivatives at t
   instead (fmi2SetRealInputDerivatives) and follows it within the step.

5. What each connected input held during its slave's latest `_do_step` is kept in
   `node.held` (one value per incoming connection, in `node.incoming` order; for
   a destination that follows the polynomial, its mean over the step). Inputs
   set through `_set_inputs` and `_set_step_inputs` are tracked; a subclass that
   sets inputs another way calls `_given(inputs, values)` as well. The error
   indicators (master/indicators.py) compare it with the sources' outputs. A subclass
   whose global order in the step is not what its extrapolation says (1 with zero-order
   hold, else 2) sets the class attribute `coupling_order`; step doubling uses it.

Register a subclass by name in `ALGORITHMS`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from functools import lru_cache
from math import factorial
from typing import Iterable, Mapping, Sequence

from .slave import ConfigurationError


@dataclass(frozen=True)
class Connection:
    """Output `src_instance.src_variable` feeds input `dst_instance.dst_variable`."""

    src_instance: str
    src_variable: str
    dst_instance: str
    dst_variable: str
    extrapolation: int | None = None
    """Order 0, 1 or 2 of the input extrapolation; None: the algorithm's global order."""
    nominal: float | None = None
    """Scale [unit of the variable] of the error indicator on this connection; None: the source's."""

    def __str__(self) -> str:
        return (f"{self.src_instance}.{self.src_variable} -> "
                f"{self.dst_instance}.{self.dst_variable}")


EXTRAPOLATION_ORDERS = (0, 1, 2)


def _lagrange_basis(times: Sequence[float], t: float) -> list[list[float]]:
    """Coefficients, in powers of (tau - t), of the Lagrange basis polynomials through `times` [s]."""
    s = [tj - t for tj in times]
    basis = []
    for j, sj in enumerate(s):
        c, denominator = [1.0], 1.0
        for m, sm in enumerate(s):
            if m != j:
                c = [(c[k - 1] if k else 0.0) - sm * (c[k] if k < len(c) else 0.0)
                     for k in range(len(c) + 1)]
                denominator *= sj - sm
        basis.append([ck / denominator for ck in c])
    return basis


def mean_weights(times: Sequence[float], t: float, h: float) -> list[float]:
    """Weights w: sum(w_j u_j) is the mean over [t, t + h] [s] of the polynomial through (times_j, u_j)."""
    return [sum(ck * h ** k / (k + 1) for k, ck in enumerate(c)) for c in _lagrange_basis(times, t)]


@lru_cache(maxsize=64)
def _unit_mean_weights(positions: tuple[float, ...]) -> list[float]:
    return mean_weights(positions, 0.0, 1.0)


def derivative_weights(times: Sequence[float], t: float) -> list[list[float]]:
    """Per order d = 0 .. len(times)-1, weights giving the d-th derivative at t [s] of that polynomial."""
    basis = _lagrange_basis(times, t)
    return [[c[d] * factorial(d) for c in basis] for d in range(len(times))]


def _feeds(slave, input_name: str) -> list[str]:
    """Outputs of `slave` that depend directly on its input `input_name`."""
    return [o for o, deps in slave.feedthrough.items() if input_name in deps]


def validate_connections(slaves: Mapping, connections: Iterable[Connection]) -> list[str]:
    """All problems with `connections` (unknown names, wrong causality or type, an input fed twice)."""
    problems, fed = [], {}
    for c in connections:
        for role, inst, var, causality in (("source", c.src_instance, c.src_variable, "output"),
                                           ("target", c.dst_instance, c.dst_variable, "input")):
            if inst not in slaves:
                problems.append(f"{c}: unknown {role} instance {inst!r}")
                continue
            try:
                v = slaves[inst].variable(var)
            except KeyError as e:
                problems.append(f"{c}: {e}")
                continue
            if v.causality != causality:
                problems.append(f"{c}: {inst}.{var} is {v.causality}, not {causality}")
            if v.type != "Real":
                problems.append(f"{c}: {inst}.{var} is {v.type}; only Real connections are supported")
        if c.extrapolation is not None and c.extrapolation not in EXTRAPOLATION_ORDERS:
            problems.append(f"{c}: extrapolation order {c.extrapolation!r}; expected one of "
                            f"{', '.join(map(str, EXTRAPOLATION_ORDERS))}")
        dst = (c.dst_instance, c.dst_variable)
        if dst in fed:
            problems.append(f"{c}: input already fed by {fed[dst]}")
        fed.setdefault(dst, c)
    return problems


def dependency_order(slaves: Mapping, connections: Sequence[Connection]) -> list[str]:
    """Instance names sorted so that every algebraic connection goes forward.

    A connection is algebraic when its input feeds through to some output of
    its destination (per `slave.feedthrough`): the destination's outputs are
    only right once that input is. Ties keep the order of `slaves`. A cycle
    of algebraic connections (an algebraic loop) raises ConfigurationError
    naming them.
    """
    names = list(slaves)
    edges = {n: [] for n in names}
    for c in connections:
        if _feeds(slaves[c.dst_instance], c.dst_variable):
            edges[c.src_instance].append(c)
    indegree = {n: 0 for n in names}
    for c in (c for out in edges.values() for c in out):
        indegree[c.dst_instance] += 1
    order = []
    while len(order) < len(names):
        ready = [n for n in names if indegree[n] == 0 and n not in order]
        if not ready:
            raise ConfigurationError([_describe_loop(slaves, edges, set(names) - set(order))])
        order.append(ready[0])
        for c in edges[ready[0]]:
            indegree[c.dst_instance] -= 1
    return order


def _describe_loop(slaves, edges, remaining: set[str]) -> str:
    # Every instance left over by the topological sort has an algebraic
    # predecessor among the left-over ones, so walking predecessors must
    # come back to an instance already visited: that closes the loop.
    into = {n: [c for out in edges.values() for c in out
                if c.dst_instance == n and c.src_instance in remaining] for n in remaining}
    node = next(n for n in slaves if n in remaining)
    walk, seen = [], {}
    while node not in seen:
        seen[node] = len(walk)
        c = into[node][0]
        walk.append(c)
        node = c.src_instance
    loop = walk[seen[node]:][::-1]
    links = ", ".join(
        f"{c} (feeds {', '.join(_feeds(slaves[c.dst_instance], c.dst_variable))})" for c in loop)
    return f"algebraic loop: {links}; break it or give an explicit order"


class _Inputs:
    """A batch of one slave's connected inputs, where their values come from, and their orders."""

    __slots__ = ("slave", "handle", "sources", "orders", "derivatives", "given", "positions")

    def __init__(self, slave, handle, sources, orders, given=None, positions=()):
        self.slave, self.handle, self.sources, self.orders = slave, handle, sources, orders
        self.derivatives = bool(getattr(slave, "can_interpolate_inputs", False))
        # The destination node's `given` list and where these inputs sit in it.
        self.given, self.positions = given, tuple(positions)


class _Node:
    """One slave in the plan: its connected outputs (cached) and inputs.

    `values` is one list for the whole run, updated in place by every read;
    `time` [s] is when it was read, and `history` keeps the values of the
    previous communication points that extrapolating connections need.
    `early_x` and `late_x` are the subsets of `early` and `late` that
    extrapolate over a step, `early_0` the rest of `early`.
    """

    __slots__ = ("name", "slave", "out_names", "out_handle", "values", "time", "history",
                 "early", "late", "early_x", "late_x", "early_0", "late_feeds_through", "early_x_feeds_through",
                 "early_feeds_through", "incoming", "given", "held")

    def __init__(self, name: str, slave):
        self.name, self.slave = name, slave
        self.out_names: list[str] = []
        self.out_handle = None
        self.values: list[float] = []
        self.time: float | None = None
        self.history: deque | None = None
        self.early: _Inputs | None = None
        self.late: _Inputs | None = None
        self.early_x: _Inputs | None = None
        self.late_x: _Inputs | None = None
        self.early_0: _Inputs | None = None
        self.early_x_feeds_through = self.early_feeds_through = False
        # Only an explicit order can give a node late inputs that reach its outputs.
        self.late_feeds_through = False
        self.incoming: list[Connection] = []
        self.given: list[float] = []  # latest value set on each incoming connection
        self.held: list[float] = []   # what they held during the latest do_step


class CouplingAlgorithm:
    """Base class of coupling algorithms; see the module docstring for the contract."""

    name = "abstract"

    def __init__(self, slaves: Mapping, connections: Iterable[Connection],
                 order: Sequence[str] | None = None, extrapolation: int = 0):
        self.slaves = slaves
        self.connections = list(connections)
        self.extrapolation = extrapolation
        problems = validate_connections(slaves, self.connections)
        if extrapolation not in EXTRAPOLATION_ORDERS:
            problems.append(f"extrapolation order {extrapolation!r}; expected one of "
                            f"{', '.join(map(str, EXTRAPOLATION_ORDERS))}")
        if order is not None and sorted(order) != sorted(slaves):
            problems.append(f"order {list(order)} is not a permutation of {list(slaves)}")
        if problems:
            raise ConfigurationError(problems)
        # An explicit order is trusted as given, which is how a loop that is
        # only declared (e.g. pythonfmu writes no output dependencies, so every
        # output "depends" on every input) can be run.
        self.order = list(order) if order is not None else dependency_order(slaves, self.connections)
        self.nodes = self._plan()
        self.extrapolating = any(n.early_x or n.late_x for n in self.nodes)
        self._now = 0.0  # time [s] the outputs being read belong to
        self.n_steps = self.n_do_step_calls = self.n_get = self.n_set = 0

    def order_of(self, c: Connection) -> int:
        """Extrapolation order of connection `c`: its own, else the global one."""
        return self.extrapolation if c.extrapolation is None else c.extrapolation

    def _plan(self) -> list[_Node]:
        nodes = {n: _Node(n, self.slaves[n]) for n in self.order}
        position = {n: i for i, n in enumerate(self.order)}
        for c in self.connections:
            src = nodes[c.src_instance]
            if c.src_variable not in src.out_names:
                src.out_names.append(c.src_variable)
        for node in nodes.values():
            if node.out_names:
                node.out_handle = node.slave.real_refs(node.out_names)
                node.values = [math.nan] * len(node.out_names)
        for node in nodes.values():
            incoming = [c for c in self.connections if c.dst_instance == node.name]
            node.incoming = incoming
            node.given, node.held = [math.nan] * len(incoming), [math.nan] * len(incoming)
            early = [c for c in incoming if position[c.src_instance] < position[node.name]]
            late = [c for c in incoming if c not in early]
            node.early, node.late = (self._inputs(node, cs, nodes) for cs in (early, late))
            node.early_x, node.late_x = (self._inputs(node, [c for c in cs if self.order_of(c)], nodes)
                                         for cs in (early, late))
            node.early_0 = self._inputs(node, [c for c in early if not self.order_of(c)], nodes)
            node.late_feeds_through = any(_feeds(node.slave, c.dst_variable) for c in late)
            node.early_x_feeds_through = any(_feeds(node.slave, c.dst_variable) for c in early
                                             if self.order_of(c))
            node.early_feeds_through = any(_feeds(node.slave, c.dst_variable) for c in early)
        for c in self.connections:
            src = nodes[c.src_instance]
            keep = max(self.order_of(c), src.history.maxlen if src.history is not None else 0)
            if keep:
                src.history = deque(maxlen=keep)
        return list(nodes.values())

    def _inputs(self, node: _Node, connections: list[Connection], nodes) -> _Inputs | None:
        if not connections:
            return None
        sources = []
        for c in connections:
            src = nodes[c.src_instance]
            sources.append((src, src.out_names.index(c.src_variable)))
        handle = node.slave.real_refs([c.dst_variable for c in connections])
        positions = [[d.dst_variable for d in self.connections if d.dst_instance == node.name]
                     .index(c.dst_variable) for c in connections]
        return _Inputs(node.slave, handle, sources, [self.order_of(c) for c in connections],
                       node.given, positions)

    # -- building blocks ----------------------------------------------------

    def _input_values(self, inputs: _Inputs) -> list[float]:
        return [src.values[i] for src, i in inputs.sources]

    @staticmethod
    def _points(src: _Node, i: int, k: int) -> tuple[list[float], list[float]]:
        """Times [s] and values of output i of src: the latest and up to k before it."""
        past = list(src.history)[-k:] if k else []
        return [t for t, _ in past] + [src.time], [v[i] for _, v in past] + [src.values[i]]

    def _step_values(self, inputs: _Inputs, t: float, h: float) -> list[float]:
        values = []
        for (src, i), k in zip(inputs.sources, inputs.orders):
            past = list(src.history)[-k:] if k else []
            # The weights depend only on where the points lie relative to the step, the same
            # at every step of a uniform grid. Rounding those positions to 1e-12 of the step
            # lets them be reused and moves the polynomial by about 1e-12 h du/dt.
            w = _unit_mean_weights(tuple(round((tp - t) / h, 12) for tp, _ in past)
                                   + (round((src.time - t) / h, 12),))
            values.append(sum(wj * v[i] for wj, (_, v) in zip(w, past)) + w[-1] * src.values[i])
        return values

    @staticmethod
    def _given(inputs: _Inputs, values: Sequence[float]) -> None:
        """Note that `inputs` were set to `values` (see the module docstring, 5)."""
        given = inputs.given
        for p, v in zip(inputs.positions, values):
            given[p] = v

    def _set_inputs(self, inputs: _Inputs | None) -> None:
        if inputs is not None:
            values = self._input_values(inputs)
            inputs.slave.set_reals(inputs.handle, values)
            self._given(inputs, values)
            self.n_set += 1

    def _set_step_inputs(self, inputs: _Inputs | None, t: float, h: float) -> None:
        """Set extrapolating inputs for the step from t over h [s] (see the module docstring, 4)."""
        if inputs is None:
            return
        if not inputs.derivatives:
            values = self._step_values(inputs, t, h)
            inputs.slave.set_reals(inputs.handle, values)
            self._given(inputs, values)
            self.n_set += 1
            return
        weights, means = [], []
        for (src, i), k in zip(inputs.sources, inputs.orders):
            times, u = self._points(src, i, k)
            weights.append([[w * x for w, x in zip(ws, u)] for ws in derivative_weights(times, t)])
            means.append(sum(w * x for w, x in zip(mean_weights(times, t, h), u)))
        self._given(inputs, means)
        inputs.slave.set_reals(inputs.handle, [sum(d[0]) for d in weights])
        for order in range(1, max(inputs.orders) + 1):
            inputs.slave.set_real_input_derivatives(
                inputs.handle, order, [sum(d[order]) if order < len(d) else 0.0 for d in weights])
        self.n_set += 1

    def _read(self, node: _Node) -> None:
        if node.out_handle is not None:
            if node.history is not None and node.time is not None and node.time != self._now:
                node.history.append((node.time, tuple(node.values)))
            node.values[:] = node.slave.get_reals(node.out_handle)
            node.time = self._now
            self.n_get += 1

    def _do_step(self, node: _Node, t: float, h: float) -> None:
        node.held[:] = node.given
        node.slave.do_step(t, h)
        self.n_do_step_calls += 1

    def _set_late_inputs(self) -> None:
        """Set every node's late inputs; re-read the outputs they feed through to.

        With the order from `dependency_order` late inputs reach no output. An
        explicit order may break that; the re-read keeps each slave's recorded
        outputs consistent with its inputs, while slaves earlier in the order
        have already taken the value from before (they lag by one exchange).
        """
        for node in self.nodes:
            self._set_inputs(node.late)
            if node.late_feeds_through:
                self._read(node)

    def _exchange(self) -> None:
        """Make all inputs consistent with outputs, respecting feedthrough.

        In the order, each slave gets its early inputs (from slaves already
        read) before its outputs are read; late inputs are set at the end.
        """
        for node in self.nodes:
            self._set_inputs(node.early)
            self._read(node)
        self._set_late_inputs()

    # -- public -------------------------------------------------------------

    def initialize(self, t: float = 0.0) -> None:
        """Initial exchange at the start time `t` [s], in and after initialization mode."""
        self._now = t
        self._exchange()

    def step(self, t: float, h: float) -> None:
        """Advance every slave from `t` to `t + h` [s] and leave inputs consistent."""
        self._now = t + h
        self._step_impl(t, h)
        self.n_steps += 1

    def _restore_consistency(self) -> None:
        """After a step with extrapolated early inputs: give every early input its source's latest
        value again and re-read the outputs that reach, in order, so that a re-read source's
        new value travels on to the slaves after it."""
        reread = set()
        for node in self.nodes:
            if node.early is not None and any(src.name in reread for src, _ in node.early.sources):
                self._set_inputs(node.early)
                feeds = node.early_feeds_through
            elif node.early_x is not None:
                self._set_inputs(node.early_x)
                feeds = node.early_x_feeds_through
            else:
                continue
            if feeds:
                self._read(node)
                reread.add(node.name)

    def _step_impl(self, t: float, h: float) -> None:
        raise NotImplementedError

    def checkpoint(self) -> tuple:
        """The algorithm's own state at this communication point (outputs read, their history), for `rollback`."""
        return self._now, [(n.values[:], n.time, None if n.history is None else tuple(n.history),
                            n.given[:]) for n in self.nodes]

    def rollback(self, checkpoint: tuple) -> None:
        """Return to a `checkpoint()`; the slaves' own states are restored by master.rollback.Snapshot."""
        self._now, nodes = checkpoint
        for node, (values, time, history, given) in zip(self.nodes, nodes):
            node.values[:] = values
            node.given[:] = given
            node.time = time
            if history is not None:
                node.history.clear()
                node.history.extend(history)

    def connected_outputs(self) -> list[tuple[str, list[str], list[float]]]:
        """(instance, output names, values) for every slave with connected outputs.

        The value lists are live: every exchange updates them in place.
        """
        return [(n.name, n.out_names, n.values) for n in self.nodes if n.out_handle is not None]

    @property
    def counters(self) -> dict[str, int]:
        """Cost so far: steps, do_step calls and batched get/set calls."""
        return {"n_steps": self.n_steps, "n_do_step_calls": self.n_do_step_calls,
                "n_get": self.n_get, "n_set": self.n_set}


class Jacobi(CouplingAlgorithm):
    """All slaves step from t with inputs held at their values at t, then exchange."""

    name = "jacobi"

    def _step_impl(self, t: float, h: float) -> None:
        if self.extrapolating:
            for node in self.nodes:
                self._set_step_inputs(node.early_x, t, h)
                self._set_step_inputs(node.late_x, t, h)
        for node in self.nodes:
            self._do_step(node, t, h)
        self._exchange()


class JacobiLibcosimOrder(Jacobi):
    """Jacobi in libcosim's exchange order, to reproduce libcosim's results; not for use otherwise.

    libcosim's fixed-step algorithm reads each slave's outputs right after its fmi2DoStep and
    only then sets the inputs, so an output with direct feedthrough (Hydraulics' F_n depends
    on psi and psi_dot) reaches the next slave computed from the inputs of the step's start,
    while `Jacobi` sets the inputs first and reads outputs consistent with them. Not in
    ALGORITHMS: it ignores declared dependencies on purpose (docs/interop.md has the figures).
    Input extrapolation is not applied.
    """

    name = "jacobi-libcosim-order"

    def _step_impl(self, t: float, h: float) -> None:
        for node in self.nodes:
            self._do_step(node, t, h)
            self._read(node)
        for node in self.nodes:
            self._set_inputs(node.early)
            self._set_inputs(node.late)


class GaussSeidel(CouplingAlgorithm):
    """Slaves step in order; each first gets the t + h outputs of those already stepped."""

    name = "gauss-seidel"

    def _step_impl(self, t: float, h: float) -> None:
        for node in self.nodes:
            if self.extrapolating:
                # Late sources have not stepped (extrapolate from t), early ones have (interpolate).
                self._set_inputs(node.early_0)
                self._set_step_inputs(node.late_x, t, h)
                self._set_step_inputs(node.early_x, t, h)
            else:
                self._set_inputs(node.early)
            self._do_step(node, t, h)
            self._read(node)
        if self.extrapolating:
            self._restore_consistency()
        self._set_late_inputs()


ALGORITHMS: dict[str, type[CouplingAlgorithm]] = {"jacobi": Jacobi, "gauss-seidel": GaussSeidel}
