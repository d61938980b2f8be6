"""Scenario files: TOML that names the FMUs, their parameters, connections, master settings,
what to record and timed events. `load()` checks everything against the FMUs' model
descriptions and reports every problem at once (docs/scenarios.md has the format).
"""
from __future__ import annotations

import difflib
import fnmatch
import math
import reprlib
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from types import SimpleNamespace
from pathlib import Path
from typing import Callable, NamedTuple

from .algorithms import Connection, dependency_order
from .registry import ALGORITHMS, EXTRAPOLATION_ORDERS
from .acceleration import ACCELERATIONS
from .execution import fixed_step_problems
from .timegrid import TICKS_PER_SECOND, TimeGrid
from .fmucheck import FmuFileError, read_checked
from .iterative import IterativeCoupling
from .slave import ConfigurationError, feedthrough
from .fmi3 import INACCESSIBLE_TYPES, as_master_types, fmi_version, unsupported_features


#: Longest value echoed in a message [characters]; longer ones are cut with an ellipsis.
SHOWN_LENGTH = 80
#: Longest problem line [characters]: a safety net for whatever a message echoes.
PROBLEM_LENGTH = 500

_reprs = reprlib.Repr()
_reprs.maxlevel, _reprs.maxstring, _reprs.maxother = 3, SHOWN_LENGTH, SHOWN_LENGTH
_reprs.maxlist = _reprs.maxtuple = _reprs.maxdict = 6


def shown(value, limit=SHOWN_LENGTH) -> str:
    """repr(value) for a message: at most `limit` characters (cut with '...'), nesting cut at 3 levels."""
    text = _reprs.repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def shown_path(path, limit=200) -> str:
    """A path for a message: as it is, cut with '...' past `limit` characters (a name the OS refused)."""
    return cut(str(path), limit)


def cut(text, limit):
    """text, cut to at most `limit` characters with '...'."""
    return text if len(text) <= limit else text[:limit - 3] + "..."


class ScenarioError(Exception):
    """A scenario file that cannot be run; `problems` lists every reason, each naming the key."""

    def __init__(self, path, problems):
        self.path = Path(path)
        self.problems = [cut(str(p), PROBLEM_LENGTH) for p in problems]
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
    warnings: list = field(default_factory=list)  # what the check noticed but allows (an unconnected input)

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


_TOP_KEYS = {"description", "simulation", "fmus", "connections", "record", "events", "sweep"}  # sweep: master/sweep.py
MAX_SUBSTEPS = 100_000
"""Most sub-steps of one instance per communication step: more would make one step run for
hours between the communication points, where a run can be stopped."""

ITERATION_KEYS = ("iteration_tolerance", "max_iterations", "acceleration")
"""[simulation] settings of the iterative algorithms (master/iterative.py); others ignore them."""
STEP_CONTROL_KEYS = ("tolerance", "step_min", "step_max", "error_indicator", "power_bond", "check_every")
"""[simulation] settings of the error-controlled step (master/stepcontrol.py)."""
_SIM_KEYS = {"algorithm", "step", "start", "stop", "order", "extrapolation", *ITERATION_KEYS, *STEP_CONTROL_KEYS}
#: What [simulation] error_indicator may name (master/indicators.py).
ERROR_INDICATORS = ("doubling", "connections", "energy")
_FMU_KEYS = {"fmu", "parameters", "start", "substeps", "fmi_version"}
_CONNECTION_KEYS = {"from", "to", "extrapolation", "nominal"}
_RECORD_KEYS = {"variables"}
_EVENT_KEYS = {"time", "variable", "value"}


def _is_number(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool)


#: The largest time [s] the master's grid of integer 1 ns ticks holds (a signed 64-bit count,
#: as libcosim's): about 292 years. Every time value is checked against it.
MAX_SECONDS = (2**63 - 1) / TICKS_PER_SECOND


class Kind(NamedTuple):
    """What a settings key must hold: `expected` (words for a message), `ok(value)` for its type
    and, optionally, `bound(value)`: why a value of the right type is out of range, or None."""

    expected: str
    ok: Callable
    bound: Callable | None = None


def _time_bound(x):
    if not math.isfinite(x):
        return "expected a finite number of seconds"
    if abs(x) > MAX_SECONDS:
        return f"expected at most {MAX_SECONDS:.4g} s in magnitude (what the master's 1 ns time grid holds)"
    return None


