"""Checking scenario data (parsed TOML, or what the SSP reader maps onto it) into a `Scenario`.

`check` validates every section against the FMUs' model descriptions and reports every
problem at once, each naming the key (docs/scenarios.md has the format). The settings'
rules are rules.py's; the sections are checked one at a time (`_settings` for [simulation],
`_Fmus`, `_References` for connections, record and the power bond, `_Events`), and the checks
that span sections are plain functions, which `variant` runs again on a changed scenario.
"""
from __future__ import annotations

import fnmatch
import math
from pathlib import Path
from types import SimpleNamespace

from . import rules
from .algorithms import Connection, dependency_order
from .registry import ALGORITHMS
from .fmucheck import (FmuFileError, interface as usable_interface, read_checked, shared_value_references,
                       validation_problems, validation_warning)
from .loops import find_loops
from .iterative import IterativeCoupling
from .rules import did_you_mean, is_number, shown, shown_path, type_name
from .scenario import ITERATION_KEYS, STEP_CONTROL_KEYS, GroupSpec, Instance, Scenario, ScenarioError
from .slave import ConfigurationError, feedthrough, typed_start
from .fmi3 import (INACCESSIBLE_TYPES, INTEGER_TYPES, NUMBER_TYPES, as_master_types, fmi_version,
                     unsupported_features)
from .stepcontrol import DEFAULT_STEP_MIN
from .timegrid import TimeGrid

TOP_KEYS = {"description", "simulation", "fmus", "connections", "record", "events", "sweep", "groups"}  # sweep: sweep.py
SIM_KEYS = {"algorithm", "step", "start", "stop", "order", "extrapolation", *ITERATION_KEYS, *STEP_CONTROL_KEYS}
_FMU_KEYS = {"fmu", "parameters", "start", "substeps", "fmi_version", "interface", "solver", "rtol"}
_ME_KEYS = ("solver", "rtol")  # of an ME instance, and of a [[groups]] entry
_GROUP_KEYS = {"name", "instances", *_ME_KEYS}
_CONNECTION_KEYS = {"from", "to", "extrapolation", "nominal"}
_RECORD_KEYS = {"variables"}
_EVENT_KEYS = {"time", "variable", "value"}
#: [simulation] key -> its default when the file does not set it.
_DEFAULTS = {"algorithm": "jacobi", "step": None, "start": 0.0, "stop": None, "order": None, "extrapolation": 0,
             "tolerance": None, "step_min": None, "step_max": None, "error_indicator": "doubling",
             "power_bond": None, "check_every": 1, **{k: None for k in ITERATION_KEYS}}


def check(path, data, *, overrides=None, fmu_dir=None, catalogue=None) -> Scenario:
    """Validate scenario `data` read from `path`, with the `overrides` of the command line or
    API (setting -> value, None: the file's); built-in model names resolve through
    `catalogue` (a master.catalogue.Catalogue, None: files only) into `fmu_dir`.

    Raises ScenarioError listing every problem, each naming the key.
    """
    return _Checker(Path(path), data, fmu_dir, catalogue).scenario(overrides or {})


def unknown_keys(where, table, allowed, problems):
    """Add a problem for each key of `table` not in `allowed`."""
    for key in table:
        if key not in allowed:
            problems.append(f"{where}: unknown key {shown(key)}{did_you_mean(key, sorted(allowed))}; "
                            f"expected one of {', '.join(sorted(allowed))}")


def value_problem(var, value):
    """Why `value` cannot be set on model variable `var`, or None."""
    if var.type in INACCESSIBLE_TYPES:
        return f"the master cannot write {var.type} variables; expected a variable of a number, Boolean or String type"
    # FMI 3.0's other number types take the values of the FMI 2.0 type they resemble.
    kind = "Real" if var.type in NUMBER_TYPES else "Integer" if var.type in INTEGER_TYPES else var.type
    expected = {"Real": "a number", "Integer": "an integer", "Enumeration": "an integer",
                "Boolean": "true or false", "String": "a string"}[kind]
    ok = {"Real": is_number(value) and math.isfinite(value),
          "Integer": rules.is_integer(value), "Enumeration": rules.is_integer(value),
          "Boolean": isinstance(value, bool), "String": isinstance(value, str)}[kind]
    if ok:
        return None
    return f"expected {expected} ({var.type}{', ' + var.unit if var.unit else ''}), got {type_name(value)} {shown(value)}"


def _xs_boolean(text):
    if text not in ("true", "false", "1", "0"):
        raise ValueError(text)


#: kind of a start value -> (what reads its text, raising ValueError, and what it expects).
_START_READERS = {"Real": (float, "a number"), "Integer": (int, "an integer"),
                  "Boolean": (_xs_boolean, "true, false, 1 or 0")}


