"""Coupling-error studies: every (algorithm, extrapolation order, step) of a scenario against its reference.

`run_study` runs the combinations on the Dask engine of `bridgelift sweep` (master/engine.py:
a local cluster of worker processes, or an existing cluster's scheduler; each run a plain
`bridgelift.simulate` whose results.csv and summary.json come back into its own folder),
compares every run with the monolithic reference at the run's own communication points,
and writes:

- `study.csv`: one row per run (see COLUMNS), written as runs finish, so a study that is
  stopped keeps what it measured;
- `study.json`: per (algorithm, extrapolation) the observed order of the max psi error,
  fitted on the stable steps, and the largest stable step; per (algorithm, extrapolation)
  of the error-controlled runs (`tolerances`), the error at each tolerance and whether it
  falls with the tolerance;
- `error_vs_step.png`, `error_vs_wall.png`, `energy_residual.png`.

An error-controlled run (a tolerance; its step is then the first step) has non-uniform
communication points: it is compared with the reference solved at its own times.

The reference (`bridgelift.monolithic.reference_kind`) is the built-in bridge's Python
functions solved as one ODE; for a scenario whose FMUs all offer Model Exchange, the master's
integration of them as one strongly coupled group at `rtol` (`ModelExchangeReference`); or,
with `reference=ReferenceFile(...)`, a CSV from elsewhere (another tool, a paper:
`master.compare.read_reference`). Against the latter two every run is compared at its own
points, the reference interpolated linearly onto them; the table then has the errors of each
compared column (`max_<instance>.<variable>`, ...) and the orders are fitted on the first two
(`headline` in study.json). When every FMU offers both Co-Simulation and Model Exchange, each
combination runs both ways (`interfaces`): the FMUs' own solvers, and each instance integrated
by the master on its own (master/groups.py), so the study shows the coupling error of both.

A run is stable when it completed without the master's divergence warning (see
`monitors.DivergenceMonitor`). A failed or diverging run is a row of the table, never an
abort of the study.
"""
from __future__ import annotations

import csv
import dataclasses
import functools
import json
import math
import os
import tempfile
import time as wallclock
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridgelift import coupled, monolithic
from bridgelift.api import simulate
from bridgelift.catalogue import BUILTIN
from bridgelift.master import loader
from bridgelift.master.compare import CompareError, differences, read_reference
from bridgelift.master.engine import Engine, materialize, pack
from bridgelift.master.interrupts import Interrupts
from bridgelift.master.resultsfile import read_results
from bridgelift.master.rules import INTERFACES
from bridgelift.master.scenario import ScenarioError
from bridgelift.master.slave import declared_unit
from bridgelift.master.variant import variant

#: Compared variables: (column suffix, which instance role).
VARIABLES = (("psi", "mechanics"), ("psi_dot", "mechanics"), ("F_n", "hydraulics"),
             ("p1", "hydraulics"), ("q", "mechanics"), ("y", "mechanics"), ("phi", "mechanics"))
#: The bridge's headline variables: the orders are fitted on their max errors, the figures show the first.
BRIDGE_HEADLINE = ("psi", "p1")


def table_columns(keys, energy=True, interfaces=False):
    """study.csv's columns for the compared `keys` (max_<key>, rms_<key>, end_<key>), with the
    interface energy residual's when `energy`, and an `interface` column when `interfaces`."""
    return (["algorithm", *(["interface"] if interfaces else []), "extrapolation", "step", "tolerance", "status",
             "stable", "steps", "steps_rejected", "step_mean", "iterations", "error_indicator_max", "wall_time"]
            + [f"{kind}_{v}" for v in keys for kind in ("max", "rms", "end")]
            + (["energy_residual_max", "energy_residual_end", "work_end"] if energy else [])
            + ["t_end", "compared_to", "reason"])


#: study.csv's columns for the bridge against its own reference.
COLUMNS = table_columns([v for v, _ in VARIABLES])


@dataclass(frozen=True)
class ReferenceFile:
    """A reference CSV from elsewhere: its path, its time column [s], {run column: its column}
    for columns named otherwise, and the header lines above its column names."""

    path: Path
    time: str = "time"
    mapping: tuple = ()  # ((run column, reference column), ...)
    skip: int = 0


