"""FMI 3.0 shell (pythonfmu3) over the FMI 2.0 bridgelift slaves: same model, same variables.

`Fmi3Shell` holds one instance of an FMI 2.0 slave class (`model_class`, a subclass of
`base.FmuBase`) and hands every FMI 3.0 call to it: variables by value reference (Float64 for
Real, Int32 for Integer, Boolean, String), the life cycle, `do_step` and the FMU state. Its
modelDescription.xml is the FMI 2.0 one translated element by element (`fmi3_model_description`),
so units, nominal values, start values, descriptions and dependencies cannot drift apart.

This module travels inside the FMI 3.0 FMUs: standard library, pythonfmu, pythonfmu3 and
relative imports only. pythonfmu3 0.3's binary does not implement Float32, the 8/16-bit
integers, UInt32, Binary, clocks or intermediate update, and never sets earlyReturn or
eventHandlingNeeded, so the shell exposes none of those.
"""
from xml.etree.ElementTree import Element, SubElement

from pythonfmu3 import Fmi3Slave, Fmi3Status, Fmi3StepResult

#: FMI 2.0 ScalarVariable type element -> FMI 3.0 variable element (SSP: Real <-> Float64, Integer <-> Int32).
VARIABLE_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String",
                  "Enumeration": "Enumeration"}

#: FMI 2.0 SimpleType child -> FMI 3.0 type definition element.
TYPE_DEFINITIONS = {"Real": "Float64Type", "Integer": "Int32Type", "Boolean": "BooleanType",
                    "String": "StringType", "Enumeration": "EnumerationType"}

#: FMI 2.0 <CoSimulation> attribute -> FMI 3.0 name (the FMU-state ones changed case).
CAPABILITIES = {"needsExecutionTool": "needsExecutionTool",
                "canBeInstantiatedOnlyOncePerProcess": "canBeInstantiatedOnlyOncePerProcess",
                "canGetAndSetFMUstate": "canGetAndSetFMUState",
                "canSerializeFMUstate": "canSerializeFMUState",
                "canHandleVariableCommunicationStepSize": "canHandleVariableCommunicationStepSize"}

#: FMI 2.0 ModelStructure list -> FMI 3.0 element of each of its unknowns.
_UNKNOWNS = (("Outputs", "Output"), ("Derivatives", "ContinuousStateDerivative"),
             ("InitialUnknowns", "InitialUnknown"))

#: Root attributes FMI 3.0 keeps; guid becomes instantiationToken.
_ROOT_ATTRIBUTES = ("modelName", "description", "author", "version", "copyright", "license",
                    "generationDateAndTime", "variableNamingConvention")


def capability_options(fmi2_options):
    """pythonfmu build options of FMI 2.0 (`canGetAndSetFMUstate` ...) under their FMI 3.0 names."""
    return {CAPABILITIES[k]: v for k, v in fmi2_options.items() if k in CAPABILITIES}


def fmi3_model_description(fmi2, generation_tool):
    """The FMI 3.0 co-simulation modelDescription of the FMI 2.0 one `fmi2` (an Element).

    Value references, names, causalities, variabilities, initial, units (UnitDefinitions),
    nominal/min/max/start and the dependencies of ModelStructure carry over unchanged;
    ModelStructure indices (FMI 2.0) become value references (FMI 3.0).
    """
    attrib = {"fmiVersion": "3.0"}
    attrib.update((k, fmi2.get(k)) for k in _ROOT_ATTRIBUTES if fmi2.get(k) is not None)
    attrib["instantiationToken"] = fmi2.get("guid")
    attrib["generationTool"] = generation_tool
    root = Element("fmiModelDescription", attrib)

    cs2 = fmi2.find("CoSimulation")
    cs = SubElement(root, "CoSimulation", modelIdentifier=cs2.get("modelIdentifier"))
    for name2, name3 in CAPABILITIES.items():
        if cs2.get(name2) is not None:
            cs.set(name3, cs2.get(name2))
    # UnitDefinitions, LogCategories and DefaultExperiment have the same form in both versions.
    if fmi2.find("UnitDefinitions") is not None:
        root.append(fmi2.find("UnitDefinitions"))
    types2 = fmi2.find("TypeDefinitions")
    if types2 is not None:
        types = SubElement(root, "TypeDefinitions")
        for simple in types2:
            (spec,) = list(simple)
            node = SubElement(types, TYPE_DEFINITIONS[spec.tag], simple.attrib, **spec.attrib)
            node.extend(list(spec))  # enumeration Items
    categories = fmi2.find("LogCategories")
    if categories is not None:
        for category in categories:
            category.set("description", category.get("description", "").replace("fmi2", "fmi3"))
        root.append(categories)
    if fmi2.find("DefaultExperiment") is not None:
        root.append(fmi2.find("DefaultExperiment"))

    variables = SubElement(root, "ModelVariables")
    value_references = []  # FMI 2.0 index - 1 -> value reference
    for scalar in fmi2.find("ModelVariables"):
        (spec,) = list(scalar)
        attrib = {k: v for k, v in scalar.attrib.items() if k != "canHandleMultipleSetPerTimeInstant"}
        value_references.append(attrib["valueReference"])
        node = SubElement(variables, VARIABLE_TYPES[spec.tag], attrib)
        start = spec.attrib.pop("start", None) if spec.tag == "String" else None
        node.attrib.update(spec.attrib)
        if start is not None:
            SubElement(node, "Start", value=start)  # FMI 3.0 Strings have <Start> children
    # FMI 3.0 wants exactly one independent variable; it takes the next free value reference.
    SubElement(variables, "Float64", name="time", valueReference=str(len(value_references)),
               causality="independent", variability="continuous", unit="s",
               description="simulation time")

    structure = SubElement(root, "ModelStructure")
    structure2 = fmi2.find("ModelStructure")
    for list_tag, tag in _UNKNOWNS:
        for unknown in structure2.iterfind(f"{list_tag}/Unknown"):
            node = SubElement(structure, tag,
                              valueReference=value_references[int(unknown.get("index")) - 1])
            deps = unknown.get("dependencies")
            if deps is not None:
                node.set("dependencies", " ".join(value_references[int(i) - 1] for i in deps.split()))
            if unknown.get("dependenciesKind") is not None:
                node.set("dependenciesKind", unknown.get("dependenciesKind"))
    return root