def start_problem(var):
    """Why the start value that model variable `var` declares is not a value of its type, or None."""
    kind = "Real" if var.type in NUMBER_TYPES else "Integer" if var.type in INTEGER_TYPES else var.type
    if var.start is None or kind not in _START_READERS:
        return None
    read, expected = _START_READERS[kind]
    try:
        read(var.start)
        return None
    except ValueError:
        return f"declares start=\"{var.start[:40]}\", not a value of type {var.type}; expected {expected}"


def fmi_problem(md, version=None, interface=None):
    """Why the master cannot run the FMU of model description `md` (or, with `version`, why it
    is not that FMI version; with `interface`, "co-simulation" or "model-exchange", why it does
    not offer that), or None. An FMU without co-simulation runs through Model Exchange when it
    offers that. FMI 3.0 descriptions are renamed to the master's types (`fmi3.as_master_types`)."""
    found = fmi_version(md) if str(md.fmiVersion) in ("2.0", "3.0") else None
    if version is not None and found != version:
        return f"is FMI {md.fmiVersion}; fmi_version = {version} expects FMI {version}.0"
    # The interface the file asks for, checked first: the messages below are for the default.
    for asked, element, what in (("model-exchange", md.modelExchange, "model exchange"),
                                 ("co-simulation", md.coSimulation, "co-simulation")):
        if found is not None and interface == asked and element is None:
            return f"is FMI {md.fmiVersion} without {what}; interface = {asked!r} expects it"
    me = interface == "model-exchange" or (interface is None and md.coSimulation is None
                                           and md.modelExchange is not None)
    if found == 2 and (md.coSimulation is not None or me):
        return None
    if found == 3:
        problems = unsupported_features(md, "modelExchange" if me else "coSimulation")
        if problems:
            return "is FMI 3.0 and " + "; ".join(problems)
        as_master_types(md)
        return None
    missing = " without co-simulation or model exchange" if usable_interface(md) is None else (
        " without co-simulation" if md.coSimulation is None else "")
    return f"is FMI {md.fmiVersion}{missing}; expected FMI 2.0 or 3.0 co-simulation or model exchange"


# --------------------------------------------------------------------------- checks across sections

def used_variable_problems(instances, shared, connections, events, record, power_bond) -> list[str]:
    """What makes a variable the scenario uses impossible to exchange: a type the master cannot read
    or write, a start value not of its type (inputs' too: an unconnected one holds it), or a value
    reference shared with another variable in use (`shared`: instance -> fmucheck.shared_value_references):
    FMI 2.0 aliases that the scenario sets both of, FMI 3.0 duplicates."""
    written = {n: set(i.parameters) | set(i.start) for n, i in instances.items()}
    read = {n: set() for n in instances}
    for a, x, b, y in connections:
        read[a].add(x)
        written[b].add(y)
    for _, n, v, _ in events:
        written[n].add(v)
    for n, v in [*record, *(power_bond or ())]:
        read[n].add(v)
    problems = []
    for n, inst in instances.items():
        where, used, variables = f"[fmus.{n}] fmu: {inst.fmu.name}", written[n] | read[n], inst.variables
        inputs = {name for name, v in variables.items() if v.causality == "input"}
        for name in sorted((used | inputs) & set(variables)):
            var = variables[name]
            if var.type in INACCESSIBLE_TYPES and name in used:
                problems.append(f"{where}: variable '{name}' is of type {var.type}, which the master cannot "
                                f"read or write; expected a variable of a number, Boolean or String type")
            elif (p := start_problem(var)) is not None:
                problems.append(f"{where}: variable '{name}' {p}")
        fmi2 = str(inst.model_description.fmiVersion) == "2.0"
        pairs = {tuple(sorted((a, b))) for a in used for b in shared.get(n, {}).get(a, ()) if b in used}
        for a, b in sorted(pairs):
            if fmi2 and not {a, b} <= written[n]:
                continue  # FMI 2.0 aliases: one value, set through one of them and read through any
            why = "and the scenario sets both" if fmi2 else "which FMI 3.0 allows an <Alias> only"
            problems.append(f"{where}: '{a}' and '{b}' share value reference {variables[a].valueReference}, "
                            f"{why}; expected a value reference of its own for each variable the scenario uses")
    return problems


def state_support(instances, algorithm, key) -> list[str]:
    """An iterative algorithm repeats steps from saved FMU states: every FMU must offer them."""
    cls = ALGORITHMS.get(algorithm)
    if cls is None or not issubclass(cls, IterativeCoupling):
        return []
    return [f"{key}: {algorithm} repeats each step from saved FMU states, but [fmus.{name}] {inst.fmu.name} "
            f"does not declare canGetAndSetFMUstate; use jacobi or gauss-seidel"
            for name, inst in instances.items() if not _interface(inst).canGetAndSetFMUstate]


