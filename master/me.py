"""One Model Exchange FMU instance: `Me2Model` (FMI 2.0) and `Me3Model` (FMI 3.0).

They are the co-simulation classes (`fmi2.FmuSlave`, `fmi3.Fmu3Slave`) instantiated for Model
Exchange (`INTERFACE`), so variables by name, the status check, the log and the FMU state are
theirs; what Model Exchange adds is here under one name per role for both versions: time,
continuous states, derivatives, event indicators, event mode and the discrete-state update,
completedIntegratorStep. They have no `do_step`: `groups.Group` integrates one or more of
them as one ODE and is the slave the master steps (a lone ME instance is a group of one).
The hot calls (`set_time`, `set_x`, `get_dx`, `get_z`) take a C address of doubles, as the
solvers hand them out.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import NamedTuple

from fmpy.fmi2 import FMU2Model, fmi2EventInfo
from fmpy.fmi3 import FMU3Model

from .fmi import _c_function, read_model_description
from .fmi2 import FmuSlave
from .fmi3 import Fmu3Slave, fmi_version, unsupported_features

_SIZE = ctypes.c_size_t


class EventUpdate(NamedTuple):
    """What one discrete-state update in event mode returned."""

    needed: bool
    """Another round of the update is needed."""
    terminate: bool
    """The FMU asks to end the simulation."""
    states_changed: bool
    """The continuous states jumped."""
    next_time: float | None
    """The next time event [s], None if none is announced."""


class _ModelExchange:
    """What Me2Model and Me3Model add to their co-simulation siblings (a mixin, first base)."""

    INTERFACE = "modelExchange"
    #: role -> the FMI function of this version.
    ME_CALLS: dict[str, str] = {}

    def _describe(self, md, variables) -> None:
        super()._describe(md, variables)
        self.nx = md.numberOfContinuousStates
        """Number of continuous states."""
        self.nz = md.numberOfEventIndicators
        """Number of event indicators."""
        self.needs_completed_step = self._needs_completed_step(md.modelExchange)
        """True if the FMU wants completedIntegratorStep after every accepted solver step."""

    def _bind(self, dll) -> None:
        # Not the co-simulation binding: an ME-only library has no DoStep.
        c = self.ME_CALLS
        self._c_get_real = _c_function(dll, c["get_real"])
        self._c_set_real = _c_function(dll, c["set_real"])
        self._c_set_time = _c_function(dll, c["set_time"], ctypes.c_void_p, ctypes.c_double)
        self._c_set_x = _c_function(dll, c["set_x"], ctypes.c_void_p, ctypes.c_void_p, _SIZE)
        self._c_get_dx = _c_function(dll, c["get_dx"], ctypes.c_void_p, ctypes.c_void_p, _SIZE)
        self._c_get_z = _c_function(dll, c["get_z"], ctypes.c_void_p, ctypes.c_void_p, _SIZE)
        self._c_get_x = _c_function(dll, c["get_x"], ctypes.c_void_p, ctypes.c_void_p, _SIZE)
        self._c_nominals = _c_function(dll, c["nominals"], ctypes.c_void_p, ctypes.c_void_p, _SIZE)

    def _checked(self, role: str, status: int) -> None:
        if status:
            raise self._fail(self.ME_CALLS[role], status)

    def set_time(self, t: float) -> None:
        """fmi2SetTime / fmi3SetTime: the model's time t [s]."""
        self.time = t
        self._checked("set_time", self._c_set_time(self._component, t))

    def set_x(self, address: int) -> None:
        """The continuous states from the `nx` doubles at C `address`."""
        self._checked("set_x", self._c_set_x(self._component, address, self.nx))

    def get_x(self, address: int) -> None:
        """The continuous states into the `nx` doubles at C `address`."""
        self._checked("get_x", self._c_get_x(self._component, address, self.nx))

    def get_dx(self, address: int) -> None:
        """The state derivatives [unit/s] into the `nx` doubles at C `address`."""
        self._checked("get_dx", self._c_get_dx(self._component, address, self.nx))

    def get_z(self, address: int) -> None:
        """The event indicators into the `nz` doubles at C `address`."""
        self._checked("get_z", self._c_get_z(self._component, address, self.nz))

    def get_nominals(self, address: int) -> None:
        """The nominal values of the continuous states into the `nx` doubles at C `address`."""
        self._checked("nominals", self._c_nominals(self._component, address, self.nx))

    def enter_event_mode(self) -> None:
        """fmi2EnterEventMode / fmi3EnterEventMode."""
        self._call(self.ME_CALLS["event_mode"])

    def enter_continuous_time_mode(self) -> None:
        """fmi2EnterContinuousTimeMode / fmi3EnterContinuousTimeMode."""
        self._call(self.ME_CALLS["continuous_mode"])

    def completed_integrator_step(self) -> tuple[bool, bool]:
        """completedIntegratorStep: (enter event mode, terminate simulation)."""
        enter, terminate = self.BOOL(), self.BOOL()
        self._call(self.ME_CALLS["completed"], self.BOOL(not self.rolls_back),
                   ctypes.byref(enter), ctypes.byref(terminate))
        return bool(enter.value), bool(terminate.value)


