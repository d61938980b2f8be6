"""One FMI 3.0 co-simulation FMU instance: `Fmu3Slave`, sibling of `fmi2.FmuSlave` over `fmi.FmiSlave`.

`Fmu3Slave` wraps `fmpy.fmi3.FMU3Slave` the way `FmuSlave` wraps FMI 2.0: variables by name,
every status other than fmi3OK an `FmuError` naming the instance, the call and the time, a
batch path for Float64 values (`real_refs`, `get_reals`, `set_reals`) on ctypes function
pointers, and FMU state save/restore. `slaves.open_slave(path, name)` picks the class from
the model description's fmiVersion, so FMI 2.0 and 3.0 FMUs mix in one co-simulation.

Types follow the SSP rule for FMI 2.0 and 3.0 ends of a connection: the master sees a Float64
as a Real and an Int32 as an Integer (`master_type`); Float32, Int8..UInt64, Boolean, String
and Enumeration keep their names and are read and written with their own fmi3Get/fmi3Set.
Variables that share a value reference (BouncingBall's h and h_ft) are read each on its own.
The master uses no event mode and no intermediate update: it exchanges values at communication
points only, and an FMU with events handles them inside fmi3DoStep (FMI 3.0 allows this when
eventModeUsed is false). An FMU that declares mightReturnEarlyFromDoStep may return early at
such an event: a fixed step steps it on to the communication point, an error-controlled one
retakes the step to end at the event (`do_step`, slave.EventReached). `unsupported_features` lists what an FMU needs
beyond that (clocks, Scheduled Execution, Binary), for the scenario check to refuse.

Arrays (StateSpace) are seen element by element: `expand_arrays` replaces an array variable
`y` of shape (2, 3) by the scalars `y[1,1]` .. `y[2,3]` (FMI 3.0's structured names, 1-based,
row-major as FMI 3.0 stores arrays), with their dimensions fixed at the start values of their
structural parameters. Reading an element reads its array; writing one writes its array
whole, from the values the master set last (or the start values).
"""

from __future__ import annotations

import copy
import ctypes
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from fmpy.fmi3 import FMU3Slave

from .fmi import FmiSlave, ValueRefs, _c_function, lenient_start
from .slave import EventReached, FmuError, TerminateRequest, Variable, declared_unit, format_time, log_entry

STATUS_NAMES = ("fmi3OK", "fmi3Warning", "fmi3Discard", "fmi3Error", "fmi3Fatal")
_DISCARD, _ERROR = 2, 3
_SAME_TIME = 1e-9
"""Times [s] closer than this (the master's 1 ns tick) are one communication point."""

#: FMI 3.0 types that the master reads and writes as an FMI 2.0 type (SSP: Real <-> Float64,
#: Integer <-> Int32); every other FMI 3.0 type keeps its own name.
FMI2_EQUIVALENT = {"Float64": "Real", "Int32": "Integer"}

#: FMI 3.0 type -> (fmi3Get/fmi3Set suffix, C type, Python type of its values).
_TYPES = {
    "Float64": ("Float64", ctypes.c_double, float), "Float32": ("Float32", ctypes.c_float, float),
    "Int8": ("Int8", ctypes.c_int8, int), "UInt8": ("UInt8", ctypes.c_uint8, int),
    "Int16": ("Int16", ctypes.c_int16, int), "UInt16": ("UInt16", ctypes.c_uint16, int),
    "Int32": ("Int32", ctypes.c_int32, int), "UInt32": ("UInt32", ctypes.c_uint32, int),
    "Int64": ("Int64", ctypes.c_int64, int), "UInt64": ("UInt64", ctypes.c_uint64, int),
    "Enumeration": ("Int64", ctypes.c_int64, int), "Boolean": ("Boolean", ctypes.c_bool, bool),
    "String": ("String", ctypes.c_char_p, str),
}

#: Master-side type (see `master_type`) -> how a scenario value is checked and converted.
NUMBER_TYPES = {"Real", "Float32"}
INTEGER_TYPES = {"Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64"}