def _interface(inst):
    """The model description's interface that instance `inst` runs through."""
    md = inst.model_description
    return md.modelExchange if inst.model_exchange else md.coSimulation


def read_groups(tables, instances, declared) -> list:
    """The [[groups]] entries as GroupSpecs (their members set to run through Model Exchange);
    problems go to tables.problems: names, members that exist, offer ME and are in one group only."""
    groups, member_of = [], {}
    for where, g in tables.array_of_tables("groups", _GROUP_KEYS):
        name, members = g.get("name"), g.get("instances")
        if not isinstance(name, str) or not name or "." in name:
            tables.problems.append(f"{where} name: expected a non-empty name without '.', got {shown(name)}")
            continue
        if name in declared or any(x.name == name for x in groups):
            tables.problems.append(f"{where} name: {name!r} is already an instance's or a group's name")
            continue
        if not (isinstance(members, list) and members and all(isinstance(m, str) for m in members)):
            tables.problems.append(f"{where} instances: expected a list of instance names, got {shown(members)}")
            continue
        found = []
        for key in _ME_KEYS:
            found += getattr(rules, key)(g.get(key), f"{where} {key}")
        for m in members:
            if m not in declared:
                found.append(f"{where} instances: no FMU instance {m!r}{did_you_mean(m, declared)}")
            elif m in member_of:
                found.append(f"{where} instances: {m!r} is already in group {member_of[m]!r}; an instance "
                             f"belongs to one group at most")
            elif m in instances and instances[m].interface == "co-simulation":
                found.append(f"{where} instances: [fmus.{m}] says interface = 'co-simulation'; a group "
                             f"integrates its members through Model Exchange")
            elif m in instances and instances[m].model_description.modelExchange is None:
                found.append(f"{where} instances: {instances[m].fmu.name} ({m}) does not offer Model Exchange")
            else:
                member_of[m] = name
        tables.problems += found
        if not found:
            for m in members:
                if m in instances:
                    instances[m].interface = "model-exchange"
            groups.append(GroupSpec(name, list(members), g.get("solver"), g.get("rtol")))
    return groups


def algebraic_loops(instances, connections) -> list[str]:
    """Direct-feedthrough connections that no stepping order serves, outside the algebraic loops
    (which the algorithms solve, master/loops.py), and loops through non-Real connections (which
    they cannot)."""
    if any(c[0] not in instances or c[2] not in instances for c in connections):
        return []
    stubs = {n: SimpleNamespace(feedthrough=feedthrough(i.model_description)) for n, i in instances.items()}
    connections = [Connection(*c) for c in connections]
    problems = []
    for loop in find_loops(stubs, connections):
        discrete = [c for c in loop if instances[c.dst_instance].variables[c.dst_variable].type != "Real"]
        if discrete:
            problems.append(f"[[connections]]: algebraic loop {', '.join(map(str, loop))}: "
                            f"{', '.join(map(str, discrete))} not Real, so the loop cannot be solved; "
                            f"break it or give an explicit order")
    try:
        dependency_order(stubs, connections)
    except ConfigurationError as err:
        problems += [f"[[connections]]: {p}" for p in err.problems]
    return problems


def builtin_parameters(instances, catalogue) -> list[str]:
    """Parameter values a catalogue's model would refuse when initialization ends."""
    problems = []
    for name, inst in instances.items() if catalogue is not None else ():
        model = inst.model_description.modelName
        if not catalogue.knows(model):
            continue
        p = {v.name: typed_start(v.type, v.start) for v in inst.model_description.modelVariables
             if v.causality == "parameter"}
        p.update(inst.parameters)
        problems += [f"[fmus.{name}.parameters] {m}" for m in catalogue.parameter_problems(model, p)]
    return problems


def shared_parameters(instances, connections, catalogue) -> list[str]:
    """Connected instances must agree on the parameters their catalogue says they share."""
    if catalogue is None:
        return []
    problems = []
    pairs = sorted({tuple(sorted((c[0], c[2]))) for c in connections
                    if c[0] in instances and c[2] in instances and c[0] != c[2]})
    for a, b in pairs:
        ia, ib = instances[a], instances[b]
        common = {n for n in set(ia.variables) & set(ib.variables)
                  if ia.variables[n].causality == "parameter" and ib.variables[n].causality == "parameter"}
        shared = catalogue.shared_parameters(ia.model_description.modelName, ib.model_description.modelName, common)
        for name in sorted(shared):
            xa = ia.parameters.get(name, float(ia.variables[name].start))
            xb = ib.parameters.get(name, float(ib.variables[name].start))
            if xa != xb:
                problems.append(
                    f"[fmus.{b}.parameters] {name}: {xb!r}{'' if name in ib.parameters else ' (default)'} "
                    f"differs from {xa!r}{'' if name in ia.parameters else ' (default)'} in {a}; "
                    f"both models use it (cylinder geometry, initial angle), set the same value on both")
    return problems