SECONDS = Kind("a number of seconds", _is_number, _time_bound)
STRING = Kind("a string", lambda x: isinstance(x, str))
INTEGER = Kind("an integer", lambda x: isinstance(x, int) and not isinstance(x, bool))
WHOLE = Kind("a whole number", INTEGER.ok)
NUMBER = Kind("a number", _is_number, lambda x: None if math.isfinite(x) else "expected a finite number")
ORDER = Kind("a list naming every instance once", lambda x: isinstance(x, list) and all(isinstance(n, str) for n in x))

#: [simulation] key -> its Kind, checked before any other use of the value; a new key declares
#: its kind here (and its name in _SIM_KEYS).
SIMULATION_KINDS = {"algorithm": STRING, "step": SECONDS, "start": SECONDS, "stop": SECONDS,
                    "order": ORDER, "extrapolation": INTEGER,
                    "iteration_tolerance": NUMBER, "max_iterations": WHOLE, "acceleration": STRING,
                    "tolerance": NUMBER, "step_min": SECONDS, "step_max": SECONDS, "error_indicator": STRING,
                    "power_bond": Kind("a list of two '<instance>.<output>' names", lambda x: isinstance(x, list)),
                    "check_every": WHOLE}


def kind_problem(kind, value):
    """Why `value` is not of `kind` (see Kind), or None."""
    if not kind.ok(value):
        return f"expected {kind.expected}, got {_type_name(value)} {shown(value)}"
    why = kind.bound(value) if kind.bound is not None else None
    return None if why is None else f"{why}, got {shown(value)}"


def checked_kinds(settings, where, kinds, problems):
    """Replace each value of `settings` that is not of its kind in `kinds` by None, adding a
    problem named by where[key]; returns the keys replaced."""
    bad = set()
    for key, kind in kinds.items():
        value = settings.get(key)
        if value is not None and (p := kind_problem(kind, value)) is not None:
            problems.append(f"{where[key]}: {p}")
            settings[key] = None
            bad.add(key)
    return bad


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
                        f"(relative to nominal), got {shown(tol)}")
    if n is not None and not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
        problems.append(f"{where['max_iterations']}: expected a whole number of iterations >= 1, got {shown(n)}")
    if acc is not None and acc not in ACCELERATIONS:
        problems.append(f"{where['acceleration']}: expected one of {', '.join(ACCELERATIONS)}, got {shown(acc)}")
    return problems


