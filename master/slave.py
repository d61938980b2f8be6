"""One FMI 2.0 co-simulation FMU instance, addressed by variable name.

`FmuSlave` wraps `fmpy.fmi2.FMU2Slave` once: every FMI call goes through one
status check that turns any status other than fmi2OK (warnings included) into
an `FmuError` naming the instance, the call and the simulation time.

fmpy raises only for statuses above fmi2Warning and its convenience methods
(`doStep`, `getReal`, ...) drop the status, so this module calls fmpy's
low-level `fmi2*` methods (which return the status) on the cold path and its
own ctypes function pointers on the hot path (`do_step`, `get_reals`,
`set_reals`), where fmpy's per-call bookkeeping would dominate the cost.
"""

from __future__ import annotations

import ctypes
import difflib
import itertools
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import fmpy
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Boolean,
    fmi2FMUstate,
    fmi2LastSuccessfulTime,
    fmi2Terminated,
)

from . import extraction

STATUS_NAMES = ("fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending")
_DISCARD, _ERROR, _FATAL = 2, 3, 4
_LOG_KEPT = 10
"""Number of recent FMU log messages kept for error messages."""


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


def _dispatch_log(env, _instance, status, category, message) -> None:
    sink = _LOG_SINKS.get(env or 0)
    if sink is not None:
        sink.append(log_entry(STATUS_NAMES, status, message))


# One set of callbacks for the whole process: fmpy's C logger proxy keeps a single
# static pointer to the last Python logger it was given, so a per-instance callback,
# freed with its instance, would crash the next FMU that logs through the proxy.
_LOGGER = fmi2CallbackLoggerTYPE(_dispatch_log)
_CALLOC = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
_FREE = fmi2CallbackFreeMemoryTYPE(fmpy.free)
_LOG_SINKS: dict[int, deque] = {}
_LOG_KEYS = itertools.count(1)


class FmuError(Exception):
    """An FMI call returned a status other than fmi2OK.

    Attributes: `instance` (instance name), `call` (FMI function name),
    `time` (simulation time [s] when the call was made), `status` (FMI status
    code), `log` (the FMU's last log messages, oldest first).
    """

    #: The names of the status codes (slave3.Fmu3Error has FMI 3.0's).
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


class RealRefs:
    """A precomputed batch of Real value references plus its value buffer."""

    __slots__ = ("names", "refs", "size", "buffer")

    def __init__(self, names: list[str], value_references: list[int]):
        self.names = names
        n = len(value_references)
        self.size = ctypes.c_size_t(n)
        self.refs = (ctypes.c_uint * n)(*value_references)
        self.buffer = (ctypes.c_double * n)()


#: FMI 2.0 type -> (the fmi2Get/fmi2Set suffix, the C type of its values).
_FMI_TYPES = {"Real": ("Real", ctypes.c_double), "Integer": ("Integer", ctypes.c_int),
              "Enumeration": ("Integer", ctypes.c_int), "Boolean": ("Boolean", ctypes.c_int),
              "String": ("String", ctypes.c_char_p)}
#: How a value of each FMI type leaves a C buffer (`get_values`) and goes into one (`set_values`;
#: Integer and Enumeration take int). Built once: the non-Real exchange runs at every step.
_FROM_C = {"Boolean": bool, "String": lambda x: (x or b"").decode("utf-8")}
_TO_C = {"Real": float, "Boolean": lambda x: 1 if x else 0, "String": lambda x: str(x).encode("utf-8")}


class ValueRefs:
    """A precomputed batch of variables of any FMI type: one get or set call per type.

    `groups` holds, per FMI type present, (type, positions in `names`, value references).
    """

    __slots__ = ("names", "groups")
    #: The Variable field that groups the batch (slave3.ValueRefs3 groups by the FMI 3.0 type).
    TYPE_FIELD = "type"

    def __init__(self, names: list[str], variables: list[Variable]):
        self.names = names
        by_type: dict[str, list[int]] = {}
        for i, v in enumerate(variables):
            by_type.setdefault(getattr(v, self.TYPE_FIELD), []).append(i)
        self.groups = [(t, positions, (ctypes.c_uint * len(positions))(
            *[variables[i].value_reference for i in positions])) for t, positions in by_type.items()]