def unconnected_inputs(instances, connected, events, catalogue):
    """(problems, warnings) of the inputs no connection drives: a problem for a catalogue's model
    that needs them driven, unless [fmus.<instance>.start] or an event sets them; a warning,
    naming the value held, for any other FMU."""
    evented = {(e[1], e[2]) for e in events}
    problems, warnings = [], []
    for name, inst in instances.items():
        model = inst.model_description.modelName
        for var in inst.model_description.modelVariables:
            ref = (name, var.name)
            if (var.causality != "input" or ref in connected or var.name in inst.start or ref in evented
                    or start_problem(var)):  # refused by used_variable_problems
                continue
            if catalogue is not None and catalogue.needs_inputs_driven(model):
                problems.append(
                    f"[fmus.{name}] input '{var.name}': not connected; the {model} model needs it driven: "
                    f"add a [[connections]] entry to '{name}.{var.name}', or set a constant in [fmus.{name}.start]")
            elif var.start is None:
                warnings.append(f"input {name}.{var.name} is not connected and declares no start value: "
                                f"it holds whatever the FMU starts it with for the whole run")
            else:
                unit = var.unit or (var.declaredType.unit if var.declaredType is not None else None)
                warnings.append(f"input {name}.{var.name} is not connected: it holds its start value "
                                f"{shown(typed_start(var.type, var.start))}{' ' + unit if unit else ''} "
                                f"for the whole run")
    return problems, warnings


def step_control_problems(sc, where) -> list[str]:
    """Problems with the error-control settings of scenario `sc`, each named by where[key]."""
    problems = (rules.check_every(sc.check_every, where["check_every"])
                + rules.tolerance(sc.tolerance, where["tolerance"])
                + rules.step(sc.step_min, where["step_min"]) + rules.step(sc.step_max, where["step_max"])
                + rules.step_range(sc.step_min, sc.step_max, where["step_min"]))
    if sc.tolerance is not None:
        problems += rules.error_control(sc.fixed_step_instances(), where["tolerance"])
    return problems


def substep_problems(substeps, settings, where) -> list[str]:
    """Every sub-step of the smallest communication step (step_min under error control) must span 1 ns."""
    step, key = settings["step"], "step"
    if settings["tolerance"] is not None:  # error control may shorten the step to step_min
        step, key = settings["step_min"] if settings["step_min"] is not None else DEFAULT_STEP_MIN, "step_min"
    if rules.step(step, key) or step is None:
        return []  # reported with the step
    shortest = f"{where[key]} {step:g} s" if settings[key] is not None else f"the default step_min {step:g} s"
    return rules.substep_length(substeps, step, shortest)


# --------------------------------------------------------------------------- sections

class _Tables:
    """The parsed data and the problems found in it, with the accessors every section uses."""

    def __init__(self, path, data):
        self.path, self.data = path, data
        self.problems = []

    def table(self, key, what):
        """The table data[key] ({} when absent)."""
        value = self.data.get(key, {})
        if not isinstance(value, dict):
            self.problems.append(f"[{key}]: expected a table {what}")
            return {}
        return value

    def array_of_tables(self, key, keys):
        """(position key, table) for each well-formed [[key]] entry."""
        entries = self.data.get(key, [])
        what = f"a table with {', '.join(sorted(keys))}"
        if not isinstance(entries, list):
            self.problems.append(f"{key}: expected an array of tables [[{key}]], each {what}")
            return
        for i, entry in enumerate(entries):
            where = f"[[{key}]] #{i + 1}"
            if not isinstance(entry, dict):
                self.problems.append(f"{where}: expected {what}")
                continue
            unknown_keys(where, entry, keys, self.problems)
            yield where, entry


