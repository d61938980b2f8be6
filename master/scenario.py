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
from functools import cached_property
from types import SimpleNamespace
from pathlib import Path

import fmpy

from .algorithms import ALGORITHMS, EXTRAPOLATION_ORDERS, Connection, dependency_order
from .acceleration import ACCELERATIONS
from .execution import TimeGrid, fixed_step_problems
from .iterative import IterativeCoupling
from .slave import ConfigurationError, feedthrough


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

    @cached_property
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
    extrapolation: int = 0  # global input-extrapolation order
    connection_extrapolation: dict = field(default_factory=dict)  # connection tuple -> own order
    iteration_tolerance: float | None = None  # the iterative algorithms' settings (None: their default)
    max_iterations: int | None = None
    acceleration: str | None = None
    substeps: dict = field(default_factory=dict)  # instance -> sub-steps per communication step
    connection_nominal: dict = field(default_factory=dict)  # connection tuple -> indicator scale
    tolerance: float | None = None  # error-controlled step when set (master/stepcontrol.py)
    step_min: float | None = None
    step_max: float | None = None
    error_indicator: str = "doubling"
    power_bond: tuple | None = None  # ((instance, work output), (instance, work output))
    check_every: int = 1  # step doubling on every n-th step only

    def master_connections(self) -> list:
        """The connections as the master's `Connection`s, each with its own extrapolation order."""
        return [Connection(*c, self.connection_extrapolation.get(c), self.connection_nominal.get(c))
                for c in self.connections]

    def step_control(self):
        """The run's stepcontrol.StepControl, or None for a fixed step."""
        from .stepcontrol import StepControl

        if self.tolerance is None:
            return None
        return StepControl(self.tolerance, self.step_min, self.step_max, self.error_indicator,
                           self.power_bond, self.check_every)

    def algorithm_options(self) -> dict:
        """Keyword arguments of the algorithm: `substeps`, and an iterative algorithm's settings that are set."""
        options = {"substeps": dict(self.substeps)} if self.substeps else {}
        if issubclass(ALGORITHMS[self.algorithm], IterativeCoupling):
            options.update({k: getattr(self, k) for k in ITERATION_KEYS if getattr(self, k) is not None})
        return options


_TOP_KEYS = {"description", "simulation", "fmus", "connections", "record", "events"}
ITERATION_KEYS = ("iteration_tolerance", "max_iterations", "acceleration")
"""[simulation] settings of the iterative algorithms (master/iterative.py); others ignore them."""
STEP_CONTROL_KEYS = ("tolerance", "step_min", "step_max", "error_indicator", "power_bond", "check_every")
"""[simulation] settings of the error-controlled step (master/stepcontrol.py)."""
_SIM_KEYS = {"algorithm", "step", "start", "stop", "order", "extrapolation", *ITERATION_KEYS, *STEP_CONTROL_KEYS}
#: What [simulation] error_indicator may name (master/indicators.py).
ERROR_INDICATORS = ("doubling", "connections", "energy")
_FMU_KEYS = {"fmu", "parameters", "start", "substeps"}
_CONNECTION_KEYS = {"from", "to", "extrapolation", "nominal"}
_RECORD_KEYS = {"variables"}
_EVENT_KEYS = {"time", "variable", "value"}


def _is_number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _is_order(x):
    return isinstance(x, int) and not isinstance(x, bool) and x in EXTRAPOLATION_ORDERS


def _type_name(x):
    return type(x).__name__


def iteration_problems(settings, where):
    """Problems with the iteration settings in `settings` (None: unset), each named by `where[key]`."""
    problems = []
    tol, n, acc = (settings.get(k) for k in ITERATION_KEYS)
    if tol is not None and not (_is_number(tol) and 0 < tol < 1):
        problems.append(f"{where['iteration_tolerance']}: expected a number between 0 and 1 "
                        f"(relative to nominal), got {tol!r}")
    if n is not None and not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
        problems.append(f"{where['max_iterations']}: expected a whole number of iterations >= 1, got {n!r}")
    if acc is not None and acc not in ACCELERATIONS:
        problems.append(f"{where['acceleration']}: expected one of {', '.join(ACCELERATIONS)}, got {acc!r}")
    return problems