class TerminateRequest(Exception):
    """A slave asked to end the simulation: fmi2DoStep returned fmi2Discard and
    fmi2GetBooleanStatus(fmi2Terminated) is true. `time` [s] is its fmi2LastSuccessfulTime."""

    #: How the slave asked (slave3.Terminate3Request: FMI 3.0's way).
    HOW = "fmi2DoStep returned fmi2Discard with fmi2Terminated"

    def __init__(self, instance: str, time: float):
        self.instance, self.time = instance, time
        super().__init__(f"{instance} requested termination at t={format_time(time)} s ({self.HOW})")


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


def _variable(v) -> Variable:
    nominal = getattr(v, "nominal", None)
    return Variable(v.name, v.valueReference, v.type, v.causality, v.variability,
                    v.initial, declared_unit(v), typed_start(v.type, v.start), v.description,
                    float(nominal) if nominal is not None else None)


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


def _c_function(dll, name: str, *argtypes):
    # dll[name] makes a fresh function object, so setting argtypes here does
    # not change the one fmpy configured for its own wrappers. Without
    # argtypes the caller must pass ctypes objects, which saves about 0.4 us
    # per call of argument conversion.
    function = dll[name]
    if argtypes:
        function.argtypes = argtypes
    function.restype = ctypes.c_int
    return function


