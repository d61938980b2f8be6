"""The execution loop: initialize the slaves, step them to the stop time, report.

Recording (observers), scenario events and the coupling algorithm plug in
around this loop; it only keeps time, checks values and handles failure.
Time is kept as integer ticks of 1 ns, like libcosim, so that n steps of h
never drift and the last step lands exactly on the stop time.
"""

from __future__ import annotations

import math
import time as wallclock
from typing import Any, Callable, Iterable, Mapping, Sequence

from .algorithms import Connection, CouplingAlgorithm
from .registry import ALGORITHMS
from .events import Event, EventSchedule
from .results import Observer, OutputError, RunResult
from .rollback import CouplingNotConverged
from .slave import ConfigurationError, FmuError, TerminateRequest, UnknownVariableError, format_time
from .stepcontrol import AdaptiveLoop, StepStatistics
from .timegrid import PROGRESS_INTERVAL, TICKS_PER_SECOND, NonFiniteError, TimeGrid

FIXED_STEP_WARNING = 0.05
"""A fixed-step run warns once its connection defect (master/indicators.py), relative to
the values' scale, passes this: the inputs a step used were 5 % off what the sources did."""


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

        self.where = [locate(inst, name) for inst, name in columns]

    def sample(self, t: float) -> list:
        """Values of all columns at `t` [s]; NonFiniteError if a checked one is not finite."""
        rows = []
        # _check_finite's test inline (once per communication point and batch, a hot path).
        for inst, names, values in self.outputs:
            total = sum(values)
            if total - total != 0.0:
                _check_finite(inst, names, values, t)
            rows.append(values)
        for inst, names, slave, handle in self.batches:
            values = slave.get_reals(handle)
            total = sum(values)
            if total - total != 0.0:
                _check_finite(inst, names, values, t)
            rows.append(values)
        if self.singles:
            rows.append([_recorded(slave.get(name)) for slave, name in self.singles])
        return [rows[k][i] for k, i in self.where]


def _recorded(value):
    # Integer, Enumeration and Boolean as integers (so results.csv stays numeric), String as
    # text, FMI 3.0's Float32 as the number it is.
    return value if isinstance(value, (str, float)) else int(value)


def fixed_step_problems(fixed_step: Iterable[str], grid: TimeGrid, key: str = "step") -> list[str]:
    """Why the instances `fixed_step` (canHandleVariableCommunicationStepSize false) cannot run on `grid`."""
    if not fixed_step or (grid.stop - grid.start) % grid.step == 0:
        return []
    return [f"{key}: {', '.join(fixed_step)} cannot change the communication step "
            f"(canHandleVariableCommunicationStepSize=\"false\"), but stop - start = "
            f"{(grid.stop - grid.start) / TICKS_PER_SECOND!r} s is not a whole number of steps of "
            f"{grid.step / TICKS_PER_SECOND!r} s; choose a step that divides it"]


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


