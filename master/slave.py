"""What the master knows of a slave: the `Slave` protocol, its variables and its errors.

`Slave` lists exactly the attributes and methods the master (execution, algorithms,
iterative, rollback, indicators, runner, monitors) uses of a co-simulation slave.
`fmi2.FmuSlave` (FMI 2.0) and `fmi3.Fmu3Slave` (FMI 3.0), siblings over `fmi.FmiSlave`,
implement it over FMI; the test slaves (tests/toy_slaves.py) in plain Python;
`slaves.open_slave` opens an FMU as the one its fmiVersion needs.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Protocol, Sequence, runtime_checkable

STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")


def format_time(t: float) -> str:
    """Simulation time [s] as written in every message of the master."""
    return f"{t:.10g}"


def status_name(names: tuple[str, ...], status: int, unknown: str) -> str:
    """The name of FMI status code `status` in `names` (FMI 2.0's or 3.0's), else `unknown`."""
    return names[status] if 0 <= status < len(names) else unknown


def log_entry(names: tuple[str, ...], status: int, message: bytes | None) -> str:
    """One FMU log message as kept for error messages: its status name, then its text."""
    label = status_name(names, status, str(status))
    return f"[{label}] {message.decode('utf-8', 'replace') if message else ''}"


class FmuError(Exception):
    """An FMI call returned a status other than fmi2OK.

    Attributes: `instance` (instance name), `call` (FMI function name),
    `time` (simulation time [s] when the call was made), `status` (FMI status
    code), `log` (the FMU's last log messages, oldest first).
    """

    #: The names of the status codes (fmi3.Fmu3Error has FMI 3.0's).
    STATUS_NAMES = STATUS_NAMES

    def __init__(self, instance: str, call: str, time: float, status: int,
                 log: Iterable[str] = ()):
        self.instance, self.call, self.time, self.status = instance, call, time, status
        self.log = list(log)
        label = status_name(self.STATUS_NAMES, status, f"status {status}")
        message = f"{instance}: {call} returned {label} at t={format_time(time)} s"
        if self.log:
            message += "; FMU log: " + " | ".join(self.log)
        super().__init__(message)


class UnknownVariableError(KeyError):
    """A variable name that the instance does not have (lists close matches)."""

    def __init__(self, instance: str, name: str, known: Iterable[str]):
        close = difflib.get_close_matches(name, list(known), n=5)
        hint = f"; close matches: {', '.join(close)}" if close else ""
        self.message = f"{instance} has no variable {name!r}{hint}"
        super().__init__(self.message)

    def __str__(self) -> str:
        return self.message


class ConfigurationError(ValueError):
    """A co-simulation set-up that cannot run; `problems` lists all that were found."""

    def __init__(self, problems: Iterable[str]):
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


@dataclass(frozen=True)
class Variable:
    """One FMI model variable as declared in modelDescription.xml.

    `type` is 'Real', 'Integer', 'Enumeration', 'Boolean' or 'String';
    `start` is converted to that Python type (None when not declared).
    """

    name: str
    value_reference: int
    type: str
    causality: str = "local"
    variability: str = "continuous"
    initial: str | None = None
    unit: str | None = None
    start: Any = None
    description: str | None = None
    nominal: float | None = None
    """The declared `nominal` of a Real (None when the model description gives none)."""

    @property
    def settable_before_init(self) -> bool:
        """True if FMI 2.0 lets the master set this variable before initialization."""
        return self.variability != "constant" and (
            self.causality in ("input", "parameter") or self.initial in ("exact", "approx"))


class TerminateRequest(Exception):
    """A slave asked to end the simulation: fmi2DoStep returned fmi2Discard and
    fmi2GetBooleanStatus(fmi2Terminated) is true. `time` [s] is its fmi2LastSuccessfulTime."""

    #: How the slave asked (fmi3.Terminate3Request: FMI 3.0's way).
    HOW = "fmi2DoStep returned fmi2Discard with fmi2Terminated"

    def __init__(self, instance: str, time: float):
        self.instance, self.time = instance, time
        super().__init__(f"{instance} requested termination at t={format_time(time)} s ({self.HOW})")


class EventReached(Exception):
    """A slave ended its step early, at `time` [s], at an event it handled itself (FMI 3.0 early
    return); raised only by a slave whose `stop_at_events` the master set (error control)."""

    def __init__(self, instance: str, time: float):
        self.instance, self.time = instance, time
        super().__init__(f"{instance} returned early from its step at an event at t={format_time(time)} s")


def typed_start(type_: str, text: str | None) -> Any:
    """A start value from the model description's text, as the Python type of FMI `type_`."""
    if text is None:
        return None
    if type_ == "Real":
        return float(text)
    if type_ in ("Integer", "Enumeration"):
        return int(text)
    if type_ == "Boolean":
        return text in ("true", "1")
    return text


def declared_unit(v) -> str | None:
    """The unit of fmpy model variable `v`: its own, else its declared type's (None if neither)."""
    return v.unit or (v.declaredType.unit if v.declaredType is not None else None)


def feedthrough(model_description) -> dict[str, set[str]]:
    """Output name -> names of the inputs it depends on directly, from ModelStructure/Outputs."""
    # FMI 2.0 section 2.2.8: an output without a `dependencies` attribute
    # depends on all inputs; an output missing from ModelStructure is treated
    # the same way, the only safe reading.
    variables = model_description.modelVariables
    inputs = [v.name for v in variables if v.causality == "input"]
    result = {v.name: set(inputs) for v in variables if v.causality == "output"}
    for unknown in model_description.outputs:
        if unknown.dependencies is not None:
            result[unknown.variable.name] = {
                d.name for d in unknown.dependencies if d.causality == "input"}
    return result


@runtime_checkable
class Slave(Protocol):
    """One co-simulation slave as the master uses it; every time in s, values in SI units.

    A handle from `real_refs` (or `value_refs`) is opaque to the master: it is made once
    per batch of variable names and passed back to `get_reals`/`set_reals` (or
    `get_values`/`set_values`) at every step. Failing calls raise `FmuError` (or a
    subclass); a slave that asks to end the run raises `TerminateRequest` from `do_step`.
    """

    name: str
    """The instance name, as the scenario's key for it."""
    time: float
    """Simulation time [s] the slave has reached (used in error messages)."""
    inputs: Sequence[str]
    """Names of the variables of causality input."""
    outputs: Sequence[str]
    """Names of the variables of causality output."""
    parameters: Sequence[str]
    """Names of the variables of causality parameter."""
    feedthrough: Mapping[str, set]
    """Output name -> names of the inputs it depends on directly (algebraically)."""
    can_get_set_state: bool
    """True if `get_state`/`set_state`/`free_state` work (rollback, step doubling, iteration)."""
    can_interpolate_inputs: bool
    """True if `set_real_input_derivatives` works: the slave follows a polynomial input over a step."""
    fixed_step: bool
    """True if the slave needs one constant communication step over the whole run."""
    rolls_back: bool
    """Set by the master: True while it may restore a state from before the current point."""

    def variable(self, name: str) -> Variable:
        """The declared variable `name`; UnknownVariableError (a KeyError) if there is none."""

    def get(self, name: str) -> Any:
        """Current value of variable `name`, as the Python type of its FMI type."""

    def set(self, name: str, value: Any) -> None:
        """Set variable `name` to `value`, converted to its FMI type."""

    def real_refs(self, names: Iterable[str]) -> Any:
        """A reusable handle on the Real variables `names`, for `get_reals` and `set_reals`."""

    def get_reals(self, handle: Any) -> list[float]:
        """The values of the handle's variables, in its order (a new list)."""

    def set_reals(self, handle: Any, values: Sequence[float]) -> None:
        """Set the handle's variables to `values`, in its order."""

    def value_refs(self, names: Iterable[str]) -> Any:
        """A reusable handle on variables `names` of any type, for `get_values` and `set_values`."""

    def get_values(self, handle: Any) -> list:
        """The values of the handle's variables, in its order, as the Python types of their FMI types."""

    def set_values(self, handle: Any, values: Sequence) -> None:
        """Set the handle's variables to `values`, in its order."""

    def set_real_input_derivatives(self, handle: Any, order: int, values: Sequence[float]) -> None:
        """The `order`-th time derivatives [unit/s^order] of the handle's Real inputs at the current time."""

    def setup(self, start_time: float, stop_time: float | None = None,
              tolerance: float | None = None) -> None:
        """The experiment: start and optional stop time [s], optional relative tolerance [1]."""

    def enter_initialization_mode(self) -> None:
        """Enter initialization mode (after `setup` and the parameters are set)."""

    def exit_initialization_mode(self) -> None:
        """Leave initialization mode: the slave is then ready to step."""

    def do_step(self, t: float, h: float) -> None:
        """Advance from communication point `t` [s] over `h` [s]."""

    def get_state(self) -> Any:
        """A new saved state of the slave; release it with `free_state`."""

    def set_state(self, state: Any) -> None:
        """Return the slave to a saved `state`."""

    def free_state(self, state: Any) -> None:
        """Release a saved `state`."""

    def terminate(self) -> None:
        """End the simulation (only if initialized and not failed)."""

    def free(self) -> None:
        """Release the slave and everything it holds (idempotent)."""
