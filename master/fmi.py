"""What FMI 2.0 and FMI 3.0 co-simulation slaves share: the base class `FmiSlave`.

`fmi2.FmuSlave` and `fmi3.Fmu3Slave` are siblings over it. It reads the model description,
extracts and instantiates the FMU, runs the life cycle (exit initialization, terminate,
free) and the FMU state calls through one status check that turns any status other than
OK (warnings included) into the subclass's `ERROR` naming the instance, the call and the
simulation time. fmpy raises only for statuses above Warning, so this module calls fmpy's
low-level `fmi2*`/`fmi3*` methods (which return the status); the subclasses bind their own
ctypes function pointers for the hot path (`do_step`, `get_reals`, `set_reals`).
"""

from __future__ import annotations

import atexit
import ctypes
from collections import deque
from pathlib import Path
from typing import Any

from fmpy.fmi1 import FMICallException

from . import extraction
from .fmucheck import FmuFileError, read_checked
from .slave import FmuError, UnknownVariableError, Variable, feedthrough

_ERROR, _FATAL = 3, 4
_LOG_KEPT = 10
"""Number of recent FMU log messages kept for error messages."""


def release_pythonfmu_state(dll) -> None:
    """Let go of the interpreter guard of a PythonFMU 0.7 library `dll` (no-op for other FMUs);
    call it only when no instance of that library is in use any more.

    Why: pythonfmu 0.7's binary keeps its PyState in a static std::shared_ptr that two routines
    reset, the C++ static destructor and `finalizePythonInterpreter`, a destructor function of
    the library. dlclose runs the latter first, which is safe. At process exit, glibc runs every
    static destructor first and the destructor functions of the libraries still loaded last,
    so `finalizePythonInterpreter` then resets a shared_ptr already destroyed and decrements a
    count inside a freed 128-byte block (valgrind: "Invalid read of size 4 ...
    finalizePythonInterpreter ... inside a block of size 128 free'd"); when that block has
    been reused or sits in one of glibc's lists, the process aborts with "corrupted
    double-linked list". A library is still loaded at exit when its instance was never freed
    (a run or test stopped half-way), and always for the first copy of the binary a process
    loads: its STB_GNU_UNIQUE symbols make dlclose keep it. Emptying the shared_ptr here
    (the PyState's destructor only joins its thread: our host, Python, had initialized the
    interpreter, so the PyState never finalizes it) leaves both routines nothing to do.
    """
    try:
        finalize = dll.finalizePythonInterpreter
    except AttributeError:
        return
    finalize.argtypes, finalize.restype = [], None
    finalize()


#: The FMU libraries loaded and not yet unloaded (id -> ctypes library), for `_release_at_exit`.
_LOADED: dict[int, Any] = {}


def _unload(fmu) -> None:
    """Unload the library of fmpy FMU object `fmu`, PythonFMU's interpreter guard released first."""
    release_pythonfmu_state(fmu.dll)
    _LOADED.pop(id(fmu.dll), None)
    fmu.freeLibrary()


@atexit.register
def _release_at_exit() -> None:
    # Python's atexit handlers run before the C exit handlers: see release_pythonfmu_state.
    for dll in list(_LOADED.values()):
        release_pythonfmu_state(dll)


class ValueRefs:
    """A precomputed batch of variables of any FMI type: one get or set call per type.

    `groups` holds, per FMI type present, (type, positions in `names`, value references).
    """

    __slots__ = ("names", "groups")
    #: The Variable field that groups the batch (fmi3.ValueRefs3 groups by the FMI 3.0 type).
    TYPE_FIELD = "type"

    def __init__(self, names: list[str], variables: list[Variable]):
        self.names = names
        by_type: dict[str, list[int]] = {}
        for i, v in enumerate(variables):
            by_type.setdefault(getattr(v, self.TYPE_FIELD), []).append(i)
        self.groups = [(t, positions, (ctypes.c_uint * len(positions))(
            *[variables[i].value_reference for i in positions])) for t, positions in by_type.items()]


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


def read_model_description(path: str | Path, chosen: str | None = None):
    """The model description of the FMU at `path`, read as the scenario check reads it
    (`fmucheck.read_checked`: leniently, its binary for interface `chosen`, "co-simulation" or
    "model-exchange", or the default); FmuFileError (a ValueError) naming the file if it cannot run here."""
    try:
        return read_checked(path, chosen)
    except FmuFileError as e:
        raise FmuFileError(f"{path} cannot run here: {e}") from None


def lenient_start(convert, fmi_type: str, text: str | None):
    """`convert(fmi_type, text)`, a start value from its text, or None when the text is not of
    the type: the scenario check refuses it where the scenario uses it, and it must not stop an
    instantiation where it does not."""
    try:
        return convert(fmi_type, text)
    except ValueError:
        return None


