"""The Mechanics and Hydraulics FMUs: model description, physics through FMI, state, self-containment."""
import json
import math
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
import fmpy
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.validation import validate_fmu

import bridgelift
from bridgelift import parameters
from bridgelift.fmus import base, build
from bridgelift.hydraulics import chamber, cylinder
from bridgelift.mechanics import multibody
import builtin_models

NAMES = ("Mechanics", "Hydraulics")
DT = 1e-3


class Fmu:
    """One instantiated FMU, variables addressed by name (a test helper, not the master's wrapper)."""

    def __init__(self, path, unzipdir, instance, logging=False):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path), unzipdir=str(unzipdir))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.messages = []
        callbacks = None
        if logging:
            # Our own logger, called directly: fmpy's default goes through its C proxy,
            # which keeps ONE logger per process, the last one any instance registered.
            callbacks = fmi2CallbackFunctions()
            callbacks.logger = fmi2CallbackLoggerTYPE(self._on_log)
            callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
            callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        self.fmu.instantiate(callbacks=callbacks, loggingOn=logging)
        self.t = 0.0
        self.fatal = False

    def _on_log(self, env, instance, status, category, message):
        self.messages.append((status, message.decode()))

    def initialize(self, **start):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(**start)
        self.fmu.exitInitializationMode()
        self.t = 0.0
        return self

    def set(self, **values):
        if values:
            self.fmu.setReal([self.vr[n] for n in values], list(values.values()))

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def counters(self):
        return self.fmu.getInteger([self.vr["solver.n_accepted"], self.vr["solver.n_rejected"]])

    def step(self, dt=DT):
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=dt)
        self.t += dt

    def close(self):
        # FMI 2.0: after fmi2Fatal no function of the instance may be called (pythonfmu
        # crashes the process later on if it is).
        if not self.fatal:
            self.fmu.terminate()
            self.fmu.freeInstance()


@pytest.fixture
def open_fmu(built_fmus, tmp_path):
    opened = []

    def _open(name, instance=None, logging=False):
        fmu = Fmu(built_fmus[name], tmp_path / f"{name}-{len(opened)}", instance or name.lower(),
                  logging)
        opened.append(fmu)
        return fmu

    yield _open
    for fmu in opened:
        fmu.close()


# ------------------------------------------------------------------ model description

@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validation_finds_no_problems(built_fmus, name):
    assert validate_fmu(str(built_fmus[name])) == []


@pytest.mark.parametrize("name", NAMES)
def test_header_experiment_and_capabilities(built_fmus, name):
    md = read_model_description(str(built_fmus[name]))
    assert md.modelName == name and md.coSimulation.modelIdentifier == name
    assert md.author and md.description
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    ex = md.defaultExperiment
    assert (float(ex.startTime), float(ex.stopTime), float(ex.stepSize)) == (0.0, 20.0, 1e-3)


@pytest.mark.parametrize("name", NAMES)
def test_xml_elements_follow_the_fmi2_schema_order(built_fmus, name):
    import xml.etree.ElementTree as ET

    with zipfile.ZipFile(built_fmus[name]) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    schema = ["ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions",
              "LogCategories", "DefaultExperiment", "VendorAnnotations", "ModelVariables",
              "ModelStructure"]
    tags = [child.tag for child in root]
    assert tags == sorted(tags, key=schema.index)
    assert "UnitDefinitions" in tags
    structure = [child.tag for child in root.find("ModelStructure")]
    assert structure == ["Outputs", "InitialUnknowns"]


