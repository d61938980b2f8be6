"""Numbers a sweep computes from each run's rows: built-in metrics by name, plug-ins by `module:function`.

A metric is `function(data) -> float | None`, where `data` is the run's structured array
(`bridgelift.simulate(...).data`); the built-in coupling errors (`psi_error`, `p1_error`)
also get the monolithic reference of the same parameters, which the sweep then solves for
each run. A spec names one: a built-in (`METRICS`), optionally
with an argument after `=` (`lift_time=60`: the time psi falls below 60 deg;
`phi_max=0:5`: max |phi| over 0-5 s), or a plug-in `module:function` (an importable
module, or a `file.py` that the sweep ships to its workers). The spec is the column's name
in sweep.csv. The built-ins read the variables by name (`<instance>.psi`, ...), so they
work on any scenario that records them; on a run that failed they measure the rows it
computed. Units are SI: rad, s, Pa, J.

An empty value (None) is honest, never a stand-in number: `lift_time` is empty when psi
never falls below the angle within the run, a settling time (and `damping_time`) when the
rate has not settled by the run's end (`UNREACHED` says it in words; a metric that could
not be computed says why in the row's warnings instead). `final`, `min` and `max` take a
recorded variable (`max=hyd.p1`): the defaults of a sweep of a scenario that is not the
bridge (see `defaults`).
"""
from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from bridgelift.fidelity import LIFT_END_DEG, crossing, settling_time
from bridgelift.master.resultsfile import column
from bridgelift.master.rules import did_you_mean

PHI_WINDOW = (0.0, 5.0)
"""Default window [s] of phi_max: the chassis oscillation, as docs/fidelity.md measures it."""


def series(data, variable):
    """{'time': ..., variable: ...} of the first recorded `<instance>.<variable>`; KeyError if none."""
    name = column(data.dtype.names, variable)
    if name is None:
        raise KeyError(f"no recorded variable '<instance>.{variable}' (recorded: {', '.join(data.dtype.names[1:])})")
    return {"time": data["time"], variable: data[name]}


def _lift_time(data, arg):
    deg = LIFT_END_DEG if arg is None else float(arg)
    return crossing(series(data, "psi"), "psi", math.radians(deg))


def _phi_max(data, arg):
    a, b = PHI_WINDOW if arg is None else (float(x) for x in arg.split(":"))
    r = series(data, "phi")
    inside = (r["time"] >= a) & (r["time"] <= b)
    return float(np.max(np.abs(r["phi"][inside]))) if inside.any() else None


def _settled(data, variable):
    """Settling time [s] of `variable`, None if it was still above the threshold at the run's last row."""
    r = series(data, variable)
    t = settling_time(r, variable)
    return None if len(r["time"]) and t >= r["time"][-1] else t


def _settling(variable):
    return lambda data, arg: _settled(data, variable)


def _damping_time(data, arg):
    times = [_settled(data, v) for v in ("q_dot", "y_dot", "phi_dot")]
    return None if None in times else max(times)


def _of_variable(reduce):
    def measure(data, arg):
        if arg not in data.dtype.names:
            raise KeyError(f"no recorded variable {arg!r} (recorded: {', '.join(data.dtype.names[1:])})")
        return float(reduce(data[arg]))
    return measure


def _error(variable):
    def measure(data, arg, reference):
        a, b = series(data, variable), series(reference, variable)
        n = min(len(a["time"]), len(b["time"]))
        return float(np.max(np.abs(a[variable][:n] - b[variable][:n]))) if n else None
    return measure


def _energy_residual(data, arg):
    w_n, w_psi = series(data, "W_n")["W_n"], series(data, "W_psi")["W_psi"]
    return float(np.max(np.abs(w_n - w_psi)))


@dataclass(frozen=True)
class Builtin:
    """A built-in metric: `measure(data, argument or None[, reference data])`, its unit and what it is."""

    measure: Callable
    unit: str
    text: str
    reference: bool = False
    """True if `measure` also takes the reference's rows (and the sweep must solve it)."""


#: Built-in metrics by name.
METRICS = {
    "p1_peak": Builtin(lambda d, a: float(np.max(series(d, "p1")["p1"])), "Pa", "peak chamber pressure p1"),
    "lift_time": Builtin(_lift_time, "s", f"first time psi < {LIFT_END_DEG:g} deg (=DEG for another angle; "
                                          f"empty: never)"),
    "psi_end": Builtin(lambda d, a: float(series(d, "psi")["psi"][-1]), "rad", "psi at the stop time"),
    "phi_max": Builtin(_phi_max, "rad", f"max |phi| over {PHI_WINDOW[0]:g}-{PHI_WINDOW[1]:g} s (=A:B for "
                                        f"another window [s])"),
    "q_dot_settling": Builtin(_settling("q_dot"), "s", "settling time of q_dot (docs/fidelity.md; empty: "
                                                       "not settled within the run)"),
    "y_dot_settling": Builtin(_settling("y_dot"), "s", "settling time of y_dot (docs/fidelity.md; empty: "
                                                       "not settled within the run)"),
    "phi_dot_settling": Builtin(_settling("phi_dot"), "s", "settling time of phi_dot (docs/fidelity.md; "
                                                           "empty: not settled within the run)"),
    "damping_time": Builtin(_damping_time, "s", "latest settling time of q_dot, y_dot, phi_dot "
                                                "(docs/fidelity.md; empty: one not settled within the run)"),
    "energy_residual": Builtin(_energy_residual, "J", "interface energy residual max |W_n - W_psi|"),
    "psi_error": Builtin(_error("psi"), "rad", "coupling error: max |psi - psi of the monolithic reference|",
                         reference=True),
    "p1_error": Builtin(_error("p1"), "Pa", "coupling error: max |p1 - p1 of the monolithic reference|",
                        reference=True),
    "final": Builtin(_of_variable(lambda x: x[-1]), "", "=VARIABLE: its value at the run's last row"),
    "min": Builtin(_of_variable(np.min), "", "=VARIABLE: its least value"),
    "max": Builtin(_of_variable(np.max), "", "=VARIABLE: its greatest value"),
}