class FmuSlave:
    """One instance of an FMI 2.0 co-simulation FMU.

    `FmuSlave(path, instance_name)` extracts the FMU, reads its model
    description, checks that it is FMI 2.0 with CoSimulation and instantiates
    it. Variables are addressed by name; `real_refs` precomputes a batch for
    the step loop. Call `free()` (or use it as a context manager) when done.
    """

    #: The FMI functions that the life-cycle and state methods call: FMI 2.0's here,
    #: FMI 3.0's in slave3.Fmu3Slave, which shares those methods.
    FMI_CALLS = {"instantiate": "fmi2Instantiate", "exit": "fmi2ExitInitializationMode",
                 "terminate": "fmi2Terminate", "free": "fmi2FreeInstance",
                 "get_state": "fmi2GetFMUstate", "set_state": "fmi2SetFMUstate",
                 "free_state": "fmi2FreeFMUstate"}
    #: The error a failed call raises (slave3.Fmu3Error names FMI 3.0's statuses).
    ERROR = FmuError
    #: The fmpy class of one instance (slave3.Fmu3Slave: FMU3Slave).
    FMPY_CLASS = FMU2Slave
    #: Whether `free` unloads the library after a Fatal status too (slave3.Fmu3Slave: no).
    UNLOAD_AFTER_FATAL = True
    #: The Variable field and value of what `real_refs` batches, and its name in errors.
    REAL_TYPE = ("type", "Real", "Real")

    def __init__(self, path: str | Path, instance_name: str):
        self.name = instance_name
        self.path = Path(path)
        self.time = 0.0
        """Simulation time [s] the instance has reached, used in error messages."""
        self._phase = "new"
        self._log: deque[str] = deque(maxlen=_LOG_KEPT)
        self._log_key = None
        self._unzipdir = None
        try:
            md = fmpy.read_model_description(str(self.path))
        except Exception as e:
            raise ValueError(f"{self.path}: cannot read modelDescription.xml: {e}") from e
        self._check(md)
        self._describe(md, self._read_variables(md))

        # Extracted once per instance; removed again by free().
        self._unzipdir = extraction.extract(self.path)
        try:
            self._fmu = self.FMPY_CLASS(guid=md.guid, unzipDirectory=self._unzipdir,
                                        modelIdentifier=md.coSimulation.modelIdentifier,
                                        instanceName=instance_name)
            self._instantiate()
        except BaseException:
            extraction.remove(self._unzipdir)
            raise
        self._c_component = ctypes.c_void_p(self._component)
        self._bind(self._fmu.dll)

    def _check(self, md) -> None:
        """Raise ValueError naming the file if model description `md` is not one this class runs."""
        if md.fmiVersion != "2.0":
            raise ValueError(f"{self.path}: FMI version {md.fmiVersion}, only FMI 2.0 is supported")
        if md.coSimulation is None:
            raise ValueError(f"{self.path}: does not support CoSimulation (Model Exchange only)")

    def _read_variables(self, md) -> dict[str, Variable]:
        """The variables of model description `md` that the master addresses, by name."""
        return {v.name: _variable(v) for v in md.modelVariables}

    def _bind(self, dll) -> None:
        """The ctypes function pointers of the hot path, from the loaded library `dll`."""
        self._c_do_step = _c_function(dll, "fmi2DoStep", ctypes.c_void_p, ctypes.c_double,
                                      ctypes.c_double, ctypes.c_int)
        self._c_get_real = _c_function(dll, "fmi2GetReal")
        self._c_set_real = _c_function(dll, "fmi2SetReal")

    def _describe(self, md, variables: dict) -> None:
        """What the master reads of model description `md`, its `variables` by name (FMI 2.0 and 3.0)."""
        self.model_description = md
        self.variables = variables
        by_causality = lambda c: [n for n, v in self.variables.items() if v.causality == c]
        self.inputs, self.outputs = by_causality("input"), by_causality("output")
        self.parameters = by_causality("parameter")
        self.feedthrough = feedthrough(md)
        self.can_get_set_state = md.coSimulation.canGetAndSetFMUstate
        self.can_interpolate_inputs = md.coSimulation.canInterpolateInputs
        self.fixed_step = not md.coSimulation.canHandleVariableCommunicationStepSize
        """True if the FMU needs one constant communication step (canHandleVariableCommunicationStepSize false)."""
        self.rolls_back = False
        """True while a master may restore an earlier state (DoStep's noSetFMUStatePriorToCurrentPoint false)."""

    # -- life cycle -------------------------------------------------------

    def _instantiate(self) -> None:
        try:
            self._fmu.instantiate(**self._instantiate_arguments())
        except Exception:
            self._fmu.freeLibrary()
            _LOG_SINKS.pop(self._log_key, None)
            raise self.ERROR(self.name, self.FMI_CALLS["instantiate"], self.time, _ERROR,
                             self._log) from None
        self._component = self._fmu.component
        self._phase = "instantiated"

    def _instantiate_arguments(self) -> dict:
        """The keyword arguments of fmpy's `instantiate` for this instance."""
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _LOGGER
        callbacks.allocateMemory = _CALLOC
        callbacks.freeMemory = _FREE
        # The logger finds this instance's log through the environment pointer.
        self._log_key = next(_LOG_KEYS)
        _LOG_SINKS[self._log_key] = self._log
        callbacks.componentEnvironment = self._log_key
        try:
            # The C proxy formats the variadic log message that ctypes cannot.
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(ctypes.byref(callbacks))
        except (ImportError, OSError):
            pass
        # loggingOn lets FMUs such as pythonfmu's report their errors.
        return {"callbacks": callbacks, "loggingOn": True}

    def _fail(self, call: str, status: int, time: float | None = None) -> FmuError:
        if status >= _ERROR:
            # FMI 2.0 and 3.0: after an Error status only FreeInstance (or a reset) is
            # allowed, after Fatal nothing at all.
            self._phase = "fatal" if status >= _FATAL else "error"
        error = self.ERROR(self.name, call, self.time if time is None else time, status, self._log)
        self._log.clear()
        return error

    def _call(self, call: str, *args) -> None:
        try:
            status = getattr(self._fmu, call)(self._component, *args)
        except FMICallException as e:
            raise self._fail(call, e.status) from None
        if status:
            raise self._fail(call, status)

    def setup(self, start_time: float, stop_time: float | None = None,
              tolerance: float | None = None) -> None:
        """fmi2SetupExperiment: start and optional stop time [s], optional relative tolerance."""
        self.time = start_time
        self._call("fmi2SetupExperiment", tolerance is not None, tolerance or 0.0,
                   start_time, stop_time is not None, stop_time or 0.0)

    def enter_initialization_mode(self) -> None:
        """fmi2EnterInitializationMode."""
        self._call("fmi2EnterInitializationMode")

    def exit_initialization_mode(self) -> None:
        """fmi2ExitInitializationMode: after it the instance is ready to step."""
        self._call(self.FMI_CALLS["exit"])
        self._phase = "initialized"

    def terminate(self) -> None:
        """fmi2Terminate, only if the instance is initialized and has not failed."""
        if self._phase == "initialized":
            self._phase = "terminated"
            self._call(self.FMI_CALLS["terminate"])

    def free(self) -> None:
        """fmi2FreeInstance, unload the library and delete the extracted files (idempotent)."""
        if self._phase in ("new", "freed"):
            return
        fatal = self._phase == "fatal"
        if not fatal:  # FMI 2.0 and 3.0 allow no call at all after a Fatal status
            getattr(self._fmu, self.FMI_CALLS["free"])(self._component)
        if not fatal or self.UNLOAD_AFTER_FATAL:
            self._fmu.freeLibrary()
        self._phase = "freed"
        _LOG_SINKS.pop(self._log_key, None)
        extraction.remove(self._unzipdir)

    def __enter__(self) -> FmuSlave:
        return self

    def __exit__(self, *exc) -> None:
        self.free()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.path)!r}, {self.name!r})"

    # -- variables by name ------------------------------------------------

    def variable(self, name: str) -> Variable:
        """The declared variable `name`; UnknownVariableError lists close matches."""
        try:
            return self.variables[name]
        except KeyError:
            raise UnknownVariableError(self.name, name, self.variables) from None

    def get(self, name: str) -> float | int | bool | str:
        """Current value of variable `name`, as the Python type of its FMI type."""
        v = self.variable(name)
        refs = (ctypes.c_uint * 1)(v.value_reference)
        if v.type == "Real":
            value = (ctypes.c_double * 1)()
            self._call("fmi2GetReal", refs, 1, value)
        elif v.type == "String":
            value = (ctypes.c_char_p * 1)()
            self._call("fmi2GetString", refs, 1, value)
            return value[0].decode("utf-8") if value[0] is not None else ""
        else:
            value = (ctypes.c_int * 1)()
            self._call("fmi2GetBoolean" if v.type == "Boolean" else "fmi2GetInteger",
                       refs, 1, value)
            if v.type == "Boolean":
                return bool(value[0])
        return value[0]

    def set(self, name: str, value: float | int | bool | str) -> None:
        """Set variable `name` to `value`, converted to its FMI type."""
        v = self.variable(name)
        refs = (ctypes.c_uint * 1)(v.value_reference)
        if v.type == "Real":
            self._call("fmi2SetReal", refs, 1, (ctypes.c_double * 1)(float(value)))
        elif v.type == "String":
            self._call("fmi2SetString", refs, 1, (ctypes.c_char_p * 1)(str(value).encode("utf-8")))
        elif v.type == "Boolean":
            self._call("fmi2SetBoolean", refs, 1, (ctypes.c_int * 1)(1 if value else 0))
        else:
            self._call("fmi2SetInteger", refs, 1, (ctypes.c_int * 1)(int(value)))

    # -- hot path -----------------------------------------------------------

    def _real_variables(self, names: list[str]) -> list[Variable]:
        """The variables `names`; TypeError for the first one that `real_refs` cannot batch."""
        field, type_, wording = self.REAL_TYPE
        variables = []
        for name in names:
            v = self.variable(name)
            if getattr(v, field) != type_:
                raise TypeError(f"{self.name}.{name} is {getattr(v, field)}, not {wording}")
            variables.append(v)
        return variables

    def real_refs(self, names: Iterable[str]) -> RealRefs:
        """A reusable handle for `get_reals` / `set_reals` on the Real variables `names`."""
        names = list(names)
        return RealRefs(names, [v.value_reference for v in self._real_variables(names)])

    def get_reals(self, handle: RealRefs) -> list[float]:
        """Values of the batch `handle`, in its order (one fmi2GetReal call)."""
        status = self._c_get_real(self._c_component, handle.refs, handle.size, handle.buffer)
        if status:
            raise self._fail("fmi2GetReal", status)
        return handle.buffer[:]

    def set_reals(self, handle: RealRefs, values: Iterable[float]) -> None:
        """Set the batch `handle` to `values`, in its order (one fmi2SetReal call)."""
        handle.buffer[:] = values
        status = self._c_set_real(self._c_component, handle.refs, handle.size, handle.buffer)
        if status:
            raise self._fail("fmi2SetReal", status)

    def value_refs(self, names: Iterable[str]) -> ValueRefs:
        """A reusable handle for `get_values` / `set_values` on variables `names` of any type."""
        names = list(names)
        return ValueRefs(names, [self.variable(n) for n in names])

    def get_values(self, handle: ValueRefs) -> list:
        """Values of the batch `handle`, in its order, as the Python types of their FMI types."""
        values: list = [None] * len(handle.names)
        for type_, positions, refs in handle.groups:
            suffix, c_type = _FMI_TYPES[type_]
            buffer = (c_type * len(positions))()
            self._call("fmi2Get" + suffix, refs, len(positions), buffer)
            convert = _FROM_C.get(type_)
            for i, x in zip(positions, buffer):
                values[i] = x if convert is None else convert(x)
        return values

    def set_values(self, handle: ValueRefs, values: list) -> None:
        """Set the batch `handle` to `values` (in its order), converted to their FMI types."""
        for type_, positions, refs in handle.groups:
            suffix, c_type = _FMI_TYPES[type_]
            convert = _TO_C.get(type_, int)
            buffer = (c_type * len(positions))(*[convert(values[i]) for i in positions])
            self._call("fmi2Set" + suffix, refs, len(positions), buffer)

    def set_real_input_derivatives(self, handle: RealRefs, order: int, values: Iterable[float]) -> None:
        """fmi2SetRealInputDerivatives: the `order`-th time derivatives [unit/s^order] of the batch
        `handle` at the current time, for FMUs that can interpolate inputs over the next step."""
        orders = (ctypes.c_int * handle.size.value)(*[order] * handle.size.value)
        buffer = (ctypes.c_double * handle.size.value)(*values)
        self._call("fmi2SetRealInputDerivatives", handle.refs, handle.size, orders, buffer)

    def do_step(self, t: float, h: float) -> None:
        """fmi2DoStep from communication point `t` [s] over `h` [s]."""
        # noSetFMUStatePriorToCurrentPoint tells the FMU whether it may drop what a
        # rollback (master/rollback.py) would need.
        status = self._c_do_step(self._c_component, t, h, 0 if self.rolls_back else 1)
        if status:
            if status == _DISCARD and self._terminated():
                raise TerminateRequest(self.name, self._last_successful_time(t))
            raise self._fail("fmi2DoStep", status, t)
        self.time = t + h

    def _terminated(self) -> bool:
        # FMI 2.0 section 4.2.3: after fmi2Discard, fmi2Terminated says whether the slave
        # wants the simulation to end; a slave that cannot tell does not.
        value = fmi2Boolean()
        try:
            return self._fmu.fmi2GetBooleanStatus(self._component, fmi2Terminated,
                                                  ctypes.byref(value)) == 0 and bool(value.value)
        except FMICallException:
            return False

    def _last_successful_time(self, t: float) -> float:
        value = ctypes.c_double()
        try:
            if self._fmu.fmi2GetRealStatus(self._component, fmi2LastSuccessfulTime,
                                           ctypes.byref(value)) == 0:
                return value.value
        except FMICallException:
            pass
        return t

    # -- state --------------------------------------------------------------

    def get_state(self) -> fmi2FMUstate:
        """fmi2GetFMUstate: a new opaque state; release it with `free_state`."""
        state = fmi2FMUstate()  # a void pointer, as fmi3FMUState
        self._call(self.FMI_CALLS["get_state"], ctypes.byref(state))
        return state

    def set_state(self, state: fmi2FMUstate) -> None:
        """fmi2SetFMUstate: roll the instance back (or forward) to `state`."""
        self._call(self.FMI_CALLS["set_state"], state)

    def free_state(self, state: fmi2FMUstate) -> None:
        """fmi2FreeFMUstate."""
        self._call(self.FMI_CALLS["free_state"], ctypes.byref(state))
