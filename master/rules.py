"""One function per scenario setting, saying what is wrong with a value: the rules.

Every reader of settings (the TOML and SSP readers, `variant` for the API and sweeps, the
command line) calls these, so a rule is written once. Each rule takes the value and `key`,
the setting's name as the caller's user wrote it (`[simulation] step`, `--step`, `step`), and
returns the problems it finds, each starting with `key` and saying what was expected; [] when
the value is good. None means "not set" and is always good: whether a setting is required is
the reader's business. The words for messages (`shown`, `did_you_mean`) live here too.
"""
from __future__ import annotations

import difflib
import math
import reprlib
from collections.abc import Iterable

from .acceleration import ACCELERATIONS
from .registry import ALGORITHMS, EXTRAPOLATION_ORDERS
from .timegrid import TICKS_PER_SECOND, TimeGrid

#: Longest value echoed in a message [characters]; longer ones are cut with an ellipsis.
SHOWN_LENGTH = 80
#: The shortest step [s]: one tick of the master's time grid.
MIN_STEP = 1e-9
#: The largest time [s] the master's grid of integer 1 ns ticks holds (a signed 64-bit count,
#: as libcosim's): about 292 years. Every time value is checked against it.
MAX_SECONDS = (2**63 - 1) / TICKS_PER_SECOND
MAX_SUBSTEPS = 100_000
"""Most sub-steps of one instance per communication step: more would make one step run for
hours between the communication points, where a run can be stopped."""
#: What an error indicator may be named (master/indicators.py).
ERROR_INDICATORS = ("doubling", "connections", "energy")
#: The FMI versions the master runs.
FMI_VERSIONS = (2, 3)
#: How an instance may be run: the FMU's own solver, or integrated by the master (master/groups.py).
INTERFACES = ("co-simulation", "model-exchange")
#: The solvers of ME instances and groups (master/integrators.py): FMPy's CVode or a solve_ivp method.
SOLVERS = ("cvode", "RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")

_reprs = reprlib.Repr()
_reprs.maxlevel, _reprs.maxstring, _reprs.maxother = 3, SHOWN_LENGTH, SHOWN_LENGTH
_reprs.maxlist = _reprs.maxtuple = _reprs.maxdict = 6


# --------------------------------------------------------------------------- words

def shown(value, limit=SHOWN_LENGTH) -> str:
    """repr(value) for a message: at most `limit` characters (cut with '...'), nesting cut at 3 levels."""
    return cut(_reprs.repr(value), limit)


def shown_path(path, limit=200) -> str:
    """A path for a message: as it is, cut with '...' past `limit` characters (a name the OS refused)."""
    return cut(str(path), limit)


def cut(text, limit):
    """text, cut to at most `limit` characters with '...'."""
    return text if len(text) <= limit else text[:limit - 3] + "..."


