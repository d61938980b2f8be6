"""Coupling algorithms: in which order slaves step and how values cross connections.

A coupling algorithm is a strategy object. The contract, for a subclass of
`CouplingAlgorithm`:

1. The constructor takes `slaves` (instance name -> slave), `connections` and
   an optional explicit `order`. The base class validates the connections,
   finds the algebraic loops (master/loops.py; none with an explicit order),
   fixes the order (see `dependency_order`) and builds the exchange plan: per
   slave one batched get of its connected outputs and at most two batched sets
   of its connected inputs, "early" ones (whose source comes before it in the
   order) and "late" ones (source after it, or itself; a loop's connections fed
   backwards are not among them: they hold the loop's solution).
2. A subclass implements `_step_impl(t, h)`: call `self._do_step(node, t, h)`
   for every node of `self.nodes` and, when it returns, every connected input
   must hold a value consistent with the outputs at t + h. The building blocks
   are `_set_inputs(node.early | node.late)`, `_read(node)` and `_exchange()`;
   after `_read(node)` of a node whose `closes` is not empty, `_close_loops(node)`
   solves the loops it closes (`_exchange` does).
3. The public `initialize()` (initial exchange) and `step(t, h)` own the
   bookkeeping: `n_steps`, `n_do_step_calls`, `n_get`, `n_set` (batched FMI
   get/set calls, the loops' and the exchange after initialization mode included;
   the one in it is loops.initial_exchange's) and the loops' `loop_*` counters.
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

5. Connections of the other FMI types (Integer, Enumeration, Boolean, String)
   ride along in the same batches' `discrete` part (`FmuSlave.value_refs`):
   exchanged at communication points in the same early/late order, never
   extrapolated (`order_of` is 0), outside the Real hot path.
6. What each connected Real input held during its slave's latest `_do_step` is kept
   in `node.held` (one value per incoming Real connection, in `node.incoming` order;
   for a destination that follows the polynomial, its mean over the step; with
   sub-steps, the mean over them). Inputs set through `_set_inputs` and
   `_set_step_inputs` are tracked; a subclass that sets inputs another way calls
   `_given(inputs, values)` as well. The error indicators (master/indicators.py)
   compare it with the sources' outputs. A subclass whose global order in the step
   is not what its extrapolation says (1 with zero-order hold, else 2) sets the class
   attribute `coupling_order`; step doubling uses it.

List a subclass in master/registry.py's `ALGORITHMS` to make it selectable by name.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from functools import lru_cache
from math import factorial
from operator import itemgetter
from typing import Iterable, Mapping, Sequence

from .loops import ITERATION_TOLERANCE, MAX_ITERATIONS, Loop, find_loops, loop_counters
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
    # Up to three points (extrapolation 2) unrolled with mean_weights' own operations, in its
    # order (bit-identical): variable steps miss the cache at every step, and the general
    # loop took about 30 us a call, a third of an error-controlled run's time on the lift.
    n = len(positions)
    if n == 3:
        a, b, c = positions
        return [_mean3(a, b, c), _mean3(b, a, c), _mean3(c, a, b)]
    if n == 2:
        a, b = positions
        return [(0.0 - b * 1.0) / (1.0 * (a - b)) + (1.0 / (1.0 * (a - b))) / 2,
                (0.0 - a * 1.0) / (1.0 * (b - a)) + (1.0 / (1.0 * (b - a))) / 2]
    return mean_weights(positions, 0.0, 1.0)


def _mean3(sj: float, s1: float, s2: float) -> float:
    # The mean over [0, 1] of the Lagrange basis polynomial of sj through (sj, s1, s2).
    d = 1.0 * (sj - s1) * (sj - s2)
    return (0.0 - s2 * (0.0 - s1 * 1.0)) / d + (((0.0 - s1 * 1.0) - s2 * 1.0) / d) / 2 + ((1.0 - s2 * 0.0) / d) / 3


def derivative_weights(times: Sequence[float], t: float) -> list[list[float]]:
    """Per order d = 0 .. len(times)-1, weights giving the d-th derivative at t [s] of that polynomial."""
    basis = _lagrange_basis(times, t)
    return [[c[d] * factorial(d) for c in basis] for d in range(len(times))]


def _feeds(slave, input_name: str) -> list[str]:
    """Outputs of `slave` that depend directly on its input `input_name`."""
    return [o for o, deps in slave.feedthrough.items() if input_name in deps]


def _is_real(slaves: Mapping, c: Connection) -> bool:
    return slaves[c.dst_instance].variable(c.dst_variable).type == "Real"


def validate_connections(slaves: Mapping, connections: Iterable[Connection]) -> list[str]:
    """All problems with `connections` (unknown names, wrong causality or type, an input fed twice)."""
    problems, fed = [], {}
    for c in connections:
        types = []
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
            types.append(v.type)
        if len(types) == 2 and types[0] != types[1]:
            problems.append(f"{c}: {c.src_instance}.{c.src_variable} is {types[0]} but "
                            f"{c.dst_instance}.{c.dst_variable} is {types[1]}")
        elif types and types[-1] != "Real" and c.extrapolation:
            problems.append(f"{c}: a {types[-1]} connection is exchanged at communication points "
                            f"only; extrapolation order {c.extrapolation!r} needs Real")
        if c.extrapolation is not None and c.extrapolation not in EXTRAPOLATION_ORDERS:
            problems.append(f"{c}: extrapolation order {c.extrapolation!r}; expected one of "
                            f"{', '.join(map(str, EXTRAPOLATION_ORDERS))}")
        dst = (c.dst_instance, c.dst_variable)
        if dst in fed:
            problems.append(f"{c}: input already fed by {fed[dst]}")
        fed.setdefault(dst, c)
    return problems


def substep_problems(slaves: Mapping, substeps: Mapping) -> list[str]:
    """All problems with `substeps` (instance name -> number of sub-steps per communication step)."""
    problems = []
    for name, k in substeps.items():
        if name not in slaves:
            problems.append(f"substeps: unknown instance {name!r}; instances: {', '.join(slaves)}")
        elif isinstance(k, bool) or not isinstance(k, int) or k < 1:
            problems.append(f"substeps of {name}: expected a whole number of sub-steps >= 1, got {k!r}")
    return problems


def dependency_order(slaves: Mapping, connections: Sequence[Connection],
                     loops: Sequence[Sequence[Connection]] | None = None) -> list[str]:
    """Instance names sorted so that every algebraic connection outside a loop goes forward.

    A connection is algebraic when its input feeds through to some output of
    its destination (per `slave.feedthrough`): the destination's outputs are
    only right once that input is. The instances of an algebraic loop (`loops`,
    by default `loops.find_loops`; an output that depends, through connections
    and direct feedthrough, on itself) stay together, so that the loop is solved
    once all of them are read, before anyone after them reads their outputs.
    Ties keep the order of `slaves`. When no order fits them all, the
    connections whose input reaches only outputs that feed nothing further
    (their values are re-read for recording, see `_set_late_inputs`) are left
    out; when still none fits, ConfigurationError.
    """
    names = list(slaves)
    loops = find_loops(slaves, connections) if loops is None else loops
    in_loop = {c for loop in loops for c in loop}
    group = {n: n for n in names}  # instance -> its group's first instance in `names`

    def root(n: str) -> str:
        while group[n] != n:
            n = group[n]
        return n

    for loop in loops:
        first, *rest = sorted({root(i) for c in loop for i in (c.src_instance, c.dst_instance)}, key=names.index)
        for r in rest:
            group[r] = first
    members = {r: [n for n in names if root(n) == r] for r in names if root(r) == r}
    algebraic = [c for c in connections if c not in in_loop and _feeds(slaves[c.dst_instance], c.dst_variable)]
    connected = {(c.src_instance, c.src_variable) for c in connections}
    reaching = [c for c in algebraic if any(
        (c.dst_instance, o) in connected for o in _feeds(slaves[c.dst_instance], c.dst_variable))]
    for edges in (algebraic, reaching):
        across = [(root(c.src_instance), root(c.dst_instance)) for c in edges
                  if root(c.src_instance) != root(c.dst_instance)]
        groups = _topological(list(members), across)
        if groups is not None:
            order = []
            for r in groups:
                inside = [(c.src_instance, c.dst_instance) for c in edges
                          if root(c.src_instance) == root(c.dst_instance) == r]
                order += _topological(members[r], inside) or members[r]
            return order
    where = "outside the algebraic loops, which are solved, " if loops else ""
    raise ConfigurationError([
        f"no stepping order of the instances lets every algebraic connection {where}go forward, "
        f"although no variable {'outside them ' if loops else ''}depends on itself "
        f"({', '.join(map(str, algebraic))}); give an explicit order"])


def iteration_problems(iteration_tolerance, max_iterations) -> list[str]:
    """What is wrong with the tolerance [1] and the most iterations of coupling iterations and loops."""
    problems = []
    if isinstance(iteration_tolerance, bool) or not isinstance(iteration_tolerance, (int, float)) \
            or not 0 < iteration_tolerance < 1:
        problems.append(f"iteration tolerance: expected a number between 0 and 1, got {iteration_tolerance!r}")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) or max_iterations < 1:
        problems.append(f"max iterations: expected a whole number >= 1, got {max_iterations!r}")
    return problems


def _topological(names: list[str], edges: list[tuple[str, str]]) -> list[str] | None:
    """`names` with every edge (source, destination) going forward, ties in the order of `names`; None if cyclic."""
    indegree = {n: 0 for n in names}
    for _, dst in edges:
        indegree[dst] += 1
    order = []
    while len(order) < len(names):
        ready = [n for n in names if indegree[n] == 0 and n not in order]
        if not ready:
            return None
        order.append(ready[0])
        for src, dst in edges:
            if src == ready[0]:
                indegree[dst] -= 1
    return order


class _Inputs:
    """A batch of one slave's connected inputs, where their values come from, and their orders."""

    __slots__ = ("slave", "handle", "sources", "orders", "derivatives", "discrete", "given", "positions",
                 "current", "span")

    def __init__(self, slave, handle, sources, orders, discrete=None, given=None, positions=()):
        self.slave, self.handle, self.sources, self.orders = slave, handle, sources, orders
        self.derivatives = bool(getattr(slave, "can_interpolate_inputs", False))
        self.discrete = discrete
        """(ValueRefs, sources) of the non-Real inputs, set at communication points only; or None."""
        # The destination node's `given` list and where these (Real) inputs sit in it.
        self.given, self.positions = given, tuple(positions)
        self.current = _current(sources)
        """A function giving the sources' latest values, in order (the exchange's hot path)."""
        first = self.positions[0] if self.positions else 0
        contiguous = self.positions == tuple(range(first, first + len(self.positions)))
        self.span = slice(first, first + len(self.positions)) if contiguous else None
        """Where these inputs sit in `given` when that is one slice (else None)."""


