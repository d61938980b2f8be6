"""A scenario as one FMI 2.0 co-simulation FMU: `export_fmu`, built by FMPy's container FMU.

The builder is `fmpy.container_fmu` (FMPy's own, with binaries for Linux, Windows and macOS):
it is a dependency already, and its step is our Jacobi's. Per communication step of
`fixedStepSize` h the container calls every FMU's doStep(t, h) with the inputs it holds,
then runs its connections in their listed order, each a get of the source output and a set
of the destination input; initialization runs the connections once before every FMU exits
initialization mode. Listing the connections in the order of `Jacobi`'s exchange (by source,
in the scenario's dependency order) makes the container's step that of `bridgelift run`
with jacobi.

What the builder leaves to us (FMPy 0.3.32):

- Connections are typed by their FMUs' variables, so those of FMI 2.0 FMUs come out as
  `Real` or `Integer`, which the container's JSON reader does not know (it wants `Float64`,
  `Int32`: "unknown variant `Real`" at instantiation). The connections are therefore given
  copies of the variables under the container's type names (`_as_container_type`).
- It carries no parameter binding or start value of a scenario. They become start values of
  the container's own variables (parameters, inputs), which the container sets on its FMUs
  when it is instantiated (and reset).
- It defines no units, so that FMPy's own validation refuses the container: the FMUs' unit
  definitions are copied (`_units`).
- It writes no step or exchange order: the model description's `description` says both.

What its step cannot do is refused (`export_problems`): error control, iterative coupling,
Gauss-Seidel, events, sub-steps, input extrapolation, Model Exchange.
"""
from __future__ import annotations

import hashlib
import shutil
import tempfile
from pathlib import Path
from types import SimpleNamespace

from fmpy.container_fmu.cli import create_container_fmu
from fmpy.container_fmu.config import Component, Configuration, Connection as ContainerConnection
from fmpy.model_description import (CoSimulation, DefaultExperiment, ModelDescription, ModelVariable, Unit,
                                    Unknown)

from .algorithms import Connection, dependency_order
from .iterative import IterativeCoupling
from .registry import ALGORITHMS
from .slave import declared_unit, feedthrough

_CONTAINER_TYPE = {"Real": "Float64", "Integer": "Int32", "Float64": "Float64", "Int32": "Int32",
                   "Boolean": "Boolean", "String": "String"}
"""A component variable's type -> the container's name for it (FMI 3.0 names)."""
_FMI2_TYPE = {"Float64": "Real", "Int32": "Integer"}
"""FMI 3.0 type -> the FMI 2.0 type of the container's own variable (others keep their name)."""


class ExportError(Exception):
    """A scenario the container FMU cannot carry; `problems` lists every reason."""

    def __init__(self, path, problems):
        self.path, self.problems = Path(path), list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{self.path}: cannot be exported as one FMU:\n{lines}")


def _type_of(inst, var) -> str | None:
    """The container's type name of variable `var` of instance `inst`, or None if it has none.

    An FMI 2.0 Enumeration is an Integer to the FMI calls; an FMI 3.0 one is an Int64, which
    the container exchanges but our FMI 2.0 container cannot expose.
    """
    t = var.type
    if var.dimensions:  # an FMI 3.0 array: an FMI 2.0 variable is a scalar
        return None
    if t == "Enumeration" and inst.model_description.fmiMajorVersion == 2:
        t = "Integer"
    return _CONTAINER_TYPE.get(t)