def ssp_value_type(master_type_: str) -> str:
    """The SSP 1.0 type (ssv:Real, ssv:Integer, ...) that carries a value of the master's type:
    FMI 3.0's other number types go as Real or Integer, an Enumeration as its Integer."""
    if master_type_ in NUMBER_TYPES:
        return "Real"
    if master_type_ in INTEGER_TYPES:
        return "Integer"
    return master_type_


def master_type(fmi3_type: str) -> str:
    """The type name the master uses for an FMI 3.0 variable type (Real for Float64, Integer for Int32)."""
    return FMI2_EQUIVALENT.get(fmi3_type, fmi3_type)


def fmi_version(model_description) -> int:
    """Major FMI version of a parsed model description (2 or 3)."""
    return int(str(model_description.fmiVersion).split(".")[0])


def unsupported_features(md, interface: str = "coSimulation") -> list[str]:
    """What the FMI 3.0 model description `md`, run through `interface` ("coSimulation" or
    "modelExchange", me.py), needs that this master does not do, one line each."""
    problems = []
    if getattr(md, interface) is None:
        kinds = [k for k, i in (("Co-Simulation", md.coSimulation), ("Scheduled Execution", md.scheduledExecution),
                                ("Model Exchange", md.modelExchange)) if i is not None]
        wanted = "Co-Simulation or Model Exchange" if interface == "coSimulation" else "Model Exchange"
        problems.append(f"it offers {' and '.join(kinds) or 'no interface'} but not {wanted}; "
                        f"Scheduled Execution is not supported")
    clocks = [v.name for v in md.modelVariables if v.type == "Clock" or v.clocks]
    if clocks:
        problems.append(f"clocks (and the event mode they need) are not supported: "
                        f"{', '.join(clocks)}")
    return problems


#: FMI 3.0 types the master cannot read or write.
INACCESSIBLE_TYPES = ("Binary", "Clock")


def inaccessible(md) -> set[str]:
    """Names of the variables of `md` that the master cannot read or write (Binary, Clock)."""
    return {v.name for v in md.modelVariables if v.type in INACCESSIBLE_TYPES}


def as_master_types(md) -> None:
    """Turn, in place, FMI 3.0 model description `md` into what the master sees: arrays as
    their elements (`expand_arrays`), Float64 and Int32 variables renamed Real and Integer, so
    that the scenario check and the SSP writer treat them as the FMI 2.0 types they connect to
    (the SSP rule)."""
    expand_arrays(md)
    for v in md.modelVariables:
        v.type = master_type(v.type)


@dataclass(frozen=True)
class ArrayElement:
    """Where an array element lives: its array's value reference, its row-major offset, the array's size."""

    value_reference: int
    offset: int
    size: int


def _shape(v, by_value_reference) -> tuple[int, ...]:
    # A Dimension gives its size itself or names the structural parameter that holds it.
    return tuple(int(d.start) if d.start is not None else int(by_value_reference[d.valueReference].start)
                 for d in v.dimensions)


def expand_arrays(md) -> dict[str, ArrayElement]:
    """Replace, in place, every array variable of FMI 3.0 model description `md` (and its
    entries in ModelStructure) by one scalar variable per element, named `name[i,j]`;
    returns element name -> ArrayElement. Idempotent."""
    by_value_reference = {v.valueReference: v for v in md.modelVariables}
    elements, replaced, variables = {}, {}, []
    for v in md.modelVariables:
        if not v.dimensions:
            variables.append(v)
            continue
        shape = _shape(v, by_value_reference)
        size = math.prod(shape)
        starts = v.start.split() if v.start is not None else None
        items = []
        for k, index in enumerate(itertools.product(*(range(1, n + 1) for n in shape))):
            element = copy.copy(v)
            element.name = f"{v.name}[{','.join(map(str, index))}]"
            element.dimensions = []
            # FMI 3.0: one start value is the start of every element.
            element.start = None if starts is None else starts[k if len(starts) > 1 else 0]
            items.append(element)
            elements[element.name] = ArrayElement(v.valueReference, k, size)
        replaced[id(v)] = items
        variables.extend(items)
    md.modelVariables[:] = variables

    def expand(dependencies):
        return [e for d in dependencies for e in replaced.get(id(d), [d])]

    def expand_kinds(dependencies, kinds):
        return [k for d, k in zip(dependencies, kinds) for _ in replaced.get(id(d), [d])]

    for unknowns in (md.outputs, md.derivatives, md.initialUnknowns):
        expanded = []
        for u in unknowns:
            for variable in replaced.get(id(u.variable), [u.variable]):
                element = copy.copy(u)
                element.variable = variable
                if u.dependencies is not None:
                    element.dependencies = expand(u.dependencies)
                    if u.dependenciesKind is not None:
                        element.dependenciesKind = expand_kinds(u.dependencies, u.dependenciesKind)
                expanded.append(element)
        unknowns[:] = expanded
    return elements