def _current(sources):
    """A function returning the latest values of `sources` ((node, output index) pairs) in order.

    Each node's `values` is one list for the whole run, updated in place, so it is bound here.
    """
    lists = {id(src.values) for src, _ in sources}
    if len(lists) != 1:
        return lambda: [src.values[i] for src, i in sources]
    values = sources[0][0].values
    if len(sources) == 1:
        i = sources[0][1]
        return lambda: (values[i],)
    pick = itemgetter(*[i for _, i in sources])
    return lambda: pick(values)


class _Node:
    """One slave in the plan: its connected outputs (cached) and inputs.

    `values` is one list for the whole run, updated in place by every read;
    `time` [s] is when it was read, and `history` keeps the values of the
    previous communication points that extrapolating connections need.
    `early_x` and `late_x` are the subsets of `early` and `late` that
    extrapolate over a step, `early_0` the rest of `early`. `closes` lists the
    algebraic loops solved once this node, their last member, is read: (loop,
    member nodes in order, the source (node, output index) of each connection).
    """

    __slots__ = ("name", "slave", "out_names", "read_names", "out_handle", "values", "time", "history",
                 "early", "late", "early_x", "late_x", "early_0", "late_feeds_through", "early_x_feeds_through",
                 "early_feeds_through", "substeps", "d_out_names", "d_handle", "d_values",
                 "incoming", "given", "held", "closes", "refresh")

    def __init__(self, name: str, slave):
        self.name, self.slave = name, slave
        self.out_names: list[str] = []
        self.read_names: list[str] | None = None  # out_names and what is read along (read_along)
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
        self.substeps = 1
        # Connected non-Real outputs (Integer, Enumeration, Boolean, String): one typed batch.
        self.d_out_names: list[str] = []
        self.d_handle = None
        self.d_values: list = []
        self.incoming: list[Connection] = []  # the Real connections into this node
        self.given: list[float] = []  # latest value set on each of them
        self.held: list[float] = []   # what they held during the latest do_step
        self.closes: list = []
        self.refresh: _Inputs | None = None  # non-loop inputs from the members of its loops