def _settings(tables, overrides):
    """Master settings from [simulation], overrides applied; (settings, where) with a bad value set to None."""
    sim = tables.table("simulation", "of master settings")
    unknown_keys("[simulation]", sim, SIM_KEYS, tables.problems)
    settings = {k: (overrides[k] if overrides.get(k) is not None else sim.get(k, d)) for k, d in _DEFAULTS.items()}
    where = {k: ("--" + k.replace("_", "-") if overrides.get(k) is not None else f"[simulation] {k}")
             for k in settings}
    found = rules.settings(settings, where)
    order = settings["order"]
    if order is not None and not (isinstance(order, list) and all(isinstance(n, str) for n in order)):
        found["order"] = [f"{where['order']}: expected a list naming every instance once, "
                          f"got {type_name(order)} {shown(order)}"]
    bond = settings["power_bond"]
    if bond is not None and not isinstance(bond, list):
        found["power_bond"] = [f"{where['power_bond']}: expected a list of two '<instance>.<output>' names, "
                               f"got {type_name(bond)} {shown(bond)}"]
    if not isinstance(settings["error_indicator"], str):
        found["error_indicator"] = rules.error_indicator(settings["error_indicator"], where["error_indicator"])
    for key, problems in found.items():
        tables.problems += problems
        settings[key] = None
    for key in ("step", "start", "stop"):
        if settings[key] is None and key not in found:
            tables.problems.append(f"{where[key]}: missing; expected a number of seconds")
    return settings, where


class _Fmus:
    """The [fmus.<instance>] tables: each FMU found, read and checked, its values checked."""

    def __init__(self, tables, fmu_dir, catalogue):
        self.tables, self.fmu_dir, self.catalogue = tables, fmu_dir, catalogue
        self.problems = tables.problems
        self.instances, self.substeps = {}, {}
        self.shared, self.warnings, self.validated = {}, [], set()
        self.builtin = ", ".join(catalogue.names) if catalogue is not None else ""
        fmus = tables.table("fmus", "of [fmus.<instance>] tables")
        if not fmus:
            self.problems.append("[fmus]: expected at least one table [fmus.<instance>] with key 'fmu'")
        self.declared = list(fmus)
        for name, spec in fmus.items():
            self.instance(name, spec)

    def instance(self, name, spec):
        """Check one [fmus.<name>] table into self.instances."""
        where = f"[fmus.{name}]"
        if "." in name or not name:
            self.problems.append(f"{where}: an instance name must be non-empty and without '.', "
                                 f"since variables are named '<instance>.<variable>'")
            return
        if not isinstance(spec, dict):
            self.problems.append(f"{where}: expected a table")
            return
        unknown_keys(where, spec, _FMU_KEYS, self.problems)
        ref = spec.get("fmu")
        if not isinstance(ref, str):
            models = f" or a built-in model name ({self.builtin})" if self.builtin else ""
            self.problems.append(f"{where} fmu: expected a path to an .fmu{models}, got {shown(ref)}")
            return
        version = spec.get("fmi_version")
        if (p := rules.fmi_version(version, f"{where} fmi_version")):
            self.problems += p
            return
        found = []
        for key, rule in (("interface", rules.interface), *((k, getattr(rules, k)) for k in _ME_KEYS)):
            found += rule(spec.get(key), f"{where} {key}")
        if found:
            self.problems += found
            return
        md, fmu = self.model_description(where, ref, version, spec.get("interface"))
        if md is None:
            return
        shared = shared_value_references(md)  # before fmi_problem expands FMI 3.0 arrays
        if (p := fmi_problem(md, version, spec.get("interface"))) is not None:
            self.problems.append(f"{where} fmu: {fmu} {p}")
            return
        inst = self.instances[name] = Instance(name, fmu, md, interface=spec.get("interface"),
                                               solver=spec.get("solver"), rtol=spec.get("rtol"))
        self.shared[name] = shared
        self.validate(fmu)
        if "substeps" in spec:
            if (p := rules.substeps(spec["substeps"], f"{where} substeps")):
                self.problems += p
            else:
                self.substeps[name] = spec["substeps"]
        self.values(inst, spec, "parameters", lambda v: v.causality == "parameter", "a parameter")
        self.values(inst, spec, "start", lambda v: v.causality != "parameter" and
                    (v.causality == "input" or v.initial in ("exact", "approx")),
                    "an input or a variable with an exact/approx start value")

    def validate(self, fmu):
        """fmpy's strict validation of FMU file `fmu`, once per file: what it finds is one warning."""
        if fmu not in self.validated:
            self.validated.add(fmu)
            if (warning := validation_warning(fmu, validation_problems(fmu))) is not None:
                self.warnings.append(warning)

    def resolve(self, ref, version):
        """Path of the .fmu `ref` names: a catalogue's model (built when stale) or a path relative to the file."""
        if self.catalogue is not None and ref in self.catalogue.names:
            return self.catalogue.fmu(ref, self.fmu_dir, version)
        path = Path(ref)
        return path if path.is_absolute() else (self.tables.path.parent / path)

    def model_description(self, where, ref, version, chosen=None):
        """(model description, .fmu path) of `ref` run through interface `chosen` (None: its
        default), or (None, None) after recording a problem."""
        try:
            fmu = self.resolve(ref, version)
            if not fmu.is_file():
                expected = (f"an .fmu file or a built-in model name: {self.builtin}" if self.builtin else
                            "an .fmu file; model names need the application's catalogue of built-in models")
                self.problems.append(f"{where} fmu: file not found: {shown_path(fmu)} (expected {expected})")
                return None, None
            return read_checked(fmu, chosen), fmu
        except OSError as err:  # a name the OS refuses, an unreadable file or cache folder
            if self.catalogue is not None and ref in self.catalogue.names:
                folder = self.catalogue.folder(self.fmu_dir)
                self.problems.append(f"{where} fmu: the built-in {ref} cannot be built into {shown_path(folder)} "
                                     f"(--fmu-dir, default the user cache folder): {err.strerror or err}")
            else:
                self.problems.append(f"{where} fmu: {shown_path(err.filename or ref)}: {err.strerror or err}")
        except FmuFileError as err:
            self.problems.append(f"{where} fmu: {fmu} cannot run here: {err}")
        return None, None

    def values(self, inst, spec, table, settable, what):
        """Check [fmus.<instance>.<table>] name = value pairs into inst.<table>."""
        values = spec.get(table, {})
        if not isinstance(values, dict):
            self.problems.append(f"[fmus.{inst.name}.{table}]: expected a table of name = value")
            return
        variables = inst.variables
        for var_name, value in values.items():
            key = f"[fmus.{inst.name}.{table}] {var_name}"
            var = variables.get(var_name)
            if var is None:
                candidates = [v.name for v in variables.values() if settable(v)]
                self.problems.append(f"{key}: {inst.fmu.name} has no variable '{var_name}'"
                                     f"{did_you_mean(var_name, candidates)}")
            elif not settable(var):
                self.problems.append(f"{key}: '{var_name}' of {inst.fmu.name} has causality "
                                     f"'{var.causality}'; expected {what}")
            elif (p := value_problem(var, value)) is not None:
                self.problems.append(f"{key}: {p}")
            else:
                getattr(inst, table)[var_name] = value