#: Bridge metrics (by name) that read the variables of the TMM-3M bridge.
BRIDGE = tuple(name for name in METRICS if name not in ("final", "min", "max"))
#: What an empty value of a metric means when the row's warnings give no other reason.
UNREACHED = {"lift_time": "lift not reached",
             **dict.fromkeys(("q_dot_settling", "y_dot_settling", "phi_dot_settling", "damping_time"),
                             "not settled")}


def defaults(sc, bridge: bool) -> list[str]:
    """The metric specs of a sweep given none: every bridge metric that needs no reference when
    `bridge` (the scenario is the bridge they were made for), else `final`, `min` and `max` of
    each variable `sc` records."""
    if bridge:
        return [name for name in BRIDGE if not METRICS[name].reference]
    return [f"{kind}={inst}.{var}" for inst, var in sc.record for kind in ("final", "min", "max")]


#: Units [SI] of the settings a sweep may vary.
SETTING_UNITS = {"step": "s", "stop": "s", "step_min": "s", "step_max": "s"}


def units_of(sc, names, specs) -> dict:
    """{name or metric spec: SI unit} of the parameters or settings `names` of scenario `sc` and of
    the metric `specs`, where known (the model descriptions' units, the built-in metrics'); no
    entry for a number without unit."""
    units = {}

    def variable_unit(name):
        inst, _, var = name.partition(".")
        md = getattr(sc.instances.get(inst), "model_description", None)
        found = [v for v in getattr(md, "modelVariables", []) if v.name == var]
        if found:
            v = found[0]
            return v.unit or (v.declaredType.unit if v.declaredType is not None else None)
        return None

    for name in names:
        units[name] = SETTING_UNITS.get(name) or variable_unit(name)
    for spec in specs:
        name, _, arg = spec.partition("=")
        if name in ("final", "min", "max"):
            units[spec] = variable_unit(arg)
        elif name in METRICS:
            units[spec] = METRICS[name].unit
    return {k: v for k, v in units.items() if v and v != "1"}


def needs_reference(specs) -> bool:
    """True if a spec is a built-in metric that compares with the monolithic reference."""
    return any(spec.partition("=")[0] in METRICS and METRICS[spec.partition("=")[0]].reference
               for spec in specs if not (":" in spec and "=" not in spec))


def check(spec: str) -> str | None:
    """Why `spec` names no metric (None if it does); plug-ins are checked where they are imported."""
    if ":" in spec and "=" not in spec:
        module, _, function = spec.partition(":")
        return None if module and function.isidentifier() else (
            f"metric {spec!r}: expected 'module:function' or 'file.py:function'")
    name, _, arg = spec.partition("=")
    if name not in METRICS:
        return (f"metric {spec!r}: no built-in metric {name!r}{did_you_mean(name, METRICS)}; built-in: "
                f"{', '.join(METRICS)}, or a plug-in 'module:function'")
    if name in ("final", "min", "max"):
        return None if arg else f"metric {spec!r}: expected a recorded variable after '=' ({name}=INSTANCE.VARIABLE)"
    if arg and name not in ("lift_time", "phi_max"):
        return f"metric {spec!r}: {name} takes no argument"
    try:
        if name == "lift_time" and arg:
            float(arg)
        elif name == "phi_max" and arg:
            a, b = (float(x) for x in arg.split(":"))
            if not a < b:
                raise ValueError
    except ValueError:
        expected = "an angle [deg]" if name == "lift_time" else "a window A:B [s] with A < B"
        return f"metric {spec!r}: expected {expected} after '='"
    return None


def resolve(spec: str) -> Callable:
    """The function `(data, reference) -> value` a (checked) spec names; a plug-in's module is imported here."""
    if ":" in spec and "=" not in spec:
        module, _, function = spec.partition(":")
        plugin = getattr(importlib.import_module(module), function)
        return lambda data, reference: plugin(data)
    name, _, arg = spec.partition("=")
    builtin = METRICS[name]
    if builtin.reference:
        return lambda data, reference: None if reference is None else builtin.measure(data, arg or None, reference)
    return lambda data, reference: builtin.measure(data, arg or None)


def measure(specs, data, reference=None):
    """({spec: value or None}, [problems]) of `data` (and the `reference` rows, for the coupling errors);
    a metric that fails gives None and a problem."""
    values, problems = {}, []
    for spec in specs:
        try:
            value = resolve(spec)(data, reference) if len(data) else None
            values[spec] = None if value is None else float(value)
        except Exception as err:  # a plug-in's bug or a variable not recorded: this row's problem
            values[spec] = None
            problems.append(f"metric {spec}: {type(err).__name__}: {err}")
    return values, problems