def did_you_mean(name, candidates):
    """' (did you mean ...?)' for the closest of candidates to name, or ''."""
    close = difflib.get_close_matches(name, list(candidates), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _unknown_keys(where, table, allowed, problems):
    for key in table:
        if key not in allowed:
            problems.append(f"{where}: unknown key '{key}'{did_you_mean(key, sorted(allowed))}; "
                            f"expected one of {', '.join(sorted(allowed))}")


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


#: Files that are SSP 1.0 systems rather than TOML scenarios (master/ssp.py reads them).
SSP_SUFFIXES = (".ssp", ".ssd")


def load(path, *, step=None, algorithm=None, stop=None, extrapolation=None, fmu_dir=None,
         iteration_tolerance=None, max_iterations=None, acceleration=None,
         tolerance=None, step_min=None, step_max=None, check_every=None) -> Scenario:
    """Read and validate a scenario: a TOML file, or an SSP archive (.ssp) or bare .ssd by suffix.

    Command-line overrides (step [s], algorithm, stop [s], global extrapolation order, the
    iteration settings, tolerance, step_min and step_max [s] and check_every of the
    error-controlled step) win. Raises ScenarioError listing every problem found.
    """
    path = Path(path)
    overrides = {"step": step, "algorithm": algorithm, "stop": stop, "extrapolation": extrapolation,
                 "iteration_tolerance": iteration_tolerance, "max_iterations": max_iterations,
                 "acceleration": acceleration,
                 "tolerance": tolerance, "step_min": step_min, "step_max": step_max,
                 "check_every": check_every}
    if path.suffix.lower() in SSP_SUFFIXES:
        return _step_control(path, _load_ssp(path, path, overrides, "--extrapolation"), overrides)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(path, ["file not found"]) from None
    except OSError as err:
        raise ScenarioError(path, [f"cannot be read: {err.strerror or err}"]) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ScenarioError(path, [f"not valid TOML: {err}"]) from None
    if "ssp" in data:
        return _step_control(path, _from_ssp(path, data, overrides), overrides)
    return check(path, data, overrides=overrides, fmu_dir=fmu_dir)


def _step_control(path, sc, overrides):
    """Scenario `sc` of an SSP with the command line's error-control settings, checked."""
    problems = []
    for key in ("tolerance", "step_min", "step_max", "check_every"):
        if overrides.get(key) is not None:
            setattr(sc, key, overrides[key])
    _check_step_control(sc, {k: f"--{k.replace('_', '-')}"
                             for k in ("tolerance", "step_min", "step_max", "check_every")}, problems)
    if problems:
        raise ScenarioError(path, problems)
    return sc


def _check_step_control(sc, where, problems):
    """Problems with the error-control settings of scenario `sc` (each named by `where[key]`)."""
    tol = sc.tolerance
    every = sc.check_every
    if not (isinstance(every, int) and not isinstance(every, bool) and every >= 1):
        problems.append(f"{where.get('check_every', '[simulation] check_every')}: expected a whole number "
                        f"of steps, at least 1, got {every!r}")
    if tol is not None and not (_is_number(tol) and 0 < tol < 1):
        problems.append(f"{where['tolerance']}: expected a number between 0 and 1, got {tol!r}")
    for key in ("step_min", "step_max"):
        v = getattr(sc, key)
        if v is not None and not (_is_number(v) and math.isfinite(v) and v >= 1e-9):
            problems.append(f"{where[key]}: expected a positive number of seconds (at least 1e-9), got {v!r}")
    if (_is_number(sc.step_min) and _is_number(sc.step_max) and sc.step_min > sc.step_max):
        problems.append(f"{where['step_min']}: {sc.step_min!r} s is larger than step_max {sc.step_max!r} s")
    if tol is not None:
        fixed = [n for n, i in sc.instances.items()
                 if not i.model_description.coSimulation.canHandleVariableCommunicationStepSize]
        if fixed:
            problems.append(f"{where['tolerance']}: {', '.join(fixed)} declares "
                            f"canHandleVariableCommunicationStepSize=\"false\" (its step cannot change), "
                            f"so the communication step cannot be error-controlled; run without a tolerance")


def check(path, data, *, overrides=None, fmu_dir=None) -> Scenario:
    """Validate scenario `data` (parsed TOML, or what another format maps onto it) read from `path`.

    Raises ScenarioError listing every problem, each naming the key.
    """
    return _Checker(Path(path), data, fmu_dir).scenario(overrides or {})


_SSP_KEYS = {"description", "ssp", "simulation"}

#: Parameters every built-in FMU has for its own integrator: each instance may set its own.
SOLVER_PARAMETERS = {"rtol", "atol"}


def _from_ssp(path, data, overrides):
    """A TOML file that points to an SSP archive (key `ssp`); its [simulation] settings win over the SSP's."""
    problems = []
    _unknown_keys("top level (with 'ssp')", data, _SSP_KEYS, problems)
    sim = data.get("simulation", {})
    if not isinstance(sim, dict):
        problems.append("[simulation]: expected a table of master settings")
        sim = {}
    _unknown_keys("[simulation] (with 'ssp')", sim, {"algorithm", "step", "stop", "extrapolation",
                                                     *ITERATION_KEYS}, problems)
    if not isinstance(data["ssp"], str):
        problems.append(f"ssp: expected the path of an .ssp archive, got {data['ssp']!r}")
    # Checked here, where they are written: the SSP reader would report them as its overrides.
    for key in ("step", "stop"):
        v = sim.get(key)
        if v is not None and not (_is_number(v) and math.isfinite(v) and v >= 1e-9):
            problems.append(f"[simulation] {key}: expected a positive number of seconds, got {v!r}")
    if sim.get("algorithm") is not None and sim["algorithm"] not in ALGORITHMS:
        problems.append(f"[simulation] algorithm: expected one of {', '.join(ALGORITHMS)}, got {sim['algorithm']!r}")
    if problems:
        raise ScenarioError(path, problems)
    settings = {k: overrides.get(k) if overrides.get(k) is not None else sim.get(k)
                for k in ("algorithm", "step", "stop", "extrapolation", *ITERATION_KEYS)}
    ssp_path = Path(data["ssp"]) if Path(data["ssp"]).is_absolute() else path.parent / data["ssp"]
    sc = _load_ssp(path, ssp_path, settings, "[simulation] extrapolation")
    if "description" in data:
        sc.description = data["description"]
    return sc


def _load_ssp(path, ssp_path, settings, key):
    """load_ssp of ssp_path with settings; the extrapolation order, which SSP has no place for,
    comes only from `settings` (checked and reported as `key` of `path`)."""
    from .ssp import load_ssp

    order = settings["extrapolation"]
    if order is not None and not _is_order(order):
        raise ScenarioError(path, [f"{key}: expected an extrapolation order "
                                   f"{', '.join(map(str, EXTRAPOLATION_ORDERS))}, got {order!r}"])
    cli = key.startswith("--")  # `key` says where the settings came from: the command line or the file
    where = {k: "--" + k.replace("_", "-") if cli else f"[simulation] {k}" for k in ITERATION_KEYS}
    problems = iteration_problems(settings, where)
    if problems:
        raise ScenarioError(path, problems)
    sc = load_ssp(ssp_path, step=settings["step"], algorithm=settings["algorithm"], stop=settings["stop"])
    if order is not None:
        sc.extrapolation = order
    for k in ITERATION_KEYS:
        if settings.get(k) is not None:
            setattr(sc, k, settings[k])
    return sc


class _Checker:
    """Validates one parsed scenario section by section, collecting every problem."""

    def __init__(self, path, data, fmu_dir):
        self.path, self.data, self.fmu_dir = path, data, fmu_dir
        self.problems = []
        self.instances = {}
        self.connected_inputs = {}  # (instance, input) -> "[[connections]] #n" that drives it
        self.connection_extrapolation = {}
        self.connection_nominal = {}
        self.substeps = {}

    def scenario(self, overrides) -> Scenario:
        """The validated Scenario, or ScenarioError with every problem."""
        _unknown_keys("top level", self.data, _TOP_KEYS, self.problems)
        description = self.data.get("description", "")
        if not isinstance(description, str):
            self.problems.append(f"description: expected a string, got {_type_name(description)}")
        settings = self.simulation(overrides)
        self.fmus()
        self.state_support(settings)
        connections = self.connections()
        order = settings["order"]
        if order is not None and (not isinstance(order, list) or not all(isinstance(n, str) for n in order)
                                  or sorted(order) != sorted(self.declared)):
            self.problems.append(f"{settings['where']['order']}: expected a list naming every instance once "
                                 f"({', '.join(self.declared)}), got {order!r}")
        elif order is None:
            self.algebraic_loops(connections)
        self.shared_parameters(connections)
        self.builtin_parameters()
        record = self.record()
        try:
            grid = TimeGrid.from_seconds(settings["start"], settings["step"], settings["stop"])
        except (ConfigurationError, TypeError):
            grid = None  # the settings are wrong, and simulation() said so
        if grid is not None:
            self.problems += fixed_step_problems(
                [n for n, i in self.instances.items()
                 if not i.model_description.coSimulation.canHandleVariableCommunicationStepSize],
                grid, f"{settings['where']['step']} (and {settings['where']['stop']})")
        events = self.events(grid)
        power_bond = self.power_bond(settings)
        if self.problems:
            raise ScenarioError(self.path, self.problems)
        sc = Scenario(path=self.path, description=description, instances=self.instances,
                        connections=connections, algorithm=settings["algorithm"],
                        step=float(settings["step"]), start=float(settings["start"]),
                        stop=float(settings["stop"]), order=order, record=record,
                        events=sorted(events, key=lambda e: e[0]),
                        extrapolation=settings["extrapolation"],
                        connection_extrapolation=self.connection_extrapolation,
                        connection_nominal=self.connection_nominal,
                        tolerance=settings["tolerance"], step_min=settings["step_min"],
                        step_max=settings["step_max"], error_indicator=settings["error_indicator"],
                        power_bond=power_bond, check_every=settings["check_every"],
                        substeps=self.substeps, **{k: settings[k] for k in ITERATION_KEYS})
        _check_step_control(sc, settings["where"], self.problems)
        if self.problems:
            raise ScenarioError(self.path, self.problems)
        return sc

    def power_bond(self, settings):
        """The [simulation] power_bond as two (instance, output) pairs, checked; None when absent."""
        bond, where = settings["power_bond"], settings["where"]["power_bond"]
        indicator = settings["error_indicator"]
        if indicator not in ERROR_INDICATORS:
            self.problems.append(f"{settings['where']['error_indicator']}: expected one of "
                                 f"{', '.join(ERROR_INDICATORS)}, got {indicator!r}")
        if bond is None:
            if indicator == "energy":
                self.problems.append(f"{settings['where']['error_indicator']}: 'energy' needs [simulation] "
                                     f"power_bond = [\"<instance>.<work>\", \"<instance>.<work>\"]")
            return None
        if not (isinstance(bond, list) and len(bond) == 2):
            self.problems.append(f"{where}: expected two '<instance>.<output>' work variables, got {bond!r}")
            return None
        pairs = [self.variable(ref, where, ("output",)) for ref in bond]
        return tuple(pairs) if all(pairs) else None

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
            _unknown_keys(where, entry, keys, self.problems)
            yield where, entry

    def simulation(self, overrides):
        """Master settings from [simulation], command-line overrides applied."""
        sim = self.table("simulation", "of master settings")
        _unknown_keys("[simulation]", sim, _SIM_KEYS, self.problems)
        settings = {k: (overrides[k] if overrides.get(k) is not None else sim.get(k, d))
                    for k, d in (("algorithm", "jacobi"), ("step", None), ("start", 0.0),
                                 ("stop", None), ("order", None), ("extrapolation", 0),
                                 ("tolerance", None), ("step_min", None), ("step_max", None),
                                 ("error_indicator", "doubling"), ("power_bond", None), ("check_every", 1),
                                 *((k, None) for k in ITERATION_KEYS))}
        where = {k: ("--" + k.replace("_", "-") if overrides.get(k) is not None else f"[simulation] {k}")
                 for k in settings}
        settings["where"] = where
        if settings["algorithm"] not in ALGORITHMS:
            self.problems.append(f"{where['algorithm']}: expected one of {', '.join(ALGORITHMS)}, "
                                 f"got {settings['algorithm']!r}")
        if not _is_order(settings["extrapolation"]):
            self.problems.append(f"{where['extrapolation']}: expected an extrapolation order "
                                 f"{', '.join(map(str, EXTRAPOLATION_ORDERS))}, got {settings['extrapolation']!r}")
        self.problems += iteration_problems(settings, where)
        for key in ("step", "start", "stop"):
            v = settings[key]
            if v is None:
                self.problems.append(f"{where[key]}: missing; expected a number of seconds")
            elif not _is_number(v) or not math.isfinite(v):
                self.problems.append(f"{where[key]}: expected a number of seconds, got {_type_name(v)} {v!r}")
                settings[key] = None
        step, start, stop = settings["step"], settings["start"], settings["stop"]
        if step is not None and step < 1e-9:
            self.problems.append(f"{where['step']}: expected a positive number of seconds "
                                 f"(at least 1e-9), got {step!r}")
        if start is not None and stop is not None and stop <= start:
            self.problems.append(f"{where['stop']}: stop time {stop!r} s must be after start time {start!r} s")
        return settings

    def fmus(self):
        """Fill self.instances from the [fmus.<instance>] tables."""
        from ..fmus import build

        fmus = self.table("fmus", "of [fmus.<instance>] tables")
        if not fmus:
            self.problems.append("[fmus]: expected at least one table [fmus.<instance>] with key 'fmu'")
        self.declared = list(fmus)
        for name, spec in fmus.items():
            where = f"[fmus.{name}]"
            if "." in name or not name:
                self.problems.append(f"{where}: an instance name must be non-empty and without '.', "
                                     f"since variables are named '<instance>.<variable>'")
                continue
            if not isinstance(spec, dict):
                self.problems.append(f"{where}: expected a table")
                continue
            _unknown_keys(where, spec, _FMU_KEYS, self.problems)
            ref = spec.get("fmu")
            if not isinstance(ref, str):
                self.problems.append(f"{where} fmu: expected a path to an .fmu or a built-in model name "
                                     f"({', '.join(build.BUILTIN)}), got {ref!r}")
                continue
            fmu = resolve_fmu(ref, self.path.parent, self.fmu_dir)
            if not fmu.is_file():
                self.problems.append(f"{where} fmu: file not found: {fmu} (expected an .fmu file or a "
                                     f"built-in model name: {', '.join(build.BUILTIN)})")
                continue
            try:
                md = fmpy.read_model_description(str(fmu), validate=False)
            except Exception as err:  # fmpy raises many kinds for broken archives
                self.problems.append(f"{where} fmu: {fmu} is not a readable FMU: {err}")
                continue
            if md.fmiVersion != "2.0" or md.coSimulation is None:
                self.problems.append(f"{where} fmu: {fmu} is FMI {md.fmiVersion}"
                                     f"{'' if md.coSimulation else ' without co-simulation'}; "
                                     f"expected FMI 2.0 co-simulation")
                continue
            inst = self.instances[name] = Instance(name, fmu, md)
            if "substeps" in spec:
                k = spec["substeps"]
                if isinstance(k, int) and not isinstance(k, bool) and k >= 1:
                    self.substeps[name] = k
                else:
                    self.problems.append(f"{where} substeps: expected a whole number of sub-steps per "
                                         f"communication step >= 1, got {k!r}")
            self.values(inst, spec, "parameters", lambda v: v.causality == "parameter",
                        "a parameter")
            self.values(inst, spec, "start", lambda v: v.causality != "parameter" and
                        (v.causality == "input" or v.initial in ("exact", "approx")),
                        "an input or a variable with an exact/approx start value")

    def state_support(self, settings):
        """An iterative algorithm repeats steps from saved FMU states: every FMU must offer them."""
        algorithm = ALGORITHMS.get(settings["algorithm"])
        if algorithm is None or not issubclass(algorithm, IterativeCoupling):
            return
        for name, inst in self.instances.items():
            if not inst.model_description.coSimulation.canGetAndSetFMUstate:
                self.problems.append(f"{settings['where']['algorithm']}: {settings['algorithm']} repeats each "
                                     f"step from saved FMU states, but [fmus.{name}] {inst.fmu.name} does not "
                                     f"declare canGetAndSetFMUstate; use jacobi or gauss-seidel")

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
            elif (p := _value_problem(var, value)) is not None:
                self.problems.append(f"{key}: {p}")
            else:
                getattr(inst, table)[var_name] = value

    def variable(self, ref, key, causalities=()):
        """(instance, variable) for 'instance.variable', or None after recording a problem."""
        if not isinstance(ref, str) or "." not in ref:
            self.problems.append(f"{key}: expected '<instance>.<variable>', got {ref!r}")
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
        for where, c in self.array_of_tables("connections", _CONNECTION_KEYS):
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
                if "nominal" in c:
                    if _is_number(c["nominal"]) and math.isfinite(c["nominal"]) and c["nominal"] > 0:
                        self.connection_nominal[(*src, *dst)] = float(c["nominal"])
                    else:
                        self.problems.append(f"{where} nominal: expected a positive number (the "
                                             f"error indicator's scale of this connection), got {c['nominal']!r}")
                if "extrapolation" in c:
                    if ts != "Real" and c["extrapolation"] != 0:
                        self.problems.append(f"{where} extrapolation: a {ts} connection is exchanged "
                                             f"at communication points only; expected 0 or no key")
                    elif _is_order(c["extrapolation"]):
                        self.connection_extrapolation[(*src, *dst)] = c["extrapolation"]
                    else:
                        self.problems.append(f"{where} extrapolation: expected an order "
                                             f"{', '.join(map(str, EXTRAPOLATION_ORDERS))}, "
                                             f"got {c['extrapolation']!r}")
        return connections

    def record(self):
        """(instance, variable) to record: [record] variables, or every output."""
        rec = self.table("record", "with key 'variables'")
        _unknown_keys("[record]", rec, _RECORD_KEYS, self.problems)
        patterns = rec.get("variables")
        if patterns is None:
            return [(n, v.name) for n, inst in self.instances.items()
                    for v in inst.model_description.modelVariables if v.causality == "output"]
        if not isinstance(patterns, list) or not all(isinstance(p, str) for p in patterns):
            self.problems.append(f"[record] variables: expected a list of '<instance>.<variable>' "
                                 f"(wildcards allowed), got {patterns!r}")
            return []
        record = []
        all_names = [f"{n}.{v}" for n, inst in self.instances.items() for v in inst.variables]
        for pat in patterns:
            matches = fnmatch.filter(all_names, pat) if any(ch in pat for ch in "*?[") else [pat]
            if not matches:
                self.problems.append(f"[record] variables: '{pat}' matches no variable")
            for m in matches:
                ref = self.variable(m, f"[record] variables '{pat}'")
                if ref and ref not in record:
                    record.append(ref)
        return record

    def events(self, grid):
        """(time, instance, variable, value) for each [[events]]; grid is None if the settings are bad."""
        events = []
        for where, ev in self.array_of_tables("events", _EVENT_KEYS):
            t = ev.get("time")
            if not _is_number(t) or not math.isfinite(t):
                self.problems.append(f"{where} time: expected a number of seconds, got {t!r}")
                t = None
            elif grid is not None:
                n = grid.index_at_or_after(t)
                if n < 0:
                    self.problems.append(f"{where} time: {t!r} s is before the start time {grid.time(0)!r} s")
                elif n >= grid.n_steps:
                    self.problems.append(
                        f"{where} time: {t!r} s would take effect at the stop time, after the last step; "
                        f"expected at most {grid.time(grid.n_steps - 1)!r} s (an event acts at the first "
                        f"communication point at or after its time)")
            ref = self.variable(ev.get("variable"), f"{where} variable")
            if not ref:
                continue
            var = self.instances[ref[0]].variables[ref[1]]
            if not (var.causality == "input" or
                    (var.causality == "parameter" and var.variability == "tunable")):
                self.problems.append(f"{where} variable: '{ev['variable']}' is a {var.variability} "
                                     f"{var.causality}; events can set inputs and tunable parameters only")
            elif ref in self.connected_inputs:
                self.problems.append(f"{where} variable: '{ev['variable']}' is driven by "
                                     f"{self.connected_inputs[ref]}; an event would be overwritten")
            elif "value" not in ev:
                self.problems.append(f"{where} value: missing")
            elif (p := _value_problem(var, ev["value"])) is not None:
                self.problems.append(f"{where} value: {p}")
            elif t is not None:
                events.append((t, ref[0], ref[1], ev["value"]))
        return events

    def algebraic_loops(self, connections):
        """Report a cycle of direct-feedthrough connections, which no stepping order can resolve."""
        if any(c[0] not in self.instances or c[2] not in self.instances for c in connections):
            return
        stubs = {n: SimpleNamespace(feedthrough=feedthrough(i.model_description))
                 for n, i in self.instances.items()}
        try:
            dependency_order(stubs, [Connection(*c) for c in connections])
        except ConfigurationError as err:
            self.problems.extend(f"[[connections]]: {p}" for p in err.problems)

    def builtin_parameters(self):
        """Parameter values a built-in model would refuse when initialization ends (a bad Q1_table ...)."""
        from ..hydraulics.models import MODELS
        from .slave import typed_start

        for name, inst in self.instances.items():
            model = MODELS.get(inst.model_description.modelName)
            check = model.check if model is not None else None
            if check is None:
                continue
            p = {v.name: typed_start(v.type, v.start) for v in inst.model_description.modelVariables
                 if v.causality == "parameter"}
            p.update(inst.parameters)
            try:
                check(p)
            except ValueError as err:
                self.problems.append(f"[fmus.{name}.parameters] {err}")

    def shared_parameters(self, connections):
        """Connected built-in models must agree on the parameters they share (geometry, psi_0)."""
        from ..fmus import build

        builtin = {n for n, i in self.instances.items() if i.model_description.modelName in build.BUILTIN}
        pairs = sorted({tuple(sorted((c[0], c[2]))) for c in connections
                        if c[0] in builtin and c[2] in builtin and c[0] != c[2]})
        for a, b in pairs:
            ia, ib = self.instances[a], self.instances[b]
            for name in sorted(set(ia.variables) & set(ib.variables) - SOLVER_PARAMETERS):
                va, vb = ia.variables[name], ib.variables[name]
                if va.causality != "parameter" or vb.causality != "parameter":
                    continue
                xa = ia.parameters.get(name, float(va.start))
                xb = ib.parameters.get(name, float(vb.start))
                if xa != xb:
                    self.problems.append(
                        f"[fmus.{b}.parameters] {name}: {xb!r}{'' if name in ib.parameters else ' (default)'} "
                        f"differs from {xa!r}{'' if name in ia.parameters else ' (default)'} in {a}; "
                        f"both models use it (cylinder geometry, initial angle), set the same value on both")