def did_you_mean(name, candidates):
    """' (did you mean ...?)' for the closest of candidates to name, or ''."""
    if len(name) > SHOWN_LENGTH:  # no name that long is close to one of ours; difflib would be slow
        return ""
    close = difflib.get_close_matches(name, list(candidates), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def type_name(value) -> str:
    """The name of value's type, for 'got str 'x''."""
    return type(value).__name__


def is_number(x) -> bool:
    """True for an int or float (not a bool)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def is_integer(x) -> bool:
    """True for an int (not a bool)."""
    return isinstance(x, int) and not isinstance(x, bool)


def _wrong_type(value, key, expected, ok):
    return [] if ok(value) else [f"{key}: expected {expected}, got {type_name(value)} {shown(value)}"]


def _finite_number(value, key):
    return (_wrong_type(value, key, "a number", is_number)
            or ([] if math.isfinite(value) else [f"{key}: expected a finite number, got {shown(value)}"]))


# --------------------------------------------------------------------------- times

def seconds(value, key) -> list[str]:
    """A time [s]: a finite number that the master's 1 ns grid holds."""
    if value is None:
        return []
    if not is_number(value):
        return [f"{key}: expected a number of seconds, got {type_name(value)} {shown(value)}"]
    if not math.isfinite(value):
        return [f"{key}: expected a finite number of seconds, got {shown(value)}"]
    if abs(value) > MAX_SECONDS:
        return [f"{key}: expected at most {MAX_SECONDS:.4g} s in magnitude (what the master's 1 ns "
                f"time grid holds), got {shown(value)}"]
    return []


def start(value, key) -> list[str]:
    """The start time [s]: any time the grid holds."""
    return seconds(value, key)


def stop(value, key, start=None) -> list[str]:
    """The stop time [s]: a time after `start` [s] (when given and good)."""
    problems = seconds(value, key)
    if not problems and value is not None and is_number(start) and value <= start:
        problems.append(f"{key}: stop time {value!r} s must be after start time {start!r} s")
    return problems


def step(value, key) -> list[str]:
    """A step [s] (the communication step, step_min, step_max): at least one 1 ns tick."""
    problems = seconds(value, key)
    if not problems and value is not None and value < MIN_STEP:
        problems.append(f"{key}: expected a positive number of seconds (at least 1e-9), got {value!r}")
    return problems


def step_range(step_min, step_max, key) -> list[str]:
    """step_min [s] no larger than step_max [s] (either unset: nothing to compare); `key` names step_min."""
    if is_number(step_min) and is_number(step_max) and step_min > step_max:
        return [f"{key}: {step_min!r} s is larger than step_max {step_max!r} s"]
    return []


def record_interval(value, key) -> list[str]:
    """The interval [s] between two kept rows: a positive time."""
    if value is None or (is_number(value) and 0 < value <= MAX_SECONDS):
        return []
    return [f"{key}: expected a positive number of seconds, got {value!r}"]


# --------------------------------------------------------------------------- coupling

def algorithm(value, key) -> list[str]:
    """A coupling algorithm's name (master/algorithms.py, master/iterative.py)."""
    if value is None:
        return []
    return (_wrong_type(value, key, "a string", lambda x: isinstance(x, str))
            or ([] if value in ALGORITHMS else
                [f"{key}: expected one of {', '.join(ALGORITHMS)}, got {shown(value)}"]))


def extrapolation(value, key) -> list[str]:
    """An input-extrapolation order: 0 (hold), 1 (linear) or 2 (quadratic)."""
    if value is None or (is_integer(value) and value in EXTRAPOLATION_ORDERS):
        return []
    return [f"{key}: expected an extrapolation order {', '.join(map(str, EXTRAPOLATION_ORDERS))}, got {shown(value)}"]


def iteration_tolerance(value, key) -> list[str]:
    """The tolerance [1], relative to the nominal values, of the iterative algorithms and of every
    algorithm's algebraic-loop solve (master/loops.py): 0 < value < 1."""
    if value is None:
        return []
    return _finite_number(value, key) or ([] if 0 < value < 1 else [
        f"{key}: expected a number between 0 and 1 (relative to nominal), got {shown(value)}"])


def max_iterations(value, key) -> list[str]:
    """Most iterations of one step of an iterative algorithm, and most Newton steps of one
    algebraic-loop solve: a whole number, at least 1."""
    if value is None:
        return []
    return _wrong_type(value, key, "a whole number", is_integer) or ([] if value >= 1 else [
        f"{key}: expected a whole number of iterations >= 1, got {shown(value)}"])


def acceleration(value, key) -> list[str]:
    """The iterative algorithms' acceleration's name (master/acceleration.py)."""
    if value is None:
        return []
    return (_wrong_type(value, key, "a string", lambda x: isinstance(x, str))
            or ([] if value in ACCELERATIONS else
                [f"{key}: expected one of {', '.join(ACCELERATIONS)}, got {shown(value)}"]))


def substeps(value, key) -> list[str]:
    """Sub-steps of one instance per communication step: a whole number from 1 to MAX_SUBSTEPS."""
    if value is None or (is_integer(value) and 1 <= value <= MAX_SUBSTEPS):
        return []
    return [f"{key}: expected a whole number of sub-steps per communication step from 1 to "
            f"{MAX_SUBSTEPS}, got {shown(value)}"]


def substep_length(substeps: dict, shortest, shortest_words) -> list[str]:
    """Every sub-step of the shortest communication step `shortest` [s] (in a message:
    `shortest_words`, such as "[simulation] step 0.001 s") must span a 1 ns tick; `substeps`
    is instance -> sub-steps."""
    ticks = round(shortest * TICKS_PER_SECOND)
    return [f"[fmus.{name}] substeps: {k} sub-steps of {shortest_words} are shorter than "
            f"the master's 1 ns time grid; expected at most {ticks}"
            for name, k in substeps.items() if k > ticks]


def fmi_version(value, key) -> list[str]:
    """The FMI version a scenario asks of an FMU: 2 or 3."""
    if value is None or (is_integer(value) and value in FMI_VERSIONS):
        return []
    return [f"{key}: expected {' or '.join(map(str, FMI_VERSIONS))}, got {shown(value)}"]


def interface(value, key) -> list[str]:
    """How an instance runs: "co-simulation" or "model-exchange"."""
    if value is None or value in INTERFACES:
        return []
    return [f"{key}: expected one of {', '.join(map(repr, INTERFACES))}, got {shown(value)}"]


def solver(value, key) -> list[str]:
    """The solver of an ME instance or group: one of SOLVERS."""
    if value is None or (isinstance(value, str) and value in SOLVERS):
        return []
    return [f"{key}: expected one of {', '.join(SOLVERS)}{did_you_mean(str(value), SOLVERS)}, got {shown(value)}"]


def rtol(value, key) -> list[str]:
    """The relative tolerance [1] of an ME instance's or group's solver: 0 < value < 1."""
    if value is None:
        return []
    return _finite_number(value, key) or ([] if 0 < value < 1 else [
        f"{key}: expected a relative tolerance between 0 and 1, got {value!r}"])


# --------------------------------------------------------------------------- error control

def tolerance(value, key) -> list[str]:
    """The error-controlled step's tolerance [1]: 0 < value < 1."""
    if value is None:
        return []
    return _finite_number(value, key) or ([] if 0 < value < 1 else [
        f"{key}: expected a number between 0 and 1, got {value!r}"])


TOLERANCE_EXTRAPOLATION = 2
"""The input-extrapolation order of an error-controlled run that was given none. Zero-order
hold makes the coupling first order in the step: on the 20 s lift at tolerance 1e-4 it took
196 775 accepted steps (issue 21), extrapolation 2 takes 1857."""


def run_extrapolation(extrapolation, given, tolerance) -> tuple[int, str | None]:
    """The global input-extrapolation order a run uses, and why when this rule chose it.

    `extrapolation` is the scenario's order, `given` whether the user gave one (command line,
    API, [simulation], or on a connection); with a `tolerance` and none given the run takes
    TOLERANCE_EXTRAPOLATION, else the scenario's. Returns (order, note or None).
    """
    if tolerance is None or given:
        return extrapolation, None
    return TOLERANCE_EXTRAPOLATION, ("chosen for the tolerance: no order was given; extrapolation 0 "
                                     "keeps zero-order hold")


def check_every(value, key) -> list[str]:
    """Estimate the error on every n-th step: a whole number, at least 1."""
    if value is None:
        return []
    return _wrong_type(value, key, "a whole number", is_integer) or ([] if value >= 1 else [
        f"{key}: expected a whole number of steps, at least 1, got {value!r}"])


def error_indicator(value, key, power_bond=None, power_bond_key="[simulation] power_bond") -> list[str]:
    """The error indicator's name; 'energy' needs `power_bond` (two work outputs) set."""
    if value is None:
        return []
    problems = (_wrong_type(value, key, "a string", lambda x: isinstance(x, str))
                or ([] if value in ERROR_INDICATORS else
                    [f"{key}: expected one of {', '.join(ERROR_INDICATORS)}, got {value!r}"]))
    if not problems and value == "energy" and power_bond is None:
        problems.append(f"{key}: 'energy' needs {power_bond_key} = [\"<instance>.<work>\", \"<instance>.<work>\"]")
    return problems


# --------------------------------------------------------------------------- fixed-step FMUs

def whole_steps(fixed_step: Iterable[str], grid: TimeGrid, key) -> list[str]:
    """The instances `fixed_step` (canHandleVariableCommunicationStepSize false) need stop - start
    to be a whole number of steps of `grid`: no shorter last step."""
    fixed_step = list(fixed_step)
    if not fixed_step or (grid.stop - grid.start) % grid.step == 0:
        return []
    return [f"{key}: {', '.join(fixed_step)} cannot change the communication step "
            f"(canHandleVariableCommunicationStepSize=\"false\"), but stop - start = "
            f"{(grid.stop - grid.start) / TICKS_PER_SECOND!r} s is not a whole number of steps of "
            f"{grid.step / TICKS_PER_SECOND!r} s; choose a step that divides it"]


def error_control(fixed_step: Iterable[str], key) -> list[str]:
    """An error-controlled step (a tolerance, named `key`) changes the step, which the
    instances `fixed_step` cannot follow."""
    fixed_step = list(fixed_step)
    if not fixed_step:
        return []
    return [f"{key}: {', '.join(fixed_step)} declares canHandleVariableCommunicationStepSize=\"false\" "
            f"(its step cannot change), so the communication step cannot be error-controlled; "
            f"run without a tolerance"]


#: The rule of each setting a reader takes, by the setting's name.
SETTING_RULES = {"step": step, "start": start, "stop": stop, "algorithm": algorithm,
                 "extrapolation": extrapolation, "iteration_tolerance": iteration_tolerance,
                 "max_iterations": max_iterations, "acceleration": acceleration,
                 "tolerance": tolerance, "step_min": step, "step_max": step, "check_every": check_every}


def settings(values: dict, where: dict) -> dict:
    """The problems of each setting in `values` (name -> value, None unset) by its rule in
    SETTING_RULES, named where[name]; stop is checked against values['start']. Returns
    name -> problems for the settings that have any."""
    found = {}
    for name in sorted(values, key=lambda n: n == "stop"):  # stop after start
        value = values[name]
        rule = SETTING_RULES.get(name)
        if rule is None:
            continue
        if name == "stop":  # against a good start only: a bad one is reported as itself
            problems = rule(value, where[name], None if "start" in found else values.get("start"))
        else:
            problems = rule(value, where[name])
        if problems:
            found[name] = problems
    return found
