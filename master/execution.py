"""The execution loop: initialize the slaves, step them to the stop time, report.

One loop for every run. Before each step the manipulators act (events.Manipulator:
timed events, a stop on a signal); the step policy (stepcontrol: fixed, or
error-controlled with rollback) takes one accepted step, the coupling algorithm's
(iterations included) inside it, and samples the observed values; the observers
(results.Observer: recorders) then see that point, and the block observers
(results.BlockObserver: monitors) get the points in blocks. The loop itself only keeps
time, reports progress and handles failure. Time is kept as integer ticks of 1 ns, like
libcosim, so that n steps of h never drift and the last step lands exactly on the stop time.
"""

from __future__ import annotations

import math
import time as wallclock
from operator import itemgetter
from typing import Any, Callable, Iterable, Mapping, Sequence

from . import rules
from .algorithms import Connection, CouplingAlgorithm
from .registry import ALGORITHMS
from .events import Event, Events, Manipulator
from .loops import initial_exchange
from .results import BlockObserver, Observer, OutputError, RunResult
from .rollback import CouplingNotConverged
from .slave import ConfigurationError, FmuError, TerminateRequest, UnknownVariableError, format_time
from .stepcontrol import StepControl, step_policy
from .timegrid import PROGRESS_INTERVAL, TICKS_PER_SECOND, NonFiniteError, TimeGrid


def _check_finite(instance: str, names: list[str], values: list[float], t: float) -> None:
    # One sum is NaN or inf if any term is; only then look for the culprit.
    # A false alarm (finite terms overflowing the sum) finds none.
    s = sum(values)
    if s - s != 0.0:
        for name, v in zip(names, values):
            if not math.isfinite(v):
                raise NonFiniteError(instance, name, v, t)


class _Sampler:
    """Reads the observed variables once per communication point and checks them.

    Connected outputs, and the Real variables the algorithm reads along with
    them (`read_along`), come from the algorithm's cache (already read by the
    exchange); other Real variables are read in one batch per instance.
    """

    def __init__(self, slaves: Mapping, algorithm: CouplingAlgorithm,
                 columns: list[tuple[str, str]]):
        self.outputs = outputs = algorithm.read_outputs()
        cached = {(inst, name): (k, i) for k, (inst, names, _) in enumerate(outputs)
                  for i, name in enumerate(names)}
        reals: dict[str, list[str]] = {}
        others: list[tuple[str, str]] = []
        for inst, name in columns:
            if (inst, name) in cached:
                continue
            if slaves[inst].variable(name).type == "Real":
                reals.setdefault(inst, []).append(name)
            else:
                others.append((inst, name))
        self.batches = [(inst, names, slaves[inst], slaves[inst].real_refs(names))
                        for inst, names in reals.items()]
        self.singles = [(slaves[inst], name) for inst, name in others]
        # sample() assembles rows: the cached outputs, one row per Real batch,
        # then one row of the other variables; each column is (row, position).
        batch_row = {inst: len(outputs) + k for k, inst in enumerate(reals)}

        def locate(inst: str, name: str) -> tuple[int, int]:
            if (inst, name) in cached:
                return cached[(inst, name)]
            if name in reals.get(inst, ()):
                return batch_row[inst], reals[inst].index(name)
            return len(outputs) + len(reals), others.index((inst, name))

        where = [locate(inst, name) for inst, name in columns]
        # The rows are concatenated and the columns picked from that by position, in C.
        lengths = [len(values) for _, _, values in outputs] + [len(names) for names in reals.values()]
        offsets = [sum(lengths[:k]) for k in range(len(lengths) + 1)]
        picks = [offsets[k] + i for k, i in where]
        self.pick = ((lambda flat: []) if not picks else (lambda flat: [flat[picks[0]]]) if len(picks) == 1
                     else (lambda flat, get=itemgetter(*picks): list(get(flat))))

    def sample(self, t: float) -> list:
        """Values of all columns at `t` [s]; NonFiniteError if a checked one is not finite."""
        flat = []
        # _check_finite's test inline (once per communication point and batch, a hot path).
        for inst, names, values in self.outputs:
            total = sum(values)
            if total - total != 0.0:
                _check_finite(inst, names, values, t)
            flat += values
        for inst, names, slave, handle in self.batches:
            values = slave.get_reals(handle)
            total = sum(values)
            if total - total != 0.0:
                _check_finite(inst, names, values, t)
            flat += values
        if self.singles:
            flat += [_recorded(slave.get(name)) for slave, name in self.singles]
        return self.pick(flat)