@dataclass(frozen=True)
class Variable3(Variable):
    """An FMI 3.0 model variable: `type` is the master's name (`master_type`), `fmi_type` the
    declared one; an array element has its array's value reference, its `offset` in the array
    and the array's `size` (a scalar: 0 and 1)."""

    fmi_type: str = "Float64"
    offset: int = 0
    size: int = 1


def typed_start3(fmi3_type: str, text: str | None) -> Any:
    """A start value from the model description's text, as the Python type of FMI 3.0 `fmi3_type`."""
    if text is None or fmi3_type not in _TYPES:
        return text
    python_type = _TYPES[fmi3_type][2]
    if python_type is bool:
        return text in ("true", "1")
    return python_type(text)


def _variable(v, element: ArrayElement | None) -> Variable3:
    offset, size = (element.offset, element.size) if element is not None else (0, 1)
    # By keyword: Variable may gain fields.
    return Variable3(name=v.name, value_reference=v.valueReference, type=master_type(v.type),
                     causality=v.causality, variability=v.variability, initial=v.initial,
                     unit=declared_unit(v), start=lenient_start(typed_start3, v.type, v.start),
                     description=v.description,
                     nominal=float(v.nominal) if getattr(v, "nominal", None) is not None else None,
                     fmi_type=v.type, offset=offset, size=size)


class Fmu3Error(FmuError):
    """An FMI 3.0 call returned a status other than fmi3OK (attributes as FmuError)."""

    STATUS_NAMES = STATUS_NAMES


class EarlyReturnStalled(Fmu3Error):
    """An FMI 3.0 slave returned early from fmi3DoStep again and again without getting past the
    time it started from (`time` [s]): stepping it on would never reach the communication point."""

    def __init__(self, instance: str, time: float, tries: int, log=()):
        Exception.__init__(self, f"{instance}: fmi3DoStep returned early {tries} times at t={format_time(time)} s "
                                 f"without advancing (lastSuccessfulTime did not grow); expected it to reach "
                                 f"the communication point or an event after t")
        self.instance, self.call, self.time, self.status, self.log = instance, "fmi3DoStep", time, 0, list(log)


#: How many early returns in a row that do not advance end the run (EarlyReturnStalled).
STALLED_RETURNS = 10


class Terminate3Request(TerminateRequest):
    """An FMI 3.0 slave set terminateSimulation in fmi3DoStep; `time` [s] is its lastSuccessfulTime."""

    HOW = "fmi3DoStep returned terminateSimulation = true"


class Float64Refs:
    """A precomputed batch of Float64 variables and array elements plus its value buffer:
    one fmi3GetFloat64 / fmi3SetFloat64 call for all of them."""

    __slots__ = ("names", "refs", "size", "n_values", "buffer", "picks", "arrays")

    def __init__(self, names: list[str], variables: list[Variable3]):
        self.names = names
        refs, self.picks, first, total = [], [], {}, 0
        #: (value reference, first position in buffer, size) of each array in the batch.
        self.arrays = []
        for v in variables:
            if v.size == 1:  # every scalar its own value, aliases (one value reference) too
                refs.append(v.value_reference)
                self.picks.append(total)
                total += 1
                continue
            if v.value_reference not in first:  # an array once, however many of its elements
                refs.append(v.value_reference)
                first[v.value_reference] = total
                self.arrays.append((v.value_reference, total, v.size))
                total += v.size
            self.picks.append(first[v.value_reference] + v.offset)
        self.refs = (ctypes.c_uint * len(refs))(*refs)
        self.size = ctypes.c_size_t(len(refs))
        self.n_values = ctypes.c_size_t(total)
        self.buffer = (ctypes.c_double * total)()


