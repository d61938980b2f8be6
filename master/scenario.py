"""Scenario files: TOML that names the FMUs, their parameters, connections, master settings,
what to record and timed events. `load()` checks everything against the FMUs' model
descriptions and reports every problem at once (docs/scenarios.md has the format).
"""
from __future__ import annotations

import difflib
import fnmatch
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import fmpy

from .algorithms import ALGORITHMS


class ScenarioError(Exception):
    """A scenario file that cannot be run; `problems` lists every reason, each naming the key."""

    def __init__(self, path, problems):
        self.path = Path(path)
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        n = len(self.problems)
        super().__init__(f"{self.path}: {n} problem{'s' if n != 1 else ''}:\n{lines}")


@dataclass
class Instance:
    """One FMU instance of a scenario: its name, .fmu file, model description and values to set."""

    name: str
    fmu: Path
    model_description: object
    parameters: dict = field(default_factory=dict)
    start: dict = field(default_factory=dict)

    @property
    def variables(self):
        """Model variables by name."""
        return {v.name: v for v in self.model_description.modelVariables}


@dataclass
class Scenario:
    """A validated scenario: instances, connections, settings [s], recorded variables and events."""

    path: Path
    description: str
    instances: dict
    connections: list  # of (src_instance, src_variable, dst_instance, dst_variable)
    algorithm: str
    step: float
    start: float
    stop: float
    order: list | None
    record: list  # of (instance, variable)
    events: list  # of (time, instance, variable, value)


_TOP_KEYS = {"description", "simulation", "fmus", "connections", "record", "events"}
_SIM_KEYS = {"algorithm", "step", "start", "stop", "order"}
_FMU_KEYS = {"fmu", "parameters", "start"}
_CONNECTION_KEYS = {"from", "to"}
_RECORD_KEYS = {"variables"}
_EVENT_KEYS = {"time", "variable", "value"}


def _is_number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _type_name(x):
    return type(x).__name__


def _unknown_keys(where, table, allowed, problems):
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, sorted(allowed), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            problems.append(f"{where}: unknown key '{key}'{hint}; expected one of {', '.join(sorted(allowed))}")


def _value_problem(var, value):
    """Why `value` cannot be set on model variable `var`, or None."""
    expected = {"Real": "a number", "Integer": "an integer", "Enumeration": "an integer",
                "Boolean": "true or false", "String": "a string"}[var.type]
    ok = {"Real": _is_number(value) and math.isfinite(value),
          "Integer": isinstance(value, int) and not isinstance(value, bool),
          "Enumeration": isinstance(value, int) and not isinstance(value, bool),
          "Boolean": isinstance(value, bool),
          "String": isinstance(value, str)}[var.type]
    if ok:
        return None
    return f"expected {expected} ({var.type}{', ' + var.unit if var.unit else ''}), got {_type_name(value)} {value!r}"


def resolve_fmu(ref, base_dir, fmu_dir=None):
    """Path of the .fmu a scenario names: a built-in model name (built when stale) or a path relative to the file."""
    from ..fmus import build

    if ref in build.BUILTIN:
        return build.ensure_built(ref, fmu_dir or build.default_cache_dir())
    path = Path(ref)
    return path if path.is_absolute() else (Path(base_dir) / path)