def _recorded(value):
    # Integer, Enumeration and Boolean as integers (so results.csv stays numeric), String as
    # text, FMI 3.0's Float32 as the number it is.
    return value if isinstance(value, (str, float)) else int(value)


def fixed_step_problems(fixed_step: Iterable[str], grid: TimeGrid, key: str = "step") -> list[str]:
    """Why the instances `fixed_step` (canHandleVariableCommunicationStepSize false) cannot run on `grid`."""
    return rules.whole_steps(fixed_step, grid, key)


def _setting_problems(slaves: Mapping, values: Mapping, kind: str) -> list[str]:
    problems = []
    for inst, assignments in values.items():
        if inst not in slaves:
            problems.append(f"{kind}: unknown instance {inst!r}")
            continue
        for name in assignments:
            try:
                v = slaves[inst].variable(name)
            except UnknownVariableError as e:
                problems.append(f"{kind}: {e}")
                continue
            if kind == "parameters" and v.causality != "parameter":
                problems.append(f"{kind}: {inst}.{name} is {v.causality}, not a parameter")
            elif not v.settable_before_init:
                problems.append(f"{kind}: {inst}.{name} cannot be set before initialization")
    return problems


def _problems(slaves: Mapping, parameters: Mapping, start_values: Mapping, grid: TimeGrid,
              columns: list[tuple[str, str]]) -> list[str]:
    problems = [f"instance key {key!r} names slave {s.name!r}"
                for key, s in slaves.items() if key != s.name]
    problems += _setting_problems(slaves, parameters, "parameters")
    problems += _setting_problems(slaves, start_values, "start values")
    problems += fixed_step_problems([n for n, s in slaves.items() if getattr(s, "fixed_step", False)], grid)
    for inst, name in columns:
        try:
            if inst not in slaves:
                problems.append(f"recorded {inst}.{name}: unknown instance {inst!r}")
            else:
                slaves[inst].variable(name)
        except UnknownVariableError as e:
            problems.append(f"recorded: {e}")
    return problems


def _algorithm(slaves, connections, algorithm, order, extrapolation, options) -> CouplingAlgorithm:
    if isinstance(algorithm, CouplingAlgorithm):
        if algorithm.slaves is not slaves or algorithm.connections != connections:
            raise ConfigurationError(["the algorithm instance was built on other slaves or connections"])
        return algorithm
    if isinstance(algorithm, str):
        problems = rules.algorithm(algorithm, "algorithm")
        if problems:
            raise ConfigurationError(problems)
        algorithm = ALGORITHMS[algorithm]
    return algorithm(slaves, connections, order, extrapolation, **options)


