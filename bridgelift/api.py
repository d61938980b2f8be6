"""The Python API, in FMPy's style: `simulate` a scenario through the master, or solve its `reference`.

Both return a `Result`: `.data`, a numpy structured array (`time`, then one field
`<instance>.<variable>` per recorded variable, the rows `results.csv` would have),
`.summary` (what `summary.json` holds), `.warnings`, `.to_dataframe()`. With `out=None`
nothing is written to disk; with `out=DIR` the same files as `bridgelift run` (or
`bridgelift reference`) are written, figures aside. The `bridgelift` command is built on
these two functions.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

from bridgelift import monolithic
from bridgelift.catalogue import BUILTIN
from bridgelift.master import loader, rules, runner, scenario as scenario_mod
from bridgelift.master.results import ArrayRecorder, EveryInterval, RunResult, summary as summary_of
from bridgelift.master.variant import variant
from bridgelift.monitors import region_monitors


@dataclass
class Result:
    """One run: its rows (`data`), its summary (`summary`, the content of summary.json) and `run_result`."""

    data: object
    """numpy structured array: field `time` [s], then `<instance>.<variable>` [SI] per recorded variable
    (None from `simulate(..., keep_data=False)`)."""
    summary: dict
    run_result: RunResult

    @property
    def status(self) -> str:
        """'completed', 'failed', 'terminated' (an FMU asked to end the run) or 'interrupted'
        (SIGINT or SIGTERM, with `interrupts`)."""
        return self.run_result.status

    @property
    def ok(self) -> bool:
        """True if the run reached the stop time."""
        return self.run_result.ok

    @property
    def reason(self) -> str | None:
        """Why the run failed (None when it completed)."""
        return self.run_result.reason

    @property
    def warnings(self) -> list[str]:
        """What the run's monitors noticed, each with its time (an unstable coupling, p1 < 0, ...)."""
        return list(self.run_result.warnings)

    def to_dataframe(self):
        """`data` as a pandas DataFrame (pandas must be installed)."""
        try:
            import pandas
        except ImportError:
            raise ImportError("Result.to_dataframe() needs pandas: pip install pandas") from None
        return pandas.DataFrame(self.data)


def prepare(scenario, fmu_dir=None, parameters=None, **settings):
    """The checked scenario to run: a path is loaded with the settings, a loaded Scenario copied with them."""
    if isinstance(scenario, scenario_mod.Scenario):
        return variant(scenario, parameters=parameters, **settings)
    sc = loader.load(scenario, fmu_dir, catalogue=BUILTIN, **settings)
    return variant(sc, parameters=parameters)


def _as_json(result, extra):
    """The summary exactly as summary.json holds it (paths and such as strings)."""
    return json.loads(json.dumps(summary_of(result, extra), default=str))


def simulate(scenario, *, step=None, stop=None, algorithm=None, extrapolation=None, parameters=None,
             out=None, fmu_dir=None, progress=None, iteration_tolerance=None, max_iterations=None,
             acceleration=None, interrupts=None, record_interval=None, tolerance=None, step_min=None,
             step_max=None, check_every=None, keep_data=True) -> Result:
    """Co-simulate `scenario` (a TOML or SSP path, or a Scenario from `bridgelift.master.loader.load`).

    `step` [s], `stop` [s], `algorithm` ('jacobi', 'gauss-seidel', 'iterative-jacobi',
    'iterative-gauss-seidel'), `extrapolation` (0, 1, 2) and the iterative algorithms'
    `iteration_tolerance`, `max_iterations` and `acceleration`, and the error-controlled
    step's `tolerance`, `step_min`, `step_max` [s] and `check_every` override the scenario's; `parameters` ({"hydraulics.Q1": 5e-4, ...}, SI) are set on
    the instances before initialization. `out` is a folder for results.csv and summary.json
    (None: nothing written); `fmu_dir` is where built-in FMUs are built; `progress(t, start,
    stop)` is called about twice a second; with `interrupts` (an entered
    `bridgelift.master.interrupts.Interrupts`) a SIGINT or SIGTERM ends the run at the next
    communication point, with status 'interrupted'. `record_interval` [s] keeps a row per
    interval instead of one per communication point (`bridgelift.master.results.EveryInterval`),
    in the result and in results.csv. `keep_data=False` (with `out`) writes the rows to
    results.csv alone and leaves `data` None: memory then does not grow with the run's length
    (what `bridgelift run` does). Raises ScenarioError, listing every problem, for
    bad input; a run that fails mid-way returns its rows so far and says why (`reason`).
    """
    sc = prepare(scenario, fmu_dir, parameters, step=step, stop=stop, algorithm=algorithm,
                 extrapolation=extrapolation, iteration_tolerance=iteration_tolerance,
                 max_iterations=max_iterations, acceleration=acceleration, tolerance=tolerance,
                 step_min=step_min, step_max=step_max, check_every=check_every)
    if (problems := rules.record_interval(record_interval, "record_interval")):
        raise scenario_mod.ScenarioError(sc.path, problems)
    if not keep_data and out is None:
        raise ValueError("simulate: keep_data=False needs an output folder `out` for the rows")
    memory = ArrayRecorder(sc.record) if keep_data else None
    kept = [] if memory is None else [memory if record_interval is None else EveryInterval(memory, record_interval)]
    if out is None:
        result, extra = runner.execute(sc, kept, progress, interrupts, monitors=[region_monitors])
        extra["record_interval"] = record_interval
    else:
        result, extra = runner.run_into(sc, out, progress, interrupts, observers=kept,
                                        record_interval=record_interval, monitors=[region_monitors])
    return Result(None if memory is None else memory.data(), _as_json(result, extra), result)


def reference(scenario, *, step=None, stop=None, parameters=None, rtol=1e-10, atol=1e-10, out=None,
              fmu_dir=None, progress=None, interrupts=None) -> Result:
    """Solve `scenario`'s coupled equations as one system: the same rows as `simulate`.

    A bridge of the built-in models is solved from their Python functions (scipy DOP853;
    Radau for HydraulicsCounterbalance; `rtol`, `atol`); a scenario whose instances all offer
    Model Exchange is integrated by the master as one strongly coupled group (CVode at `rtol`;
    `progress` and `interrupts` as for `simulate`); any other raises ScenarioError.
    `step` [s] is the output interval (default: the scenario's communication step); the rest
    as for `simulate`.
    """
    sc = prepare(scenario, fmu_dir, parameters, step=step, stop=stop)
    if monolithic.reference_kind(sc) == monolithic.MODEL_EXCHANGE:
        result, data, extra = monolithic.solve_model_exchange(sc, rtol, out, progress, interrupts)
        return Result(data, _as_json(result, extra), result)
    result, data, extra = monolithic.solve_scenario(sc, rtol, atol, out)
    if out is not None:
        monolithic.write_reference(out, result, data, extra)
    return Result(data, _as_json(result, extra), result)