def load(path, *, step=None, algorithm=None, stop=None, fmu_dir=None) -> Scenario:
    """Read and validate a scenario file; command-line overrides (step [s], algorithm, stop [s]) win.

    Raises ScenarioError listing every problem found.
    """
    from ..fmus import build

    path = Path(path)
    problems = []
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(path, ["file not found"]) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ScenarioError(path, [f"not valid TOML: {err}"]) from None

    _unknown_keys("top level", data, _TOP_KEYS, problems)
    description = data.get("description", "")
    if not isinstance(description, str):
        problems.append(f"description: expected a string, got {_type_name(description)}")

    # [simulation]
    sim = data.get("simulation", {})
    if not isinstance(sim, dict):
        problems.append("[simulation]: expected a table")
        sim = {}
    _unknown_keys("[simulation]", sim, _SIM_KEYS, problems)
    overrides = {"step": step, "algorithm": algorithm, "stop": stop}
    settings = {k: (overrides[k] if overrides.get(k) is not None else sim.get(k, d))
                for k, d in (("algorithm", "jacobi"), ("step", None), ("start", 0.0),
                             ("stop", None), ("order", None))}
    where = {k: ("--" + k if overrides.get(k) is not None else f"[simulation] {k}") for k in settings}
    if settings["algorithm"] not in ALGORITHMS:
        problems.append(f"{where['algorithm']}: expected one of {', '.join(ALGORITHMS)}, "
                        f"got {settings['algorithm']!r}")
    for key in ("step", "start", "stop"):
        v = settings[key]
        if v is None:
            problems.append(f"{where[key]}: missing; expected a number of seconds")
        elif not _is_number(v) or not math.isfinite(v):
            problems.append(f"{where[key]}: expected a number of seconds, got {_type_name(v)} {v!r}")
            settings[key] = None
    if _is_number(settings["step"]) and settings["step"] < 1e-9:
        problems.append(f"{where['step']}: expected a positive number of seconds (at least 1e-9), got {settings['step']!r}")
    if _is_number(settings["start"]) and _is_number(settings["stop"]) and settings["stop"] <= settings["start"]:
        problems.append(f"{where['stop']}: stop time {settings['stop']!r} s must be after start time "
                        f"{settings['start']!r} s")

    # [fmus.<instance>]
    instances = {}
    fmus = data.get("fmus", {})
    if not isinstance(fmus, dict) or not fmus:
        problems.append("[fmus]: expected at least one table [fmus.<instance>] with key 'fmu'")
        fmus = {}
    for name, spec in fmus.items():
        where_i = f"[fmus.{name}]"
        if not isinstance(spec, dict):
            problems.append(f"{where_i}: expected a table")
            continue
        _unknown_keys(where_i, spec, _FMU_KEYS, problems)
        ref = spec.get("fmu")
        if not isinstance(ref, str):
            problems.append(f"{where_i} fmu: expected a path to an .fmu or a built-in model name "
                            f"({', '.join(build.BUILTIN)}), got {ref!r}")
            continue
        fmu = resolve_fmu(ref, path.parent, fmu_dir)
        if not fmu.is_file():
            problems.append(f"{where_i} fmu: file not found: {fmu} (expected an .fmu file or a built-in "
                            f"model name: {', '.join(build.BUILTIN)})")
            continue
        try:
            md = fmpy.read_model_description(str(fmu), validate=False)
        except Exception as err:  # fmpy raises many kinds for broken archives
            problems.append(f"{where_i} fmu: {fmu} is not a readable FMU: {err}")
            continue
        if md.fmiVersion != "2.0" or md.coSimulation is None:
            problems.append(f"{where_i} fmu: {fmu} is FMI {md.fmiVersion}"
                            f"{'' if md.coSimulation else ' without co-simulation'}; expected FMI 2.0 co-simulation")
            continue
        inst = Instance(name, fmu, md)
        variables = inst.variables
        for table, check in (("parameters", lambda v: v.causality == "parameter"),
                             ("start", lambda v: v.causality != "parameter" and
                              (v.causality == "input" or v.initial in ("exact", "approx")))):
            values = spec.get(table, {})
            if not isinstance(values, dict):
                problems.append(f"{where_i}.{table}: expected a table of name = value")
                continue
            for var_name, value in values.items():
                key = f"[fmus.{name}.{table}] {var_name}"
                var = variables.get(var_name)
                if var is None:
                    candidates = [v.name for v in variables.values() if check(v)]
                    close = difflib.get_close_matches(var_name, candidates, n=1)
                    hint = f" (did you mean '{close[0]}'?)" if close else ""
                    problems.append(f"{key}: {fmu.name} has no variable '{var_name}'{hint}")
                elif not check(var):
                    what = ("a parameter" if table == "parameters"
                            else "an input or a variable with an exact/approx start value")
                    problems.append(f"{key}: '{var_name}' of {fmu.name} has causality '{var.causality}'; "
                                    f"expected {what}")
                elif (p := _value_problem(var, value)) is not None:
                    problems.append(f"{key}: {p}")
                else:
                    getattr(inst, table)[var_name] = value
        instances[name] = inst

    def variable(ref, key, causalities):
        """(instance, variable) for 'instance.variable', or None after recording a problem."""
        if not isinstance(ref, str) or "." not in ref:
            problems.append(f"{key}: expected '<instance>.<variable>', got {ref!r}")
            return None
        inst_name, var_name = ref.split(".", 1)
        if inst_name not in instances:
            if inst_name not in fmus:
                problems.append(f"{key}: no FMU instance '{inst_name}'; instances: {', '.join(fmus) or 'none'}")
            return None
        var = instances[inst_name].variables.get(var_name)
        if var is None:
            close = difflib.get_close_matches(var_name, list(instances[inst_name].variables), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            problems.append(f"{key}: {instances[inst_name].fmu.name} has no variable '{var_name}'{hint}")
            return None
        if causalities and var.causality not in causalities:
            problems.append(f"{key}: '{ref}' has causality '{var.causality}'; expected {' or '.join(causalities)}")
            return None
        return inst_name, var_name

    # [[connections]]
    connections = []
    connected_inputs = {}
    raw_connections = data.get("connections", [])
    if not isinstance(raw_connections, list):
        problems.append("connections: expected an array of tables [[connections]] with 'from' and 'to'")
        raw_connections = []
    for i, c in enumerate(raw_connections):
        key = f"[[connections]] #{i + 1}"
        if not isinstance(c, dict):
            problems.append(f"{key}: expected a table with 'from' and 'to'")
            continue
        _unknown_keys(key, c, _CONNECTION_KEYS, problems)
        src = variable(c.get("from"), f"{key} from", ("output",))
        dst = variable(c.get("to"), f"{key} to", ("input",))
        if src and dst:
            ts = instances[src[0]].variables[src[1]].type
            td = instances[dst[0]].variables[dst[1]].type
            if ts != td:
                problems.append(f"{key}: '{c['from']}' is {ts} but '{c['to']}' is {td}")
            elif dst in connected_inputs:
                problems.append(f"{key} to: input '{c['to']}' is already driven by connection "
                                f"#{connected_inputs[dst]}")
            else:
                connected_inputs[dst] = i + 1
                connections.append((*src, *dst))

    # order
    order = settings["order"]
    if order is not None:
        if (not isinstance(order, list) or sorted(order) != sorted(fmus)):
            problems.append(f"{where['order']}: expected a list naming every instance once "
                            f"({', '.join(fmus)}), got {order!r}")

    # [record]
    record = []
    rec = data.get("record", {})
    if not isinstance(rec, dict):
        problems.append("[record]: expected a table with key 'variables'")
        rec = {}
    _unknown_keys("[record]", rec, _RECORD_KEYS, problems)
    patterns = rec.get("variables")
    if patterns is None:
        record = [(n, v.name) for n, inst in instances.items()
                  for v in inst.model_description.modelVariables if v.causality == "output"]
    elif not isinstance(patterns, list) or not all(isinstance(p, str) for p in patterns):
        problems.append(f"[record] variables: expected a list of '<instance>.<variable>' "
                        f"(wildcards allowed), got {patterns!r}")
    else:
        all_names = [f"{n}.{v}" for n, inst in instances.items() for v in inst.variables]
        for pat in patterns:
            matches = fnmatch.filter(all_names, pat) if any(ch in pat for ch in "*?[") else [pat]
            if not matches:
                problems.append(f"[record] variables: '{pat}' matches no variable")
            for m in matches:
                ref = variable(m, f"[record] variables '{pat}'", ())
                if ref and ref not in record:
                    record.append(ref)

    # [[events]]
    events = []
    raw_events = data.get("events", [])
    if not isinstance(raw_events, list):
        problems.append("events: expected an array of tables [[events]] with time, variable, value")
        raw_events = []
    for i, ev in enumerate(raw_events):
        key = f"[[events]] #{i + 1}"
        if not isinstance(ev, dict):
            problems.append(f"{key}: expected a table with time, variable, value")
            continue
        _unknown_keys(key, ev, _EVENT_KEYS, problems)
        t = ev.get("time")
        if not _is_number(t):
            problems.append(f"{key} time: expected a number of seconds, got {t!r}")
        elif _is_number(settings["start"]) and _is_number(settings["stop"]) and \
                not settings["start"] <= t <= settings["stop"]:
            problems.append(f"{key} time: {t!r} s is outside the run [{settings['start']}, {settings['stop']}] s")
        ref = variable(ev.get("variable"), f"{key} variable", ())
        if ref:
            var = instances[ref[0]].variables[ref[1]]
            if not (var.causality == "input" or
                    (var.causality == "parameter" and var.variability == "tunable")):
                problems.append(f"{key} variable: '{ev['variable']}' is a {var.variability} {var.causality}; "
                                f"events can set inputs and tunable parameters only")
            elif ref in connected_inputs:
                problems.append(f"{key} variable: '{ev['variable']}' is driven by connection "
                                f"#{connected_inputs[ref]}; an event would be overwritten")
            elif "value" not in ev:
                problems.append(f"{key} value: missing")
            elif (p := _value_problem(var, ev["value"])) is not None:
                problems.append(f"{key} value: {p}")
            elif _is_number(t):
                events.append((t, ref[0], ref[1], ev["value"]))

    if problems:
        raise ScenarioError(path, problems)
    return Scenario(path=path, description=description, instances=instances, connections=connections,
                    algorithm=settings["algorithm"], step=float(settings["step"]),
                    start=float(settings["start"]), stop=float(settings["stop"]),
                    order=order, record=record, events=sorted(events, key=lambda e: e[0]))