@dataclass(frozen=True)
class Combination:
    """One run of a study: coupling algorithm, extrapolation order, communication step [s]
    (the first step when `tolerance`, of the error-controlled step, is set)."""

    algorithm: str
    extrapolation: int
    step: float
    tolerance: float | None = None
    interface: str | None = None  # every instance's, when set; else as the scenario says

    @property
    def folder(self) -> str:
        """Name of the run's output folder."""
        tol = "" if self.tolerance is None else f"_tol{self.tolerance!r}"
        interface = "" if self.interface is None else f"_{self.interface}"
        return f"{self.algorithm}_x{self.extrapolation}_h{self.step!r}{tol}{interface}"


def _run_one(shipped, combination, rtol=None):
    """Task: run one combination of the shipped scenario, ME instances at `rtol` unless they set
    theirs; (summary dict, {file name: bytes}) or (None, error text)."""
    try:
        sc = with_interface(materialize(shipped), combination.interface, rtol)
        with tempfile.TemporaryDirectory(prefix="bridgelift-study-") as tmp:
            simulate(sc, step=combination.step, algorithm=combination.algorithm,
                     extrapolation=combination.extrapolation, tolerance=combination.tolerance, out=tmp)
            files = {p.name: p.read_bytes() for p in Path(tmp).iterdir() if p.is_file()}
        return json.loads(files["summary.json"]), files
    except Exception:  # reported in the table, with its traceback's last line
        return None, traceback.format_exc(limit=3).strip().splitlines()[-1]


def with_interface(sc, interface, rtol=None):
    """Scenario `sc` with every instance run through `interface` ("co-simulation", or
    "model-exchange": each integrated by the master on its own, no groups, at its own rtol or
    else `rtol`); `sc` itself for None."""
    if interface is None:
        return sc
    instances = {n: dataclasses.replace(i, interface=interface, rtol=i.rtol if i.rtol is not None else rtol)
                 for n, i in sc.instances.items()}
    return dataclasses.replace(sc, instances=instances, groups=[])


def default_interfaces(sc):
    """Both interfaces when every FMU of `sc` offers Co-Simulation and Model Exchange, else
    (None,): the runs as the scenario says."""
    both = all(i.model_description.coSimulation is not None and i.model_description.modelExchange is not None
               for i in sc.instances.values())
    return tuple(INTERFACES) if both else (None,)


def compare(results, ref, roles):
    """Errors of a run's results (columns) against the reference outputs at the same times: a row dict.

    Both may have stopped early; they are compared over the times both reached.
    """
    n = min(len(results["time"]), len(ref["psi"]))
    row = {"compared_to": float(results["time"][n - 1]) if n else None}
    for var, role in VARIABLES:
        column = f"{roles[role]}.{var}"
        if column not in results or n == 0:
            continue
        err = np.abs(results[column][:n] - ref[var][:n])
        row.update({f"max_{var}": float(np.max(err)), f"rms_{var}": float(np.sqrt(np.mean(err ** 2))),
                    f"end_{var}": float(err[-1])})
    return {**row, **energy_residual(results, roles, n)}


def energy_residual(results, roles, n=None):
    """The bridge's interface energy residual W_n - W_psi [J] over a run's first n rows (all when
    None): {energy_residual_max, energy_residual_end, work_end}, {} without the two works."""
    w_n, w_psi = (f"{roles['hydraulics']}.W_n", f"{roles['mechanics']}.W_psi")
    n = len(results["time"]) if n is None else n
    if w_n not in results or w_psi not in results or not n:
        return {}
    residual = results[w_n][:n] - results[w_psi][:n]
    return {"energy_residual_max": float(np.max(np.abs(residual))),
            "energy_residual_end": float(residual[-1]), "work_end": float(results[w_n][n - 1])}


def compare_columns(results, ref):
    """Errors of a run's results (columns) against reference columns of the same names at the
    run's own points within the time both cover, the reference interpolated linearly onto them:
    a row dict of max_<name>, rms_<name>, end_<name> (absolute) and compared_to [s]."""
    try:
        stats, (t, _), _ = differences(results, ref, at_run=True)
    except CompareError:  # no time in common (a run or reference that failed at once): nothing compared
        return {"compared_to": None}
    row = {"compared_to": float(t[-1])}
    for name, s in stats.items():
        row.update({f"max_{name}": s["max"], f"rms_{name}": s["rms"], f"end_{name}": abs(s["end"])})
    return row


