"""A loaded scenario with other settings or parameter values, checked as `loader.load` checks a file.

`bridgelift.simulate(sc, step=..., parameters={"hydraulics.Q1": 5e-4})` and every run of a
sweep go through `variant`: it copies the scenario (the original is left as it was) and
reports every problem at once, each naming the setting or `<instance>.<parameter>`.
"""
from __future__ import annotations

import dataclasses

from . import rules
from .rules import did_you_mean
from .scenario import ITERATION_KEYS, ScenarioError
from .scenario_check import (builtin_parameters, shared_parameters, state_support, step_control_problems,
                             value_problem)

#: The error-controlled step's settings a variant may change (master/stepcontrol.py).
STEP_CONTROL_SETTINGS = ("tolerance", "step_min", "step_max", "check_every")
#: Settings a variant may change, as `simulate` takes them.
SETTINGS = ("step", "stop", "algorithm", "extrapolation", *ITERATION_KEYS, *STEP_CONTROL_SETTINGS)
#: The settings that take whole numbers only (a sweep's range of them gives ints).
INTEGER_SETTINGS = ("extrapolation", "max_iterations", "check_every")


def _plain(value):
    """A numpy scalar as the Python number it holds (the scenario's type checks expect those)."""
    return value.item() if hasattr(value, "item") and not isinstance(value, (str, bytes)) else value


def _event_problems(sc):
    """Events that the new time grid would put at the stop time."""
    grid = sc.grid
    problems = []
    for t, inst, var, _ in sc.events:
        n = grid.index_at_or_after(t)
        if n >= grid.n_steps:
            problems.append(f"event at {t!r} s on {inst}.{var}: with stop {sc.stop!r} s and step {sc.step!r} s "
                            f"it would take effect at the stop time, after the last step")
    return problems


def unknown_parameter(instances, key):
    """Why `key` names no parameter of `instances` ('<instance>.<parameter>'), or None."""
    inst_name, _, var_name = str(key).partition(".")
    if inst_name not in instances or not var_name:
        return (f"parameters {key!r}: expected '<instance>.<parameter>' with an instance "
                f"of the scenario ({', '.join(instances)})")
    inst = instances[inst_name]
    var = inst.variables.get(var_name)
    if var is None or var.causality != "parameter":
        known = [v.name for v in inst.variables.values() if v.causality == "parameter"]
        what = "no parameter" if var is None else f"a {var.causality} variable, not a parameter,"
        return f"parameters {key!r}: {inst.fmu.name} has {what} '{var_name}'{did_you_mean(var_name, known)}"
    return None


def _parameter_problems(instances, parameters):
    """Set `parameters` ({"instance.variable": value}) on copies in `instances`; the problems found."""
    problems = []
    for key, value in parameters.items():
        if (p := unknown_parameter(instances, key)) is not None:
            problems.append(p)
            continue
        inst_name, _, var_name = key.partition(".")
        inst = instances[inst_name]
        if (p := value_problem(inst.variables[var_name], value)) is not None:
            problems.append(f"parameters {key!r}: {p}")
        else:
            inst.parameters[var_name] = value
    return problems


def variant(sc, *, parameters=None, **settings):
    """A copy of scenario `sc` with `settings` (step [s], stop [s], algorithm, extrapolation and
    the iteration settings; None keeps the scenario's) and `parameters` ({"instance.parameter":
    value [SI]}) set.

    Raises ScenarioError naming every problem: a bad setting or value, an unknown parameter,
    parameters that connected built-in models share set differently, an event that the new
    stop time leaves out.
    """
    unknown = sorted(set(settings) - set(SETTINGS))
    if unknown:
        raise TypeError(f"variant() got unknown settings {unknown}; known: {', '.join(SETTINGS)}")
    settings = {k: _plain(v) for k, v in settings.items() if v is not None}
    parameters = {k: _plain(v) for k, v in (parameters or {}).items()}
    if not settings and not parameters:
        return sc
    found = rules.settings({"start": sc.start, **settings}, {k: k for k in ("start", *settings)})
    problems = [p for key_problems in found.values() for p in key_problems]
    instances = {name: dataclasses.replace(inst, parameters=dict(inst.parameters))
                 for name, inst in sc.instances.items()}
    problems += _parameter_problems(instances, parameters)
    if problems:
        raise ScenarioError(sc.path, problems)
    new = dataclasses.replace(sc, instances=instances, **{k: float(v) if k in ("step", "stop") else v
                                                          for k, v in settings.items()})
    if "extrapolation" in settings:
        new.extrapolation_given = True
    # The checks that span instances, as load() makes them.
    problems = (shared_parameters(instances, sc.connections, sc.catalogue) + builtin_parameters(instances, sc.catalogue)
                + state_support(instances, new.algorithm, "algorithm") + _event_problems(new)
                + step_control_problems(new, {k: k for k in STEP_CONTROL_SETTINGS}))
    problems += rules.whole_steps(new.fixed_step_instances(), new.grid, "step (and stop)")
    if problems:
        raise ScenarioError(sc.path, problems)
    return new
