"""Run a validated scenario: instantiate its FMUs, run the execution, write results.csv and summary.json."""
from __future__ import annotations

from pathlib import Path

from .events import Event
from .execution import Execution
from .monitors import DivergenceMonitor, RegionMonitor
from .monolithic import roles
from .plots import FIGURES
from .results import CsvRecorder, Observer, RunResult, write_summary
from .slave import FmuSlave


class ParameterSnapshot(Observer):
    """Observer that reads, after initialization, the value of every parameter each instance really uses."""

    def __init__(self, slaves):
        self.slaves = slaves
        self.values = {}

    def on_start(self, execution):
        """Read every parameter of every slave."""
        for name, slave in self.slaves.items():
            self.values[name] = {p: slave.get(p) for p in slave.parameters}


def run_scenario(sc, out_dir, progress=None) -> RunResult:
    """Run scenario `sc` (from scenario.load) and write its results into out_dir; returns the RunResult."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # Files of an earlier run in the same folder must not pass for this run's results.
    for stale in ["results.csv", "summary.json", *(f"{stem}.png" for stem in FIGURES)]:
        (out / stale).unlink(missing_ok=True)
    slaves = {}
    snapshot = ParameterSnapshot(slaves)
    extra = {
        "scenario": str(sc.path),
        "description": sc.description,
        "extrapolation": sc.extrapolation,
        "algorithm_options": sc.algorithm_options(),
        "instances": {n: {"fmu": str(i.fmu.resolve())} for n, i in sc.instances.items()},
    }
    bridge, not_a_bridge = roles(sc)
    try:
        for name, inst in sc.instances.items():
            slaves[name] = FmuSlave(inst.fmu, name)
        monitors = [DivergenceMonitor()]
        if not not_a_bridge:  # the model-region warnings are the bridge's
            monitors.append(RegionMonitor(bridge["mechanics"], bridge["hydraulics"],
                                          slaves[bridge["mechanics"]]))
        execution = Execution(
            slaves,
            sc.master_connections(),
            algorithm=sc.algorithm, step=sc.step, start=sc.start, stop=sc.stop, order=sc.order,
            extrapolation=sc.extrapolation,
            parameters={n: i.parameters for n, i in sc.instances.items()},
            start_values={n: i.start for n, i in sc.instances.items()},
            events=[Event(*e) for e in sc.events],
            observers=[snapshot, CsvRecorder(out / "results.csv", sc.record), *monitors],
            progress=progress,
            algorithm_options=sc.algorithm_options(),
            step_control=sc.step_control(),
        )
    except Exception as err:  # an FMU that cannot be loaded or set up: fmpy raises many kinds
        for s in slaves.values():
            s.free()
        where = f"instantiating {name}" if name not in slaves else "setting up the execution"
        result = RunResult(status="failed", reason=f"{where}: {err}", start=sc.start, stop=sc.stop,
                           t_end=sc.start, step=sc.step, algorithm=sc.algorithm, n_steps=0, wall_time=0.0)
        write_summary(out / "summary.json", result, extra)
        return result
    result = execution.run()
    for name, values in snapshot.values.items():
        extra["instances"][name]["parameters"] = values
    write_summary(out / "summary.json", result, extra)
    return result