class CouplingAlgorithm:
    """Base class of coupling algorithms; see the module docstring for the contract."""

    name = "abstract"

    def __init__(self, slaves: Mapping, connections: Iterable[Connection],
                 order: Sequence[str] | None = None, extrapolation: int = 0, *,
                 substeps: Mapping[str, int] | None = None,
                 iteration_tolerance: float = ITERATION_TOLERANCE, max_iterations: int = MAX_ITERATIONS):
        self.slaves = slaves
        self.connections = list(connections)
        self.extrapolation = extrapolation
        problems = validate_connections(slaves, self.connections)
        self.discrete = set() if problems else {c for c in self.connections if not _is_real(slaves, c)}
        """The non-Real connections: values exchanged at communication points, never extrapolated."""
        if extrapolation not in EXTRAPOLATION_ORDERS:
            problems.append(f"extrapolation order {extrapolation!r}; expected one of "
                            f"{', '.join(map(str, EXTRAPOLATION_ORDERS))}")
        if order is not None and sorted(order) != sorted(slaves):
            problems.append(f"order {list(order)} is not a permutation of {list(slaves)}")
        problems += substep_problems(slaves, substeps or {})
        problems += iteration_problems(iteration_tolerance, max_iterations)
        if problems:
            raise ConfigurationError(problems)
        self.iteration_tolerance, self.max_iterations = float(iteration_tolerance), max_iterations
        # An explicit order is trusted as given: it breaks the loops explicitly (the
        # values fed backwards lag by one exchange), and none is solved.
        self.explicit_order = order is not None
        loops = find_loops(slaves, self.connections) if order is None else []
        self.loops = [Loop(slaves, cs, self.iteration_tolerance, max_iterations) for cs in loops]
        """The algebraic loops, solved at every exchange (master/loops.py)."""
        self.order = list(order) if order is not None else dependency_order(slaves, self.connections, loops)
        self.nodes = self._plan()
        by_name = {node.name: node for node in self.nodes}
        for node in self.nodes:
            node.substeps = (substeps or {}).get(node.name, 1)
        for loop in self.loops:
            members = [by_name[n] for n in self.order if n in loop.instances]
            sources = [(by_name[c.src_instance], by_name[c.src_instance].out_names.index(c.src_variable))
                       for c in loop.connections]
            targets = [(by_name[c.dst_instance], by_name[c.dst_instance].incoming.index(c))
                       for c in loop.connections]
            members[-1].closes.append((loop, members, sources, targets))
        self.extrapolating = any(n.early_x or n.late_x for n in self.nodes)
        self._now = 0.0  # time [s] the outputs being read belong to
        self.n_steps = self.n_do_step_calls = self.n_get = self.n_set = 0

    def order_of(self, c: Connection) -> int:
        """Extrapolation order of connection `c`: its own, else the global one (0 for non-Real)."""
        if c in self.discrete:
            return 0
        return self.extrapolation if c.extrapolation is None else c.extrapolation

    def _plan(self) -> list[_Node]:
        nodes = {n: _Node(n, self.slaves[n]) for n in self.order}
        looped = {c for loop in self.loops for c in loop.connections}
        grouped: dict[str, set] = {}  # instance -> the members of every loop it is in
        for loop in self.loops:
            for n in loop.instances:
                grouped.setdefault(n, set()).update(loop.instances)
        position = {n: i for i, n in enumerate(self.order)}
        for c in self.connections:
            src = nodes[c.src_instance]
            names = src.d_out_names if c in self.discrete else src.out_names
            if c.src_variable not in names:
                names.append(c.src_variable)
        for node in nodes.values():
            if node.out_names:
                node.out_handle = node.slave.real_refs(node.out_names)
                node.values = [math.nan] * len(node.out_names)
            if node.d_out_names:
                node.d_handle = node.slave.value_refs(node.d_out_names)
                node.d_values = [None] * len(node.d_out_names)
        for node in nodes.values():
            incoming = [c for c in self.connections if c.dst_instance == node.name]
            node.incoming = [c for c in incoming if c not in self.discrete]
            node.given, node.held = [math.nan] * len(node.incoming), [math.nan] * len(node.incoming)
            early = [c for c in incoming if position[c.src_instance] < position[node.name]]
            late_all = [c for c in incoming if c not in early]
            # A loop's connections fed backwards hold its solution (set by _close_loops), not a
            # source's latest value: re-set, they would take one more fixed-point pass.
            late = [c for c in late_all if c not in looped]
            node.early, node.late = (self._inputs(node, cs, nodes) for cs in (early, late))
            node.early_x, node.late_x = (self._inputs(node, [c for c in cs if self.order_of(c)], nodes)
                                         for cs in (early, late_all))
            node.early_0 = self._inputs(node, [c for c in early if not self.order_of(c)], nodes)
            node.refresh = self._inputs(node, [c for c in incoming if c not in looped
                                               and c.src_instance in grouped.get(node.name, ())], nodes)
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
        discrete = [c for c in connections if c in self.discrete]
        connections = [c for c in connections if c not in self.discrete]
        sources = []
        for c in connections:
            src = nodes[c.src_instance]
            sources.append((src, src.out_names.index(c.src_variable)))
        handle = node.slave.real_refs([c.dst_variable for c in connections]) if connections else None
        if discrete:
            discrete = (node.slave.value_refs([c.dst_variable for c in discrete]),
                        [(nodes[c.src_instance], nodes[c.src_instance].d_out_names.index(c.src_variable))
                         for c in discrete])
        real_in = [d.dst_variable for d in node.incoming]
        return _Inputs(node.slave, handle, sources, [self.order_of(c) for c in connections],
                       discrete or None, node.given, [real_in.index(c.dst_variable) for c in connections])

    # -- building blocks ----------------------------------------------------

    @staticmethod
    def _input_values(inputs: _Inputs) -> Sequence[float]:
        return inputs.current()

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
    def _given(inputs: _Inputs, values) -> None:
        """Note that the Real `inputs` were set to `values` (see the module docstring, 6)."""
        given = inputs.given
        if inputs.span is not None:
            given[inputs.span] = values
            return
        for p, v in zip(inputs.positions, values):
            given[p] = v

    def _set_inputs(self, inputs: _Inputs | None) -> None:
        if inputs is not None:
            if inputs.handle is not None:
                values = inputs.current()
                inputs.slave.set_reals(inputs.handle, values)
                if inputs.span is not None:  # _given's common case, inline: the hot path
                    inputs.given[inputs.span] = values
                else:
                    self._given(inputs, values)
            if inputs.discrete is not None:
                handle, sources = inputs.discrete
                inputs.slave.set_values(handle, [src.d_values[i] for src, i in sources])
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
        if node.d_handle is not None:
            node.d_values[:] = node.slave.get_values(node.d_handle)
            self.n_get += 1

    def _do_step(self, node: _Node, t: float, h: float) -> None:
        k = node.substeps
        if k == 1:
            node.held[:] = node.given
            node.slave.do_step(t, h)
            self.n_do_step_calls += 1
            return
        # Sub-step ends computed from the communication step's own ends, so that
        # the last one lands on t + h exactly.
        held = node.held
        held[:] = [0.0] * len(held)
        for j in range(k):
            a, b = j / k, (j + 1) / k
            self._set_substep_inputs(node, t, h, a, b)
            for p, v in enumerate(node.given):  # equal sub-steps: the mean is the average
                held[p] += v / k
            tj = t + a * h
            node.slave.do_step(tj, (t + h if j == k - 1 else t + b * h) - tj)
            self.n_do_step_calls += 1

    def _set_substep_inputs(self, node: _Node, t: float, h: float, a: float, b: float) -> None:
        """Set node's inputs for the sub-step [t + a h, t + b h] of the step from t over h [s]."""
        self._set_step_inputs(node.early_x, t + a * h, (b - a) * h)
        self._set_step_inputs(node.late_x, t + a * h, (b - a) * h)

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
        read) before its outputs are read, and a loop is solved once its last
        member is read; late inputs are set at the end.
        """
        for node in self.nodes:
            self._set_inputs(node.early)
            self._read(node)
            if node.closes:
                self._close_loops(node)
        self._set_late_inputs()

    def _close_loops(self, node: _Node) -> None:
        """Solve the loops `node` closes at the current time (master/loops.py), from the sources'
        latest values; then give the members, in order, their other inputs from each other
        again and re-read them, so that their other outputs are consistent with the solution too."""
        for loop, members, sources, targets in node.closes:
            u, _, _ = loop.solve(self._now, [src.values[i] for src, i in sources])
            for (dst, position), value in zip(targets, u.tolist()):
                dst.given[position] = value  # as _given does (module docstring, 6)
            for member in members:
                self._set_inputs(member.refresh)
                self._read(member)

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
                            n.d_values[:], n.given[:]) for n in self.nodes]

    def rollback(self, checkpoint: tuple) -> None:
        """Return to a `checkpoint()`; the slaves' own states are restored by master.rollback.Snapshot."""
        self._now, nodes = checkpoint
        for node, (values, time, history, d_values, given) in zip(self.nodes, nodes):
            node.values[:] = values
            node.d_values[:] = d_values
            node.given[:] = given
            node.time = time
            if history is not None:
                node.history.clear()
                node.history.extend(history)

    def restart_extrapolation(self) -> None:
        """Forget the outputs' earlier points: the extrapolations start again from the current one,
        as at the start of a run (after a discontinuity, which a polynomial through it would carry on)."""
        for node in self.nodes:
            if node.history is not None:
                node.history.clear()

    def read_along(self, columns: Iterable[tuple[str, str]]) -> None:
        """Read the Real variables `columns` ((instance, name)) of every slave that has connected
        outputs together with those, in the same batched get, from now on.

        For recording: one fmi2GetReal per slave and step instead of two. The values read
        along are appended to the node's values (`connected_outputs`), so the positions of
        the connected ones do not move. Call before `initialize`.
        """
        for node in self.nodes:
            if node.out_handle is None:
                continue
            extra = [name for inst, name in columns if inst == node.name
                     and name not in node.out_names and node.slave.variable(name).type == "Real"]
            if extra:
                node.read_names = node.out_names + extra
                node.values.extend([math.nan] * len(extra))
                node.out_handle = node.slave.real_refs(node.read_names)

    def read_outputs(self) -> list[tuple[str, list[str], list[float]]]:
        """As `connected_outputs`, with the variables `read_along` them: (instance, names, values)."""
        return [(n.name, n.read_names or n.out_names, n.values) for n in self.nodes
                if n.out_handle is not None]

    def connected_outputs(self) -> list[tuple[str, list[str], list[float]]]:
        """(instance, output names, values) for every slave with connected outputs.

        The value lists are live: every exchange updates them in place. They may be longer
        than the names: values `read_along` follow the connected ones.
        """
        return [(n.name, n.out_names, n.values) for n in self.nodes if n.out_handle is not None]

    @property
    def counters(self) -> dict[str, int]:
        """Cost so far: steps, do_step calls and batched get/set calls."""
        return {"n_steps": self.n_steps, "n_do_step_calls": self.n_do_step_calls,
                "n_get": self.n_get + sum(lp.n_get for lp in self.loops),
                "n_set": self.n_set + sum(lp.n_set for lp in self.loops), **loop_counters(self.loops)}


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
    registry.ALGORITHMS: it ignores declared dependencies on purpose (docs/interop.md has the figures).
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
            if node.closes and not self.extrapolating:
                self._close_loops(node)
        if self.extrapolating and self.loops:
            # The members were read with step means as inputs: the loops are solved in a
            # whole exchange at t + h, from every source's own value.
            self._exchange()
            return
        if self.extrapolating:
            self._restore_consistency()
        self._set_late_inputs()

