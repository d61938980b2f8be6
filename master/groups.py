"""Model Exchange instances as slaves: `Group`, one ODE of one or more ME FMUs, and its member views.

A `Group` integrates its members (me.Me2Model / me.Me3Model) between communication points as
one ODE: their continuous states side by side, the connections between members resolved at
every right-hand-side evaluation, one solver (integrators.py), their events handled together,
following FMPy's ME loop (fmpy.simulation.simulateME): time events (nextEventTime), state
events (roots of the event indicators), step events (completedIntegratorStep), event
iteration (newDiscreteStates / updateDiscreteStates until no member needs more), terminate
requests. To the master it is one slave: inputs are the members' inputs no member drives,
outputs all members' outputs, named `<instance>.<variable>`; a lone ME instance is a group of
one named as the instance, with its variables' own names. Its inputs follow the master's
extrapolation (`set_real_input_derivatives`: the polynomial is evaluated at every
right-hand-side evaluation), and its state (`get_state`) is every member's FMU state, the
time, the inputs and the next time event, so rollback and the iterative algorithms work on it.

A named group (`[[groups]]`, docs/scenarios.md) also gets a `MemberView` per member, under the
member's name, through which parameters, start values, events and recorded columns keep their
`<instance>.<variable>` names; the views have no inputs or outputs and do not step
(slaves.py opens a scenario's slaves so). `all_model_exchange` and `whole_scenario` give the
monolithic reference of a scenario.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Iterable, Sequence

from .integrators import DEFAULT_RTOL, DEFAULT_SOLVER, SolverFailure, solver as make_solver
from .scenario import GroupSpec
from .slave import ConfigurationError, FmuError, TerminateRequest, UnknownVariableError, format_time

MAX_EVENT_ITERATIONS = 100
"""Most rounds of the discrete-state update at one event before the event iteration is a failure."""
MAX_EVENTS_PER_STEP = 1000
"""Most events within one communication step before the events count as chattering (a failure)."""
_DOUBLE = 8  # bytes of a C double
_CLOSE = 1e-12  # relative: two times this close are one (FMPy's ME loop has the same notion)


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= _CLOSE * max(1.0, abs(a), abs(b))


def _continuous_input(v) -> bool:
    # In continuous-time mode FMI lets only these change; the rest is set in event mode.
    return v.type == "Real" and v.causality == "input" and v.variability == "continuous"


class IntegrationError(FmuError):
    """An ME instance or group could not go on: its solver gave up, its events chattered or its
    event iteration did not converge. `instance`, `time` [s] and `call` (what happened) as FmuError."""

    def __init__(self, instance: str, time: float, what: str):
        self.instance, self.time, self.call, self.status, self.log = instance, time, what, 3, []
        Exception.__init__(self, f"{instance}: {what} at t={format_time(time)} s")


class MeTerminateRequest(TerminateRequest):
    """A Model Exchange FMU set terminateSimulation (in its event update or completedIntegratorStep)."""

    HOW = "the Model Exchange FMU set terminateSimulation"


class _Refs:
    """A group's batch of variables: per member (model, the member's own handle, positions);
    `continuous` the same for the continuous ones, which can be set at any time, `others`
    (position, name) of the rest; `inputs` (position, name) of the inputs."""

    __slots__ = ("names", "parts", "continuous", "others", "inputs")

    def __init__(self, names, parts, continuous, others, inputs):
        self.names, self.parts, self.continuous, self.others, self.inputs = names, parts, continuous, others, inputs


@dataclasses.dataclass
class _Input:
    """An external Real input: its value at `t0` [s] and its time derivatives there."""

    model: Any
    handle: Any
    t0: float = 0.0
    value: float = 0.0
    derivatives: list = dataclasses.field(default_factory=lambda: [0.0, 0.0])

    def at(self, t: float) -> float:
        """The input at time `t` [s]: its Taylor polynomial from `t0`, as the master extrapolates it."""
        s = t - self.t0
        return self.value + self.derivatives[0] * s + 0.5 * self.derivatives[1] * s * s


@dataclasses.dataclass
class _State:
    """A group's saved state: every member's FMU state and what the group keeps besides."""

    time: float
    members: list
    inputs: dict
    next_event: float | None
    discrete: dict
    input_event: bool
    """Inputs had jumped since the last event iteration: the step from here starts with one."""


class Group:
    """One slave integrating Model Exchange FMUs `models` (instance -> model) as one ODE.

    `internal`: the connections (src, output, dst, input) between members, resolved at every
    right-hand-side evaluation. `solver` (integrators.SOLVERS; None: DEFAULT_SOLVER) at relative
    tolerance `rtol` (None: DEFAULT_RTOL).
    `prefixed`: variables are named `<instance>.<variable>` (a named group), else by their
    own names (a lone instance, `name` its name). Raises ConfigurationError for an
    algebraic loop among the members.
    """

    def __init__(self, name: str, models: dict, internal: Sequence[tuple] = (),
                 solver: str | None = None, rtol: float | None = None, prefixed: bool = True):
        self.name, self.models = name, dict(models)
        self.solver_name = DEFAULT_SOLVER if solver is None else solver
        self.rtol = DEFAULT_RTOL if rtol is None else rtol
        self.prefixed = prefixed
        self.time = 0.0
        self.rolls_back = False
        self._full = (lambda inst, var: f"{inst}.{var}") if prefixed else (lambda inst, var: var)
        self._where = {}  # full name -> (model, its own name)
        self.variables = {}
        for inst, m in self.models.items():
            for own, v in m.variables.items():
                full = self._full(inst, own)
                self._where[full] = (m, own)
                self.variables[full] = dataclasses.replace(v, name=full) if prefixed else v
        driven = {(c[2], c[3]) for c in internal}
        by_causality = lambda attr, skip=(): [self._full(i, n) for i, m in self.models.items()
                                              for n in getattr(m, attr) if (i, n) not in skip]
        self.inputs = by_causality("inputs", driven)
        self.outputs = by_causality("outputs")
        self.parameters = by_causality("parameters")
        self.feedthrough, ordered = _through(self.models, internal, self._full)
        self.can_get_set_state = all(m.can_get_set_state for m in self.models.values())
        self.can_interpolate_inputs = True
        self.fixed_step = False
        real = [c for c in ordered if self.models[c[0]].variable(c[1]).type == "Real"]
        self._links = [(self.models[s], self.models[s].real_refs([o]), self.models[d], self.models[d].real_refs([i]))
                       for s, o, d, i in real]
        self._discrete_links = [(self.models[s], self.models[s].value_refs([o]), self.models[d],
                                 self.models[d].value_refs([i])) for s, o, d, i in ordered if (s, o, d, i) not in real]
        self.nx = sum(m.nx for m in self.models.values())
        self.nz = sum(m.nz for m in self.models.values())
        self._x_parts = _offsets(self.models.values(), "nx")
        self._z_parts = _offsets(self.models.values(), "nz")
        self._inputs: dict[str, _Input] = {}
        self._moving: list[_Input] = []
        self._discrete: dict = {}  # name -> the value set last of each variable set in event mode
        self._running = False
        self._next_event = None
        self._restart = False  # the solver must start afresh (states, inputs or mode changed)
        self._input_event = False  # inputs jumped: event indicators may have changed sign
        self._stop = None
        self._solver = None
        self._t = 0.0

    def __repr__(self) -> str:
        return f"Group({self.name!r}, {list(self.models)})"

    # -- variables ---------------------------------------------------------------

    def variable(self, name: str):
        """The declared variable `name` (as the group names it)."""
        if name not in self.variables:
            raise UnknownVariableError(self.name, name, self.variables)
        return self.variables[name]

    def _own(self, name: str):
        self.variable(name)
        return self._where[name]

    def _settable_now(self, name: str) -> bool:
        return not self._running or _continuous_input(self.variable(name))

    def get(self, name: str):
        """Current value of variable `name`."""
        model, own = self._own(name)
        self._resolve()
        return model.get(own)

    def set(self, name: str, value) -> None:
        """Set variable `name` (a discrete one or a parameter, once running, in an event iteration)."""
        if self._settable_now(name):
            model, own = self._own(name)
            model.set(own, value)
            self._restart = self._input_event = True
        else:
            self._set_in_event_mode([(name, value)])

    def _set_in_event_mode(self, items: Sequence[tuple]) -> None:
        """Set discrete variables and parameters (name, value) in an event iteration at the current
        time, as a co-simulation FMU takes them at once; unchanged values cause none."""
        changed = [(n, v) for n, v in items if n not in self._discrete or self._discrete[n] != v]
        if not changed:
            return
        for m in self.models.values():
            m.enter_event_mode()
        for name, value in changed:
            model, own = self._own(name)
            model.set(own, value)
            self._discrete[name] = value
        self._iterate_events(self.time, enter=False)

    def _parts(self, names: list[str], positions: Iterable[int], make: str) -> list:
        by_model: dict[int, tuple] = {}
        for k in positions:
            model, own = self._own(names[k])
            by_model.setdefault(id(model), (model, [], []))
            by_model[id(model)][1].append(own)
            by_model[id(model)][2].append(k)
        return [(m, getattr(m, make)(owns), ks) for m, owns, ks in by_model.values()]

    def _batch(self, names: Iterable[str], make: str) -> _Refs:
        names = list(names)
        for name in names:
            self.variable(name)
        continuous = [k for k, n in enumerate(names) if _continuous_input(self.variables[n])]
        return _Refs(names, self._parts(names, range(len(names)), make), self._parts(names, continuous, make),
                     [(k, n) for k, n in enumerate(names) if k not in continuous],
                     [(k, names[k]) for k in continuous])

    def real_refs(self, names: Iterable[str]) -> _Refs:
        """A reusable handle on the Real variables `names`."""
        return self._batch(names, "real_refs")

    def value_refs(self, names: Iterable[str]) -> _Refs:
        """A reusable handle on variables `names` of any type."""
        return self._batch(names, "value_refs")

    def _gather(self, handle: _Refs, get: str) -> list:
        self._resolve()
        values = [None] * len(handle.names)
        for model, own, positions in handle.parts:
            for k, x in zip(positions, getattr(model, get)(own)):
                values[k] = x
        return values

    def get_reals(self, handle: _Refs) -> list[float]:
        """The values of the handle's variables, in its order."""
        return self._gather(handle, "get_reals")

    def get_values(self, handle: _Refs) -> list:
        """The values of the handle's variables, in its order, as the Python types of their FMI types."""
        return self._gather(handle, "get_values")

    def set_reals(self, handle: _Refs, values: Sequence[float], setter: str = "set_reals") -> None:
        """Set the handle's Real variables (continuous inputs are then held until derivatives are
        given; discrete ones and parameters in one event iteration, as `set` says)."""
        for model, own, positions in handle.continuous:
            getattr(model, setter)(own, [values[k] for k in positions])
        for k, name in handle.inputs:
            self._held(name, values[k])
        if handle.others:
            if self._running:
                self._set_in_event_mode([(name, values[k]) for k, name in handle.others])
            else:
                for k, name in handle.others:
                    self.set(name, values[k])

    def set_values(self, handle: _Refs, values: Sequence) -> None:
        """Set the handle's variables (discrete ones in one event iteration, as `set` says)."""
        self.set_reals(handle, values, "set_values")

    def _held(self, name: str, value: float) -> None:
        entry = self._inputs.get(name)
        if entry is None:
            model, own = self._where[name]
            entry = self._inputs[name] = _Input(model, model.real_refs([own]))
        if entry.value != value or any(entry.derivatives):
            self._restart = self._input_event = True
        if entry in self._moving:
            self._moving.remove(entry)
        entry.t0, entry.value, entry.derivatives = self.time, value, [0.0, 0.0]

    def set_real_input_derivatives(self, handle: _Refs, order: int, values: Sequence[float]) -> None:
        """The `order`-th (1 or 2) time derivatives [unit/s^order] of the handle's continuous inputs
        at the current time."""
        if order not in (1, 2):
            raise IntegrationError(self.name, self.time, f"input derivatives of order {order} (expected 1 or 2)")
        for k, name in handle.inputs:
            entry = self._inputs[name]
            entry.derivatives[order - 1] = float(values[k])
            if values[k] != 0.0 and entry not in self._moving:
                self._moving.append(entry)
                self._restart = True

    # -- the ODE (integrators.py's system) -----------------------------------------

    def _resolve(self) -> None:
        """Connections between members: each destination input set from its source's output."""
        for src, out, dst, inp in self._links:
            dst.set_reals(inp, src.get_reals(out))

    def _apply_inputs(self, t: float) -> None:
        for entry in self._moving:
            entry.model.set_reals(entry.handle, [entry.at(t)])

    def set_time(self, t: float) -> None:
        """Every member's time [s]."""
        self._t = t
        for m in self.models.values():
            m.set_time(t)

    def get_x(self, address: int) -> None:
        """The members' continuous states into the doubles at C `address`."""
        for m, offset in self._x_parts:
            m.get_x(address + _DOUBLE * offset)

    def set_x(self, address: int) -> None:
        """The members' continuous states from the doubles at C `address`."""
        for m, offset in self._x_parts:
            m.set_x(address + _DOUBLE * offset)

    def get_nominals(self, address: int) -> None:
        """The members' state nominals into the doubles at C `address`."""
        for m, offset in self._x_parts:
            m.get_nominals(address + _DOUBLE * offset)

    def get_dx(self, address: int) -> None:
        """The derivatives at the time and states set last, the inputs and connections applied."""
        self._apply_inputs(self._t)
        self._resolve()
        for m, offset in self._x_parts:
            m.get_dx(address + _DOUBLE * offset)

    def get_z(self, address: int) -> None:
        """The event indicators at the time and states set last, the inputs and connections applied."""
        self._apply_inputs(self._t)
        self._resolve()
        for m, offset in self._z_parts:
            m.get_z(address + _DOUBLE * offset)

    # -- life cycle ------------------------------------------------------------------

    def setup(self, start_time: float, stop_time: float | None = None,
              tolerance: float | None = None) -> None:
        """The experiment for every member; the members' own tolerance is the group's rtol."""
        self.time = self._t = start_time
        self._stop = stop_time
        for m in self.models.values():
            m.setup(start_time, stop_time, self.rtol if tolerance is None else tolerance)

    def enter_initialization_mode(self) -> None:
        """Every member into initialization mode."""
        for m in self.models.values():
            m.enter_initialization_mode()

    def exit_initialization_mode(self) -> None:
        """Connections resolved, every member out of initialization mode, the first event iteration, the solver made."""
        self._resolve_all()
        for m in self.models.values():
            m.exit_initialization_mode()
        self._iterate_events(self.time, enter=False)
        self._running = True
        span = (self._stop - self.time) if self._stop is not None else math.inf
        # As simulate_fmu: at most 1/50 of the run per solver step.
        self._solver = make_solver(self.solver_name, self, self.time, self.rtol, span / 50 if span > 0 else math.inf)
        self._restart = self._input_event = False

    def _resolve_all(self) -> None:
        self._resolve()
        for src, out, dst, inp in self._discrete_links:
            dst.set_values(inp, src.get_values(out))

    def _iterate_events(self, t: float, enter: bool = True) -> None:
        """Event mode for every member, their discrete states updated together until none needs more."""
        if enter:
            for m in self.models.values():
                m.enter_event_mode()
        updates = {}
        for _ in range(MAX_EVENT_ITERATIONS):
            self._resolve_all()
            for inst, m in self.models.items():
                updates[inst] = m.update_discrete_states()
                if updates[inst].terminate:
                    raise MeTerminateRequest(inst, t)
            if not any(u.needed for u in updates.values()):
                break
        else:
            raise IntegrationError(self.name, t, f"the event iteration did not converge in "
                                                 f"{MAX_EVENT_ITERATIONS} rounds of the discrete-state update")
        for m in self.models.values():
            m.enter_continuous_time_mode()
        self._resolve()
        times = [u.next_time for u in updates.values() if u.next_time is not None]
        self._next_event = min(times) if times else None
        self._restart = True

    def next_event_time(self) -> float | None:
        """The next time event [s] a member announced after the last completed step, or None."""
        return self._next_event

    def do_step(self, t: float, h: float) -> None:
        """Integrate from communication point `t` over `h` [s], events included."""
        if not _close(t, self.time):
            raise IntegrationError(self.name, t, f"a step from t={format_time(t)} s, but the group is at "
                                                 f"t={format_time(self.time)} s")
        for m in self.models.values():
            m.rolls_back = self.rolls_back
        if self._input_event and self.nz:
            self._iterate_events(t)
        self._input_event = False
        solver, t_end, time, events = self._solver, t + h, t, 0
        # Under rollback every step starts the solver afresh, so that a step retried from a
        # saved state is the same step; else the solver goes on as FMPy's loop does.
        if self._restart or self.rolls_back:
            solver.reset(t)
            self._restart = False
        try:
            while not _close(time, t_end) and time < t_end:
                t_next = t_end
                time_event = self._next_event is not None and self._next_event < t_end + _CLOSE * max(1.0, abs(t_end))
                if time_event:
                    t_next = max(self._next_event, time)
                if time_event and _close(t_next, time):  # due now (an FMU announcing the time it is at)
                    state_event = False
                else:
                    state_event, _, time = solver.step(time, t_next)
                    time_event = time_event and _close(time, t_next)
                self.set_time(time)
                self._apply_inputs(time)
                self._resolve()
                step_event = self._completed_step(time)
                if time_event or state_event or step_event:
                    events += 1
                    if events > MAX_EVENTS_PER_STEP:
                        raise IntegrationError(self.name, time, f"more than {MAX_EVENTS_PER_STEP} events in one "
                                                                f"communication step (chattering: an event indicator "
                                                                f"crosses zero again at once after each event)")
                    self._iterate_events(time)
                    solver.reset(time)
                    self._restart = False
        except SolverFailure as e:
            raise IntegrationError(self.name, time, f"the solver ({self.solver_name}, rtol {self.rtol:g}) "
                                                    f"gave up: {e}") from None
        # The solvers never pass t_end (CVode interpolates to it, solve_ivp stops there, a root is
        # capped by it); a root a hair short of it ends the loop, and the group's time is the grid's.
        self.time = t_end

    def _completed_step(self, time: float) -> bool:
        event = False
        for inst, m in self.models.items():
            if m.needs_completed_step:
                enter, terminate = m.completed_integrator_step()
                if terminate:
                    raise MeTerminateRequest(inst, time)
                event = event or enter
        return event

    # -- state ---------------------------------------------------------------------

    def get_state(self) -> _State:
        """Every member's FMU state, the time, the inputs, the next time event and a pending input event."""
        inputs = {n: (e.t0, e.value, list(e.derivatives), e in self._moving) for n, e in self._inputs.items()}
        return _State(self.time, [m.get_state() for m in self.models.values()], inputs,
                      self._next_event, dict(self._discrete), self._input_event)

    def set_state(self, state: _State) -> None:
        """Back (or forward) to a saved `state`; the solver starts afresh from it."""
        for m, s in zip(self.models.values(), state.members):
            m.set_state(s)
        self.time = self._t = state.time
        self._moving = []
        for name, (t0, value, derivatives, moving) in state.inputs.items():
            entry = self._inputs[name]
            entry.t0, entry.value, entry.derivatives = t0, value, list(derivatives)
            if moving:
                self._moving.append(entry)
        self._next_event, self._discrete = state.next_event, dict(state.discrete)
        # A step retried from here must handle the input jump the first try handled.
        self._input_event = state.input_event
        self._restart = True

    def free_state(self, state: _State) -> None:
        """Release a saved `state`."""
        for m, s in zip(self.models.values(), state.members):
            m.free_state(s)

    def terminate(self) -> None:
        """Terminate every member that is initialized and has not failed."""
        first = None
        for m in self.models.values():
            try:
                m.terminate()
            except FmuError as e:
                first = first or e
        if first is not None:
            raise first

    def free(self) -> None:
        """Free every member and the solver (idempotent)."""
        self._solver = None
        for m in self.models.values():
            m.free()