#: The two results of `Fmi3Shell.do_step`, made once: a NamedTuple cannot change.
_STEP_OK = Fmi3StepResult()
_STEP_ERROR = Fmi3StepResult(status=Fmi3Status.error)


class _Time:
    """The independent variable: the end of the model's last communication step [s], read-only."""

    def __init__(self, model):
        self.getter = lambda: model.time

    def setter(self, value):
        raise TypeError("the independent variable time cannot be set")


class Fmi3Shell(Fmi3Slave):
    """FMI 3.0 co-simulation slave (pythonfmu3) running one instance of the FMI 2.0 slave class
    `model_class` (set by a subclass): every variable, unit, parameter and default is the model's.
    """

    #: The FMI 2.0 slave class (a bridgelift.fmus.base.FmuBase subclass) this shell runs.
    model_class = None

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.model = self.model_class(**kwargs)
        self.modelName = self.model.modelName
        self.description = self.model.description
        # The model logs through the shell, whose queue pythonfmu3's binary reads (pythonfmu's
        # LogMsg lacks the `debug` field pythonfmu3 expects).
        self.model.log = lambda msg, status=Fmi3Status.ok, category=None, debug=None: \
            self.log(msg, Fmi3Status(int(status)), category)
        self._variables = dict(self.model.vars)  # value reference -> pythonfmu variable
        self._types = {vr: VARIABLE_TYPES[type(v).__name__] for vr, v in self._variables.items()}
        # The independent variable `time` that fmi3_model_description adds.
        self._time_vr = len(self._types)
        self._variables[self._time_vr] = _Time(self.model)
        self._types[self._time_vr] = "Float64"

    # ------------------------------------------------------------ modelDescription.xml
    def to_xml(self, model_options=dict()):
        """The model's FMI 2.0 modelDescription translated to FMI 3.0 (`fmi3_model_description`)."""
        from pythonfmu3 import __version__

        return fmi3_model_description(self.model.to_xml(model_options),
                                      f"PythonFMU3 {__version__} (bridgelift FMI 3.0 shell)")

    # ------------------------------------------------------------ life cycle
    def enter_initialization_mode(self):
        """The model's enter_initialization_mode (the start time arrives with the first do_step)."""
        self.model.enter_initialization_mode()

    def exit_initialization_mode(self):
        """The model's exit_initialization_mode (parameter checks, states from the *_0 values)."""
        self.model.exit_initialization_mode()

    def do_step(self, current_time, step_size):
        """The model's do_step from current_time over step_size [s]; fmi3Error when it fails."""
        return _STEP_OK if self.model.do_step(current_time, step_size) else _STEP_ERROR

    def terminate(self):
        """The model's terminate."""
        self.model.terminate()

    # ------------------------------------------------------------ FMU state
    def _get_fmu_state(self):
        return self.model._get_fmu_state()

    def _set_fmu_state(self, state):
        self.model._set_fmu_state(state)

    # ------------------------------------------------------------ variables
    def _get(self, vrs, type_, convert):
        values = []
        for vr in vrs:
            if self._types.get(vr) != type_:
                raise TypeError(f"{self.modelName}: value reference {vr} is not a {type_}")
            values.append(convert(self._variables[vr].getter()))
        return values

    def _set(self, vrs, values, type_):
        for vr, value in zip(vrs, values):
            if self._types.get(vr) != type_:
                raise TypeError(f"{self.modelName}: value reference {vr} is not a {type_}")
            self._variables[vr].setter(value)

    def get_float64(self, vrs):
        """fmi3GetFloat64 of the model's Real variables and the time [s]."""
        # The model's get_real is the fast batch of the FMI 2.0 FMU, the same values; it
        # raises for a value reference that is not one of its Reals.
        if self._time_vr in vrs:
            return self._get(vrs, "Float64", float)
        return self.model.get_real(vrs)

    def set_float64(self, vrs, values):
        """fmi3SetFloat64 of the model's Real variables (the time cannot be set)."""
        if self._time_vr in vrs:
            self._set(vrs, values, "Float64")
        else:
            self.model.set_real(vrs, values)

    def get_int32(self, vrs):
        """fmi3GetInt32 of the model's Integer variables."""
        return self._get(vrs, "Int32", int)

    def set_int32(self, vrs, values):
        """fmi3SetInt32 of the model's Integer variables."""
        self._set(vrs, values, "Int32")

    def get_boolean(self, vrs):
        """fmi3GetBoolean of the model's Boolean variables."""
        return self._get(vrs, "Boolean", bool)

    def set_boolean(self, vrs, values):
        """fmi3SetBoolean of the model's Boolean variables."""
        self._set(vrs, values, "Boolean")

    def get_string(self, vrs):
        """fmi3GetString of the model's String variables."""
        return self._get(vrs, "String", str)

    def set_string(self, vrs, values):
        """fmi3SetString of the model's String variables."""
        self._set(vrs, values, "String")