class ValueRefs3(ValueRefs):
    """A precomputed batch of FMI 3.0 variables of any type: one get or set call per type.

    `groups` holds, per FMI 3.0 type present, (type, positions in `names`, value references).
    """

    __slots__ = ()
    TYPE_FIELD = "fmi_type"


class Fmu3Slave(FmiSlave):
    """One instance of an FMI 3.0 co-simulation FMU, used exactly like `fmi2.FmuSlave`.

    `Fmu3Slave(path, instance_name)` extracts the FMU, reads its model description, checks that
    it is FMI 3.0 with Co-Simulation and nothing `unsupported_features` names, and
    instantiates it (event mode off, early return where the FMU might return early). Call `free()` when done. Construction,
    exiting initialization, terminating, freeing and the FMU state are FmiSlave's methods on
    FMI 3.0's calls (`FMI_CALLS`) and hooks (`_check`, `_read_variables`, `_bind`, ...).
    """

    FMI_CALLS = {"instantiate": "fmi3InstantiateCoSimulation",
                 "exit": "fmi3ExitInitializationMode", "terminate": "fmi3Terminate",
                 "free": "fmi3FreeInstance", "get_state": "fmi3GetFMUState",
                 "set_state": "fmi3SetFMUState", "free_state": "fmi3FreeFMUState"}
    ERROR = Fmu3Error
    FMPY_CLASS = FMU3Slave
    # After fmi3Fatal the instance still lives inside the library (FMI 3.0 allows no
    # fmi3FreeInstance then), so the library stays loaded: unloading pythonfmu3's under
    # its live instance crashed the process.
    UNLOAD_AFTER_FATAL = False
    REAL_TYPE = ("fmi_type", "Float64", "Float64 (Real)")

    def __init__(self, path: str | Path, instance_name: str, *, model_description=None):
        self._experiment = (0.0, None, None)
        super().__init__(path, instance_name, model_description=model_description)

    def _check(self, md) -> None:
        """Raise ValueError naming the file unless `md` is FMI 3.0 without `unsupported_features`."""
        if fmi_version(md) != 3:
            raise ValueError(f"{self.path}: FMI version {md.fmiVersion}, expected FMI 3.0")
        problems = unsupported_features(md)
        if problems:
            raise ValueError(f"{self.path}: " + "; ".join(problems))

    def _read_variables(self, md) -> dict[str, Variable3]:
        """The readable variables of `md` by name, its arrays expanded in place (`expand_arrays`)."""
        elements = expand_arrays(md)
        hidden = inaccessible(md)
        return {v.name: _variable(v, elements.get(v.name)) for v in md.modelVariables
                if v.name not in hidden}

    def _describe(self, md, variables: dict) -> None:
        super()._describe(md, variables)
        self.can_interpolate_inputs = False  # FMI 3.0 has no fmi3SetInputDerivatives
        self.stop_at_events = False
        """Set by the master: raise EventReached where the FMU returns early (see do_step)."""
        # Array value reference -> the values the master set last, initially the start values.
        self._arrays: dict[int, list] = {}
        for v in self.variables.values():
            if v.size > 1:
                self._arrays.setdefault(v.value_reference, [None] * v.size)[v.offset] = v.start

    def _bind(self, dll) -> None:
        self._c_do_step = _c_function(
            dll, "fmi3DoStep", ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_bool,
            ctypes.POINTER(ctypes.c_bool), ctypes.POINTER(ctypes.c_bool),
            ctypes.POINTER(ctypes.c_bool), ctypes.POINTER(ctypes.c_double))
        self._c_get_real = _c_function(dll, "fmi3GetFloat64")
        self._c_set_real = _c_function(dll, "fmi3SetFloat64")
        self._event = ctypes.c_bool()
        self._terminate = ctypes.c_bool()
        self._early = ctypes.c_bool()
        self._reached = ctypes.c_double()
        self._step_out = (ctypes.byref(self._event), ctypes.byref(self._terminate),
                          ctypes.byref(self._early), ctypes.byref(self._reached))

    # -- life cycle -------------------------------------------------------

    def _instantiate_arguments(self) -> dict:
        def log_message(_env, status, _category, message):
            self._log.append(log_entry(STATUS_NAMES, status, message))

        # loggingOn lets FMUs such as pythonfmu3's report their errors. An FMU that might return
        # early does so at its events (handled inside, without event mode): see do_step.
        cs = self.model_description.coSimulation  # None for me.Me3Model of an ME-only FMU
        return {"loggingOn": True, "eventModeUsed": False,
                "earlyReturnAllowed": bool(cs and cs.mightReturnEarlyFromDoStep),
                "logMessage": log_message}

    def setup(self, start_time: float, stop_time: float | None = None,
              tolerance: float | None = None) -> None:
        """Start and optional stop time [s] and relative tolerance, handed to the FMU by
        `enter_initialization_mode` (FMI 3.0 has no fmi3SetupExperiment)."""
        self.time = start_time
        self._experiment = (start_time, stop_time, tolerance)

    def enter_initialization_mode(self) -> None:
        """fmi3EnterInitializationMode with the experiment of `setup`."""
        start, stop, tolerance = self._experiment
        self._call("fmi3EnterInitializationMode", tolerance is not None, tolerance or 0.0,
                   start, stop is not None, stop or 0.0)

    # -- variables by name ------------------------------------------------

    def _get_values(self, fmi_type: str, refs, n: int, n_values: int | None = None) -> list:
        suffix, c_type, _ = _TYPES[fmi_type]
        n_values = n if n_values is None else n_values
        buffer = (c_type * n_values)()
        self._call("fmi3Get" + suffix, refs, n, buffer, n_values)
        if fmi_type == "String":
            return [(x or b"").decode("utf-8") for x in buffer]
        return list(buffer)

    def _set_values(self, fmi_type: str, refs, values: list, n: int | None = None) -> None:
        suffix, c_type, python_type = _TYPES[fmi_type]
        if fmi_type == "String":
            values = [str(x).encode("utf-8") for x in values]
        else:
            values = [python_type(x) for x in values]
        self._call("fmi3Set" + suffix, refs, len(values) if n is None else n,
                   (c_type * len(values))(*values), len(values))

    def get(self, name: str) -> float | int | bool | str:
        """Current value of variable (or array element) `name`, as the Python type of its FMI 3.0 type."""
        v = self.variable(name)
        return self._get_values(v.fmi_type, (ctypes.c_uint * 1)(v.value_reference), 1,
                                v.size)[v.offset]

    def set(self, name: str, value: float | int | bool | str) -> None:
        """Set variable `name` to `value`, converted to its FMI 3.0 type; an array element
        sets its array whole, the other elements as the master set them last."""
        v = self.variable(name)
        refs = (ctypes.c_uint * 1)(v.value_reference)
        if v.size == 1:
            self._set_values(v.fmi_type, refs, [value])
            return
        values = list(self._arrays[v.value_reference])
        values[v.offset] = value
        self._set_values(v.fmi_type, refs, values, 1)
        self._arrays[v.value_reference] = values

    def value_refs(self, names: Iterable[str]) -> ValueRefs3:
        """A reusable handle for `get_values` / `set_values` on variables `names` of any type."""
        names = list(names)
        variables = [self.variable(n) for n in names]
        if any(v.size > 1 for v in variables):
            return ValueRefs3(names, [])  # array elements: one by one through get and set
        return ValueRefs3(names, variables)

    def get_values(self, handle: ValueRefs3) -> list:
        """Values of the batch `handle`, in its order, as the Python types of their FMI types."""
        if not handle.groups:
            return [self.get(n) for n in handle.names]
        values: list = [None] * len(handle.names)
        for fmi_type, positions, refs in handle.groups:
            for i, x in zip(positions, self._get_values(fmi_type, refs, len(positions))):
                values[i] = x
        return values

    def set_values(self, handle: ValueRefs3, values: list) -> None:
        """Set the batch `handle` to `values` (in its order), converted to their FMI types."""
        if not handle.groups:
            for name, value in zip(handle.names, values):
                self.set(name, value)
        for fmi_type, positions, refs in handle.groups:
            self._set_values(fmi_type, refs, [values[i] for i in positions])

    # -- hot path -----------------------------------------------------------

    def real_refs(self, names: Iterable[str]) -> Float64Refs:
        """A reusable handle for `get_reals` / `set_reals` on the Float64 variables (and array
        elements) `names`."""
        names = list(names)
        return Float64Refs(names, self._real_variables(names))

    def get_reals(self, handle: Float64Refs) -> list[float]:
        """Values of the batch `handle`, in its order (one fmi3GetFloat64 call)."""
        status = self._c_get_real(self._c_component, handle.refs, handle.size, handle.buffer,
                                  handle.n_values)
        if status:
            raise self._fail("fmi3GetFloat64", status)
        if handle.arrays:
            buffer = handle.buffer
            return [buffer[i] for i in handle.picks]
        return handle.buffer[:]

    def set_reals(self, handle: Float64Refs, values: Iterable[float]) -> None:
        """Set the batch `handle` to `values`, in its order (one fmi3SetFloat64 call; arrays whole)."""
        if handle.arrays:
            buffer = handle.buffer
            for vr, first, n in handle.arrays:
                buffer[first:first + n] = self._arrays[vr]
            for i, value in zip(handle.picks, values):
                buffer[i] = value
            for vr, first, n in handle.arrays:
                self._arrays[vr] = buffer[first:first + n]
        else:
            handle.buffer[:] = values
        status = self._c_set_real(self._c_component, handle.refs, handle.size, handle.buffer,
                                  handle.n_values)
        if status:
            raise self._fail("fmi3SetFloat64", status)

    def set_real_input_derivatives(self, handle: Float64Refs, order: int, values: Iterable[float]) -> None:
        """Not in FMI 3.0 co-simulation (can_interpolate_inputs is False): always raises."""
        raise Fmu3Error(self.name, "set_real_input_derivatives (no such FMI 3.0 call)", self.time,
                        _ERROR)

    def do_step(self, t: float, h: float) -> None:
        """fmi3DoStep from communication point `t` [s] over `h` [s]; Terminate3Request (a
        slave.TerminateRequest) if the FMU asks to stop.

        An FMU that returns early (at an event it handled) is stepped on to t + h with its
        inputs held, as if it had not; with `stop_at_events` (set by an error-controlled
        master, which then retakes the step to end there) it raises slave.EventReached instead.
        """
        end, start, step = t + h, t, h
        stalled = 0
        while True:
            # noSetFMUStatePriorToCurrentPoint tells the FMU whether it may drop what a rollback
            # (master/rollback.py) would need.
            status = self._c_do_step(self._c_component, start, step, not self.rolls_back, *self._step_out)
            # A Discard with terminateSimulation is a request to end, not to retry the step smaller.
            if status and not (status == _DISCARD and self._terminate.value):
                raise self._fail("fmi3DoStep", status, start)
            if self._terminate.value:
                raise Terminate3Request(self.name, self._reached.value)
            reached = self._reached.value
            if not self._early.value or reached >= end - _SAME_TIME:
                break
            if self.stop_at_events and reached > start + _SAME_TIME:
                self.time = reached
                raise EventReached(self.name, reached)
            stalled = stalled + 1 if reached <= start + _SAME_TIME else 0
            if stalled == STALLED_RETURNS:  # an FMU that never gets on would loop here for ever
                raise EarlyReturnStalled(self.name, start, stalled, self._log)
            start = max(reached, start)
            step = end - start
        self.time = end