def _offsets(models, count: str) -> list:
    """(model, offset) of each model with a non-zero `count` (nx or nz) in the group's vector."""
    parts, offset = [], 0
    for m in models:
        n = getattr(m, count)
        if n:
            parts.append((m, offset))
            offset += n
    return parts


def _through(models: dict, internal: Sequence[tuple], full: Callable) -> tuple[dict, list]:
    """(the group's feedthrough: output -> external inputs it depends on directly,
    the internal connections in an order in which each source is ready when read).

    An output depends on its member's inputs it feeds through; an input that another member
    drives, on what that member's output depends on. A cycle is an algebraic loop inside the
    group, which the group does not solve: ConfigurationError.
    """
    driver = {(d, i): (s, o) for s, o, d, i in internal}
    memo: dict = {}
    ordered, placed = [], set()

    def depends(inst, output, path=()):
        if (inst, output) in memo:
            return memo[(inst, output)]
        if (inst, output) in path:
            loop = " -> ".join(f"{i}.{o}" for i, o in (*path, (inst, output)))
            raise ConfigurationError([f"algebraic loop inside the group: {loop}; a group solves no algebraic "
                                      f"loops, break it (an output that does not feed through)"])
        found = set()
        for inp in models[inst].feedthrough.get(output, ()):
            if (inst, inp) in driver:
                s, o = driver[(inst, inp)]
                found |= depends(s, o, (*path, (inst, output)))
                if (s, o, inst, inp) not in placed:
                    placed.add((s, o, inst, inp))
                    ordered.append((s, o, inst, inp))
            else:
                found.add(full(inst, inp))
        memo[(inst, output)] = found
        return found

    feedthrough = {full(i, o): depends(i, o) for i, m in models.items() for o in m.outputs}
    for c in internal:  # those whose source feeds through nothing come in any order, after
        depends(c[0], c[1])
        if c not in placed:
            placed.add(c)
            ordered.append(c)
    return feedthrough, ordered


