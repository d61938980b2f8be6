"""The monolithic reference of a scenario: the same system as one ODE.

`reference_kind(sc)` decides how: a bridge of the built-in models is solved from their Python
functions by scipy; a scenario whose instances all offer Model Exchange is integrated by the
master as one strongly coupled group (`solve_model_exchange`: master/groups.py's
`whole_scenario`, CVode at rtol 1e-10 by default, through the runner); any other has none.

`problem(sc)` maps a scenario of the built-in bridge models (one `Mechanics` instance and one
hydraulic instance whose model is in `coupled.PRESSURE_RATES`, connected by psi, psi_dot
and F_n) onto `bridgelift.coupled.solve`: every parameter as the instances use it (the
FMUs' start values, overridden by the scenario), and scenario events on tunable parameters
as changes at the communication point where the master applies them. `run_reference`
writes `results.csv` with the same columns as `bridgelift run`, so that the difference
between the two files is coupling error and nothing else.
"""
from __future__ import annotations

import time as wallclock
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridgelift import coupled
from bridgelift.hydraulics import cylinder, models
from bridgelift.validity import RegionCheck
from bridgelift.master import groups, runner
from bridgelift.master.integrators import DEFAULT_SOLVER
from bridgelift.master.results import ArrayRecorder, CsvRecorder, RunResult, records, write_summary
from bridgelift.master.scenario import ScenarioError
from bridgelift.master.slave import typed_start

MECHANICS = "Mechanics"
#: The connections a bridge scenario must have: (from Mechanics, to hydraulics) and back.
BRIDGE_CONNECTIONS = (("mechanics", "psi", "hydraulics", "psi"),
                      ("mechanics", "psi_dot", "hydraulics", "psi_dot"),
                      ("hydraulics", "F_n", "mechanics", "F_n"))


@dataclass
class ReferenceProblem:
    """What `coupled.solve` needs for a scenario, and which instance plays which part."""

    parameters: dict  # name -> value [SI] (strings for string parameters)
    model: str        # hydraulic law, a key of coupled.PRESSURE_RATES
    changes: list     # (time [s], parameter name, value)
    instances: dict   # "mechanics"/"hydraulics" -> instance name
    t: np.ndarray     # the scenario's communication points [s]
    events: list      # (time [s], instance, parameter name, value): the changes, by instance


def _start_values(md):
    return {v.name: typed_start(v.type, v.start) for v in md.modelVariables
            if v.causality == "parameter" and v.start is not None}


def roles(sc) -> tuple[dict, list[str]]:
    """({"mechanics": instance, "hydraulics": instance}, problems) of a scenario: no problems
    when it is one bridge of built-in models, connected by psi, psi_dot and F_n."""
    problems, found = [], {}
    for name, inst in sc.instances.items():
        model = inst.model_description.modelName
        role = ("mechanics" if model == MECHANICS else
                "hydraulics" if model in coupled.PRESSURE_RATES else None)
        if role is None:
            problems.append(f"[fmus.{name}]: model {model!r} has no monolithic form; the reference "
                            f"solves {MECHANICS} with one of {', '.join(coupled.PRESSURE_RATES)}")
        elif role in found:
            problems.append(f"[fmus.{name}]: a second {role} instance ({found[role]} is the first); "
                            f"the reference solves one bridge")
        else:
            found[role] = name
    for role in ("mechanics", "hydraulics"):
        if role not in found and not problems:
            problems.append(f"[fmus]: no {role} instance; the reference needs {MECHANICS} and a "
                            f"hydraulic model ({', '.join(coupled.PRESSURE_RATES)})")
    if not problems:
        wanted = {(found[a], b, found[c], d) for a, b, c, d in BRIDGE_CONNECTIONS}
        have = set(map(tuple, sc.connections))
        for c in sorted(wanted - have):
            problems.append(f"[[connections]]: missing {c[0]}.{c[1]} -> {c[2]}.{c[3]}")
        for c in sorted(have - wanted):
            problems.append(f"[[connections]]: {c[0]}.{c[1]} -> {c[2]}.{c[3]} is not part of the "
                            f"monolithic model")
    return found, problems


BRIDGE, MODEL_EXCHANGE = "bridge", "model-exchange"