def export_problems(sc) -> list[str]:
    """Why scenario `sc` cannot run as a container FMU (empty if it can), each naming the setting."""
    problems = []
    if sc.tolerance is not None:
        problems.append(f"tolerance = {sc.tolerance:g}: the container has no error control; it steps "
                        f"with one fixed step (remove tolerance)")
    cls = ALGORITHMS[sc.algorithm]
    if issubclass(cls, IterativeCoupling):
        problems.append(f"algorithm = {sc.algorithm!r}: the container cannot repeat a step (no iterative "
                        f"coupling); export with --algorithm jacobi")
    elif sc.algorithm != "jacobi":
        problems.append(f"algorithm = {sc.algorithm!r}: the container steps every FMU from the inputs at t "
                        f"and exchanges after (Jacobi); export with --algorithm jacobi")
    if sc.events:
        problems.append(f"[[events]] ({len(sc.events)}): the container has no timed events")
    if sc.substeps:
        problems.append(f"substeps ({', '.join(sc.substeps)}): the container steps every FMU with the "
                        f"same step (no multirate)")
    # Other types than Real are exchanged at communication points only, whatever the order.
    extrapolating = [c for c in sc.connections if sc.connection_extrapolation.get(c, sc.extrapolation)
                     and sc.instances[c[2]].variables[c[3]].type in ("Real", "Float64")]
    if extrapolating:
        problems.append(f"extrapolation > 0 ({', '.join(f'{a}.{b} -> {c}.{d}' for a, b, c, d in extrapolating)}): "
                        f"the container holds every input over a step (order 0)")
    # An instance the master integrates (interface = "model-exchange", an ME-only FMU, a
    # [[groups]] member) would need a solver inside the container: it runs doStep only.
    me = [n for n, i in sc.instances.items() if i.model_exchange]
    if me:
        problems.append(f"model exchange ({', '.join(me)}): the container runs co-simulation FMUs only "
                        f"(no [[groups]]; interface = 'co-simulation' where the FMU offers it)")
    for name, var in _exposed(sc):
        inst = sc.instances[name]
        if _type_of(inst, inst.variables[var]) is None:
            problems.append(f"{name}.{var}: an FMI {inst.model_description.fmiVersion} "
                            f"{inst.variables[var].type} the FMI 2.0 container cannot expose"
                            + (" (leave it out of [record])" if (name, var) in sc.record else ""))
    for si, sv, di, dv in sc.connections:
        if _connection_type(sc.instances[si], sc.instances[si].variables[sv]) is None:
            problems.append(f"connection {si}.{sv} -> {di}.{dv}: the container cannot exchange "
                            f"{sc.instances[si].variables[sv].type}")
    return problems


def _connection_type(inst, var) -> str | None:
    if inst.model_description.fmiMajorVersion == 3 and var.type in ("Enumeration", "Int64"):
        return "Int64"  # FMI 3.0 on both ends: the scenario check saw the types match
    return _type_of(inst, var)


def exchange_order(sc) -> list[tuple]:
    """The scenario's connections in the order Jacobi's exchange runs them: by source, in the
    stepping order (the scenario's `order`, else the dependency order), as listed within one."""
    order = sc.order
    if order is None:
        stubs = {n: SimpleNamespace(feedthrough=feedthrough(i.model_description)) for n, i in sc.instances.items()}
        order = dependency_order(stubs, [Connection(*c) for c in sc.connections])
    return sorted(sc.connections, key=lambda c: order.index(c[0]))


def _exposed(sc) -> list[tuple[str, str]]:
    """(instance, variable) of every variable the container shows: parameters, start values,
    unconnected inputs, recorded variables; each once, in that order. A parameter or input the
    scenario leaves alone is left out if the container cannot show its type (it keeps the
    FMU's default); what the scenario sets or records is in, and refused if it cannot be."""
    connected = {(c[2], c[3]) for c in sc.connections}
    names = []
    for name, inst in sc.instances.items():
        names += [(name, v.name) for v in inst.model_description.modelVariables
                  if (v.causality == "parameter" or v.causality == "input" and (name, v.name) not in connected)
                  and (_type_of(inst, v) is not None or v.name in inst.parameters)]
        names += [(name, var) for var in inst.start]
    names += list(sc.record)
    return list(dict.fromkeys(names))