class MemberView:
    """A named group's member as the master addresses it by its own name: its variables read and
    set through the group, no inputs or outputs of its own (the group's carry them), no step."""

    inputs: Sequence[str] = ()
    outputs: Sequence[str] = ()
    feedthrough: dict = {}
    can_interpolate_inputs = False
    fixed_step = False

    def __init__(self, group: Group, instance: str):
        self.group, self.name = group, instance
        self._model = group.models[instance]
        self.parameters = list(self._model.parameters)
        self.can_get_set_state = group.can_get_set_state
        self.rolls_back = False

    @property
    def time(self) -> float:
        """The group's time [s]."""
        return self.group.time

    def _full(self, names):
        return [f"{self.name}.{n}" for n in names]

    def variable(self, name: str):
        """The member's declared variable `name`."""
        return self._model.variable(name)

    def get(self, name: str):
        """Current value of the member's variable `name`."""
        return self.group.get(f"{self.name}.{name}")

    def set(self, name: str, value) -> None:
        """Set the member's variable `name` (through the group)."""
        self.group.set(f"{self.name}.{name}", value)

    def real_refs(self, names):
        """A handle on the member's Real variables `names`."""
        return self.group.real_refs(self._full(names))

    def value_refs(self, names):
        """A handle on the member's variables `names`."""
        return self.group.value_refs(self._full(names))

    def get_reals(self, handle):
        """See Group.get_reals."""
        return self.group.get_reals(handle)

    def set_reals(self, handle, values):
        """See Group.set_reals."""
        self.group.set_reals(handle, values)

    def get_values(self, handle):
        """See Group.get_values."""
        return self.group.get_values(handle)

    def set_values(self, handle, values):
        """See Group.set_values."""
        self.group.set_values(handle, values)

    def set_real_input_derivatives(self, handle, order, values):
        """See Group.set_real_input_derivatives."""
        self.group.set_real_input_derivatives(handle, order, values)

    # The group does all of these for its members.
    def setup(self, start_time, stop_time=None, tolerance=None) -> None:
        """Nothing: the group sets its members up."""

    def enter_initialization_mode(self) -> None:
        """Nothing: see setup."""

    def exit_initialization_mode(self) -> None:
        """Nothing: see setup."""

    def do_step(self, t: float, h: float) -> None:
        """Nothing: the group integrates its members."""

    def get_state(self) -> None:
        """Nothing: the group's state holds the member's."""

    def set_state(self, state) -> None:
        """Nothing: see get_state."""

    def free_state(self, state) -> None:
        """Nothing: see get_state."""

    def terminate(self) -> None:
        """Nothing: the group terminates its members."""

    def free(self) -> None:
        """Nothing: the group frees its members."""


# --------------------------------------------------------------------------- the monolithic reference

def _without_model_exchange(sc) -> list[str]:
    return [n for n, i in sc.instances.items() if i.model_description.modelExchange is None]


def all_model_exchange(sc) -> bool:
    """True if every instance of scenario `sc` offers Model Exchange."""
    return not _without_model_exchange(sc)


def whole_scenario(sc, rtol: float = 1e-10):
    """A copy of `sc` whose instances are all in one strongly coupled group integrated at `rtol`,
    stepping at the scenario's step: running it writes the monolithic reference with the same
    columns. ConfigurationError if an instance does not offer Model Exchange."""
    missing = _without_model_exchange(sc)
    if missing:
        raise ConfigurationError([f"{n}: {sc.instances[n].fmu} does not offer Model Exchange" for n in missing])
    name = "whole"
    while name in sc.instances:
        name += "_"
    instances = {n: dataclasses.replace(i, interface="model-exchange") for n, i in sc.instances.items()}
    return dataclasses.replace(sc, instances=instances, groups=[GroupSpec(name, list(instances), DEFAULT_SOLVER, rtol)],
                               tolerance=None, substeps={}, order=None, algorithm="jacobi")