@pytest.mark.parametrize("name", NAMES)
def test_every_variable_has_an_si_unit_and_a_description(built_fmus, name):
    md = read_model_description(str(built_fmus[name]))
    units = {u.name: u for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit in units, v.name
    for name_, unit in units.items():
        expected = base.UNITS[name_]
        bu = unit.baseUnit
        got = {k: getattr(bu, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
               if getattr(bu, k)}
        assert got == expected, name_
        assert (bu.factor, bu.offset) == (1.0, 0.0)
    assert {"kg": 1, "m": -1, "s": -2} == base.UNITS["Pa"]


@pytest.mark.parametrize("name", NAMES)
def test_types_display_units_and_bounds_for_other_tools(built_fmus, name):
    md = read_model_description(str(built_fmus[name]))
    assert md.coSimulation.needsExecutionTool is False  # PyFMI refuses FMUs that need one
    assert not hasattr(md, "generationDateAndTime") or md.generationDateAndTime is None
    displays = {u.name: {d.name: d.factor for d in u.displayUnits} for u in md.unitDefinitions}
    assert displays["rad"] == {"deg": pytest.approx(180 / math.pi, rel=1e-15)}
    assert displays.get("Pa", {"MPa": 1e-6, "bar": 1e-5}) == {"MPa": 1e-6, "bar": 1e-5}
    types = {t.name: t for t in md.typeDefinitions}
    assert (types["Modelica.Units.SI.Angle"].unit, types["Modelica.Units.SI.Angle"].displayUnit) == ("rad", "deg")
    v = {x.name: x for x in md.modelVariables}
    assert (v["psi_0"].declaredType.name, v["psi_0"].displayUnit) == ("Modelica.Units.SI.Angle", "deg")
    assert (float(v["psi_0"].min), float(v["psi_0"].max)) == (0.0, math.pi)
    assert float(v["n1"].min) == float(v["rtol"].min) == 0.0
    assert v["V01"].start == "0.00064" if "V01" in v else v["m_s"].start == "7800.0"
    if name == "Mechanics":
        assert v["psi"].displayUnit == "deg" and float(v["m_s"].min) == 0.0 and v["phi_0"].min is None
    else:
        assert v["p1"].displayUnit == "MPa" and float(v["p1"].nominal) == 1e7 and v["p1"].min is None
        assert "Pa" in displays
        assert float(v["Q1"].min) == 0.0 and float(v["Q1"].start) == 4.6e-4
    for x in md.modelVariables:  # every start within its bounds
        if x.type == "Real" and x.start is not None:
            assert x.min is None or float(x.min) <= float(x.start), x.name
            assert x.max is None or float(x.start) <= float(x.max), x.name


SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def test_defaults_are_the_working_lift_and_table_1_stays_verbatim():
    lift = builtin_models.load(SCENARIOS / "tmm3m_lift.toml")
    read = {**lift.instances["mechanics"].parameters, **lift.instances["hydraulics"].parameters}
    assert read == parameters.defaults(["k3", "b3", "Q1"])
    assert parameters.values(["k3", "b3", "Q1"]) == {"k3": 107.0, "b3": 200.0, "Q1": 1.33e-5}
    table1 = builtin_models.load(SCENARIOS / "paper_table1.toml")
    printed = {**table1.instances["mechanics"].parameters, **table1.instances["hydraulics"].parameters}
    assert {n: printed[n] for n in ("k3", "b3", "Q1")} == {"k3": 107.0, "b3": 200.0, "Q1": 1.33e-5}


def test_fmus_doc_table_gives_every_parameter_its_default_and_unit(built_fmus):
    """docs/fmus.md's parameter table names every parameter of every built-in FMU with its default and unit."""
    import re

    short = {"M": ["Mechanics"], "H": ["Hydraulics"], "VF": ["HydraulicsVariableFlow"],
             "RV": ["HydraulicsReliefValve"], "CB": ["HydraulicsCounterbalance"], "all": list(build.BUILTIN),
             "hydraulic": ["Hydraulics", "HydraulicsVariableFlow", "HydraulicsReliefValve",
                           "HydraulicsCounterbalance"]}
    doc = (Path(__file__).resolve().parents[1] / "docs" / "fmus.md").read_text()
    rows = re.findall(r"^\| `(\w+)` \| ([^|]+) \| ([^|]+) \| ([^|]+) \|", doc, re.M)
    table = {}
    for name, default, unit, fmus in rows:
        for f in fmus.strip().split(", "):
            for fmu in short[f]:
                table[(fmu, name)] = (default.strip(), unit.strip())
    declared = {}
    for fmu in build.BUILTIN:
        for v in read_model_description(str(built_fmus[fmu])).modelVariables:
            if v.causality == "parameter":
                declared[(fmu, v.name)] = (v.start, v.unit or "text", v.type)
    assert set(table) == set(declared)
    for key, (start, unit, type_) in declared.items():
        default, doc_unit = table[key]
        assert doc_unit == unit, key
        assert (float(default) == float(start)) if type_ == "Real" else default == f'`"{start}"`', key


def test_two_builds_are_byte_identical_with_a_guid_from_the_content(tmp_path):
    import uuid

    first = build.build_fmu("Mechanics", tmp_path / "a").read_bytes()
    time.sleep(1.1)  # a time stamp or a uuid1 would differ now
    second = build.build_fmu("Mechanics", tmp_path / "b").read_bytes()
    assert first == second
    guid = read_model_description(str(tmp_path / "a" / "Mechanics.fmu")).guid
    assert uuid.UUID(guid).version == 5
    other = read_model_description(str(build.build_fmu("Hydraulics", tmp_path / "a"))).guid
    assert other != guid


def _by_causality(md):
    out = {}
    for v in md.modelVariables:
        out.setdefault(v.causality, []).append(v.name)
    return out


def test_mechanics_variables(built_fmus):
    md = read_model_description(str(built_fmus["Mechanics"]))
    c = _by_causality(md)
    assert c["input"] == ["F_n"]
    assert c["output"] == ["q", "y", "phi", "psi", "q_dot", "y_dot", "phi_dot", "psi_dot", "W_psi"]
    assert set(c["parameter"]) == set(multibody.PARAMETERS) | {"q_0", "y_0", "phi_0", "psi_0",
                                                               "rtol", "atol"}
    units = {v.name: v.unit for v in md.modelVariables}
    assert [units[n] for n in c["output"]] == ["m", "m", "rad", "rad", "m/s", "m/s", "rad/s", "rad/s", "J"]
    assert units["F_n"] == "N"
    for v in md.modelVariables:
        if v.causality == "parameter":
            assert v.variability == "fixed", v.name
            if v.name in parameters.DEFAULTS:
                assert float(v.start) == parameters.DEFAULTS[v.name].value
                assert v.unit == parameters.DEFAULTS[v.name].unit


def test_hydraulics_variables(built_fmus):
    md = read_model_description(str(built_fmus["Hydraulics"]))
    c = _by_causality(md)
    assert c["input"] == ["psi", "psi_dot"]
    assert c["output"] == ["F_n", "p1", "x_cy", "W_n"]
    assert set(c["parameter"]) == set(chamber.PARAMETERS) | {"psi_0", "p1_0", "rtol", "atol"}
    variability = {v.name: v.variability for v in md.modelVariables if v.causality == "parameter"}
    assert variability.pop("Q1") == "tunable"
    assert set(variability.values()) == {"fixed"}
    units = {v.name: v.unit for v in md.modelVariables}
    assert (units["F_n"], units["p1"], units["x_cy"], units["psi"], units["psi_dot"]) == \
        ("N", "Pa", "m", "rad", "rad/s")
    starts = {v.name: v.start for v in md.modelVariables}
    assert float(starts["psi"]) == parameters.INITIAL["psi_0"].value


def _dependencies(unknowns):
    return {u.variable.name: sorted(d.name for d in u.dependencies) for u in unknowns}


def test_output_dependencies(built_fmus):
    hyd = read_model_description(str(built_fmus["Hydraulics"]))
    assert _dependencies(hyd.outputs) == {"F_n": ["psi", "psi_dot"], "p1": [], "x_cy": ["psi"], "W_n": []}
    mech = read_model_description(str(built_fmus["Mechanics"]))
    deps = _dependencies(mech.outputs)
    assert set(deps) == {"q", "y", "phi", "psi", "q_dot", "y_dot", "phi_dot", "psi_dot", "W_psi"}
    assert all(d == [] for d in deps.values())


def test_initial_unknowns_and_their_dependencies(built_fmus):
    mech = read_model_description(str(built_fmus["Mechanics"]))
    deps = _dependencies(mech.initialUnknowns)
    assert deps["psi"] == ["psi_0"] and deps["q"] == ["q_0"] and deps["psi_dot"] == []
    hyd = read_model_description(str(built_fmus["Hydraulics"]))
    deps = _dependencies(hyd.initialUnknowns)
    assert deps["p1"] == ["p1_0"]
    assert {"psi", "psi_dot", "p1_0", "A1", "A2", "p2", "f_v"} <= set(deps["F_n"])
    assert "Q1" not in deps["F_n"]
    assert {"psi", "psi_0", "x0"} <= set(deps["x_cy"])


# ------------------------------------------------------------------ physics through FMI

def block_height(q, y, phi, psi, p):
    """Height of the block's centre of mass Gs above G2's rest position [m] (its potential in eqs. 17-20)."""
    return y + p["n1"] * math.sin(phi + p["alpha1"]) + p["n4"] * math.sin(phi + psi + p["alpha3"])


def test_mechanics_block_falls_without_cylinder_force(open_fmu):
    from scipy.integrate import solve_ivp

    p = parameters.defaults(multibody.PARAMETERS)
    m = open_fmu("Mechanics").initialize(F_n=0.0)
    start = m.get("q", "y", "phi", "psi")
    assert start == [0.0, 0.0, 0.0, p_psi0()]
    assert m.get("q_dot", "y_dot", "phi_dot", "psi_dot") == [0.0] * 4
    for _ in range(100):
        m.step()
    got = m.get("q", "y", "phi", "psi", "q_dot", "y_dot", "phi_dot", "psi_dot")
    # The springs start undeflected (y_0 = 0): chassis and block drop.
    assert got[1] < 0 and block_height(*got[:4], p) < block_height(*start, p)

    ref = solve_ivp(lambda t, s: list(s[4:]) + multibody.accelerations(s[:4], s[4:], 0.0, p),
                    (0.0, 0.1), [0, 0, 0, p_psi0(), 0, 0, 0, 0], method="DOP853",
                    rtol=1e-12, atol=1e-14)
    assert got == pytest.approx(list(ref.y[:, -1]), abs=1e-8)

    # A cylinder force lifts the block relative to the chassis: psi decreases.
    lifted = open_fmu("Mechanics").initialize(F_n=6.0e5)
    for _ in range(100):
        lifted.step()
    psi, W_psi = lifted.get("psi", "W_psi")
    assert psi < got[3]
    # Under a constant force the work done is F_n times the cylinder's extension.
    p = parameters.values()
    assert W_psi == pytest.approx(6.0e5 * (cylinder.S(psi, p) - cylinder.S(p_psi0(), p)), rel=1e-8)


def p_psi0():
    return parameters.INITIAL["psi_0"].value


def test_mechanics_takes_one_internal_step_per_millisecond(open_fmu):
    m = open_fmu("Mechanics").initialize(F_n=0.0)
    for _ in range(200):
        m.step()
    n_acc, n_rej = m.counters()
    assert n_rej == 0 and 200 <= n_acc <= 205
    assert m.get("solver.h")[0] >= DT


def test_hydraulics_pressure_rises_at_E_o_Q1_over_V_when_the_block_is_still(open_fmu):
    h = open_fmu("Hydraulics").initialize(psi=p_psi0(), psi_dot=0.0)
    p = parameters.defaults()
    rate = p["E_o"] * p["Q1"] / (p["V01"] + p["A1"] * p["x0"])  # x_cy = x0 at psi_0
    for _ in range(10):
        h.step()
    F_n, p1, x_cy, W_n = h.get("F_n", "p1", "x_cy", "W_n")
    assert W_n == 0.0  # the piston does not move
    assert x_cy == pytest.approx(p["x0"], abs=1e-15)
    assert p1 == pytest.approx(p["p1_0"] + rate * 10 * DT, rel=1e-13)
    assert F_n == pytest.approx(p1 * p["A1"] - p["p2"] * p["A2"], rel=1e-13)


def test_hydraulics_Q1_is_tunable_between_steps(open_fmu):
    h = open_fmu("Hydraulics").initialize(psi_dot=0.0)
    p = parameters.values()
    V = p["V01"] + p["A1"] * p["x0"]
    h.step()
    p_a = h.get("p1")[0]
    h.set(Q1=4.6e-4)
    h.step()
    assert h.get("p1")[0] - p_a == pytest.approx(p["E_o"] * 4.6e-4 / V * DT, rel=1e-12)


def test_a_fixed_parameter_cannot_be_set_after_initialization(open_fmu):
    h = open_fmu("Hydraulics").initialize()
    with pytest.raises(FMICallException) as info:
        h.set(A1=0.02)
    h.fatal = info.value.status == 4  # pythonfmu reports any Python exception as fmi2Fatal


def test_setting_psi_changes_F_n_and_x_cy_without_a_step(open_fmu):
    h = open_fmu("Hydraulics")
    p = parameters.values()
    h.fmu.setupExperiment(startTime=0.0)
    h.fmu.enterInitializationMode()
    h.set(psi=2.4, psi_dot=-0.05)  # also in initialization mode
    assert h.get("F_n")[0] == pytest.approx(chamber.F_n(p["p1_0"], 2.4, -0.05, p), rel=1e-14)
    h.fmu.exitInitializationMode()
    h.step()
    p1 = h.get("p1")[0]
    for psi, psi_dot in [(2.3, -0.05), (2.3, -0.2), (1.5, 0.1)]:
        h.set(psi=psi, psi_dot=psi_dot)
        F_n, x_cy = h.get("F_n", "x_cy")
        assert F_n == pytest.approx(chamber.F_n(p1, psi, psi_dot, p), rel=1e-14)
        assert x_cy == pytest.approx(cylinder.x_cy(psi, p), rel=1e-14)
    assert h.get("p1")[0] == p1  # the state itself only moves in doStep


def test_parameters_set_in_initialization_mode_take_effect(open_fmu):
    m = open_fmu("Mechanics")
    m.fmu.setupExperiment(startTime=0.0)
    m.fmu.enterInitializationMode()
    m.set(psi_0=2.0, y_0=-0.05)
    assert m.get("psi", "y") == [2.0, -0.05]  # outputs follow in initialization mode
    m.fmu.exitInitializationMode()
    assert m.get("psi", "y", "psi_dot") == [2.0, -0.05, 0.0]
    m.step()
    assert m.get("psi")[0] == pytest.approx(2.0, abs=1e-3)

    h = open_fmu("Hydraulics").initialize(p1_0=2.0e7, psi_0=2.0, psi=2.0)
    assert h.get("p1", "x_cy") == [2.0e7, pytest.approx(parameters.TABLE1["x0"].value, abs=1e-15)]


def _drive(fmus, n, k0=0):
    """n coupled-looking steps with inputs that change every step; returns all outputs."""
    m, h = fmus
    for k in range(k0, k0 + n):
        m.set(F_n=4.0e5 + 1.0e4 * math.sin(k))
        h.set(psi=p_psi0() - 1e-4 * k, psi_dot=-0.1 * math.cos(k))
        m.step()
        h.step()
    return (m.get("q", "y", "phi", "psi", "q_dot", "y_dot", "phi_dot", "psi_dot", "solver.h")
            + m.counters() + h.get("F_n", "p1", "x_cy", "solver.h") + h.counters())


def test_state_save_restore_is_bit_identical(open_fmu):
    fmus = open_fmu("Mechanics").initialize(), open_fmu("Hydraulics").initialize()
    _drive(fmus, 30)
    saved = [f.fmu.getFMUstate() for f in fmus]
    t_saved = [f.t for f in fmus]
    first = _drive(fmus, 40, 30)
    for f, s, t in zip(fmus, saved, t_saved):
        f.fmu.setFMUstate(s)
        f.t = t
    second = _drive(fmus, 40, 30)
    assert first == second  # exact, including the solver's step proposal and counters
    # Restoring twice from the same state gives the same again (the state is copied).
    for f, s, t in zip(fmus, saved, t_saved):
        f.fmu.setFMUstate(s)
        f.t = t
    assert _drive(fmus, 40, 30) == first
    for f, s in zip(fmus, saved):
        f.fmu.freeFMUstate(s)


def test_restore_brings_back_inputs_and_tunable_parameters(open_fmu):
    fmus = m, h = open_fmu("Mechanics").initialize(), open_fmu("Hydraulics").initialize()
    _drive(fmus, 10)
    saved = [f.fmu.getFMUstate() for f in fmus]
    t_saved = [f.t for f in fmus]

    def five_steps_without_setting_inputs():
        for _ in range(5):
            m.step()
            h.step()
        return m.get("psi", "psi_dot", "y") + h.get("F_n", "p1", "x_cy")

    first = five_steps_without_setting_inputs()
    m.set(F_n=0.0)
    h.set(psi=1.0, psi_dot=0.5, Q1=1e-3)
    for f, s, t in zip(fmus, saved, t_saved):
        f.fmu.setFMUstate(s)
        f.t = t
        f.fmu.freeFMUstate(s)
    assert five_steps_without_setting_inputs() == first


def test_serialized_state_round_trips(open_fmu):
    m = open_fmu("Mechanics").initialize(F_n=3e5)
    for _ in range(20):
        m.step()
    state = m.fmu.getFMUstate()
    blob = m.fmu.serializeFMUstate(state)
    m.fmu.freeFMUstate(state)
    t_saved = m.t
    for _ in range(20):
        m.step()
    first = m.get("psi", "psi_dot", "solver.h")
    m.fmu.setFMUstate(m.fmu.deSerializeFMUstate(blob))
    m.t = t_saved
    for _ in range(20):
        m.step()
    assert m.get("psi", "psi_dot", "solver.h") == first


def test_a_non_finite_input_fails_the_step_and_does_not_ask_to_terminate(open_fmu):
    m = open_fmu("Mechanics", logging=True).initialize()
    m.step()
    m.set(F_n=float("nan"))
    with pytest.raises(FMICallException) as info:
        m.step()
    # pythonfmu reports the exception as fmi2Fatal; do_step() == False would have been
    # fmi2Discard with fmi2Terminated, a request to end the run as if all were well.
    m.fatal = info.value.status == 4
    assert m.fatal
    status, text = m.messages[-1]
    assert status == 4 and "integration from t = 0.001 s" in text
    assert "StepSizeUnderflow" in text


# ------------------------------------------------------------------ self-containment

def test_in_process_load_uses_the_embedded_copy_not_the_installed_package(built_fmus, open_fmu):
    # This process has imported bridgelift; the FMU must still run its own copy.
    assert "bridgelift" in sys.modules
    m = open_fmu("Mechanics").initialize()
    m.step()
    package = build.embedded_package(built_fmus["Mechanics"])
    assert package.startswith("bridgelift_fmu_")
    installed = Path(bridgelift.__file__).resolve().parent
    for mod in (package, package + ".mechanics.multibody", package + ".fmus.mechanics_slave"):
        path = Path(sys.modules[mod].__file__).resolve()
        assert f"/resources/{package}/" in path.as_posix()
        assert installed not in path.parents


_ISOLATED_RUN = r"""
import importlib.abc, json, os, sys

class Block(importlib.abc.MetaPathFinder):
    # Stands for a Python without bridgelift: any attempt to import it fails loudly.
    attempts = []
    def find_spec(self, name, path=None, target=None):
        if name == "bridgelift" or name.startswith("bridgelift."):
            self.attempts.append(name)
            raise ImportError(f"blocked: {name}")
        return None

sys.meta_path.insert(0, Block())
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

out = {}
for name, path in json.loads(sys.argv[1]).items():
    md = read_model_description(path)
    d = extract(path, unzipdir=os.path.abspath(name))  # in the working directory, a tmp_path
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=name, instanceName=name)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.instantiate(); fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode(); fmu.exitInitializationMode()
    if name == "Mechanics":
        fmu.setReal([vr["F_n"]], [4.0e5])
    t = 0.0
    for k in range(50):  # time advanced as the Fmu helper of the test does, for identity
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=1e-3)
        t += 1e-3
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    out[name] = {"dir": os.path.abspath(d), "values": fmu.getReal([vr[n] for n in outputs])}
    fmu.terminate(); fmu.freeInstance()
out["modules"] = {k: getattr(m, "__file__", None) for k, m in sys.modules.items()
                  if k.startswith("bridgelift") or k.startswith("pythonfmu")}
out["blocked"] = Block.attempts
print(json.dumps(out))
"""


def test_fmus_run_in_a_python_that_cannot_import_bridgelift(built_fmus, open_fmu, tmp_path):
    paths = {name: str(built_fmus[name]) for name in NAMES}
    run = subprocess.run([sys.executable, "-I", "-c", _ISOLATED_RUN, json.dumps(paths)],
                         cwd=tmp_path, capture_output=True, text=True, timeout=60,
                         env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["blocked"] == []  # the FMU code never even tried to import bridgelift
    assert not any(k == "bridgelift" or k.startswith("bridgelift.") for k in out["modules"])
    dirs = tuple(out[name]["dir"] for name in NAMES)
    for name in NAMES:
        # FMUs built from the same sources embed the same package (the name is the sources'
        # hash), so the second FMU may reuse the first one's identical copy.
        package = build.embedded_package(built_fmus[name])
        assert out["modules"][package].startswith(dirs)
        assert out["modules"][package + ".fmus.base"].startswith(dirs)
    # The pythonfmu that ran is the copy embedded in the FMU, too.
    assert out["modules"]["pythonfmu"].startswith(dirs)
    # Same code, same interpreter: identical to a run in this process.
    for name in NAMES:
        f = open_fmu(name).initialize(**({"F_n": 4.0e5} if name == "Mechanics" else {}))
        for _ in range(50):
            f.step()
        outputs = [v.name for v in f.md.modelVariables if v.causality == "output"]
        assert f.get(*outputs) == out[name]["values"]


# ------------------------------------------------------------------ building

def test_sources_come_from_the_installed_packages():
    rels = [rel for rel, _ in build.source_files()]
    assert rels[:2] == ["__init__.py", "parameters.py"]
    assert {"mechanics/multibody.py", "hydraulics/chamber.py", "hydraulics/cylinder.py",
            "fmus/base.py", "fmus/rk.py", "fmus/mechanics_slave.py",
            "fmus/hydraulics_slave.py"} <= set(rels)
    assert "fmus/build.py" not in rels
    for rel, path in build.source_files():
        assert path.is_file() and path.as_posix().endswith(rel.split("/")[-1])


def test_building_twice_in_one_process_leaves_no_modules_behind(tmp_path):
    package = build.package_name()
    before = set(sys.modules)
    first = build.build_fmu("Hydraulics", tmp_path / "a")
    second = build.build_fmu("Hydraulics", tmp_path / "b")
    assert validate_fmu(str(first)) == [] and validate_fmu(str(second)) == []
    leftovers = {k for k in set(sys.modules) - before if k.startswith(package)
                 or k.startswith("hydraulics_")}
    assert leftovers == set()
    assert not any("bridgelift_fmu_build_" in p for p in sys.path)
    with zipfile.ZipFile(first) as zf:
        names = zf.namelist()
    assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)
    assert f"resources/{package}/fmus/base.py" in names
    assert not any(n.endswith("build.py") and package in n for n in names)


def test_ensure_built_rebuilds_only_when_stale(tmp_path):
    path = build.ensure_built("Hydraulics", tmp_path)
    mtime = path.stat().st_mtime_ns
    assert build.ensure_built("Hydraulics", tmp_path) == path
    assert path.stat().st_mtime_ns == mtime  # fresh: not rebuilt
    os.utime(path, (0, 0))  # older than every source
    build.ensure_built("Hydraulics", tmp_path)
    assert path.stat().st_mtime_ns > 0
    path.write_bytes(b"not a zip")
    build.ensure_built("Hydraulics", tmp_path)
    assert zipfile.is_zipfile(path)
    with pytest.raises(KeyError):
        build.ensure_built("Pump", tmp_path)


def test_default_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert build.default_cache_dir() == tmp_path / "bridgelift" / "fmus"


def test_fmu_code_may_not_import_outside_the_standard_library(tmp_path):
    for line in ("import numpy", "from bridgelift import parameters", "import scipy.integrate"):
        bad = tmp_path / "bad.py"
        bad.write_text(f'"""x"""\n{line}\n')
        with pytest.raises(ValueError, match="standard library"):
            build._check_imports("mechanics/bad.py", bad)
    good = tmp_path / "good.py"
    good.write_text("import math\nfrom math import cos\nfrom .. import parameters\nimport pythonfmu\n")
    build._check_imports("mechanics/good.py", good)


def test_several_instances_of_one_fmu_in_one_process(built_fmus, open_fmu):
    # pythonfmu 0.7's binary drops a reference to the slave module's namespace on every
    # instantiation; the generated slave script compensates (see build._SLAVE_TEMPLATE).
    fmus = [open_fmu("Hydraulics", f"h{i}").initialize(psi_dot=0.0) for i in range(3)]
    with zipfile.ZipFile(built_fmus["Hydraulics"]) as zf:
        module = zf.read("resources/slavemodule.txt").decode().strip()
    assert sys.getrefcount(sys.modules[module].__dict__) >= 2
    fmus[1].set(Q1=9.2e-4)
    for f in fmus:
        f.step()
    p1 = [f.get("p1")[0] for f in fmus]
    assert p1[0] == p1[2] < p1[1]  # independent instances