class _References:
    """What names '<instance>.<variable>': [[connections]], [record], [[events]] and the power bond."""

    def __init__(self, tables, fmus):
        self.tables, self.problems = tables, tables.problems
        self.instances, self.declared = fmus.instances, fmus.declared
        self.connected_inputs = {}  # (instance, input) -> "[[connections]] #n" that drives it
        self.connection_extrapolation, self.connection_nominal = {}, {}

    def variable(self, ref, key, causalities=()):
        """(instance, variable) for 'instance.variable', or None after recording a problem."""
        if not isinstance(ref, str) or "." not in ref:
            self.problems.append(f"{key}: expected '<instance>.<variable>', got {shown(ref)}")
            return None
        inst_name, var_name = ref.split(".", 1)
        if inst_name not in self.instances:
            if inst_name not in self.declared:  # else its [fmus] table was already reported
                self.problems.append(f"{key}: no FMU instance '{inst_name}'; instances: "
                                     f"{', '.join(self.declared) or 'none'}")
            return None
        inst = self.instances[inst_name]
        var = inst.variables.get(var_name)
        if var is None:
            self.problems.append(f"{key}: {inst.fmu.name} has no variable '{var_name}'"
                                 f"{did_you_mean(var_name, list(inst.variables))}")
            return None
        if causalities and var.causality not in causalities:
            self.problems.append(f"{key}: '{ref}' has causality '{var.causality}'; "
                                 f"expected {' or '.join(causalities)}")
            return None
        return inst_name, var_name

    def connections(self):
        """(src_instance, src_variable, dst_instance, dst_variable) for each [[connections]]."""
        connections = []
        for where, c in self.tables.array_of_tables("connections", _CONNECTION_KEYS):
            src = self.variable(c.get("from"), f"{where} from", ("output",))
            dst = self.variable(c.get("to"), f"{where} to", ("input",))
            if not (src and dst):
                continue
            ts = self.instances[src[0]].variables[src[1]].type
            td = self.instances[dst[0]].variables[dst[1]].type
            if ts != td:
                self.problems.append(f"{where}: '{c['from']}' is {ts} but '{c['to']}' is {td}")
            elif dst in self.connected_inputs:
                self.problems.append(f"{where} to: input '{c['to']}' is already driven by "
                                     f"{self.connected_inputs[dst]}")
            else:
                self.connected_inputs[dst] = where
                connections.append((*src, *dst))
                self.connection_settings(where, c, (*src, *dst), ts)
        return connections

    def connection_settings(self, where, c, key, var_type):
        """A connection's own nominal value and extrapolation order."""
        if "nominal" in c:
            if is_number(c["nominal"]) and math.isfinite(c["nominal"]) and c["nominal"] > 0:
                self.connection_nominal[key] = float(c["nominal"])
            else:
                self.problems.append(f"{where} nominal: expected a positive number (the error "
                                     f"indicator's scale of this connection), got {c['nominal']!r}")
        if "extrapolation" in c:
            if var_type != "Real" and c["extrapolation"] != 0:
                self.problems.append(f"{where} extrapolation: a {var_type} connection is exchanged "
                                     f"at communication points only; expected 0 or no key")
            elif (p := rules.extrapolation(c["extrapolation"], f"{where} extrapolation")):
                self.problems += p
            else:
                self.connection_extrapolation[key] = c["extrapolation"]

    def record(self):
        """(instance, variable) to record: [record] variables, or every output."""
        rec = self.tables.table("record", "with key 'variables'")
        unknown_keys("[record]", rec, _RECORD_KEYS, self.problems)
        patterns = rec.get("variables")
        if patterns is None:
            return [(n, v.name) for n, inst in self.instances.items()
                    for v in inst.model_description.modelVariables
                    if v.causality == "output" and v.type not in INACCESSIBLE_TYPES]
        if not isinstance(patterns, list) or not all(isinstance(p, str) for p in patterns):
            self.problems.append(f"[record] variables: expected a list of '<instance>.<variable>' "
                                 f"(wildcards allowed), got {shown(patterns)}")
            return []
        record = []
        all_names = [f"{n}.{v}" for n, inst in self.instances.items() for v in inst.variables]
        for pat in patterns:
            # A name as it stands wins over a pattern: array elements (FMI 3.0) are named y[1].
            matches = fnmatch.filter(all_names, pat) if any(ch in pat for ch in "*?[") \
                and pat not in all_names else [pat]
            if not matches and pat.split(".", 1)[0] in set(self.declared) - set(self.instances):
                continue  # its FMU was reported already
            if not matches:
                self.problems.append(f"[record] variables: '{pat}' matches no variable")
            for m in matches:
                ref = self.variable(m, f"[record] variables '{pat}'")
                if ref and ref not in record:
                    record.append(ref)
        return record

    def power_bond(self, bond, where):
        """The [simulation] power_bond as two (instance, output) pairs, checked; None when absent."""
        if bond is None:
            return None
        if not (isinstance(bond, list) and len(bond) == 2):
            self.problems.append(f"{where}: expected two '<instance>.<output>' work variables, got {bond!r}")
            return None
        pairs = [self.variable(ref, where, ("output",)) for ref in bond]
        return tuple(pairs) if all(pairs) else None