class BridgeReference:
    """The built-in bridge's monolithic reference (its Python functions, scipy), solved at each
    step's communication points (once per step) or at an error-controlled run's own times."""

    keys = [v for v, _ in VARIABLES]
    headline = BRIDGE_HEADLINE
    energy = True

    def __init__(self, base, rtol, progress):
        self.base, self.rtol, self.progress = base, rtol, progress
        self.instances = monolithic.problem(base).instances  # ScenarioError for another scenario
        self.by_step = {}
        self.description = f"monolithic (the bridge's equations, scipy, rtol {rtol:g})"

    def row(self, c, results):
        """The errors of combination c's results against the reference: a row dict."""
        if c.tolerance is not None:  # its own communication points
            ref = _reference(self.base, c.step, self.rtol, self.progress, times=results["time"])
        else:
            if c.step not in self.by_step:
                self.by_step[c.step] = _reference(self.base, c.step, self.rtol, self.progress)
            ref = self.by_step[c.step]
        return compare(results, ref, self.instances)


#: An error-controlled run of a Model Exchange study is compared with the reference at this
#: fraction of the finest step, interpolated linearly at the run's points: the interpolation
#: error, |x''| h^2 / 8, is then 64 times below that at the finest step (1e-8 m for the
#: two-mass oscillator's x1 from 1 ms).
REFINEMENT = 8


class ModelExchangeReference:
    """The monolithic reference of a scenario whose FMUs all offer Model Exchange: them as one
    strongly coupled group at `rtol` (`monolithic.solve_model_exchange`), at each step's
    communication points (once per step); an error-controlled run is compared with the one at
    the finest step / REFINEMENT, interpolated linearly at its points (`compare_columns`)."""

    energy = False

    def __init__(self, base, rtol, progress, steps):
        self.base, self.rtol, self.progress, self.finest = base, rtol, progress, min(steps) / REFINEMENT
        self.keys = [f"{i}.{v}" for i, v in base.record
                     if base.instances[i].variables[v].type in ("Real", "Float64", "Float32")]
        if not self.keys:
            raise ScenarioError(base.path, ["[record]: no Real variable to compare with the reference"])
        self.headline = tuple(self.keys[:2])
        self.by_step = {}
        self.description = f"monolithic (every FMU through Model Exchange as one group, rtol {rtol:g})"
        self.wall_time = 0.0

    def columns(self, step):
        """The reference's columns at the communication points of `step` [s] (up to where it got)."""
        if step not in self.by_step:
            t0 = wallclock.perf_counter()
            result, data, _ = monolithic.solve_model_exchange(variant(self.base, step=step), self.rtol)
            self.wall_time += wallclock.perf_counter() - t0
            if not result.ok:
                self.progress(f"  reference for step {step:g} s: {result.reason}; runs are compared up to "
                              f"t={result.t_end:g} s")
            self.by_step[step] = {name: np.asarray(data[name], float) for name in ["time", *self.keys]}
        return self.by_step[step]

    def row(self, c, results):
        """The errors of combination c's results against the reference: a row dict."""
        return compare_columns(results, self.columns(c.step if c.tolerance is None else self.finest))


class FileReference:
    """A reference CSV from elsewhere (`ReferenceFile`), read once; every run is compared with it
    at the run's own points (`compare_columns`)."""

    def __init__(self, base, reference):
        names = ["time"] + [f"{i}.{v}" for i, v in base.record]
        self.columns = read_reference(reference.path, names, time=reference.time,
                                      mapping=dict(reference.mapping), skip=reference.skip)
        self.keys = [n for n in names if n in self.columns and n != "time"]
        self.roles, problems = monolithic.roles(base)
        self.energy = not problems  # a bridge: its energy residual is the run's own
        # A bridge's headline stays psi and p1 when the file has them.
        bridge = tuple(f"{self.roles[role]}.{v}" for v, role in VARIABLES if v in BRIDGE_HEADLINE) if self.energy else ()
        self.headline = bridge if bridge and set(bridge) <= set(self.keys) else tuple(self.keys[:2])
        self.description = f"the file {reference.path}"

    def row(self, c, results):
        """The errors of combination c's results against the file: a row dict."""
        row = compare_columns(results, self.columns)
        return {**row, **(energy_residual(results, self.roles) if self.energy else {})}


