"""Algebraic loops between slaves, and the exchange of initialization mode.

A connection is algebraic when its input feeds through, by the slave's declared output
dependencies, to an output of its destination. A loop is a cycle of such connections through
variables: output -> input -(feedthrough)-> output -> ... back to the first output. The loops
are the strongly connected components (Tarjan) of the graph on outputs whose edges are the
connections, each reaching the outputs its input feeds through to; per variable, as the
dependencies are declared.

At a point in time, with the slaves' states fixed, the loop's connections must satisfy
u = y(u): u the values of the loop's inputs, y(u) what their sources return. `Loop.solve`
finds it by Newton's method on r(u) = y(u) - u. The Jacobian dy/du has a block per slave
(an output depends only on its own slave's inputs): fmi2GetDirectionalDerivative where the
slave provides it (`providesDirectionalDerivative`), else forward differences, one input at a
time. The loop has converged when

    max_i |y_i(u) - u_i| / (nominal_i + |u_i|) <= tolerance

(`nominal_i` the source output's declared nominal, 1 when none, and u_i in the scale the first
guess, the sources' latest values): the measure of the
iterative algorithms (master/iterative.py), with the same tolerance setting. A loop that has
not converged after `max_iterations` Newton steps raises `LoopNotConverged`, naming its
connections and the residual.

`initial_exchange` sets every connected input from its source in initialization mode, in
dependency order (the outputs' InitialUnknowns dependencies where declared), and solves the
loops that close there, which may differ from those of the steps.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

from .rollback import CouplingNotConverged
from .slave import ConfigurationError, format_time

ITERATION_TOLERANCE = 1e-8
"""Default tolerance [1] of coupling iterations and loops, relative to nominal + |value|."""
MAX_ITERATIONS = 20
"""Default most iterations (sweeps of a step, or Newton steps of a loop)."""
DIFFERENCE = 1e-7
"""Step of the forward differences, relative to nominal + |value| [1]."""


def nominal(slave, name: str) -> float:
    """The declared nominal value of variable `name` of `slave` (its unit), 1.0 when none."""
    declared = getattr(slave.variable(name), "nominal", None)
    return abs(float(declared)) or 1.0 if declared is not None else 1.0


class LoopNotConverged(CouplingNotConverged):
    """An algebraic loop whose Newton iteration did not converge at `time` [s]."""

    def __init__(self, t: float, connections: Sequence, iterations: int, residual: float, note: str = ""):
        self.time, self.step, self.iterations, self.residual = t, 0.0, iterations, residual
        self.connections = list(connections)
        Exception.__init__(
            self, f"algebraic loop {', '.join(map(str, connections))} did not converge at "
                  f"t={format_time(t)} s: normalized residual {residual:.3g} after {iterations} "
                  f"Newton iterations" + (f"; {note}" if note else ""))


def _feeds(dependencies: Mapping[str, set], input_name: str) -> list[str]:
    return [o for o, deps in dependencies.items() if input_name in deps]


def initial_dependencies(slave) -> dict[str, set[str]]:
    """Output name -> inputs it depends on in initialization mode (ModelStructure/InitialUnknowns).

    An output with initial="exact" is no initial unknown and depends on none; one listed
    without `dependencies`, or an initial unknown the file forgets, on all (as in
    `slave.feedthrough`). A slave without a model description: its `feedthrough`.
    """
    md = getattr(slave, "model_description", None)
    if md is None:
        return dict(slave.feedthrough)
    result = {}
    listed = {u.variable.name: u for u in md.initialUnknowns}
    for name in slave.outputs:
        v = slave.variable(name)
        u = listed.get(name)
        if u is None and v.initial == "exact":
            result[name] = set()
        elif u is not None and u.dependencies is not None:
            result[name] = {d.name for d in u.dependencies if d.causality == "input"}
        else:
            result[name] = set(slave.inputs)
    return result


def undeclared(slave) -> list[str]:
    """Outputs of `slave` whose model description declares no dependencies (so they depend on all inputs)."""
    md = getattr(slave, "model_description", None)
    if md is None:
        return []
    declared = {u.variable.name for u in md.outputs if u.dependencies is not None}
    return [o for o in slave.outputs if o not in declared]


def components(connections: Sequence, dependencies: Mapping[str, Mapping[str, set]]):
    """The strongly connected components of the graph on outputs (module docstring), sources first.

    Each is a list of (instance, output); `dependencies` maps each instance to its output ->
    inputs. Only the sources of `connections` and the outputs they reach are nodes.
    """
    out_of: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for c in connections:
        src = (c.src_instance, c.src_variable)
        out_of.setdefault(src, [])
        for o in _feeds(dependencies[c.dst_instance], c.dst_variable):
            out_of[src].append((c.dst_instance, o))
            out_of.setdefault((c.dst_instance, o), [])
    index: dict = {}
    low: dict = {}
    stack: list = []
    on_stack: set = set()
    found: list[list[tuple[str, str]]] = []

    # Tarjan's algorithm, for the components in dependency order (scipy's connected_components
    # labels them, unordered); the graphs are small, so recursion is fine.
    def visit(v) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in out_of[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            found.append(component)

    for v in out_of:
        if v not in index:
            visit(v)
    return found[::-1]  # Tarjan finds them sinks first


def loop_connections(component, connections: Sequence, dependencies) -> list:
    """The connections inside one component: empty unless it is a loop."""
    nodes = set(component)
    return [c for c in connections if (c.src_instance, c.src_variable) in nodes
            and any((c.dst_instance, o) in nodes for o in _feeds(dependencies[c.dst_instance], c.dst_variable))]


def find_loops(slaves: Mapping, connections: Sequence) -> list[list]:
    """The algebraic loops among `connections` by the slaves' `feedthrough`: per loop its
    connections (in the order of `connections`), the loops in dependency order."""
    dependencies = {n: s.feedthrough for n, s in slaves.items()}
    loops = []
    for component in components(connections, dependencies):
        inside = loop_connections(component, connections, dependencies)
        if inside:
            loops.append(inside)
    return loops


def describe(slaves: Mapping, connections: Sequence) -> str:
    """Where dependencies are only assumed, why the loop of `connections` may not be real ('' if not)."""
    who = sorted({c.src_instance for c in connections if c.src_variable in undeclared(slaves[c.src_instance])})
    if not who:
        return ""
    return (f"{', '.join(who)} declare{'s' if len(who) == 1 else ''} no output dependencies "
            f"(PythonFMU 0.7 writes none), so by FMI every output depends on every input and the "
            f"loop may come only from the missing declarations: declare them in modelDescription.xml, "
            f"<ModelStructure><Outputs><Unknown index=\"...\" dependencies=\"...\"/> (dependencies=\"\" "
            f"for an output that depends on no input)")


class Loop:
    """One algebraic loop: its Real `connections`, solved by `solve(t, u)` (module docstring).

    `tolerance` [1] and `max_iterations` as in the module docstring. `iterations_total` and
    `iterations_max` (Newton steps, a failed solve's too), `solves` (those that converged) and
    `residual_max` (the largest residual accepted) count its work.
    """

    def __init__(self, slaves: Mapping, connections: Sequence, tolerance: float = ITERATION_TOLERANCE,
                 max_iterations: int = MAX_ITERATIONS):
        discrete = [c for c in connections if slaves[c.dst_instance].variable(c.dst_variable).type != "Real"]
        if discrete:
            raise ConfigurationError([f"algebraic loop {', '.join(map(str, connections))}: "
                                      f"{', '.join(map(str, discrete))} not Real, so the loop cannot be "
                                      f"solved; break it or give an explicit order"])
        self.slaves, self.connections = slaves, list(connections)
        self.tolerance, self.max_iterations = tolerance, max_iterations
        self.instances = list(dict.fromkeys(c.dst_instance for c in self.connections))
        self.note = describe(slaves, self.connections)
        """Why the loop may come only from missing declarations ('' when they are all declared)."""
        # Per member slave: its loop inputs (positions in u) and the loop outputs it is the source of.
        self.members = []
        for name in self.instances:
            slave = slaves[name]
            ins = [k for k, c in enumerate(self.connections) if c.dst_instance == name]
            outs = [k for k, c in enumerate(self.connections) if c.src_instance == name]
            in_names = [self.connections[k].dst_variable for k in ins]
            out_names = list(dict.fromkeys(self.connections[k].src_variable for k in outs))
            where = [out_names.index(self.connections[k].src_variable) for k in outs]
            directional = getattr(slave, "provides_directional_derivative", False)
            self.members.append((slave, ins, slave.real_refs(in_names), outs, slave.real_refs(out_names),
                                 where, in_names, out_names, directional))
        self.nominal = np.array([nominal(slaves[c.src_instance], c.src_variable) for c in self.connections])
        self.iterations_total = self.iterations_max = self.solves = 0
        self.residual_max = 0.0
        self.n_get = self.n_set = 0  # batched FMI calls, as the algorithms count theirs
        self.n_directional = 0  # fmi2GetDirectionalDerivative calls

    def _evaluate(self, u: np.ndarray) -> np.ndarray:
        """y(u): every loop input set to u, every loop output read."""
        y = np.empty(len(u))
        for slave, ins, in_handle, _, _, _, _, _, _ in self.members:
            slave.set_reals(in_handle, u[ins].tolist())
        for slave, _, _, outs, out_handle, where, _, _, _ in self.members:
            values = slave.get_reals(out_handle)
            y[outs] = [values[i] for i in where]
        self.n_set += len(self.members)
        self.n_get += len(self.members)
        return y

    def _jacobian(self, u: np.ndarray, y: np.ndarray, scale: np.ndarray) -> np.ndarray:
        """dy/du at u (every input set to u, outputs y), block by block; inputs left at u."""
        D = np.zeros((len(u), len(u)))
        for slave, ins, in_handle, outs, out_handle, where, in_names, out_names, directional in self.members:
            for j, k in enumerate(ins):
                if directional:
                    column = slave.directional_derivative(out_names, [in_names[j]], [1.0])
                    D[outs, k] = [column[i] for i in where]
                    self.n_directional += 1
                    continue
                delta = DIFFERENCE * scale[k]
                shifted = u[ins].tolist()
                shifted[j] += delta
                slave.set_reals(in_handle, shifted)
                values = slave.get_reals(out_handle)
                self.n_set += 1
                self.n_get += 1
                D[outs, k] = [(values[i] - y[m]) / delta for i, m in zip(where, outs)]
            if not directional:
                slave.set_reals(in_handle, u[ins].tolist())
                self.n_set += 1
        return D

    def solve(self, t: float, u: Sequence[float]) -> tuple[np.ndarray, int, float]:
        """Solve the loop at time `t` [s] from the first guess `u` (one value per connection).

        Returns the solution, the Newton iterations it took and its residual; every loop
        input is left at the solution and its sources read there. LoopNotConverged if not.
        """
        u = np.array(u, dtype=float)
        scale = self.nominal + np.abs(u)
        y = self._evaluate(u)
        r = (y - u) / scale
        residual = float(np.max(np.abs(r)))
        n = 0
        while not residual <= self.tolerance:  # NaN too
            if n == self.max_iterations or not math.isfinite(residual):
                self.iterations_total += n  # the work counts, the residual is not accepted
                self.iterations_max = max(self.iterations_max, n)
                raise LoopNotConverged(t, self.connections, n, residual, self.note)
            n += 1
            J = self._jacobian(u, y, scale) - np.eye(len(u))
            step = np.linalg.lstsq(J, u - y, rcond=None)[0]
            # Backtracking: halve the Newton step, a few times at most, until the residual falls.
            for _ in range(4):
                trial = u + step
                y_trial = self._evaluate(trial)
                r_trial = float(np.max(np.abs((y_trial - trial) / scale)))
                if r_trial < residual:
                    break
                step = step / 2
            u, y, residual = trial, y_trial, r_trial
        self.solves += 1
        self.iterations_total += n
        self.iterations_max = max(self.iterations_max, n)
        self.residual_max = max(self.residual_max, residual)
        return u, n, residual


def loop_counters(loops: Sequence[Loop]) -> dict:
    """The loops' work for summary.json's counters: Newton iterations, solves, largest residual."""
    if not loops:
        return {}
    solves = sum(lp.solves for lp in loops)
    total = sum(lp.iterations_total for lp in loops)
    return {"loops": len(loops), "loop_solves": solves, "loop_iterations_total": total,
            "loop_iterations_max": max(lp.iterations_max for lp in loops),
            "loop_iterations_mean": total / max(solves, 1),
            "loop_residual_max": max(lp.residual_max for lp in loops)}


def initial_exchange(slaves: Mapping, connections: Sequence, t: float, tolerance: float = ITERATION_TOLERANCE,
                     max_iterations: int = MAX_ITERATIONS) -> dict:
    """Set every connected input from its source, in initialization mode at `t` [s] (module docstring).

    Outputs are read in dependency order (InitialUnknowns), each after the inputs it depends
    on are set; a loop among them is solved as `Loop.solve` does (one through a non-Real
    connection is passed once, in order, and not solved). Returns what summary.json records:
    `inputs` (every connected input -> the value it was given) and, per loop solved, its
    connections, Newton iterations and residual.
    """
    dependencies = {n: initial_dependencies(s) for n, s in slaves.items()}
    values: dict[tuple[str, str], object] = {}
    solved = []
    given: dict = {}  # connection -> the value its input was given last
    looped: set = set()  # connections of the loops solved: their inputs keep the solution

    def real(inst: str, name: str) -> bool:
        return slaves[inst].variable(name).type == "Real"

    def give(c) -> None:
        value, slave = values[(c.src_instance, c.src_variable)], slaves[c.dst_instance]
        if c not in given or given[c] != value:
            if real(c.dst_instance, c.dst_variable):
                slave.set_reals(slave.real_refs([c.dst_variable]), [value])
            else:
                slave.set(c.dst_variable, value)
            given[c] = value

    def read(inst: str, name: str) -> None:
        slave = slaves[inst]
        values[(inst, name)] = slave.get_reals(slave.real_refs([name]))[0] if real(inst, name) else slave.get(name)

    for component in components(connections, dependencies):
        inside = loop_connections(component, connections, dependencies)
        members = {inst for inst, _ in component}
        # The inputs from outside the component that its outputs depend on: their sources are read.
        for c in connections:
            if c.dst_instance in members and c not in inside and (c.src_instance, c.src_variable) in values \
                    and any((c.dst_instance, o) in component for o in _feeds(dependencies[c.dst_instance],
                                                                             c.dst_variable)):
                give(c)
        for c in inside:
            if (c.src_instance, c.src_variable) not in values:
                read(c.src_instance, c.src_variable)
        if inside and all(real(c.dst_instance, c.dst_variable) for c in inside):
            loop = Loop(slaves, inside, tolerance, max_iterations)
            u, n, residual = loop.solve(t, [values[(c.src_instance, c.src_variable)] for c in inside])
            given.update(zip(inside, u.tolist()))
            looped.update(inside)
            solved.append({"connections": [str(c) for c in inside], "iterations": n, "residual": residual})
        else:
            for c in inside:
                give(c)
        for inst, name in component:
            read(inst, name)
    for c in connections:
        if (c.src_instance, c.src_variable) not in values:
            read(c.src_instance, c.src_variable)
        if c not in looped:
            give(c)
    return {"inputs": {f"{c.dst_instance}.{c.dst_variable}": given[c] for c in connections}, "loops": solved}