class _Events:
    """The [[events]] tables: (time, instance, variable, value), each checked against the grid."""

    def __init__(self, tables, refs, grid):
        self.problems, self.refs, self.grid = tables.problems, refs, grid
        self.events = []
        for where, ev in tables.array_of_tables("events", _EVENT_KEYS):
            self.event(where, ev)

    def time(self, where, t):
        """The event's time [s], or None after recording a problem."""
        if (p := rules.seconds(t, f"{where} time")) or t is None:
            self.problems += p or [f"{where} time: expected a number of seconds, got NoneType None"]
            return None
        grid = self.grid
        if grid is not None:
            n = grid.index_at_or_after(t)
            if n < 0:
                self.problems.append(f"{where} time: {t!r} s is before the start time {grid.time(0)!r} s")
            elif n >= grid.n_steps:
                self.problems.append(
                    f"{where} time: {t!r} s would take effect at the stop time, after the last step; "
                    f"expected at most {grid.time(grid.n_steps - 1)!r} s (an event acts at the first "
                    f"communication point at or after its time)")
        return t

    def event(self, where, ev):
        t = self.time(where, ev.get("time"))
        ref = self.refs.variable(ev.get("variable"), f"{where} variable")
        if not ref:
            return
        var = self.refs.instances[ref[0]].variables[ref[1]]
        if not (var.causality == "input" or (var.causality == "parameter" and var.variability == "tunable")):
            self.problems.append(f"{where} variable: '{ev['variable']}' is a {var.variability} "
                                 f"{var.causality}; events can set inputs and tunable parameters only")
        elif ref in self.refs.connected_inputs:
            self.problems.append(f"{where} variable: '{ev['variable']}' is driven by "
                                 f"{self.refs.connected_inputs[ref]}; an event would be overwritten")
        elif "value" not in ev:
            self.problems.append(f"{where} value: missing")
        elif (p := value_problem(var, ev["value"])) is not None:
            self.problems.append(f"{where} value: {p}")
        elif t is not None:
            self.events.append((t, ref[0], ref[1], ev["value"]))