def fit_order(steps, errors):
    """Least-squares slope of log(error) against log(step): the observed order (None if < 2 points)."""
    pts = [(math.log(h), math.log(e)) for h, e in zip(steps, errors) if e > 0 and math.isfinite(e)]
    if len(pts) < 2:
        return None
    x, y = np.array(pts).T
    return float(np.polyfit(x, y, 1)[0])


def iterations(counters):
    """Total coupling iterations from an algorithm's counters (None for a non-iterative one)."""
    for key in ("iterations_total", "n_iterations", "iterations"):
        if isinstance(counters.get(key), (int, float)):
            return counters[key]
    return None


def _pair(r):
    """A row's (algorithm, extrapolation) and, in a study of interfaces, its interface first."""
    return (r["algorithm"], r["extrapolation"]) if r.get("interface") is None else (
        r["interface"], r["algorithm"], r["extrapolation"])


def _pair_keys(key):
    return dict(zip(("algorithm", "extrapolation") if len(key) == 2 else ("interface", "algorithm", "extrapolation"),
                    key))


def summarize_adaptive(rows, headline=BRIDGE_HEADLINE):
    """Per (algorithm, extrapolation) of the error-controlled rows: tolerances, max errors of
    headline[0], monotone or not."""
    h = f"max_{headline[0]}"
    pairs = {}
    for r in rows:
        if r.get("tolerance") is not None and h in r:
            pairs.setdefault(_pair(r), []).append(r)
    out = []
    for key, rs in sorted(pairs.items()):
        rs = sorted(rs, key=lambda r: -r["tolerance"])
        out.append({**_pair_keys(key), "tolerances": [r["tolerance"] for r in rs],
                    h: [r[h] for r in rs], "steps": [r.get("steps") for r in rs],
                    "monotone": all(a[h] > b[h] for a, b in zip(rs, rs[1:]))})
    return out


def summarize(rows, headline=BRIDGE_HEADLINE):
    """Per (algorithm, extrapolation): observed order of each headline variable's max error
    (order_<name>) on the stable steps, and the largest stable step."""
    pairs = {}
    for r in rows:
        if r.get("tolerance") is None:
            pairs.setdefault(_pair(r), []).append(r)
    first = f"max_{headline[0]}"
    out = []
    for key, rs in sorted(pairs.items()):
        rs = sorted(rs, key=lambda r: r["step"])
        # Only runs compared over their whole time span are fitted (the reference may have stopped early).
        fitted = [r for r in rs if r["stable"] and first in r and r["compared_to"] == r["t_end"]]
        out.append({**_pair_keys(key),
                    **{f"order_{h}": fit_order([r["step"] for r in fitted], [r[f"max_{h}"] for r in fitted])
                       for h in headline},
                    "fitted_steps": [r["step"] for r in fitted],
                    "largest_stable_step": max((r["step"] for r in rs if r["stable"]), default=None),
                    "unstable_steps": [r["step"] for r in rs if not r["stable"]],
                    "monotone": all(a[first] < b[first] for a, b in zip(fitted, fitted[1:]))})
    return out


