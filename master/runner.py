"""Run a validated scenario: instantiate its FMUs, run the execution, write results.csv and summary.json."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

from . import slaves as opening
from .events import Event
from .execution import Execution
from .integrators import DEFAULT_RTOL, DEFAULT_SOLVER
from .interrupts import StopOnSignal
from .monitors import DivergenceMonitor
from .results import CsvRecorder, EveryInterval, Observer, OutputError, RunResult, write_summary
from .slave import format_time

MonitorFactory = Callable[..., Sequence[Observer]]
"""`factory(sc, slaves) -> list of observers`: monitors an application adds to every run,
built once the slaves are open (the bridge's region monitor comes in this way)."""


class ParameterSnapshot(Observer):
    """Observer that reads, after initialization, the value of every parameter each instance really uses."""

    def __init__(self, slaves):
        self.slaves = slaves
        self.values = {}

    def on_start(self, execution):
        """Read every parameter of every slave."""
        for name, slave in self.slaves.items():
            self.values[name] = {p: slave.get(p) for p in slave.parameters}


def _events(sc, grid, result):
    """The scenario's events for summary.json: when each is due and acts [s] on the run's `grid`,
    whether it was applied."""
    listed = []
    for t, inst, var, value in sc.events:
        acts = grid.time(grid.index_at_or_after(t))
        # An event acts before the step from its point: a run that failed in that step applied it.
        applied = acts < result.t_end or (acts == result.t_end and result.status == "failed")
        listed.append({"time": t, "acts_at": acts, "variable": f"{inst}.{var}", "value": value,
                       "applied": applied})
    return listed


def _write_summary(out, result, extra):
    try:
        write_summary(out / "summary.json", result, extra)
    except OutputError as err:
        result.output_errors.append(str(err))


def _interrupted(result, interrupts):
    """Report a run that a signal ended as interrupted, whichever call the signal landed in."""
    if interrupts is None or interrupts.received is None:
        return
    at = f"after t={format_time(result.t_end)} s"
    landed = "" if result.reason is None or result.reason.startswith("interrupted") else f" ({result.reason})"
    result.status = "interrupted"
    result.reason = f"interrupted by the user ({interrupts.name}) {at}{landed}"


def run_scenario(sc, out_dir, progress=None, interrupts=None, observers=(), record_interval=None,
                 monitors: Sequence[MonitorFactory] = ()) -> RunResult:
    """Run scenario `sc` (from loader.load) and write its results into out_dir; returns the RunResult.

    With `interrupts` (master/interrupts.py) a first SIGINT or SIGTERM during the run ends it
    at the next communication point, with status 'interrupted'; one before the run starts
    raises KeyboardInterrupt, after freeing whatever was instantiated. `observers` see the
    run as well (an in-memory recorder, say). `record_interval` [s]:
    results.csv gets a row per interval instead of one per communication point (see
    `results.EveryInterval`). `monitors` are MonitorFactory callables whose observers watch
    the run after the built-in DivergenceMonitor; the "regions" of summary.json are gathered
    from every observer that has them. Of an earlier run in out_dir, results.csv and
    summary.json are removed first (a caller that draws figures removes its own).
    """
    return run_into(sc, out_dir, progress, interrupts, observers, record_interval, monitors)[0]


def run_into(sc, out_dir, progress=None, interrupts=None, observers=(),
             record_interval=None, monitors: Sequence[MonitorFactory] = ()) -> tuple[RunResult, dict]:
    """`run_scenario`, returning (RunResult, the summary's other keys)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # Files of an earlier run in the same folder must not pass for this run's results.
    for stale in ("results.csv", "summary.json"):
        (out / stale).unlink(missing_ok=True)
    recorder = CsvRecorder(out / "results.csv", sc.record)
    if record_interval is not None:
        recorder = EveryInterval(recorder, record_interval)
    result, extra = execute(sc, [recorder, *observers], progress, interrupts, monitors)
    extra["record_interval"] = record_interval  # None: a row per communication point
    _write_summary(out, result, extra)
    return result, extra


def execute(sc, observers, progress=None, interrupts=None,
            monitors: Sequence[MonitorFactory] = ()) -> tuple[RunResult, dict]:
    """Run scenario `sc` with `observers` (recorders), writing nothing: (RunResult, the summary's
    other keys). `interrupts` and `monitors` as for run_scenario."""
    slaves = {}
    snapshot = ParameterSnapshot(slaves)
    extrapolation, chosen = sc.run_extrapolation()
    extra = {
        "scenario": str(sc.path),
        "description": sc.description,
        "extrapolation": extrapolation,
        "extrapolation_chosen": chosen,  # why, when rules.run_extrapolation chose it; else None
        "algorithm_options": sc.algorithm_options(),
        "instances": {n: {"fmu": str(i.fmu.resolve()), **({"interface": "model-exchange"} if i.model_exchange else {})}
                      for n, i in sc.instances.items()},
    }
    if sc.groups:
        extra["groups"] = [{"name": g.name, "instances": g.instances, "solver": g.solver or DEFAULT_SOLVER,
                            "rtol": g.rtol if g.rtol is not None else DEFAULT_RTOL} for g in sc.groups]
    grid = sc.grid  # built once, with the scenario (and rebuilt by variant)
    try:
        for name, open_ in opening.openers(sc):  # ME instances and groups: master/slaves.py
            slaves.update(open_())
        watching = [DivergenceMonitor(), *(m for factory in monitors for m in factory(sc, slaves))]
        everyone = [snapshot, *observers, *watching]
        execution = Execution(
            slaves,
            opening.master_connections(sc),
            algorithm=sc.algorithm, grid=grid, order=opening.slave_order(sc),
            extrapolation=extrapolation,
            parameters={n: i.parameters for n, i in sc.instances.items()},
            start_values={n: i.start for n, i in sc.instances.items()},
            events=[Event(*e) for e in sc.events],
            observers=everyone,
            manipulators=[StopOnSignal(interrupts)] if interrupts is not None else [],
            progress=progress,
            algorithm_options=sc.algorithm_options(),
            step_control=sc.step_control(),
        )
    except BaseException as err:  # an FMU that cannot be loaded or set up: fmpy raises many kinds
        for s in slaves.values():
            s.free()
        if not isinstance(err, Exception):
            raise  # Ctrl-C before the run: nothing ran
        if interrupts is not None and interrupts.received is not None:
            raise KeyboardInterrupt from err  # the signal landed in an FMU's instantiation
        where = f"instantiating {name}" if name not in slaves else "setting up the execution"
        result = RunResult(status="failed", reason=f"{where}: {err}", start=sc.start, stop=sc.stop,
                           t_end=sc.start, step=sc.step, algorithm=sc.algorithm, n_steps=0, wall_time=0.0)
        result.warnings[:0] = sc.warnings  # a strict-validation warning may say why it failed
        return result, extra
    if interrupts is not None:
        with interrupts.deferred():
            result = execution.run()
    else:
        result = execution.run()
    _interrupted(result, interrupts)
    result.warnings[:0] = sc.warnings
    for name, values in snapshot.values.items():
        if name in extra["instances"]:  # not a group: its members are listed
            extra["instances"][name]["parameters"] = values
    extra["initialization"] = execution.initialization
    extra["events"] = _events(sc, grid, result)
    extra["regions"] = [r for o in everyone for r in getattr(o, "regions", [])]
    return result, extra