class _Checker:
    """Validates one parsed scenario section by section, collecting every problem."""

    def __init__(self, path, data, fmu_dir, catalogue):
        self.tables = _Tables(path, data)
        self.fmu_dir, self.catalogue = fmu_dir, catalogue

    def scenario(self, overrides) -> Scenario:
        """The validated Scenario, or ScenarioError with every problem."""
        tables, problems = self.tables, self.tables.problems
        unknown_keys("top level", tables.data, TOP_KEYS, problems)
        description = tables.data.get("description", "")
        if not isinstance(description, str):
            problems.append(f"description: expected a string, got {type_name(description)}")
        settings, where = _settings(tables, overrides)
        fmus = _Fmus(tables, self.fmu_dir, self.catalogue)
        instances = fmus.instances
        groups = read_groups(tables, instances, fmus.declared)
        grouped = {m for g in groups for m in g.instances}
        for name, inst in instances.items():
            for key in _ME_KEYS:
                if getattr(inst, key) is not None and (name in grouped or not inst.model_exchange):
                    problems.append(f"[fmus.{name}] {key}: " + (
                        "its group's solver integrates it; set it in the [[groups]] entry" if name in grouped else
                        "only for an instance the master integrates (interface = 'model-exchange')"))
        # A group is stepped as one: a member's own sub-steps would be ignored without a word.
        problems += [f"[fmus.{name}] substeps: {name} is in a [[groups]] entry, whose solver steps its "
                     f"members together; remove substeps" for name in fmus.substeps if name in grouped]
        problems += state_support(instances, settings["algorithm"], where["algorithm"])
        reported = len(problems)
        refs = _References(tables, fmus)
        connections = refs.connections()
        # Else an input may look unconnected only because its connection or FMU was reported.
        connections_ok = len(problems) == reported and len(instances) == len(fmus.declared)
        order = settings["order"]
        if order is not None and sorted(order) != sorted(fmus.declared):
            problems.append(f"{where['order']}: expected a list naming every instance once "
                            f"({', '.join(fmus.declared)}), got {shown(order)}")
        elif order is None:
            problems += algebraic_loops(instances, connections)
        problems += shared_parameters(instances, connections, self.catalogue)
        problems += builtin_parameters(instances, self.catalogue)
        record = refs.record()
        grid = self.grid(settings)
        if grid is not None:
            problems += rules.whole_steps([n for n, i in instances.items() if i.fixed_step], grid,
                                          f"{where['step']} (and {where['stop']})")
        problems += substep_problems(fmus.substeps, settings, where)
        events = _Events(tables, refs, grid).events
        problems += rules.error_indicator(settings["error_indicator"], where["error_indicator"],
                                          settings["power_bond"])
        power_bond = refs.power_bond(settings["power_bond"], where["power_bond"])
        problems += used_variable_problems(instances, fmus.shared, connections, events, record, power_bond)
        missing, warnings = (unconnected_inputs(instances, refs.connected_inputs, events, self.catalogue)
                             if connections_ok else ([], []))
        problems += missing
        warnings[:0] = fmus.warnings
        if problems:
            raise ScenarioError(tables.path, problems)
        sc = Scenario(path=tables.path, description=description, instances=instances,
                      connections=connections, algorithm=settings["algorithm"],
                      step=float(settings["step"]), start=float(settings["start"]),
                      stop=float(settings["stop"]), order=order, record=record,
                      events=sorted(events, key=lambda e: e[0]), extrapolation=settings["extrapolation"],
                      extrapolation_given=(where["extrapolation"].startswith("--")
                                           or "extrapolation" in tables.data.get("simulation", {})
                                           or bool(refs.connection_extrapolation)),
                      connection_extrapolation=refs.connection_extrapolation,
                      connection_nominal=refs.connection_nominal,
                      tolerance=settings["tolerance"], step_min=settings["step_min"],
                      step_max=settings["step_max"], error_indicator=settings["error_indicator"],
                      power_bond=power_bond, check_every=settings["check_every"],
                      substeps=fmus.substeps, **{k: settings[k] for k in ITERATION_KEYS},
                      warnings=warnings, catalogue=self.catalogue, groups=groups)
        problems += step_control_problems(sc, where)
        if problems:
            raise ScenarioError(tables.path, problems)
        return sc

    @staticmethod
    def grid(settings):
        """The time grid of good settings; None when the settings are wrong (and reported)."""
        try:
            return TimeGrid.from_seconds(settings["start"], settings["step"], settings["stop"])
        except (ConfigurationError, TypeError, OverflowError):
            return None