class FmiSlave:
    """One instance of an FMI co-simulation FMU: what FMI 2.0 and 3.0 share.

    `Subclass(path, instance_name)` extracts the FMU, reads its model description, checks it
    (`_check`) and instantiates it. Variables are addressed by name; `real_refs` precomputes
    a batch for the step loop. Call `free()` (or use it as a context manager) when done.
    A subclass sets the class attributes below and the hooks `_check`, `_read_variables`,
    `_bind` and `_instantiate_arguments`, and implements the variable access and `do_step`
    of its FMI version.
    """

    #: The FMI functions that the life-cycle and state methods call, by role.
    FMI_CALLS: dict[str, str] = {}
    #: The error a failed call raises.
    ERROR = FmuError
    #: The fmpy class of one instance.
    FMPY_CLASS: type = type(None)
    #: Whether `free` unloads the library after a Fatal status too.
    UNLOAD_AFTER_FATAL = True
    #: The Variable field and value of what `real_refs` batches, and its name in errors.
    REAL_TYPE = ("type", "Real", "Real")
    #: The model description's interface this class instantiates (me.py's classes: "modelExchange").
    INTERFACE = "coSimulation"

    def __init__(self, path: str | Path, instance_name: str, *, model_description=None):
        """`model_description`: fmpy's reading of `path`'s, when the caller has it (`slaves.open_slave`)."""
        self.name = instance_name
        self.path = Path(path)
        self.time = 0.0
        """Simulation time [s] the instance has reached, used in error messages."""
        self._phase = "new"
        self._log: deque[str] = deque(maxlen=_LOG_KEPT)
        self._log_key = None
        self._unzipdir = None
        if model_description is None:
            chosen = "model-exchange" if self.INTERFACE == "modelExchange" else "co-simulation"
            model_description = read_model_description(self.path, chosen)
        md = model_description
        self._check(md)
        self._describe(md, self._read_variables(md))

        # Extracted once per instance; removed again by free().
        self._unzipdir = extraction.extract(self.path)
        try:
            self._fmu = self.FMPY_CLASS(guid=md.guid, unzipDirectory=self._unzipdir,
                                        modelIdentifier=getattr(md, self.INTERFACE).modelIdentifier,
                                        instanceName=instance_name)
            _LOADED[id(self._fmu.dll)] = self._fmu.dll
            self._instantiate()
        except BaseException:
            extraction.remove(self._unzipdir)
            raise
        self._c_component = ctypes.c_void_p(self._component)
        self._bind(self._fmu.dll)

    def _check(self, md) -> None:
        """Raise ValueError naming the file if model description `md` is not one this class runs."""
        raise NotImplementedError

    def _read_variables(self, md) -> dict[str, Variable]:
        """The variables of model description `md` that the master addresses, by name."""
        raise NotImplementedError

    def _bind(self, dll) -> None:
        """The ctypes function pointers of the hot path, from the loaded library `dll`."""
        raise NotImplementedError

    def _instantiate_arguments(self) -> dict:
        """The keyword arguments of fmpy's `instantiate` for this instance."""
        raise NotImplementedError

    def _forget_log(self) -> None:
        """Drop what routes the FMU's log messages to this instance (at free or a failed instantiation)."""

    def _describe(self, md, variables: dict) -> None:
        """What the master reads of model description `md`, its `variables` by name (FMI 2.0 and 3.0)."""
        self.model_description = md
        self.variables = variables
        by_causality = lambda c: [n for n, v in self.variables.items() if v.causality == c]
        self.inputs, self.outputs = by_causality("input"), by_causality("output")
        self.parameters = by_causality("parameter")
        self.feedthrough = feedthrough(md)
        interface = getattr(md, self.INTERFACE)
        self.can_get_set_state = interface.canGetAndSetFMUstate
        # Model Exchange declares neither (me.py): the master integrates it, at any step.
        self.can_interpolate_inputs = getattr(interface, "canInterpolateInputs", False)
        self.fixed_step = not getattr(interface, "canHandleVariableCommunicationStepSize", True)
        """True if the FMU needs one constant communication step (canHandleVariableCommunicationStepSize false)."""
        self.rolls_back = False
        """True while a master may restore an earlier state (DoStep's noSetFMUStatePriorToCurrentPoint false)."""

    # -- life cycle -------------------------------------------------------

    def _instantiate(self) -> None:
        arguments = self._instantiate_arguments()  # outside the try: a bug here is not the FMU's error
        try:
            self._fmu.instantiate(**arguments)
        except Exception:
            _unload(self._fmu)
            self._forget_log()
            raise self.ERROR(self.name, self.FMI_CALLS["instantiate"], self.time, _ERROR,
                             self._log) from None
        self._component = self._fmu.component
        self._phase = "instantiated"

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

    def exit_initialization_mode(self) -> None:
        """fmi2/fmi3ExitInitializationMode: after it the instance is ready to step."""
        self._call(self.FMI_CALLS["exit"])
        self._phase = "initialized"

    def terminate(self) -> None:
        """fmi2/fmi3Terminate, only if the instance is initialized and has not failed."""
        if self._phase == "initialized":
            self._phase = "terminated"
            self._call(self.FMI_CALLS["terminate"])

    def free(self) -> None:
        """fmi2/fmi3FreeInstance, unload the library and delete the extracted files (idempotent)."""
        if self._phase in ("new", "freed"):
            return
        fatal = self._phase == "fatal"
        if not fatal:  # FMI 2.0 and 3.0 allow no call at all after a Fatal status
            getattr(self._fmu, self.FMI_CALLS["free"])(self._component)
        if not fatal or self.UNLOAD_AFTER_FATAL:
            _unload(self._fmu)
        self._phase = "freed"
        self._forget_log()
        extraction.remove(self._unzipdir)

    def __enter__(self) -> FmiSlave:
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

    # -- state --------------------------------------------------------------

    def get_state(self) -> ctypes.c_void_p:
        """fmi2GetFMUstate / fmi3GetFMUState: a new opaque state; release it with `free_state`."""
        state = ctypes.c_void_p()  # fmi2FMUstate and fmi3FMUState are void pointers
        self._call(self.FMI_CALLS["get_state"], ctypes.byref(state))
        return state

    def set_state(self, state: ctypes.c_void_p) -> None:
        """fmi2SetFMUstate / fmi3SetFMUState: roll the instance back (or forward) to `state`."""
        self._call(self.FMI_CALLS["set_state"], state)

    def free_state(self, state: ctypes.c_void_p) -> None:
        """fmi2FreeFMUstate / fmi3FreeFMUState."""
        self._call(self.FMI_CALLS["free_state"], ctypes.byref(state))