def _literal(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # the shortest text that reads back to the same double
    return str(value)


def _container_variable(sc, name, var, connected) -> ModelVariable:
    """The container's variable for `name.var`, of the FMU variable's causality, with the
    scenario's value (else the FMU's start) as its start where it may have one.

    A start value of a local variable (a state) or of a connected input becomes a fixed
    parameter: set once, before initialization, as `bridgelift run` sets it.
    """
    inst = sc.instances[name]
    v = inst.variables[var]
    t = _type_of(inst, v)
    value = inst.parameters.get(var, inst.start.get(var))
    start = _literal(value) if value is not None else v.start
    if v.causality == "parameter":
        kind = ("parameter", "tunable" if v.variability == "tunable" else "fixed", "exact", start)
    elif v.causality == "input" and (name, var) not in connected:
        kind = ("input", v.variability, None, start)
    elif v.causality == "output":
        # An output whose start the scenario sets is an output with that exact start.
        kind = ("output", v.variability, "exact", start) if var in inst.start else (
            "output", v.variability, None, None)
    elif var in inst.start:
        kind = ("parameter", "fixed", "exact", start)
    else:  # a recorded local variable
        kind = ("output", v.variability, None, None)
    causality, variability, initial, start = kind
    where = f"{inst.fmu.name}'s {v.name}"
    return ModelVariable(name=f"{name}.{var}", type=_FMI2_TYPE.get(t, t), causality=causality,
                         variability=variability, initial=initial, start=start, unit=declared_unit(v),
                         description=f"{where}: {v.description}" if v.description else where)


def _units(sc, variables) -> list:
    """The unit definitions of the units `variables` use: the FMUs' own, else a bare name
    (an FMU may use a unit it does not define; the container's description must define it)."""
    defined = {}
    for inst in sc.instances.values():
        for unit in inst.model_description.unitDefinitions:
            defined.setdefault(unit.name, unit)
    used = dict.fromkeys(v.unit for v in variables if v.unit)
    return [defined.get(u, Unit(name=u)) for u in used]


def _as_container_type(inst, var) -> ModelVariable:
    """A copy of `var` typed as the container's JSON wants it ("Float64", not "Real")."""
    copy = ModelVariable(name=var.name, type=_connection_type(inst, var), causality=var.causality,
                         variability=var.variability)
    copy.valueReference, copy.shape = var.valueReference, var.shape
    return copy


def step_description(sc, connections) -> str:
    """The container's step and exchange order, for its model description."""
    exchange = ", ".join(f"{si}.{sv} -> {di}.{dv}" for si, sv, di, dv in connections) or "none"
    how = ("each output read after the inputs it depends on are set" if sc.order is None else
           f"by source in the scenario's order {', '.join(sc.order)}")
    return (f"bridgelift scenario {sc.path.stem} as one FMU ({sc.description or 'no description'}). "
            f"Jacobi with step h = {sc.step!r} s (doStep takes whole multiples of h): "
            f"per step {', '.join(sc.instances)} each do one step from t with their inputs held at "
            f"their values at t, then the connections are exchanged in this order, {how}: {exchange}. "
            f"Before initialization mode ends the same exchange runs once. Parameters and start "
            f"values are the scenario's.")


def export_fmu(sc, output, generation_tool: str | None = None) -> Path:
    """Write scenario `sc` (from loader.load) as the FMI 2.0 co-simulation FMU `output` (.fmu).

    Raises ExportError listing what the container cannot carry (`export_problems`).
    """
    problems = export_problems(sc)
    if problems:
        raise ExportError(sc.path, problems)
    output = Path(output)
    connections = exchange_order(sc)
    connected = {(c[2], c[3]) for c in sc.connections}
    exposed = _exposed(sc)
    variables = {key: _container_variable(sc, *key, connected) for key in exposed}
    time = ModelVariable(name="time", type="Real", causality="independent", variability="continuous",
                         description="simulation time [s]")
    outputs = [v for v in variables.values() if v.causality == "output"]
    with tempfile.TemporaryDirectory(prefix="bridgelift-export-") as tmp:
        tmp = Path(tmp)
        components = {}
        for name, inst in sc.instances.items():
            # One copy per instance: each unpacks into its own resources/<instance>/, so two
            # instances of one FMU load two copies of its binary, as in `bridgelift run`.
            copy = tmp / "fmus" / f"{name}.fmu"
            copy.parent.mkdir(exist_ok=True)
            shutil.copyfile(inst.fmu, copy)
            components[name] = Component(name=name, filename=copy, modelDescription=inst.model_description)
        # The same scenario and values give the same token; other values another.
        token = "{" + hashlib.sha256(repr((step_description(sc, connections), [
            (v.name, v.start) for v in variables.values()])).encode()).hexdigest()[:32] + "}"
        md = ModelDescription(
            fmiVersion="2.0", modelName=sc.path.stem, instantiationToken=token,
            description=step_description(sc, connections), generationTool=generation_tool,
            defaultExperiment=DefaultExperiment(startTime=_literal(float(sc.start)),
                                                stopTime=_literal(float(sc.stop)),
                                                stepSize=_literal(float(sc.step))),
            coSimulation=CoSimulation(modelIdentifier="container_fmu", fixedInternalStepSize=sc.step),
            unitDefinitions=_units(sc, variables.values()),
            modelVariables=[time, *variables.values()],
            outputs=[Unknown(variable=v) for v in outputs],
            initialUnknowns=[Unknown(variable=v) for v in outputs if v.initial != "exact"])
        config = Configuration(
            parallelDoStep=False, modelDescription=md, components=list(components.values()),
            connections=[ContainerConnection(
                components[si], [_as_container_type(sc.instances[si], sc.instances[si].variables[sv])],
                components[di], [_as_container_type(sc.instances[di], sc.instances[di].variables[dv])])
                for si, sv, di, dv in connections],
            variableMappings={v: [(components[name], sc.instances[name].variables[var])]
                              for (name, var), v in variables.items()})
        build = tmp / "build"
        build.mkdir()
        built = tmp / "container.fmu"
        create_container_fmu(config, build, built)
        output.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(built, output)
    return output