def reference_kind(sc) -> str:
    """How scenario `sc` gets its monolithic reference: BRIDGE (a bridge of the built-in models,
    from their Python functions) or MODEL_EXCHANGE (every instance offers Model Exchange: one
    strongly coupled group); ScenarioError, saying why and what else to do, for any other."""
    _, problems = roles(sc)
    if not problems:
        return BRIDGE
    if groups.all_model_exchange(sc):
        return MODEL_EXCHANGE
    cs_only = [n for n, i in sc.instances.items() if i.model_description.modelExchange is None]
    raise ScenarioError(sc.path, [
        *(f"[fmus.{n}]: {sc.instances[n].fmu.name} offers no Model Exchange, so the scenario cannot be "
          f"solved as one system" for n in cs_only),
        f"nor is it a bridge of the built-in models ({problems[0]})",
        "no monolithic reference: compare the co-simulation with a reference from elsewhere instead "
        "(`bridgelift compare RUN_DIR FILE.csv`, `bridgelift study SCENARIO --reference FILE.csv`)"])


def solve_model_exchange(sc, rtol=1e-10, out_dir=None, progress=None, interrupts=None):
    """Integrate scenario `sc`, whose instances all offer Model Exchange, as one strongly coupled
    group at `rtol` (`groups.whole_scenario`): (RunResult, rows, the summary's other keys), the
    rows at the scenario's communication points with the columns `bridgelift run` records.

    With `out_dir`, results.csv (as a run writes it) and summary.json go there. A solver that
    gives up keeps the rows before it and says where and why, as a co-simulation does.
    """
    whole = groups.whole_scenario(sc, rtol)
    memory = ArrayRecorder(whole.record)
    recorders = [memory]
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        for stale in ("results.csv", "summary.json"):
            (out / stale).unlink(missing_ok=True)
        recorders.append(CsvRecorder(out / "results.csv", whole.record))
    result, extra = runner.execute(whole, recorders, progress, interrupts)
    result.algorithm = "monolithic"
    extra["solver"] = {"method": f"one Model Exchange group of {', '.join(sc.instances)} ({DEFAULT_SOLVER})",
                       "rtol": rtol}
    if out_dir is not None:
        write_summary(Path(out_dir) / "summary.json", result, extra)
    return result, memory.data(), extra


def method_of(sc) -> str:
    """The scipy method the reference solves scenario `sc` with: its hydraulic model's
    (`Model.method`), DOP853 when the scenario has no hydraulic model of ours."""
    found, _ = roles(sc)
    if "hydraulics" not in found:
        return "DOP853"
    return models.MODELS[sc.instances[found["hydraulics"]].model_description.modelName].method


def problem(sc, times=None) -> ReferenceProblem:
    """The reference problem of scenario `sc`; ScenarioError if it is not a bridge of built-in models.

    `times` [s], increasing from the start time, are the points to sample (a run's own
    communication points, uniform or not); default: the scenario's grid.
    """
    found, problems = roles(sc)
    if problems:
        raise ScenarioError(sc.path, problems)
    p = {}
    for role in ("hydraulics", "mechanics"):
        inst = sc.instances[found[role]]
        p.update(_start_values(inst.model_description))
        p.update(inst.parameters)
    grid = sc.grid
    if times is None:
        t = np.array([grid.time(n) for n in range(grid.n_steps + 1)])
    else:
        t = np.asarray(times, float)
    # Events act at the first communication point at or after their time, as in the master
    # (an error-controlled run lands on the event time itself).
    events = [(float(t[min(np.searchsorted(t, te - 0.5e-9), len(t) - 1)]), inst, var, value)
              for te, inst, var, value in sc.events]
    # Initial conditions: the FMUs start from their *_0 parameters, set before initialization.
    model = sc.instances[found["hydraulics"]].model_description.modelName
    return ReferenceProblem(p, model, [(t_, var, value) for t_, _, var, value in events], found, t, events)


def outputs(states, p, model="Hydraulics"):
    """Every output of the built-in models from the reference states of hydraulic model
    `model`: name -> array [SI]."""
    psi, psi_dot, p1 = states["psi"], states["psi_dot"], states["p1"]
    out = {name: states[name] for name in coupled.STATES[:8]}
    out["p1"] = p1
    # p2: a state of the model (HydraulicsCounterbalance), else eq. (11)'s constant.
    p2 = states.get("p2", [None] * len(p1))
    F_n = models.MODELS[model].F_n
    out["F_n"] = np.array([F_n(a, b, c, p, d) for a, b, c, d in zip(p1, psi, psi_dot, p2)])
    if "p2" in states:
        out["p2"] = states["p2"]
    out["x_cy"] = np.array([cylinder.x_cy(a, p) for a in psi])
    out["W_n"] = out["W_psi"] = states["W"]  # one work in the monolithic system
    return out