class _Table:
    """study.csv, one row appended (and flushed) per finished run."""

    def __init__(self, path, columns=COLUMNS):
        self.path, self.columns = path, columns
        self.rows = []
        with open(path, "w", newline="") as fh:
            csv.writer(fh).writerow(columns)

    def add(self, row):
        self.rows.append(row)
        with open(self.path, "a", newline="") as fh:
            csv.writer(fh).writerow([_cell(row.get(c)) for c in self.columns])

    def rewrite_sorted(self):
        self.rows.sort(key=lambda r: (r.get("interface") or "", r["algorithm"], r["extrapolation"],
                                      r.get("tolerance") or 0.0, r["step"]))
        with open(self.path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            for row in self.rows:
                w.writerow([_cell(row.get(c)) for c in self.columns])


def _cell(value):
    if value is None:
        return ""
    return repr(value) if isinstance(value, float) else value


def _keep_files(outcome, folder):
    """Write the files a task returned with its summary into `folder`."""
    if isinstance(outcome, BaseException) or outcome[0] is None:
        return
    folder.mkdir(parents=True, exist_ok=True)
    for name, blob in outcome[1].items():
        (folder / name).write_bytes(blob)


def _row(c, outcome, out, reference):
    """The study.csv row of combination c from its task's outcome, compared with `reference`
    (a BridgeReference, FileReference, ...); never raises for a bad run."""
    row = {"algorithm": c.algorithm, "extrapolation": c.extrapolation, "step": c.step, "tolerance": c.tolerance,
           "interface": c.interface}
    if isinstance(outcome, BaseException):  # the worker process itself died (KilledWorker, ...)
        summary, error = None, f"{type(outcome).__name__}: {outcome}"
    else:
        summary, error = outcome
    if summary is None:
        row.update(status="error", stable=False, reason=error)
        return row
    warnings = summary.get("warnings") or []
    unstable = [w for w in warnings if w.startswith("coupling looks unstable")]
    row.update(status=summary["status"], steps=summary.get("steps_accepted", summary["steps"]),
               steps_rejected=summary.get("steps_rejected"), step_mean=summary.get("step_mean"),
               iterations=iterations(summary.get("counters") or {}),
               error_indicator_max=summary.get("error_indicator_max"), wall_time=summary["wall_time"],
               t_end=summary["t_end"], reason=summary["reason"] or "; ".join(unstable) or None,
               stable=summary["status"] == "completed" and not unstable)
    try:
        results = read_results(out / "runs" / c.folder / "results.csv")
    except (OSError, ValueError, StopIteration):  # failed before its first row: nothing to compare
        return row
    row.update(reference.row(c, results))
    return row


def _reference(base, step, rtol, progress, times=None):
    """Reference outputs of the loaded scenario `base` at the communication points of `step` [s],
    or at `times` [s] (up to where the solver got)."""
    p = monolithic.problem(variant(base, step=step), times=times)
    try:
        states = coupled.solve(p.parameters, p.t, rtol=rtol, model=p.model, changes=p.changes)
    except coupled.ReferenceFailure as err:
        progress(f"  reference for step {step:g} s: {err}; runs are compared up to t={err.t_end:g} s")
        states = err.partial
    return monolithic.outputs(states, p.parameters, p.model)


def run_study(path, *, steps, algorithms, orders, out, stop=None, jobs=None, fmu_dir=None, rtol=1e-10,
              progress=print, scheduler=None, tolerances=(), engine=None, reference=None, interfaces=None):
    """Run every combination of `algorithms` x `orders` x `steps` [s] of scenario `path` into `out`,
    and, for each tolerance in `tolerances`, every `algorithms` x `orders` error-controlled
    from the first of `steps`.

    `stop` [s] overrides the scenario's stop time; `jobs` is the number of worker processes
    of the local cluster (default: the CPUs), `scheduler` the address of an existing Dask
    cluster to run on instead; `engine`, a started `master.engine.Engine`, runs them instead
    of one started (and closed) here, so that studies in a row start their cluster once;
    `rtol` is the reference's tolerance; `reference`, a `ReferenceFile`, is a reference CSV
    from elsewhere to compare with instead (CompareError, nothing run, if it cannot be read);
    `interfaces` ("co-simulation", "model-exchange") runs every combination with each
    (default: both when every FMU offers both, else as the scenario says).
    Returns (rows, summary). The scenario is checked first (ScenarioError, nothing run) and,
    without `reference`, must have a monolithic reference (`monolithic.reference_kind`). SIGINT (Ctrl-C) or
    SIGTERM once the scenario is checked stops it: no new run starts, the rows so far are
    kept and study.json says `interrupted`.
    """
    out = Path(out)
    base = loader.load(path, fmu_dir, catalogue=BUILTIN, stop=stop)  # also builds the built-in FMUs, once
    if reference is not None:
        compared = FileReference(base, reference)
    elif monolithic.reference_kind(base) == monolithic.BRIDGE:
        compared = BridgeReference(base, rtol, progress)
    else:
        compared = ModelExchangeReference(base, rtol, progress, steps)
    interfaces = tuple(interfaces or default_interfaces(base))
    missing = [f"--interfaces {i}: [fmus.{n}] {inst.fmu.name} does not offer it" for i in interfaces if i
               for n, inst in base.instances.items()
               if (inst.model_description.modelExchange if i == "model-exchange" else
                   inst.model_description.coSimulation) is None]
    if missing:
        raise ScenarioError(base.path, missing)
    # SIGINT and SIGTERM from here on only set `received` (nothing is cut half-way, the
    # cluster's start included); the loop then stops and the rows so far are kept.
    with Interrupts() as interrupts, interrupts.deferred():
        # Started first: a scheduler that does not answer leaves the folder as it was.
        own = engine is None
        engine = Engine(scheduler, jobs or os.cpu_count() or 1).start() if own else engine
        try:
            return _run_combinations(path, base, compared, steps, algorithms, orders, out, rtol, progress,
                                     tolerances, interrupts, engine, interfaces)
        finally:
            if own:
                engine.close()


def _run_combinations(path, base, reference, steps, algorithms, orders, out, rtol, progress, tolerances,
                      interrupts, engine, interfaces=(None,)):
    """run_study's runs, table, summary and figures on the started `engine` once the scenario is checked."""
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("study.csv", "study.json", "error_vs_step.png", "error_vs_wall.png", "energy_residual.png"):
        (out / stale).unlink(missing_ok=True)
    # Each combination once: two runs of the same one would write into the same folder.
    combinations = list(dict.fromkeys(
        [Combination(a, k, h, None, i) for i in interfaces for a in algorithms for k in orders for h in steps]
        + [Combination(a, k, steps[0], tol, i) for i in interfaces for a in algorithms for k in orders
           for tol in tolerances]))
    interfaces = any(c.interface is not None for c in combinations)
    table = _Table(out / "study.csv", table_columns(reference.keys, reference.energy, interfaces))
    headline = reference.headline
    first = f"max_{headline[0]}"
    t0 = wallclock.perf_counter()
    progress(f"study of {base.path}: {len(combinations)} runs {engine.describe()} -> {out}")
    # Workers get the FMUs with the scenario; each run's files come back into its folder.
    # ME instances integrated one by one at the reference's rtol: their error is then the coupling's.
    outcomes = engine.map(functools.partial(_run_one, rtol=rtol), engine.share(pack(base)), combinations,
                          stop=lambda: interrupts.received is not None)
    interrupted = False
    try:
        for done, (index, outcome) in enumerate(outcomes, 1):
            c = combinations[index]
            _keep_files(outcome, out / "runs" / c.folder)
            row = _row(c, outcome, out, reference)
            table.add(row)
            err = row.get(first)
            how = f"h={c.step:<8g}" if c.tolerance is None else f"tol={c.tolerance:<6g}"
            progress(f"  [{done}/{len(combinations)}] {c.algorithm:12s} x{c.extrapolation} {how} "
                     f"{'' if c.interface is None else c.interface + ' '}"
                     f"{row['status']:9s} {'stable' if row['stable'] else 'UNSTABLE':8s} "
                     f"max {headline[0]} err {'-' if err is None else f'{err:.2e}'}"
                     f"{' rad' if headline == BRIDGE_HEADLINE else ''}, {row.get('wall_time') or 0:.2f} s")
    except KeyboardInterrupt:  # a second signal
        interrupted = True
    finally:
        outcomes.close()
    table.rewrite_sorted()
    summary = summarize(table.rows, headline)
    plot_study(table.rows, out, title=base.path.stem, headline=headline[0], energy=reference.energy,
               unit="rad" if headline == BRIDGE_HEADLINE else column_unit(base, headline[0]))
    # A signal up to here (the figures included) is this study's interruption, never lost.
    if interrupted or interrupts.received is not None:
        interrupted = True
        progress(f"  interrupted ({interrupts.name or 'SIGINT (Ctrl-C)'}): {len(table.rows)} of "
                 f"{len(combinations)} runs in the table; the rest cancelled")
    (out / "study.json").write_text(json.dumps(
        {"scenario": str(path), "reference": reference.description, "reference_rtol": rtol,
         "reference_wall_time": getattr(reference, "wall_time", None),
         "headline": list(headline), "wall_time": wallclock.perf_counter() - t0,
         "interrupted": interrupted, "pairs": summary, "adaptive": summarize_adaptive(table.rows, headline)},
        indent=2) + "\n")
    return table.rows, summary


def pareto_front(rows, key="max_psi"):
    """The rows no other row beats in both wall time and `key` (an error), by wall time."""
    front, best = [], math.inf
    for r in sorted(rows, key=lambda r: (r["wall_time"], r[key])):
        if r[key] < best:
            front.append(r)
            best = r[key]
    return front


#: Line style, marker, its size [pt] and whether it is hollow, of each extrapolation order:
#: markers of falling size, so that orders whose curves coincide (the iterative algorithms
#: converge to one) all stay visible.
ORDER_STYLES = {0: ("-", "o", 9, True), 1: ("--", "s", 6.5, True), 2: (":", "^", 4.5, False)}


def _series(r):
    """What a row's curve is named by in the figures: its algorithm, and its interface in a
    study of interfaces."""
    return r["algorithm"] if r.get("interface") is None else f"{r['algorithm']}, {r['interface']}"


def _algorithm_colours(algorithms):
    """One colour per algorithm, the same in every figure of a study."""
    palette = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive")
    return {alg: palette[k % len(palette)] for k, alg in enumerate(sorted(algorithms))}


def _log_ticks(axis, lo, hi, fmt=None):
    """Log-axis ticks whose labels do not run together: decades only over more than two decades,
    else 1, 2 and 5 of each; no labels on the minor ticks. `fmt(value)`: the label (default: 10^n)."""
    from matplotlib.ticker import FuncFormatter, LogFormatterSciNotation, LogLocator, NullFormatter

    decades = math.log10(hi / lo) if lo > 0 and hi > lo else 0.0
    subs = (1.0,) if decades > 2 else (1.0, 2.0, 5.0)
    axis.set_major_locator(LogLocator(base=10, subs=subs, numticks=12))
    axis.set_major_formatter(FuncFormatter(lambda v, _: fmt(v)) if fmt else LogFormatterSciNotation(
        labelOnlyBase=False))
    axis.set_minor_formatter(NullFormatter())


def _ms(value):
    return f"{value * 1e3:g}"


def _style(k, colour):
    """Line2D keywords of extrapolation order k in `colour`."""
    line, marker, size, hollow = ORDER_STYLES.get(k, ("-.", "D", 4, False))
    return {"ls": line, "marker": marker, "ms": size, "color": colour, "mfc": "none" if hollow else colour,
            "mew": 1.3}


def error_figure(rows, xkey, ykey, ylabel, title=""):
    """Figure of `ykey` against `xkey` ("step" [s] or "wall_time" [s]) of a study's rows.

    Against the step: small multiples, one panel per algorithm in its colour (the others in
    grey behind it), one style per extrapolation order. Against wall time: one panel, with
    the error-controlled runs and the Pareto front. The legend is outside the panels; red x:
    an unstable run."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    pairs, adaptive = {}, {}
    for r in rows:
        if ykey in r and r.get(ykey) is not None and r.get(xkey):
            (pairs if r.get("tolerance") is None else adaptive).setdefault(
                (_series(r), r["extrapolation"]), []).append(r)
    pairs = {key: sorted(rs, key=lambda r: r["step"]) for key, rs in sorted(pairs.items())}
    algorithms = sorted({alg for alg, _ in pairs} | {alg for alg, _ in adaptive})
    colours = _algorithm_colours(algorithms)
    panels = algorithms if xkey == "step" and len(algorithms) > 1 else [None]
    cols = min(2, len(panels))
    nrows = math.ceil(len(panels) / cols)
    single = panels == [None]
    fig = Figure(figsize=(10.0, 5.0) if single else (4.3 * cols + 2.6, 3.4 * nrows + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, cols, squeeze=False, sharex=True, sharey=True)
    xs = [r[xkey] for rs in [*pairs.values(), *adaptive.values()] for r in rs]
    ys = [r[ykey] for rs in [*pairs.values(), *adaptive.values()] for r in rs if r[ykey] > 0]
    for ax, panel in zip(axes.flat, panels):
        for (alg, k), rs in pairs.items():
            if panel is not None and alg != panel:
                ax.loglog([r[xkey] for r in rs], [r[ykey] for r in rs], ls=_style(k, None)["ls"], color="0.82",
                          lw=1, zorder=1)
                continue
            ax.loglog([r[xkey] for r in rs], [r[ykey] for r in rs], **_style(k, colours[alg]), lw=1.4,
                      label=f"{alg}, extrapolation {k}", zorder=3)
            bad = [r for r in rs if not r["stable"]]
            if bad:
                ax.loglog([r[xkey] for r in bad], [r[ykey] for r in bad], "x", color="red", ms=10, mew=2, zorder=4)
        if panel is not None:
            ax.set_title(panel, fontsize=10, color=colours[panel])
        ax.grid(True, which="major", alpha=0.35)
        ax.grid(True, which="minor", alpha=0.12)
        if ax in axes[-1]:
            ax.set_xlabel("communication step [ms]" if xkey == "step" else "wall time [s]")
        if ax in axes[:, 0]:
            ax.set_ylabel(ylabel)
    ax = axes.flat[0]
    if xkey == "wall_time":
        for (alg, k), rs in sorted(adaptive.items()):
            rs = sorted(rs, key=lambda r: -r["tolerance"])
            tolerances = ", ".join(format(r["tolerance"], "g") for r in rs)
            ax.loglog([r["wall_time"] for r in rs], [r[ykey] for r in rs], "P-.", color=colours[alg], ms=8,
                      label=f"{alg}, extrapolation {k}, tolerance {tolerances}")
        front = pareto_front([r for r in rows if ykey in r and r.get("wall_time") and r["stable"]], ykey)
        if front:
            ax.step([r["wall_time"] for r in front], [r[ykey] for r in front], "k-", where="post",
                    lw=2, alpha=0.4, label="Pareto front (stable runs)")
    for a in list(axes.flat)[len(panels):]:
        a.set_visible(False)
    if xs and ys:
        _log_ticks(ax.xaxis, min(xs), max(xs), _ms if xkey == "step" else None)
        _log_ticks(ax.yaxis, min(ys), max(ys))
    if single:
        handles, labels = ax.get_legend_handles_labels()
    else:  # the panels name the algorithms: the legend says the orders
        orders = sorted({k for _, k in pairs})
        handles = [Line2D([], [], **_style(k, "k")) for k in orders]
        labels = [f"extrapolation {k}" for k in orders]
        handles.append(Line2D([], [], color="0.82", lw=1))
        labels.append("the other algorithms")
    if any(not r["stable"] for rs in pairs.values() for r in rs):
        handles.append(Line2D([], [], ls="none", marker="x", color="red", ms=9, mew=2))
        labels.append("unstable run")
    if handles:
        fig.legend(handles, labels, loc="outside right upper", fontsize=8, frameon=False)
    fig.suptitle(f"{title}: {ylabel.split(' [')[0]}" if title else ylabel.split(" [")[0], fontsize=10)
    return fig


def column_unit(sc, column):
    """The unit of results.csv column `column` ('<instance>.<variable>') as its FMU declares it
    (its own or its declared type's), else 'SI'."""
    inst, _, var = column.partition(".")
    v = sc.instances[inst].variables.get(var) if inst in sc.instances else None
    return (declared_unit(v) if v is not None else None) or "SI"


def plot_study(rows, out, title="", headline="psi", energy=True, unit="rad"):
    """Log-log figures of a study (`error_figure`): the max error of `headline` (a compared
    key) against step and against wall time, and the energy residual against step when
    `energy`; their paths. `unit`: the headline's."""
    label = f"max |{headline} error| [{unit}]"
    figures = [("error_vs_step.png", "step", f"max_{headline}", label),
               ("error_vs_wall.png", "wall_time", f"max_{headline}", label)]
    if energy:
        figures.append(("energy_residual.png", "step", "energy_residual_max", "max |W_n - W_psi| [J]"))
    written = []
    for name, xkey, ykey, ylabel in figures:
        fig = error_figure(rows, xkey, ykey, ylabel, title)
        fig.savefig(Path(out) / name, dpi=110)
        written.append(Path(out) / name)
    return written