class Execution:
    """One co-simulation run of `slaves` (instance name -> FmuSlave-like) from start to stop [s].

    `algorithm` is a name in ALGORITHMS, a CouplingAlgorithm subclass, or an
    instance built on the same `slaves` and `connections`; `extrapolation`
    (0, 1, 2) is the global input-extrapolation order of the connections that
    set none. `parameters` and
    `start_values` ({instance: {variable: value}}) are set before
    initialization; `events` are applied between steps (see module `events`);
    `observers` (see `results.Observer`) see every communication point;
    `algorithm_options` are keyword arguments for the algorithm's constructor
    (`substeps`, the iterative algorithms' settings); `progress(t, start, stop)` is
    called at most every PROGRESS_INTERVAL of wall-clock time and once at
    the end. With `step_control` (a stepcontrol.StepControl) the step is
    error-controlled and `step` is the first one; events then act exactly at
    their time. Set-up errors raise ConfigurationError here, listing all found;
    `run()` then never raises for a failing FMU, a non-finite value or
    Ctrl-C, and frees the slaves at its end, so an Execution runs once.
    """

    def __init__(self, slaves: Mapping, connections: Iterable[Connection],
                 algorithm: str | type[CouplingAlgorithm] | CouplingAlgorithm = "jacobi", *,
                 step: float, start: float, stop: float, order: Sequence[str] | None = None,
                 extrapolation: int = 0,
                 parameters: Mapping[str, Mapping[str, Any]] | None = None,
                 start_values: Mapping[str, Mapping[str, Any]] | None = None,
                 events: Iterable[Event] = (), observers: Iterable[Observer] = (),
                 progress: Callable[[float, float, float], None] | None = None,
                 algorithm_options: Mapping[str, Any] | None = None,
                 step_control=None):
        self.slaves = slaves
        connections = list(connections)
        self.grid = TimeGrid.from_seconds(start, step, stop)
        self.start, self.stop, self.step = start, stop, step
        self.parameters = {k: dict(v) for k, v in (parameters or {}).items()}
        self.start_values = {k: dict(v) for k, v in (start_values or {}).items()}
        self.observers = list(observers)
        self.progress = progress
        problems = [f"instance key {key!r} names slave {s.name!r}"
                    for key, s in slaves.items() if key != s.name]
        problems += _setting_problems(slaves, self.parameters, "parameters")
        problems += _setting_problems(slaves, self.start_values, "start values")
        problems += fixed_step_problems([n for n, s in slaves.items() if getattr(s, "fixed_step", False)],
                                        self.grid)
        self.columns = list(dict.fromkeys(
            tuple(c) for o in self.observers for c in getattr(o, "columns", ())))
        for inst, name in self.columns:
            try:
                if inst not in slaves:
                    problems.append(f"recorded {inst}.{name}: unknown instance {inst!r}")
                else:
                    slaves[inst].variable(name)
            except UnknownVariableError as e:
                problems.append(f"recorded: {e}")
        if problems:
            raise ConfigurationError(problems)
        self.algorithm = self._algorithm(algorithm, connections, order, extrapolation,
                                         dict(algorithm_options or {}))
        self.event_list = list(events)
        self.events = EventSchedule(self.event_list, slaves, self.grid,
                                    {(c.dst_instance, c.dst_variable) for c in connections})
        self.algorithm.read_along(self.columns)  # one get per slave and step, not two
        self._sampler = _Sampler(slaves, self.algorithm, self.columns)
        self._values: list = []
        self.time = start
        """Current communication point [s]: the one the observers are told about."""
        self.warnings: list[str] = []
        self.step_control = step_control
        self.indicator = self._indicator()
        self.stepping = None
        self._ran = False

    def warn(self, message: str) -> None:
        """Record a warning of an observer; it ends up in the RunResult (and summary.json)."""
        self.warnings.append(message)

    def reader(self, columns: Sequence[tuple[str, str]]) -> Callable[[], list]:
        """A function returning the current values of `columns`, which an observer declared."""
        try:
            view = [self.columns.index(tuple(c)) for c in columns]
        except ValueError:
            raise ValueError(f"{list(columns)}: not all declared in an observer's `columns`") from None
        return lambda: [self._values[i] for i in view]

    def _algorithm(self, algorithm, connections, order, extrapolation, options) -> CouplingAlgorithm:
        if isinstance(algorithm, CouplingAlgorithm):
            if algorithm.slaves is not self.slaves or algorithm.connections != connections:
                raise ConfigurationError(["the algorithm instance was built on other slaves or connections"])
            return algorithm
        if isinstance(algorithm, str):
            if algorithm not in ALGORITHMS:
                raise ConfigurationError([f"unknown algorithm {algorithm!r}; known: {', '.join(ALGORITHMS)}"])
            algorithm = ALGORITHMS[algorithm]
        return algorithm(self.slaves, connections, order, extrapolation, **options)

    def _indicator(self):
        from .indicators import ConnectionDefect, EnergyResidual, StepDoubling
        from .rollback import missing_state_support

        control = self.step_control
        if control is None:
            return ConnectionDefect(self.algorithm)
        problems = []
        if not (isinstance(control.tolerance, (int, float)) and 0 < control.tolerance < 1):
            problems.append(f"tolerance {control.tolerance!r}: expected a number between 0 and 1")
        if (control.step_min is not None and control.step_max is not None
                and control.step_min > control.step_max):
            problems.append(f"step_min {control.step_min!r} s is larger than step_max {control.step_max!r} s")
        fixed = [n for n, s in self.slaves.items() if getattr(s, "fixed_step", False)]
        if fixed:
            problems.append(f"{', '.join(fixed)} declares canHandleVariableCommunicationStepSize=\"false\": "
                            f"its step cannot change, so the step cannot be error-controlled; "
                            f"run without a tolerance")
        if control.indicator == "energy":
            if control.power_bond is None:
                problems.append("error indicator 'energy' needs a power bond (two work outputs)")
            else:
                for inst, var in control.power_bond:
                    try:
                        self.slaves[inst].variable(var)
                    except (KeyError, UnknownVariableError) as e:
                        problems.append(f"power bond: {e}")
        elif control.indicator not in ("connections", "doubling"):
            problems.append(f"error indicator {control.indicator!r}; expected doubling, connections or energy")
        if problems:
            raise ConfigurationError(problems)
        if control.indicator == "energy":
            return EnergyResidual(self.slaves, control.power_bond, self.stop - self.start,
                                  ConnectionDefect(self.algorithm).order)
        if control.indicator == "doubling":
            if not missing_state_support(self.slaves):
                return StepDoubling(self.algorithm, self.stop - self.start, whole=control.check_every > 1,
                                    h_ref=self.step)
            self.warn(f"step doubling needs every FMU's state ({', '.join(missing_state_support(self.slaves))} "
                      f"cannot save it): the connection-defect indicator is used instead")
        return ConnectionDefect(self.algorithm)

    def _watch(self, stats, t: float, h: float, indicator: float) -> None:
        """Book a fixed step of h [s] to t [s]; warn once when its indicator passes FIXED_STEP_WARNING."""
        stats.accept(t, h, indicator)
        if not indicator <= FIXED_STEP_WARNING and not self._warned_indicator:
            self._warned_indicator = True
            c = self.indicator.worst
            self.warn(f"coupling error: at t={format_time(t)} s the value {c.dst_instance}.{c.dst_variable} "
                      f"was given over the step differs from what {c.src_instance}.{c.src_variable} did by "
                      f"{indicator:.3g} of its scale (warning above {FIXED_STEP_WARNING:g}); use a "
                      f"smaller step, input extrapolation or --tolerance")

    def _initialize(self) -> None:
        for slave in self.slaves.values():
            slave.setup(self.start, self.stop)
        for values in (self.parameters, self.start_values):
            for inst, assignments in values.items():
                for name, value in assignments.items():
                    self.slaves[inst].set(name, value)
        for slave in self.slaves.values():
            slave.enter_initialization_mode()
        # Exchanged inside initialization mode, so that an FMU whose initial
        # unknowns depend on its inputs initializes from its sources' values,
        # and once more after it, since exiting may move the outputs.
        self.algorithm.initialize(self.start)
        for slave in self.slaves.values():
            slave.exit_initialization_mode()
        self.algorithm.initialize(self.start)

    def run(self) -> RunResult:
        """Run from start to stop; the result says whether it completed and, if not, why."""
        if self._ran:
            raise RuntimeError("an Execution runs once: its slaves are freed at the end of run()")
        self._ran = True
        wall_start = wallclock.perf_counter()
        grid, algorithm, events, sampler = self.grid, self.algorithm, self.events, self._sampler
        observers = self.observers
        t_end, reason, unexpected, terminated = None, None, None, None
        try:
            self._initialize()
            t = self.time = grid.time(0)
            self._values = sampler.sample(t)
            for observer in observers:
                observer.on_start(self)
            t_end = t
            if self.step_control is not None:
                loop = AdaptiveLoop(self, self.step_control, self.indicator)
                self.stepping = loop.stats
                try:
                    loop.run(wall_start)
                finally:
                    t_end = self.time
            else:
                stats = self.stepping = StepStatistics()
                self._warned_indicator = False
                indicator = self.indicator
                indicator.start(t)
                next_progress = wall_start + PROGRESS_INTERVAL
                tick = grid.start
                for n in range(grid.n_steps):
                    if n in events.due:
                        events.apply(n)
                    next_tick = grid.tick(n + 1)
                    h = (next_tick - tick) / TICKS_PER_SECOND
                    algorithm.step(t, h)
                    t_start, tick, t = t, next_tick, next_tick / TICKS_PER_SECOND
                    self._values = sampler.sample(t)
                    self._watch(stats, t, h, indicator.measure(t_start, h))
                    indicator.accept(t)
                    self.time = t
                    for observer in observers:
                        observer.on_step(t)
                    t_end = t
                    if self.progress is not None and wallclock.perf_counter() >= next_progress:
                        self.progress(t, self.start, self.stop)
                        next_progress = wallclock.perf_counter() + PROGRESS_INTERVAL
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
            for slave in self.slaves.values():
                try:
                    slave.terminate()
                except FmuError as e:
                    reason = str(e) if reason is None or reason == terminated else reason
            status = "completed" if reason is None else "terminated" if reason == terminated else "failed"
            result = RunResult(
                status=status, reason=reason,
                start=self.start, stop=self.stop, t_end=self.start if t_end is None else t_end,
                step=self.step, algorithm=self.algorithm.name, n_steps=self.algorithm.n_steps,
                wall_time=wallclock.perf_counter() - wall_start, counters=self.algorithm.counters,
                stepping=self.stepping.summary() if self.stepping is not None else {})
            if self.step_control is not None:
                result.stepping["tolerance"] = self.step_control.tolerance
                result.stepping["error_indicator"] = self.step_control.indicator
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