def run_reference(sc, out_dir, rtol=1e-10, atol=1e-10) -> RunResult:
    """Solve scenario `sc` monolithically and write results.csv and summary.json into out_dir.

    The rows are the scenario's communication points and the columns those `bridgelift run`
    records (`time`, `<instance>.<variable>`). A solver failure keeps the rows computed
    before it and is reported in the result, as for a co-simulation.
    """
    result, data, extra = solve_scenario(sc, rtol, atol, out_dir)
    write_reference(out_dir, result, data, extra)
    return result


def write_reference(out_dir, result, data, extra) -> None:
    """Write what `solve_scenario` returned into out_dir: results.csv (floats as repr) and summary.json."""
    out = Path(out_dir)
    columns = [data[name] for name in data.dtype.names]
    with open(out / "results.csv", "w", newline="") as fh:
        fh.write(",".join(data.dtype.names) + "\n")
        for k in range(len(data)):
            fh.write(",".join([repr(float(c[k])) for c in columns]) + "\n")
    write_summary(out / "summary.json", result, extra)


def solve_scenario(sc, rtol=1e-10, atol=1e-10, out_dir=None) -> tuple[RunResult, np.ndarray, dict]:
    """Solve scenario `sc` monolithically, writing nothing: (RunResult, rows, the summary's other keys).

    The rows are a structured array with the fields of `run_reference`'s results.csv.
    ScenarioError if the scenario is not one the reference solves; then `out_dir`, if
    given, is left as it was, else it is created and emptied of an earlier run's files.
    """
    rp = problem(sc)
    known = set(outputs({k: np.zeros(1) for k in coupled.states(rp.model)}, rp.parameters))
    own = {name: {**_start_values(sc.instances[name].model_description), **sc.instances[name].parameters}
           for name in rp.instances.values()}
    role_of = {name: role for role, name in rp.instances.items()}
    bad = [f"[record] {inst}.{var}: not a state, output or Real parameter of the {role_of[inst]} model "
           f"the reference computes" for inst, var in sc.record
           if var not in known and not isinstance(own[inst].get(var), float)]
    if bad:
        raise ScenarioError(sc.path, bad)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        for stale in ("results.csv", "summary.json"):
            (out / stale).unlink(missing_ok=True)
    wall = wallclock.perf_counter()
    stats, reason = {}, None
    try:
        states = coupled.solve(rp.parameters, rp.t, rtol=rtol, atol=atol, model=rp.model,
                                 changes=rp.changes, stats=stats)
    except coupled.ReferenceFailure as err:
        states, reason = err.partial, str(err)
    n = len(states["psi"])
    values = outputs(states, rp.parameters, rp.model)
    columns = []
    for inst, var in sc.record:
        if var in known:
            columns.append(values[var])
            continue
        column = np.full(n, own[inst][var])
        for t, ev_inst, ev_var, value in rp.events:
            if (ev_inst, ev_var) == (inst, var):
                # As a run records it: the event acts at t, so the rows after t show it.
                column[rp.t[:n] > t] = value
        columns.append(column)
    data = records(["time"] + [f"{i}.{v}" for i, v in sc.record], zip(rp.t[:n], *(c[:n] for c in columns)))
    two_chamber = models.MODELS[rp.model].p2_dot is not None
    check = RegionCheck(rp.parameters, floor=rp.parameters["p_vap"] if two_chamber else None,
                        holds_overrun=two_chamber, stroke=rp.parameters.get("stroke"),
                        end_stops="k_stop" in rp.parameters)
    for k in range(n):
        check.update(rp.t[k], states["p1"][k], states["psi"][k], states["phi"][k], values["x_cy"][k])
    t_end = float(rp.t[n - 1]) if n else sc.start
    # As a co-simulation's summary lists them (master/runner.py): due, acting at, applied; the
    # solver applies a change at its point, so one there after the last row was not applied.
    events = [{"time": due, "acts_at": acts, "variable": f"{inst}.{var}", "value": value,
               "applied": acts < t_end or (acts == t_end and reason is not None)}
              for (due, *_), (acts, inst, var, value) in zip(sc.events, rp.events)]
    result = RunResult(status="completed" if reason is None else "failed", reason=reason,
                       start=sc.start, stop=sc.stop, t_end=t_end,
                       step=sc.step, algorithm="monolithic", n_steps=max(n - 1, 0),
                       wall_time=wallclock.perf_counter() - wall, counters={"nfev": stats.get("nfev", 0)},
                       warnings=check.messages(**rp.instances))
    return result, data, {
        "scenario": str(sc.path), "description": sc.description,
        "solver": {"method": f"scipy {models.MODELS[rp.model].method}", "rtol": rtol, "atol": atol, "atol_p1": atol * 1e7},
        "model": rp.model, "instances": rp.instances, "parameters": rp.parameters,
        "changes": rp.changes, "events": events, "regions": check.spans()}
