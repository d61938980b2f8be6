"""One FMI 2.0 co-simulation FMU instance, addressed by variable name: `FmuSlave`.

`FmuSlave` wraps `fmpy.fmi2.FMU2Slave` once, over the shared base `fmi.FmiSlave` (its
sibling `fmi3.Fmu3Slave` runs FMI 3.0): every FMI call goes through one status check that
turns any status other than fmi2OK (warnings included) into an `FmuError` naming the
instance, the call and the simulation time. fmpy's convenience methods (`doStep`,
`getReal`, ...) drop the status, so this module calls fmpy's low-level `fmi2*` methods on
the cold path and its own ctypes function pointers on the hot path (`do_step`,
`get_reals`, `set_reals`), where fmpy's per-call bookkeeping would dominate the cost.
"""

from __future__ import annotations

import ctypes
import itertools
from collections import deque
from typing import Iterable

import fmpy
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Boolean,
    fmi2LastSuccessfulTime,
    fmi2Terminated,
)

from .fmi import FmiSlave, ValueRefs, _c_function, lenient_start
from .slave import STATUS_NAMES, FmuError, TerminateRequest, Variable, declared_unit, log_entry, typed_start

_DISCARD = 2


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


def _variable(v) -> Variable:
    nominal = getattr(v, "nominal", None)
    return Variable(v.name, v.valueReference, v.type, v.causality, v.variability,
                    v.initial, declared_unit(v), lenient_start(typed_start, v.type, v.start), v.description,
                    float(nominal) if nominal is not None else None)


class FmuSlave(FmiSlave):
    """One instance of an FMI 2.0 co-simulation FMU.

    `FmuSlave(path, instance_name)` extracts the FMU, reads its model description, checks
    that it is FMI 2.0 with CoSimulation and instantiates it. Variables are addressed by
    name; `real_refs` precomputes a batch for the step loop. Call `free()` (or use it as a
    context manager) when done.
    """

    FMI_CALLS = {"instantiate": "fmi2Instantiate", "exit": "fmi2ExitInitializationMode",
                 "terminate": "fmi2Terminate", "free": "fmi2FreeInstance",
                 "get_state": "fmi2GetFMUstate", "set_state": "fmi2SetFMUstate",
                 "free_state": "fmi2FreeFMUstate"}
    ERROR = FmuError
    FMPY_CLASS = FMU2Slave
    UNLOAD_AFTER_FATAL = True
    REAL_TYPE = ("type", "Real", "Real")

    def _check(self, md) -> None:
        """Raise ValueError naming the file if model description `md` is not one this class runs."""
        if md.fmiVersion != "2.0":
            raise ValueError(f"{self.path}: FMI version {md.fmiVersion}, only FMI 2.0 is supported")
        if md.coSimulation is None:
            raise ValueError(f"{self.path}: does not support CoSimulation (Model Exchange only)")

    def _read_variables(self, md) -> dict[str, Variable]:
        """The variables of model description `md` that the master addresses, by name."""
        return {v.name: _variable(v) for v in md.modelVariables}

    def _describe(self, md, variables: dict) -> None:
        super()._describe(md, variables)
        self.provides_directional_derivative = bool(getattr(md, self.INTERFACE).providesDirectionalDerivative)
        """True if `directional_derivative` works (master/loops.py uses it for a loop's Jacobian)."""

    def _bind(self, dll) -> None:
        """The ctypes function pointers of the hot path, from the loaded library `dll`."""
        self._c_do_step = _c_function(dll, "fmi2DoStep", ctypes.c_void_p, ctypes.c_double,
                                      ctypes.c_double, ctypes.c_int)
        self._c_get_real = _c_function(dll, "fmi2GetReal")
        self._c_set_real = _c_function(dll, "fmi2SetReal")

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

    def _forget_log(self) -> None:
        _LOG_SINKS.pop(self._log_key, None)

    def setup(self, start_time: float, stop_time: float | None = None,
              tolerance: float | None = None) -> None:
        """fmi2SetupExperiment: start and optional stop time [s], optional relative tolerance."""
        self.time = start_time
        self._call("fmi2SetupExperiment", tolerance is not None, tolerance or 0.0,
                   start_time, stop_time is not None, stop_time or 0.0)

    def enter_initialization_mode(self) -> None:
        """fmi2EnterInitializationMode."""
        self._call("fmi2EnterInitializationMode")

    # -- variables by name ------------------------------------------------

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

    # -- hot path -----------------------------------------------------------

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

    def directional_derivative(self, unknowns: list[str], knowns: list[str], seed: list[float]) -> list[float]:
        """fmi2GetDirectionalDerivative: per output in `unknowns`, the sum over the inputs `knowns`
        of its partial derivative times `seed` [unit of the output]; for FMUs that
        declare providesDirectionalDerivative (`provides_directional_derivative`)."""
        refs = [[self.variable(n).value_reference for n in names] for names in (unknowns, knowns)]
        try:
            return self._fmu.getDirectionalDerivative(*refs, list(seed))
        except FMICallException as e:
            raise self._fail("fmi2GetDirectionalDerivative", e.status) from None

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

