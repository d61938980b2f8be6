"""Common base of the bridgelift FMUs: SI-unit variables, a complete modelDescription.xml,
full FMU-state save/restore and an embedded Dormand-Prince integrator in `do_step`.

This module travels inside the FMUs: standard library, pythonfmu and relative imports only.

A subclass declares its variables in `__init__` with `add_parameter` (or
`add_string_parameter`), `add_input` and `add_output`, sets `self.state_names` /
`self.state_nominal`, and implements `initial_state()` (the state vector from the current
parameters) and `step_rhs()` (the state derivative f(t, y) with the inputs held at their
current values); `bind()` may bind the parameters' values into fast functions whenever they
change, and `check_parameters()` may refuse parameter values when initialization ends.
"""
from math import isfinite, pi
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Initial, Fmi2Status
from pythonfmu.variables import Integer as _Integer
from pythonfmu.variables import Real as _Real
from pythonfmu.variables import String as _String

from .. import __version__
from .. import parameters as _parameters
from . import checks, rk

#: Exponents of the SI base units (FMI 2.0 BaseUnit attributes) of every unit the FMUs use.
UNITS = {
    "1": {},
    "s": {"s": 1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "m2": {"m": 2},
    "m3": {"m": 3},
    "m3/s": {"m": 3, "s": -1},
    "m3/(s.Pa)": {"kg": -1, "m": 4, "s": 1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
}

#: Display units of a unit, name -> factor (display value = factor * SI value; FMI 2.0 DisplayUnit).
DISPLAY_UNITS = {
    "rad": {"deg": 180.0 / pi},
    "rad/s": {"deg/s": 180.0 / pi},
    "Pa": {"MPa": 1e-6, "bar": 1e-5},
    "N": {"kN": 1e-3},
    "J": {"kJ": 1e-3},
}

#: Unit -> (Modelica.Units.SI type, its quantity, the displayUnit shown by default): the
#: TypeDefinitions that every Real variable of that unit declares as its declaredType.
TYPES = {
    "s": ("Modelica.Units.SI.Time", "Time", None),
    "m": ("Modelica.Units.SI.Length", "Length", None),
    "m/s": ("Modelica.Units.SI.Velocity", "Velocity", None),
    "m/s2": ("Modelica.Units.SI.Acceleration", "Acceleration", None),
    "m2": ("Modelica.Units.SI.Area", "Area", None),
    "m3": ("Modelica.Units.SI.Volume", "Volume", None),
    "m3/s": ("Modelica.Units.SI.VolumeFlowRate", "VolumeFlowRate", None),
    "rad": ("Modelica.Units.SI.Angle", "Angle", "deg"),
    "rad/s": ("Modelica.Units.SI.AngularVelocity", "AngularVelocity", "deg/s"),
    "kg": ("Modelica.Units.SI.Mass", "Mass", None),
    "kg.m2": ("Modelica.Units.SI.MomentOfInertia", "MomentOfInertia", None),
    "N": ("Modelica.Units.SI.Force", "Force", "kN"),
    "N/m": ("Modelica.Units.SI.TranslationalSpringConstant", "TranslationalSpringConstant", None),
    "N.s/m": ("Modelica.Units.SI.TranslationalDampingConstant", "TranslationalDampingConstant", None),
    "Pa": ("Modelica.Units.SI.Pressure", "Pressure", "MPa"),
    "J": ("Modelica.Units.SI.Energy", "Energy", "kJ"),
}

#: Units of parameters that cannot be negative (masses, stiffnesses, areas, pressures, times,
#: tolerances ...): their min is 0.
NON_NEGATIVE_UNITS = {"1", "s", "m/s2", "m2", "m3", "m3/s", "m3/(s.Pa)", "kg", "kg.m2", "N/m",
                      "N.s/m", "Pa"}

#: (min, max) [SI] of the parameters whose unit alone does not bound them: lengths of the
#: geometry and the initial angle of the block (displacements and pitch may have either sign).
BOUNDS = {**{n: (0.0, None) for n in ("e", "f", "n1", "n2", "n3", "n4", "x0")}, "psi_0": (0.0, pi)}

#: Nominal interface work [J]: the atol of the work states is relative to it (1e-10 -> 1e-4 J).
W_NOMINAL = 1e6

#: Order of the BaseUnit attributes in the FMI 2.0 schema.
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


class Real(_Real):
    """A Real FMI variable with an SI `unit` (a key of `UNITS`), its declared type and display
    unit (`TYPES`), and optionally `min`, `max` and `nominal` [SI]."""

    def __init__(self, name, unit, description, nominal=None, min=None, max=None, **kwargs):
        if unit not in UNITS:
            raise ValueError(f"variable {name!r}: unit {unit!r} has no entry in UNITS")
        super().__init__(name, description=description, **kwargs)
        self.unit = unit
        self.nominal, self.min, self.max = nominal, min, max

    def to_xml(self):
        node = super().to_xml()
        real = node.find("Real")
        attributes = dict(real.attrib)
        real.attrib.clear()
        # In the order of the FMI 2.0 schema, for a reader's eye.
        if self.unit in TYPES:
            real.set("declaredType", TYPES[self.unit][0])
        real.set("unit", self.unit)
        if self.unit in TYPES and TYPES[self.unit][2]:
            real.set("displayUnit", TYPES[self.unit][2])
        for key, value in (("min", self.min), ("max", self.max), ("nominal", self.nominal)):
            if value is not None:
                real.set(key, repr(float(value)))
        if "start" in attributes:  # the shortest text that reads back as the same double
            attributes["start"] = repr(float(attributes["start"]))
        real.attrib.update(attributes)
        return node


class FmuBase(Fmi2Slave):
    """Base class of the bridgelift FMUs (FMI 2.0 co-simulation, pythonfmu 0.7).

    Time is in s, every variable has an SI unit. `do_step` integrates `rhs` over
    [t, t + step] with the inputs held constant (FMI 2.0 semantics: the binary cannot
    interpolate inputs). The integrator's tolerances are the parameters `rtol` [1] and
    `atol` [1]: atol applies to each state divided by its nominal value
    (`state_nominal`), so that a pressure of 1e7 Pa and an angle of 1 rad get the same
    relative weight.
    """

    author = "bridgelift developers"
    version = __version__
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        #: Parameter values [SI] by name: the mapping handed to the physics functions.
        self.params = {}
        self._input_names = []
        self._tunable = set()    # parameters a master may change after initialization
        self._strings = set()    # String parameters (the others are Real)
        self._output_deps = {}   # name -> names of inputs the output depends on directly
        self._initial_deps = {}  # name -> names of inputs/parameters it depends on in initialization
        self.state_names = ()
        self.state_nominal = ()
        self.states = []         # continuous state vector, in the order of state_names
        self.time = 0.0          # end of the last communication step [s]
        self._h = None           # integrator's proposal for its next internal step [s]
        self._n_accepted = 0      # internal steps accepted since initialization
        self._n_rejected = 0
        self._initialized = False
        self._rtol = 1e-8
        self._atol = []
        # value reference -> getter / setter of every Real variable, made at the first access
        # (after every variable is registered): one dict lookup per value, not pythonfmu's
        # lookup and isinstance check.
        self._real_getters = self._real_setters = None

    # ------------------------------------------------------------ declarations
    def add_parameter(self, name, value=None, unit=None, description=None, tunable=False):
        """Register parameter `name` [SI] (value, unit, description default to bridgelift.parameters.DEFAULTS).

        Its min and max come from BOUNDS, else min is 0 for the units of NON_NEGATIVE_UNITS.
        """
        if name in _parameters.DEFAULTS:
            row = _parameters.DEFAULTS[name]
            value = row.value if value is None else value
            unit = row.unit if unit is None else unit
            description = row.description if description is None else description
        self.params[name] = float(value)
        if tunable:
            self._tunable.add(name)
        variability = Fmi2Variability.tunable if tunable else Fmi2Variability.fixed
        low, high = BOUNDS.get(name, (0.0 if unit in NON_NEGATIVE_UNITS else None, None))
        self.register_variable(Real(
            name, unit, description, min=low, max=high, causality=Fmi2Causality.parameter,
            variability=variability, initial=Fmi2Initial.exact,
            getter=lambda: self.params[name], setter=lambda v: self.set_parameter(name, v)))

    def add_string_parameter(self, name, value, description):
        """Register a fixed String parameter `name`, kept as text in self.params.

        For data FMI 2.0 cannot pass as a Real, such as a table: the model parses and checks
        it when initialization ends.
        """
        self.params[name] = str(value)
        self._strings.add(name)
        self.register_variable(_String(
            name, description=description, causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
            getter=lambda: self.params[name], setter=lambda v: self.set_parameter(name, v)))

    def add_input(self, name, start, unit, description):
        """Register a continuous input `name` [unit], stored as the attribute of that name."""
        setattr(self, name, float(start))
        self._input_names.append(name)
        self.register_variable(Real(
            name, unit, description, causality=Fmi2Causality.input,
            variability=Fmi2Variability.continuous,
            getter=lambda: getattr(self, name),
            setter=lambda v: setattr(self, name, float(v))))

    def add_output(self, name, getter, unit, description, depends_on=(), initial_depends_on=(),
                   nominal=None):
        """Register a continuous output computed by `getter()` on every read.

        depends_on: inputs it depends on directly (ModelStructure/Outputs); initial_depends_on:
        inputs and parameters it depends on in initialization mode (InitialUnknowns).
        """
        self._output_deps[name] = tuple(depends_on)
        self._initial_deps[name] = tuple(initial_depends_on)
        self.register_variable(Real(
            name, unit, description, nominal=nominal, causality=Fmi2Causality.output,
            variability=Fmi2Variability.continuous, getter=getter,
            setter=lambda v: self._refuse_set(name)))

    def _refuse_set(self, name):
        raise TypeError(f"{self.modelName}: output {name!r} cannot be set")

    def add_solver_parameters(self):
        """Register `rtol`, `atol` and the integrator statistics (locals) common to all FMUs."""
        self.add_parameter("rtol", 1e-8, "1", "relative tolerance of the internal Dormand-Prince 5(4) integrator")
        self.add_parameter("atol", 1e-10, "1", "absolute tolerance of the internal integrator, "
                           "applied to each state divided by its nominal value")
        self.register_variable(Real(
            "solver.h", "s", "internal step the integrator proposes next",
            causality=Fmi2Causality.local, variability=Fmi2Variability.discrete,
            getter=lambda: self._h if self._h is not None else 0.0))
        self.register_variable(_Integer(
            "solver.n_accepted", description="internal steps accepted since initialization",
            causality=Fmi2Causality.local, variability=Fmi2Variability.discrete,
            getter=lambda: self._n_accepted))
        self.register_variable(_Integer(
            "solver.n_rejected", description="internal steps rejected since initialization",
            causality=Fmi2Causality.local, variability=Fmi2Variability.discrete,
            getter=lambda: self._n_rejected))

    # ------------------------------------------------------------ model hooks
    def initial_state(self):
        """The state vector at the start time, from the current parameter values."""
        raise NotImplementedError

    def bind(self):
        """Bind the current parameter values into the model's fast functions (default: nothing).

        Called whenever a parameter may have changed, so that do_step and the getters can use
        functions made once instead of looking every parameter up at every call.
        """

    def step_rhs(self):
        """The state derivative f(t, y) [SI] for the coming step, inputs held at their current
        values: called once per do_step, f at every stage of the integrator."""
        raise NotImplementedError

    def step_solution(self, current_time, step_size):
        """None, or, where the step from current_time over step_size [s] has a closed-form
        solution with the inputs held, that solution: solution(y, H) -> the state H [s] later
        (do_step then counts one accepted step and leaves the integrator's step proposal as
        it is). Default: None."""
        return None

    # ------------------------------------------------------------ parameters and state
    def set_parameter(self, name, value):
        """Set parameter `name` [SI, or text for a String]; before the end of initialization the state follows the *_0 values."""
        if self._initialized and name not in self._tunable:
            # Raising makes pythonfmu's fmi2SetReal return an error, as FMI 2.0 requires.
            message = (f"{self.modelName} '{self.instance_name}': {name} is a fixed parameter; "
                       f"it cannot be set after initialization (tunable: "
                       f"{', '.join(sorted(self._tunable)) or 'none'})")
            self.log(message, Fmi2Status.error)
            raise ValueError(message)
        self.params[name] = str(value) if name in self._strings else float(value)
        if name in ("rtol", "atol"):
            self._refresh_tolerances()
        if not self._initialized:
            self.states = self.initial_state()
        self.bind()

    def _refresh_tolerances(self):
        # Done when a tolerance changes, not in every do_step.
        self._rtol = self.params["rtol"]
        self._atol = [self.params["atol"] * s for s in self.state_nominal]

    def reset_state(self):
        """(Re)initialize states, solver memory and counters from the parameters."""
        self.bind()
        self.states = self.initial_state()
        self._refresh_tolerances()
        self._h = None
        self._n_accepted = self._n_rejected = 0

    # ------------------------------------------------------------ FMI life cycle
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        """Record the start time [s]; the tolerance argument is ignored (see `rtol`)."""
        self.time = float(start_time)

    def enter_initialization_mode(self):
        """Start of initialization: states follow the parameters until exit."""
        self._initialized = False
        self.reset_state()

    def check_parameters(self):
        """Raise ValueError naming the parameter and what was expected, for values the model cannot use.

        Called when initialization ends, once every parameter has been set (default: the
        built-in model's checks, `checks.check_parameters`).
        """
        checks.check_parameters(self.modelName, self.params)

    def exit_initialization_mode(self):
        """End of initialization: parameters checked, states start from the *_0 parameters set so far."""
        try:
            self.check_parameters()
        except ValueError as err:
            # pythonfmu turns the exception into fmi2Fatal; the log is what the user reads.
            message = f"{self.modelName} '{self.instance_name}': {err}"
            self.log(message, Fmi2Status.error)
            raise ValueError(message) from None
        self.reset_state()
        self._initialized = True

    def do_step(self, current_time, step_size):
        """Integrate from current_time to current_time + step_size [s] with inputs held.

        A failure raises RuntimeError, which pythonfmu returns as fmi2Error: returning False
        would be fmi2Discard with fmi2Terminated, which asks the master to end the run as if
        all were well (FMI 2.0 section 4.2.3).
        """
        t1 = current_time + step_size
        try:
            solution = self.step_solution(current_time, step_size)
            if solution is not None and t1 > current_time:
                # Over the step the master asked for, not t1 - current_time, which rounds
                # differently for masters that accumulate time differently.
                y, h, n_acc, n_rej = solution(self.states, step_size), self._h, 1, 0
            elif t1 > current_time:  # the usual case, whose arguments need no checks
                y, h, n_acc, n_rej = rk.advance(self.step_rhs(), current_time, self.states, t1,
                                                self._h, self._rtol, self._atol, span=step_size)
            else:
                y, h, n_acc, n_rej = rk.integrate(self.step_rhs(), current_time, self.states, t1,
                                                  self._h, self._rtol, self._atol)
        except Exception as exc:
            raise RuntimeError(f"{self.modelName} '{self.instance_name}': integration from t = "
                               f"{current_time!r} s to {t1!r} s failed: {type(exc).__name__}: {exc}") from None
        total = sum(y)  # NaN or inf if any state is; only then look for which
        if total - total != 0.0:
            for name, v in zip(self.state_names, y):
                if not isfinite(v):
                    raise RuntimeError(f"{self.modelName} '{self.instance_name}': state {name} = {v!r} "
                                       f"at t = {t1!r} s")
        self.states = y
        self._h = h
        self._n_accepted += n_acc
        self._n_rejected += n_rej
        self.time = t1
        return True

    def _get_fmu_state(self):
        # Everything that influences a future step, as plain JSON-able values (pythonfmu
        # serializes the state with json). Lists and dicts are copied so that the saved
        # state cannot change after the call.
        return {
            "time": self.time,
            "y": list(self.states),
            "inputs": {name: getattr(self, name) for name in self._input_names},
            "p": dict(self.params),
            "h": self._h,
            "n_accepted": self._n_accepted,
            "n_rejected": self._n_rejected,
            "initialized": self._initialized,
        }

    def _set_fmu_state(self, state):
        # Copies again: the same saved state may be restored several times.
        self.time = state["time"]
        self.states = [float(v) for v in state["y"]]
        for name, value in state["inputs"].items():
            setattr(self, name, value)
        # In place: closures and the physics keep a reference to this dict.
        self.params.clear()
        self.params.update(state["p"])
        self._h = state["h"]
        self._n_accepted = state["n_accepted"]
        self._n_rejected = state["n_rejected"]
        self._initialized = state["initialized"]
        self._refresh_tolerances()
        self.bind()

    def _index_reals(self):
        reals = [(vr, v) for vr, v in self.vars.items() if isinstance(v, _Real)]
        self._real_getters = {vr: v.getter for vr, v in reals}
        self._real_setters = {vr: v.setter for vr, v in reals}

    def get_real(self, vrs):
        """Values of the Real variables with value references `vrs` (pythonfmu's get_real, faster)."""
        if self._real_getters is None:
            self._index_reals()
        getters = self._real_getters
        try:
            return [getters[vr]() for vr in vrs]
        except KeyError:
            return super().get_real(vrs)  # raises pythonfmu's error naming the reference

    def set_real(self, vrs, values):
        """Set the Real variables with value references `vrs` (pythonfmu's set_real, faster)."""
        if self._real_setters is None:
            self._index_reals()
        setters = self._real_setters
        for vr, value in zip(vrs, values):
            setter = setters.get(vr)
            if setter is None:
                super().set_real([vr], [value])  # raises pythonfmu's error naming the reference
            else:
                setter(value)

    # ------------------------------------------------------------ modelDescription.xml
    def to_xml(self, model_options=dict()):
        """pythonfmu's modelDescription plus units, UnitDefinitions and a complete ModelStructure."""
        root = super().to_xml(model_options)
        index = {v.name: i + 1 for i, v in enumerate(self.vars.values())}

        units = Element("UnitDefinitions")
        used = sorted({v.unit for v in self.vars.values() if isinstance(v, Real)})
        for unit in used:
            node = SubElement(units, "Unit", name=unit)
            exponents = UNITS[unit]
            SubElement(node, "BaseUnit",
                       {b: str(exponents[b]) for b in _BASE_UNITS if b in exponents})
            for display, factor in DISPLAY_UNITS.get(unit, {}).items():
                SubElement(node, "DisplayUnit", name=display, factor=f"{factor:.16g}")
        types = Element("TypeDefinitions")
        for unit in used:
            if unit in TYPES:
                name, quantity, display = TYPES[unit]
                node = SubElement(types, "SimpleType", name=name)
                SubElement(node, "Real", {"quantity": quantity, "unit": unit,
                                          **({"displayUnit": display} if display else {})})
        # FMI 2.0 schema order: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories, ...
        position = list(root).index(root.find("CoSimulation")) + 1
        root.insert(position, units)
        root.insert(position + 1, types)

        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        outputs = [v for v in self.vars.values() if v.causality == Fmi2Causality.output]

        def deps(names):
            return " ".join(str(i) for i in sorted(index[n] for n in names))

        if outputs:
            node = SubElement(structure, "Outputs")
            for v in outputs:
                SubElement(node, "Unknown", index=str(index[v.name]),
                           dependencies=deps(self._output_deps[v.name]))
            # Outputs have initial="calculated" (the default), so every one is an initial unknown.
            node = SubElement(structure, "InitialUnknowns")
            for v in outputs:
                SubElement(node, "Unknown", index=str(index[v.name]),
                           dependencies=deps(self._initial_deps[v.name]))
        return root