class Me2Model(_ModelExchange, FmuSlave):
    """One instance of an FMI 2.0 Model Exchange FMU (states, derivatives, events); see the module."""

    FMPY_CLASS = FMU2Model
    BOOL = ctypes.c_int  # fmi2Boolean
    ME_CALLS = {"set_time": "fmi2SetTime", "set_x": "fmi2SetContinuousStates",
                "get_dx": "fmi2GetDerivatives", "get_z": "fmi2GetEventIndicators",
                "get_x": "fmi2GetContinuousStates", "nominals": "fmi2GetNominalsOfContinuousStates",
                "event_mode": "fmi2EnterEventMode", "continuous_mode": "fmi2EnterContinuousTimeMode",
                "completed": "fmi2CompletedIntegratorStep",
                "get_real": "fmi2GetReal", "set_real": "fmi2SetReal"}

    def _check(self, md) -> None:
        if md.fmiVersion != "2.0":
            raise ValueError(f"{self.path}: FMI version {md.fmiVersion}, only FMI 2.0 is supported")
        if md.modelExchange is None:
            raise ValueError(f"{self.path}: does not support Model Exchange")

    @staticmethod
    def _needs_completed_step(me) -> bool:
        return bool(me.needsCompletedIntegratorStep)

    def update_discrete_states(self) -> EventUpdate:
        """fmi2NewDiscreteStates once, in event mode."""
        info = fmi2EventInfo()
        self._call("fmi2NewDiscreteStates", ctypes.byref(info))
        return EventUpdate(bool(info.newDiscreteStatesNeeded), bool(info.terminateSimulation),
                           bool(info.valuesOfContinuousStatesChanged),
                           info.nextEventTime if info.nextEventTimeDefined else None)


class Me3Model(_ModelExchange, Fmu3Slave):
    """One instance of an FMI 3.0 Model Exchange FMU (states, derivatives, events); see the module."""

    FMPY_CLASS = FMU3Model
    BOOL = ctypes.c_bool
    FMI_CALLS = {**Fmu3Slave.FMI_CALLS, "instantiate": "fmi3InstantiateModelExchange"}
    ME_CALLS = {"set_time": "fmi3SetTime", "set_x": "fmi3SetContinuousStates",
                "get_dx": "fmi3GetContinuousStateDerivatives", "get_z": "fmi3GetEventIndicators",
                "get_x": "fmi3GetContinuousStates", "nominals": "fmi3GetNominalsOfContinuousStates",
                "event_mode": "fmi3EnterEventMode", "continuous_mode": "fmi3EnterContinuousTimeMode",
                "completed": "fmi3CompletedIntegratorStep",
                "get_real": "fmi3GetFloat64", "set_real": "fmi3SetFloat64"}

    def _check(self, md) -> None:
        if fmi_version(md) != 3:
            raise ValueError(f"{self.path}: FMI version {md.fmiVersion}, expected FMI 3.0")
        problems = unsupported_features(md, "modelExchange")
        if problems:
            raise ValueError(f"{self.path}: " + "; ".join(problems))

    @staticmethod
    def _needs_completed_step(me) -> bool:
        return not me.completedIntegratorStepNotNeeded

    def _instantiate_arguments(self) -> dict:
        arguments = super()._instantiate_arguments()
        return {"loggingOn": arguments["loggingOn"], "logMessage": arguments["logMessage"]}

    def update_discrete_states(self) -> EventUpdate:
        """fmi3UpdateDiscreteStates once, in event mode."""
        needed, terminate, nominals, changed, defined = (ctypes.c_bool() for _ in range(5))
        next_time = ctypes.c_double()
        self._call("fmi3UpdateDiscreteStates", *(ctypes.byref(x) for x in
                                                 (needed, terminate, nominals, changed, defined, next_time)))
        return EventUpdate(needed.value, terminate.value, changed.value,
                           next_time.value if defined.value else None)


def open_model(path: str | Path, instance_name: str, model_description=None):
    """A `Me2Model` (FMI 2.0) or `Me3Model` (FMI 3.0) for the FMU at `path`, by its fmiVersion."""
    md = model_description if model_description is not None else read_model_description(path, "model-exchange")
    cls = Me3Model if fmi_version(md) == 3 else Me2Model
    return cls(path, instance_name, model_description=md)