class Execution:
    """One co-simulation run of `slaves` (instance name -> Slave) over `grid` (a TimeGrid, ticks of 1 ns).

    `algorithm` is a name in ALGORITHMS, a CouplingAlgorithm subclass, or an
    instance built on the same `slaves` and `connections`; `extrapolation`
    (0, 1, 2) is the global input-extrapolation order of the connections that
    set none. `parameters` and `start_values` ({instance: {variable: value}}) are
    set before initialization; `events` (see module `events`) and `manipulators`
    (events.Manipulator: they act before every step, `interrupts.StopOnSignal`
    for one) change the slaves between steps; `observers` (see `results.Observer`)
    see every accepted communication point; `algorithm_options` are keyword
    arguments for the algorithm's constructor (`substeps`, the iterative
    algorithms' settings); `progress(t, start, stop)` is called at most every
    PROGRESS_INTERVAL of wall-clock time and once at the end. The steps are those of
    the grid, or, with `step_control` (a stepcontrol.StepControl), error-controlled
    from the grid's step as the first one (see stepcontrol.step_policy); events then act
    exactly at their time. Set-up errors raise ConfigurationError here, listing all found;
    `run()` then never raises for a failing FMU, a non-finite value or Ctrl-C, and
    frees the slaves at its end, so an Execution runs once.
    """

    def __init__(self, slaves: Mapping, connections: Iterable[Connection],
                 algorithm: str | type[CouplingAlgorithm] | CouplingAlgorithm = "jacobi", *,
                 grid: TimeGrid, order: Sequence[str] | None = None,
                 extrapolation: int = 0,
                 parameters: Mapping[str, Mapping[str, Any]] | None = None,
                 start_values: Mapping[str, Mapping[str, Any]] | None = None,
                 events: Iterable[Event] = (), observers: Iterable[Observer] = (),
                 manipulators: Iterable[Manipulator] = (),
                 progress: Callable[[float, float, float], None] | None = None,
                 algorithm_options: Mapping[str, Any] | None = None,
                 step_control: StepControl | None = None):
        self.slaves = slaves
        connections = list(connections)
        self.grid = grid
        self.start, self.stop, self.step = (grid.start / TICKS_PER_SECOND, grid.stop / TICKS_PER_SECOND,
                                            grid.step / TICKS_PER_SECOND)
        self.parameters = {k: dict(v) for k, v in (parameters or {}).items()}
        self.start_values = {k: dict(v) for k, v in (start_values or {}).items()}
        self.observers = list(observers)
        self.progress = progress
        self.columns = list(dict.fromkeys(
            tuple(c) for o in self.observers for c in getattr(o, "columns", ())))
        problems = _problems(slaves, self.parameters, self.start_values, grid, self.columns)
        if problems:
            raise ConfigurationError(problems)
        self.algorithm = _algorithm(slaves, connections, algorithm, order, extrapolation,
                                    dict(algorithm_options or {}))
        events = Events(events, slaves, grid, {(c.dst_instance, c.dst_variable) for c in connections})
        self.manipulators = [events, *manipulators] if len(events) else list(manipulators)
        self._blocked = [o for o in self.observers if isinstance(o, BlockObserver)]
        # Columns a block observer takes from the algorithm (its connected outputs) are the
        # algorithm's own, so they need no check.
        self.columns = list(dict.fromkeys(
            [*self.columns, *(tuple(c) for o in self._blocked for c in o.columns_for(self.algorithm))]))
        self._times: list[float] = []  # the points not yet handed to the block observers
        self._rows: list[list] = []
        self.algorithm.read_along(self.columns)  # one get per slave and step, not two
        self._sampler = _Sampler(slaves, self.algorithm, self.columns)
        self._values: list = []
        self.time = self.start
        """Current communication point [s]: the one the observers are told about."""
        self.warnings: list[str] = [
            f"algebraic loop {', '.join(map(str, loop.connections))}: solved at every communication point; "
            f"{loop.note}" for loop in self.algorithm.loops if loop.note]
        self.initialization: dict = {}
        """What initialization mode gave the connected inputs (`inputs`) and its loops (loops.initial_exchange)."""
        self._connections = connections
        self.policy = step_policy(step_control, grid, slaves, self.algorithm, self._sampler.sample, self.warn,
                                  [m.next_tick for m in self.manipulators])
        """How the run steps (stepcontrol.FixedStep or ErrorControlled)."""
        self._started = False  # the stepping began: its statistics go into the result
        self._ran = False

    BLOCK = 512
    """Points kept for the block observers (results.BlockObserver) before they are handed over."""

    def warn(self, message: str) -> None:
        """Record a warning of an observer; it ends up in the RunResult (and summary.json)."""
        self._hand_over()  # the block observers' warnings of earlier points come first
        self.warnings.append(message)

    def _hand_over(self) -> None:
        # Emptied before the observers are called: a warning they give calls this again.
        times, rows = self._times, self._rows
        if not times:
            return
        times, rows = times[:], rows[:]
        self._times.clear()
        self._rows.clear()
        for observer in self._blocked:
            observer.on_block(times, rows)

    def positions(self, columns: Sequence[tuple[str, str]]) -> list[int]:
        """Where `columns`, which an observer declared, are in the sampled rows."""
        try:
            return [self.columns.index(tuple(c)) for c in columns]
        except ValueError:
            raise ValueError(f"{list(columns)}: not all declared in an observer's `columns`") from None

    def reader(self, columns: Sequence[tuple[str, str]]) -> Callable[[], list]:
        """A function returning the current values of `columns`, which an observer declared.

        The list returned may be the execution's own row: read it, do not change it."""
        view = self.positions(columns)
        if view == list(range(len(self.columns))):  # all columns, in order: the row itself
            return lambda: self._values
        if view == list(range(len(view))):  # the first observer's columns: a slice
            n = len(view)
            return lambda: self._values[:n]
        if len(view) == 1:
            i, = view
            return lambda: [self._values[i]]
        get = itemgetter(*view)
        return lambda: list(get(self._values))

    def _initialize(self) -> None:
        for slave in self.slaves.values():
            slave.setup(self.start, self.stop)
        for values in (self.parameters, self.start_values):
            for inst, assignments in values.items():
                for name, value in assignments.items():
                    self.slaves[inst].set(name, value)
        for slave in self.slaves.values():
            slave.enter_initialization_mode()
        # Exchanged inside initialization mode, before any FMU leaves it, so that an FMU whose
        # initial unknowns depend on its inputs initializes from its sources' values (in the
        # order of the InitialUnknowns, loops solved), and once more after it, since exiting
        # may move the outputs. An explicit order is kept here too, loops unsolved.
        if not self.algorithm.explicit_order:
            self.initialization = initial_exchange(self.slaves, self._connections, self.start,
                                                   self.algorithm.iteration_tolerance,
                                                   self.algorithm.max_iterations)
        else:
            self.algorithm.initialize(self.start)
            self.initialization = {"inputs": self._connected_inputs(), "loops": []}
        for slave in self.slaves.values():
            slave.exit_initialization_mode()
        self.algorithm.initialize(self.start)

    def _connected_inputs(self) -> dict:
        """Every connected input -> its source's value as the algorithm read it last."""
        return {f"{c.dst_instance}.{c.dst_variable}": value
                for inst, names, values in self.algorithm.connected_outputs()
                for name, value in zip(names, values)
                for c in self._connections if (c.src_instance, c.src_variable) == (inst, name)}

    def run(self) -> RunResult:
        """Run from start to stop; the result says whether it completed and, if not, why."""
        if self._ran:
            raise RuntimeError("an Execution runs once: its slaves are freed at the end of run()")
        self._ran = True
        wall_start = wallclock.perf_counter()
        policy, observers, manipulators, progress = self.policy, self.observers, self.manipulators, self.progress
        step = policy.step
        # Observers that do nothing per point (a snapshot of the parameters) are not called per
        # point; block observers are handed the points in blocks, after the others saw them.
        watching = [o for o in observers if type(o).on_step is not Observer.on_step and o not in self._blocked]
        times, rows, block = self._times, self._rows, self.BLOCK if self._blocked else 0
        tick, stop = self.grid.start, self.grid.stop
        t_end, reason, unexpected, terminated = None, None, None, None
        try:
            self._initialize()
            self._values = self._sampler.sample(self.start)
            for observer in observers:
                observer.on_start(self)
            t_end = self.start
            self._started = True
            policy.start(tick)
            next_progress = wall_start + PROGRESS_INTERVAL
            while tick < stop:
                for manipulator in manipulators:
                    manipulator.step_commencing(tick)
                tick, values = step(tick)
                self._values = values
                t = self.time = tick / TICKS_PER_SECOND
                for observer in watching:
                    observer.on_step(t)
                if block:
                    times.append(t)
                    rows.append(values)
                    if len(times) >= block:
                        self._hand_over()
                t_end = t  # every observer saw it or has it in its block
                if progress is not None and wallclock.perf_counter() >= next_progress:
                    progress(t, self.start, self.stop)
                    next_progress = wallclock.perf_counter() + PROGRESS_INTERVAL
            policy.finish()
        except TerminateRequest as e:
            terminated = reason = str(e)
        except (FmuError, NonFiniteError, CouplingNotConverged, OutputError) as e:
            reason = str(e)
        except KeyboardInterrupt:
            reached = self.start if t_end is None else t_end
            reason = f"interrupted by the user after t={format_time(reached)} s"
        except BaseException as e:
            # Not a simulation failure but a bug or an environment problem:
            # clean up, then let it through with its traceback.
            unexpected, reason = e, f"{type(e).__name__}: {e}"
        return self._finish(wall_start, t_end, reason, unexpected, terminated)

    def _finish(self, wall_start: float, t_end: float | None, reason: str | None,
                unexpected: BaseException | None, terminated: str | None = None) -> RunResult:
        try:
            # Every point up to t_end, also of a failed or interrupted run (an interrupt may
            # come between keeping a point and counting it reached).
            while self._times and (t_end is None or self._times[-1] > t_end):
                self._times.pop()
                self._rows.pop()
            self._hand_over()
            for slave in self.slaves.values():
                try:
                    slave.terminate()
                except FmuError as e:
                    reason = str(e) if reason is None or reason == terminated else reason
            status = "completed" if reason is None else "terminated" if reason == terminated else "failed"
            stepping = self.policy.stats.summary() if self._started else {}
            stepping.update(self.policy.summary_keys)
            result = RunResult(
                status=status, reason=reason,
                start=self.start, stop=self.stop, t_end=self.start if t_end is None else t_end,
                step=self.step, algorithm=self.algorithm.name, n_steps=self.algorithm.n_steps,
                wall_time=wallclock.perf_counter() - wall_start, counters=self.algorithm.counters,
                stepping=stepping)
            for observer in self.observers:
                observer.on_end(result)
            result.warnings = list(self.warnings)  # on_end may add the last ones
        finally:
            for slave in self.slaves.values():
                slave.free()
        if self.progress is not None and unexpected is None:
            self.progress(result.t_end, self.start, self.stop)
        if unexpected is not None:
            raise unexpected
        return result