def did_you_mean(name, candidates):
    """' (did you mean ...?)' for the closest of candidates to name, or ''."""
    if len(name) > SHOWN_LENGTH:  # no name that long is close to one of ours; difflib would be slow
        return ""
    close = difflib.get_close_matches(name, list(candidates), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _unknown_keys(where, table, allowed, problems):
    for key in table:
        if key not in allowed:
            problems.append(f"{where}: unknown key {shown(key)}{did_you_mean(key, sorted(allowed))}; "
                            f"expected one of {', '.join(sorted(allowed))}")


def _value_problem(var, value):
    """Why `value` cannot be set on model variable `var`, or None."""
    from .fmi3 import INTEGER_TYPES, NUMBER_TYPES

    # FMI 3.0's other number types take the values of the FMI 2.0 type they resemble.
    kind = "Real" if var.type in NUMBER_TYPES else "Integer" if var.type in INTEGER_TYPES else var.type
    expected = {"Real": "a number", "Integer": "an integer", "Enumeration": "an integer",
                "Boolean": "true or false", "String": "a string"}[kind]
    ok = {"Real": _is_number(value) and math.isfinite(value),
          "Integer": isinstance(value, int) and not isinstance(value, bool),
          "Enumeration": isinstance(value, int) and not isinstance(value, bool),
          "Boolean": isinstance(value, bool),
          "String": isinstance(value, str)}[kind]
    if ok:
        return None
    return f"expected {expected} ({var.type}{', ' + var.unit if var.unit else ''}), got {_type_name(value)} {shown(value)}"


def resolve_fmu(ref, base_dir, fmu_dir=None, fmi_version=None):
    """Path of the .fmu a scenario names: a built-in model name (built when stale, as FMI
    `fmi_version`, default 2) or a path relative to the file."""
    from ..fmus import build

    if ref in build.BUILTIN:
        return build.ensure_built(ref, fmu_dir or build.default_cache_dir(), fmi_version or 2)
    path = Path(ref)
    return path if path.is_absolute() else (Path(base_dir) / path)


def fmi_problem(md, version=None):
    """Why the master cannot run the FMU of model description `md` (or, with `version`, why it
    is not that FMI version), or None. FMI 3.0 descriptions are renamed to the master's types
    (`fmi3.as_master_types`)."""
    found = fmi_version(md) if str(md.fmiVersion) in ("2.0", "3.0") else None
    if version is not None and found != version:
        return f"is FMI {md.fmiVersion}; fmi_version = {version} expects FMI {version}.0"
    if found == 2 and md.coSimulation is not None:
        return None
    if found == 3:
        problems = unsupported_features(md)
        if problems:
            return "is FMI 3.0 and " + "; ".join(problems)
        as_master_types(md)
        return None
    return (f"is FMI {md.fmiVersion}{'' if md.coSimulation else ' without co-simulation'}; "
            f"expected FMI 2.0 or 3.0 co-simulation")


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
    except RecursionError:
        raise ScenarioError(path, ["arrays or tables nested too deeply to read; a scenario needs "
                                   "at most a few levels"]) from None
    if "ssp" in data:
        sim = data.get("simulation")
        return _step_control(path, _from_ssp(path, data, overrides), overrides,
                             sim if isinstance(sim, dict) else {})
    return check(path, data, overrides=overrides, fmu_dir=fmu_dir)


_SSP_STEP_CONTROL_KEYS = ("tolerance", "step_min", "step_max", "check_every")


def _step_control(path, sc, overrides, sim=None):
    """Scenario `sc` of an SSP with the error-control settings of the command line (which win)
    or of the pointing TOML file's [simulation] table `sim`, checked."""
    problems, where = [], {}
    for key in _SSP_STEP_CONTROL_KEYS:
        if overrides.get(key) is not None:
            setattr(sc, key, overrides[key])
            where[key] = f"--{key.replace('_', '-')}"
        else:
            if (sim or {}).get(key) is not None:
                setattr(sc, key, sim[key])
            where[key] = f"[simulation] {key}"
    _check_step_control(sc, where, problems)
    if problems:
        raise ScenarioError(path, problems)
    return sc


def _check_step_control(sc, where, problems):
    """Problems with the error-control settings of scenario `sc` (each named by `where[key]`)."""
    tol = sc.tolerance
    every = sc.check_every
    if every is not None and not (isinstance(every, int) and not isinstance(every, bool) and every >= 1):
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


_SSP_KEYS = {"description", "ssp", "simulation", "sweep"}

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
                                                     *ITERATION_KEYS, *_SSP_STEP_CONTROL_KEYS}, problems)
    ssp_path = None
    if not isinstance(data["ssp"], str):
        problems.append(f"ssp: expected the path of an .ssp archive, got {shown(data['ssp'])}")
    else:
        ssp_path = Path(data["ssp"]) if Path(data["ssp"]).is_absolute() else path.parent / data["ssp"]
        try:
            if not ssp_path.is_file():
                problems.append(f"ssp: file not found: {shown_path(ssp_path)} (expected an .ssp archive, "
                                f"relative to this file)")
        except OSError as err:
            problems.append(f"ssp: {shown_path(ssp_path)}: {err.strerror or err}")
    # Checked here, where they are written: the SSP reader would report them as its overrides.
    sim = dict(sim)
    bad = checked_kinds(sim, {k: f"[simulation] {k}" for k in SIMULATION_KINDS}, SIMULATION_KINDS, problems)
    for key in ("step", "stop"):
        v = sim.get(key)
        if key not in bad and v is not None and not v >= 1e-9:
            problems.append(f"[simulation] {key}: expected a positive number of seconds, got {shown(v)}")
    if sim.get("algorithm") is not None and sim["algorithm"] not in ALGORITHMS:
        problems.append(f"[simulation] algorithm: expected one of {', '.join(ALGORITHMS)}, "
                        f"got {shown(sim['algorithm'])}")
    if problems:
        raise ScenarioError(path, problems)
    settings = {k: overrides.get(k) if overrides.get(k) is not None else sim.get(k)
                for k in ("algorithm", "step", "stop", "extrapolation", *ITERATION_KEYS)}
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
                                   f"{', '.join(map(str, EXTRAPOLATION_ORDERS))}, got {shown(order)}"])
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
        reported = len(self.problems)
        connections = self.connections()
        # Else an input may look unconnected only because its connection or FMU was reported.
        connections_ok = len(self.problems) == reported and len(self.instances) == len(self.declared)
        order = settings["order"]
        if order is not None and sorted(order) != sorted(self.declared):
            self.problems.append(f"{settings['where']['order']}: expected a list naming every instance once "
                                 f"({', '.join(self.declared)}), got {shown(order)}")
        elif order is None:
            self.algebraic_loops(connections)
        self.shared_parameters(connections)
        self.builtin_parameters()
        record = self.record()
        try:
            grid = TimeGrid.from_seconds(settings["start"], settings["step"], settings["stop"])
        except (ConfigurationError, TypeError, OverflowError):
            grid = None  # the settings are wrong, and simulation() said so
        if grid is not None:
            self.problems += fixed_step_problems(
                [n for n, i in self.instances.items()
                 if not i.model_description.coSimulation.canHandleVariableCommunicationStepSize],
                grid, f"{settings['where']['step']} (and {settings['where']['stop']})")
        self.substep_length(settings)
        events = self.events(grid)
        power_bond = self.power_bond(settings)
        warnings = self.unconnected_inputs(events) if connections_ok else []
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
                        substeps=self.substeps, **{k: settings[k] for k in ITERATION_KEYS}, warnings=warnings)
        _check_step_control(sc, settings["where"], self.problems)
        if self.problems:
            raise ScenarioError(self.path, self.problems)
        return sc

    def power_bond(self, settings):
        """The [simulation] power_bond as two (instance, output) pairs, checked; None when absent."""
        bond, where = settings["power_bond"], settings["where"]["power_bond"]
        indicator = settings["error_indicator"]
        if indicator is not None and indicator not in ERROR_INDICATORS:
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
        bad = checked_kinds(settings, where, SIMULATION_KINDS, self.problems)
        if "algorithm" not in bad and settings["algorithm"] not in ALGORITHMS:
            self.problems.append(f"{where['algorithm']}: expected one of {', '.join(ALGORITHMS)}, "
                                 f"got {shown(settings['algorithm'])}")
        if "extrapolation" not in bad and not _is_order(settings["extrapolation"]):
            self.problems.append(f"{where['extrapolation']}: expected an extrapolation order "
                                 f"{', '.join(map(str, EXTRAPOLATION_ORDERS))}, got {shown(settings['extrapolation'])}")
        self.problems += iteration_problems(settings, where)
        for key in ("step", "start", "stop"):
            if settings[key] is None and key not in bad:
                self.problems.append(f"{where[key]}: missing; expected a number of seconds")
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
                                     f"({', '.join(build.BUILTIN)}), got {shown(ref)}")
                continue
            version = spec.get("fmi_version")
            if version is not None and version not in build.FMI_VERSIONS:
                self.problems.append(f"{where} fmi_version: expected 2 or 3, got {shown(version)}")
                continue
            try:
                fmu = resolve_fmu(ref, self.path.parent, self.fmu_dir, version)
                if not fmu.is_file():
                    self.problems.append(f"{where} fmu: file not found: {shown_path(fmu)} (expected an .fmu "
                                         f"file or a built-in model name: {', '.join(build.BUILTIN)})")
                    continue
                md = read_checked(fmu)
            except OSError as err:  # a name the OS refuses, an unreadable file or cache folder
                if ref in build.BUILTIN:
                    folder = self.fmu_dir or build.default_cache_dir()
                    self.problems.append(f"{where} fmu: the built-in {ref} cannot be built into {shown_path(folder)} "
                                         f"(--fmu-dir, default the user cache folder): {err.strerror or err}")
                else:
                    self.problems.append(f"{where} fmu: {shown_path(err.filename or ref)}: {err.strerror or err}")
                continue
            except FmuFileError as err:
                self.problems.append(f"{where} fmu: {fmu} cannot run here: {err}")
                continue
            if (p := fmi_problem(md, version)) is not None:
                self.problems.append(f"{where} fmu: {fmu} {p}")
                continue
            inst = self.instances[name] = Instance(name, fmu, md)
            if "substeps" in spec:
                k = spec["substeps"]
                if isinstance(k, int) and not isinstance(k, bool) and 1 <= k <= MAX_SUBSTEPS:
                    self.substeps[name] = k
                else:
                    self.problems.append(f"{where} substeps: expected a whole number of sub-steps per "
                                         f"communication step from 1 to {MAX_SUBSTEPS}, got {shown(k)}")
            self.values(inst, spec, "parameters", lambda v: v.causality == "parameter",
                        "a parameter")
            self.values(inst, spec, "start", lambda v: v.causality != "parameter" and
                        (v.causality == "input" or v.initial in ("exact", "approx")),
                        "an input or a variable with an exact/approx start value")

    def substep_length(self, settings):
        """Every sub-step of the smallest communication step must span the 1 ns time grid."""
        from .stepcontrol import DEFAULT_STEP_MIN

        where = settings["where"]
        step, key = settings["step"], "step"
        if settings["tolerance"] is not None:  # error control may shorten the step to step_min
            step, key = settings["step_min"] if settings["step_min"] is not None else DEFAULT_STEP_MIN, "step_min"
        if not _is_number(step) or not math.isfinite(step) or step < 1e-9:
            return  # reported with the step
        shortest = f"{where[key]} {step:g} s" if settings[key] is not None else f"the default step_min {step:g} s"
        ticks = round(step * TICKS_PER_SECOND)
        for name, k in self.substeps.items():
            if k > ticks:
                self.problems.append(f"[fmus.{name}] substeps: {k} sub-steps of {shortest} are shorter than "
                                     f"the master's 1 ns time grid; expected at most {ticks}")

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
                                             f"got {shown(c['extrapolation'])}")
        return connections

    def record(self):
        """(instance, variable) to record: [record] variables, or every output."""
        rec = self.table("record", "with key 'variables'")
        _unknown_keys("[record]", rec, _RECORD_KEYS, self.problems)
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

    def events(self, grid):
        """(time, instance, variable, value) for each [[events]]; grid is None if the settings are bad."""
        events = []
        for where, ev in self.array_of_tables("events", _EVENT_KEYS):
            t = ev.get("time")
            if (p := kind_problem(SECONDS, t)) is not None:
                self.problems.append(f"{where} time: {p}")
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

    def unconnected_inputs(self, events):
        """Inputs no connection drives: a problem for a built-in model (it needs them all driven,
        as the reference does) unless [fmus.<instance>.start] or an event sets them; a warning,
        naming the value held, for any other FMU."""
        from ..fmus import build
        from .slave import typed_start

        evented = {(e[1], e[2]) for e in events}
        warnings = []
        for name, inst in self.instances.items():
            for var in inst.model_description.modelVariables:
                ref = (name, var.name)
                if var.causality != "input" or ref in self.connected_inputs:
                    continue
                if var.name in inst.start or ref in evented:
                    continue
                if inst.model_description.modelName in build.BUILTIN:
                    self.problems.append(
                        f"[fmus.{name}] input '{var.name}': not connected; the {inst.model_description.modelName} "
                        f"model needs it driven: add a [[connections]] entry to '{name}.{var.name}', or set "
                        f"a constant in [fmus.{name}.start]")
                elif var.start is None:
                    warnings.append(f"input {name}.{var.name} is not connected and declares no start value: "
                                    f"it holds whatever the FMU starts it with for the whole run")
                else:
                    unit = var.unit or (var.declaredType.unit if var.declaredType is not None else None)
                    warnings.append(f"input {name}.{var.name} is not connected: it holds its start value "
                                    f"{shown(typed_start(var.type, var.start))}{' ' + unit if unit else ''} "
                                    f"for the whole run")
        return warnings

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
        """Parameter values a built-in model would refuse when initialization ends (a bad Q1_table,
        a mass of zero, a negative tolerance ...): the FMUs' own check, `fmus.checks`."""
        from ..fmus import build
        from ..fmus.checks import check_parameters
        from .slave import typed_start

        for name, inst in self.instances.items():
            model = inst.model_description.modelName
            if model not in build.BUILTIN:
                continue
            p = {v.name: typed_start(v.type, v.start) for v in inst.model_description.modelVariables
                 if v.causality == "parameter"}
            p.update(inst.parameters)
            try:
                check_parameters(model, p)
            except KeyError:
                continue  # another FMU of the same model name, without our parameters
            except ValueError as err:
                self.problems += [f"[fmus.{name}.parameters] {p}" for p in getattr(err, "problems", [str(err)])]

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
