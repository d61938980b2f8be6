"""`bridgelift export-fmu`: a scenario as one FMI 2.0 co-simulation FMU (master/container.py, FMPy's
container FMU), run in FMPy's simulate_fmu and in libcosim against `bridgelift run` with jacobi.

The figures are printed: `python -m pytest tests/test_export_fmu.py -s -q`.
"""
import ctypes
import re
import shutil
import zipfile
from pathlib import Path

import fmpy
import fmpy.fmi1
import fmpy.fmi2
import fmpy.logging
import numpy as np
import pytest
from fmpy.container_fmu.cli import create_container_fmu
from fmpy.container_fmu.config import Component, Configuration, Connection

from bridgelift import cli
from bridgelift.master.resultsfile import read_results

from conftest import reference_fmu
from test_interop import libcosim, simulate_libcosim

REPO = Path(__file__).resolve().parents[1]
LIFT = REPO / "scenarios" / "tmm3m_lift.toml"
STEP = 2.0 ** -9
"""[s] A dyadic step: the container's t = n h and our integer-nanosecond clock give every
fmi2DoStep the same t and h."""
STOP = 1.0
"""[s] The chassis transient, where the exchange order matters most."""
ROUND_OFF = 1e-12
"""Largest difference allowed, relative to the column's largest magnitude: the same arithmetic
in the same order gives 0.0; another exchange order differs by about 1e-5 rad in psi."""
OTHER = {"mechanics.k3": 5.0e5, "mechanics.b3": 1.0e4, "hydraulics.Q1": 3.0e-4}
"""Non-default parameters (FMU defaults: k3 1e6 N/m, b3 2e4 N.s/m, Q1 4.6e-4 m^3/s)."""


def flags(fmu_dir):
    return ["--algorithm", "jacobi", "--step", repr(STEP), "--stop", repr(STOP), "--fmu-dir", str(fmu_dir)]


def export(scenario, output, fmu_dir):
    assert cli.main(["export-fmu", str(scenario), "-o", str(output), *flags(fmu_dir)]) == 0
    return output


def bridgelift_run(scenario, out, fmu_dir):
    """results.csv of `bridgelift run` of `scenario` with jacobi, as name -> column."""
    assert cli.main(["run", str(scenario), "--out", str(out), "--no-plots", *flags(fmu_dir)]) == 0
    return read_results(out / "results.csv")


def worst(ours, theirs, names):
    """Largest |ours - theirs| over the columns `names`, each relative to its largest magnitude."""
    worst_column, worst_difference = None, -1.0
    for name in names:
        a, b = np.asarray(ours[name], dtype=float), np.asarray(theirs[name], dtype=float)
        assert a.shape == b.shape, name
        d = float(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300))
        if d > worst_difference:
            worst_column, worst_difference = name, d
    return worst_column, worst_difference


def with_parameters(tmp_path, values):
    """The default lift scenario with `values` ({"instance.name": value}) for the parameters it sets."""
    text = LIFT.read_text()
    for key, value in values.items():
        text, n = re.subn(rf"(?m)^{key.split('.')[1]} = .*$", f"{key.split('.')[1]} = {value!r}", text)
        assert n == 1, key
    path = tmp_path / "lift_other.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def fmu_dir(built_fmus):
    return built_fmus["Mechanics"].parent


@pytest.fixture(scope="module")
def lift(tmp_path_factory, fmu_dir):
    """(exported .fmu, results of `bridgelift run`) of the default lift with jacobi."""
    tmp = tmp_path_factory.mktemp("lift")
    return export(LIFT, tmp / "lift.fmu", fmu_dir), bridgelift_run(LIFT, tmp / "run", fmu_dir)


def test_exported_lift_in_fmpy_agrees_with_bridgelift_run(lift):
    fmu, ours = lift
    theirs = fmpy.simulate_fmu(fmu, stop_time=STOP, output_interval=STEP)
    names = [n for n in ours if n != "time"]
    assert sorted(names) == sorted(theirs.dtype.names[1:])  # every recorded variable is an output
    assert np.allclose(theirs["time"], ours["time"], rtol=0, atol=1e-15)
    column, difference = worst(ours, theirs, names)
    print(f"\nexported lift in FMPy vs bridgelift run (jacobi), 0-{STOP:g} s: "
          f"max relative difference {difference:.1e} ({column})")
    assert difference <= ROUND_OFF, column


def test_exported_lift_in_libcosim_agrees_with_bridgelift_run(lift):
    CosimExecution, _, CosimLocalSlave, _ = libcosim()
    fmu, ours = lift
    execution = CosimExecution.from_step_size(round(STEP * 1e9))
    slave = CosimLocalSlave(str(fmu), "lift")
    assert execution.add_local_slave(slave) == 0
    times, psi, _ = simulate_libcosim(execution, STOP, STEP, observe=("lift", "mechanics.psi"))
    assert np.allclose(times, ours["time"][1:], rtol=0, atol=1e-12)
    difference = float(np.max(np.abs(psi - ours["mechanics.psi"][1:])))
    print(f"\nexported lift in libcosim vs bridgelift run (jacobi), 0-{STOP:g} s: max |d psi| = "
          f"{difference:.1e} rad")
    assert difference <= ROUND_OFF * np.max(np.abs(psi))


def test_the_scenarios_parameters_travel_inside_and_can_be_changed(lift, tmp_path, fmu_dir):
    """The scenario's bindings are the exported FMU's start values, non-default ones too; the
    parameters are the FMU's, so a tool can change them."""
    other = with_parameters(tmp_path, OTHER)
    fmu = export(other, tmp_path / "other.fmu", fmu_dir)
    md = fmpy.read_model_description(fmu)
    starts = {v.name: v.start for v in md.modelVariables}
    assert {k: float(starts[k]) for k in OTHER} == OTHER
    ours = bridgelift_run(other, tmp_path / "run", fmu_dir)
    names = [n for n in ours if n != "time"]
    # With no start values given: the values inside the FMU are the scenario's.
    column, inside = worst(ours, fmpy.simulate_fmu(fmu, stop_time=STOP, output_interval=STEP), names)
    # The default export with the same values set by the importing tool.
    set_column, set_by_tool = worst(ours, fmpy.simulate_fmu(lift[0], stop_time=STOP, output_interval=STEP,
                                                            start_values=OTHER), names)
    _, from_default = worst(ours, lift[1], ["mechanics.psi"])
    print(f"\nnon-default parameters {OTHER}: exported FMU vs bridgelift run: max relative difference "
          f"{inside:.1e} ({column}); default export with them as start values: {set_by_tool:.1e} "
          f"({set_column}); the default run differs from it by {from_default:.1e} (relative) in psi")
    assert inside <= ROUND_OFF and set_by_tool <= ROUND_OFF
    assert from_default > 1e-4  # the parameters matter: a container ignoring them would fail


def test_an_explicit_order_is_the_containers_exchange_order(tmp_path, fmu_dir):
    """With order = [hydraulics, mechanics], F_n goes first (from psi at t) and Hydraulics gets the
    new psi after: the container does the same, and says so."""
    scenario = tmp_path / "ordered.toml"
    scenario.write_text(LIFT.read_text().replace("[simulation]\n", '[simulation]\norder = ["hydraulics", "mechanics"]\n'))
    fmu = export(scenario, tmp_path / "ordered.fmu", fmu_dir)
    ours = bridgelift_run(scenario, tmp_path / "run", fmu_dir)
    assert ("exchanged in this order, by source in the scenario's order hydraulics, mechanics: "
            "hydraulics.F_n -> mechanics.F_n, mechanics.psi -> hydraulics.psi, ") in fmpy.read_model_description(fmu).description
    theirs = fmpy.simulate_fmu(fmu, stop_time=STOP, output_interval=STEP)
    column, difference = worst(ours, theirs, [n for n in ours if n != "time"])
    print(f"\nexplicit order hydraulics, mechanics: exported vs bridgelift run: max relative difference "
          f"{difference:.1e} ({column})")
    assert difference <= ROUND_OFF, column


def test_model_description_documents_the_step_and_the_exchange_order(lift):
    md = fmpy.read_model_description(lift[0])
    assert md.fmiVersion == "2.0" and md.coSimulation.modelIdentifier == "container_fmu"
    assert float(md.defaultExperiment.stepSize) == STEP
    assert "Jacobi with step h = 0.001953125 s (doStep takes whole multiples of h)" in md.description
    assert ("exchanged in this order, each output read after the inputs it depends on are set: "
            "mechanics.psi -> hydraulics.psi, mechanics.psi_dot -> hydraulics.psi_dot, "
            "hydraulics.F_n -> mechanics.F_n.") in md.description
    causality = {v.name: v.causality for v in md.modelVariables}
    assert causality["mechanics.k3"] == causality["hydraulics.Q1"] == "parameter"
    assert causality["hydraulics.F_n"] == causality["mechanics.W_psi"] == "output"


FEEDTHROUGH_TYPES = ["Float64_continuous", "Float64_discrete", "Int32", "Boolean", "String", "Enumeration"]


def reference_scenario(tmp_path):
    """Dahlquist (start x, parameter k) into Feedthrough ft1, whose outputs of every type feed ft2."""
    fmu = lambda name: reference_fmu(2, name).as_posix()
    text = f"""
[simulation]
algorithm = "jacobi"
step = 0.125
stop = 2.0
[fmus.d]
fmu = "{fmu('Dahlquist')}"
[fmus.d.parameters]
k = 0.75
[fmus.d.start]
x = 3.0
[fmus.ft1]
fmu = "{fmu('Feedthrough')}"
[fmus.ft1.parameters]
Float64_fixed_parameter = 2.5
[fmus.ft1.start]
Float64_discrete_input = -2.0
Int32_input = 7
Boolean_input = true
String_input = "hi"
Enumeration_input = 2
[fmus.ft2]
fmu = "{fmu('Feedthrough')}"
[[connections]]
from = "d.x"
to = "ft1.Float64_continuous_input"
""" + "".join(f'[[connections]]\nfrom = "ft1.{t}_output"\nto = "ft2.{t}_input"\n' for t in FEEDTHROUGH_TYPES)
    path = tmp_path / "reference.toml"
    path.write_text(text)
    return path


def test_reference_fmus_with_every_type_connected_and_start_values(tmp_path):
    """FMI 2.0 Reference FMUs: Real, Integer, Boolean, String and Enumeration connections (FMPy's
    builder would type them Real and Integer), a start value of an output state, unconnected inputs."""
    scenario = reference_scenario(tmp_path)
    assert cli.main(["export-fmu", str(scenario), "-o", str(tmp_path / "ref.fmu")]) == 0
    assert cli.main(["run", str(scenario), "--out", str(tmp_path / "run"), "--no-plots"]) == 0
    ours = read_results(tmp_path / "run" / "results.csv")
    theirs = fmpy.simulate_fmu(tmp_path / "ref.fmu", stop_time=2.0, output_interval=0.125)
    names = list(theirs.dtype.names[1:])
    assert {"d.x", "ft2.Int32_output", "ft2.Boolean_output", "ft2.Enumeration_output"} <= set(names)
    column, difference = worst(ours, theirs, names)
    print(f"\nReference FMUs (Dahlquist, 2 Feedthrough), exported vs bridgelift run: max relative "
          f"difference {difference:.1e} ({column})")
    assert difference <= ROUND_OFF, column
    assert theirs["d.x"][0] == 3.0 and theirs["ft2.Int32_output"][-1] == 7
    md = {v.name: v for v in fmpy.read_model_description(tmp_path / "ref.fmu").modelVariables}
    assert (md["d.x"].causality, md["d.x"].start) == ("output", "3.0")
    assert (md["ft1.Int32_input"].causality, md["ft1.Int32_input"].start) == ("input", "7")
    assert "ft1.Float64_continuous_input" not in md  # connected: the container feeds it


def test_fmi3_fmus_export_what_an_fmi2_container_can_show(tmp_path, capsys):
    """FMI 3.0 Reference FMUs: Float64, Int32, Boolean and String variables are shown; a recorded
    UInt16 is refused with the fix; unset parameters and inputs of such types are left out."""
    fmu = lambda name: reference_fmu(3, name).as_posix()
    text = f"""
[simulation]
step = 0.125
stop = 1.0
[fmus.ft]
fmu = "{fmu('Feedthrough')}"
[fmus.ft.start]
Float64_continuous_input = 1.5
[fmus.d]
fmu = "{fmu('Dahlquist')}"
[fmus.d.parameters]
k = 0.5
[[connections]]
from = "d.x"
to = "ft.Float64_discrete_input"
"""
    scenario = tmp_path / "fmi3.toml"
    scenario.write_text(text)
    assert cli.main(["export-fmu", str(scenario), "-o", str(tmp_path / "all.fmu")]) == 2
    assert ("ft.UInt16_output: an FMI 3.0 UInt16 the FMI 2.0 container cannot expose (leave it out of "
            "[record])") in capsys.readouterr().err
    scenario.write_text(text + '[record]\nvariables = ["ft.Float64*", "ft.Int32_output", "ft.Boolean_output", "d.x"]\n')
    assert cli.main(["export-fmu", str(scenario), "-o", str(tmp_path / "fmi3.fmu")]) == 0
    assert cli.main(["run", str(scenario), "--out", str(tmp_path / "run"), "--no-plots"]) == 0
    ours = read_results(tmp_path / "run" / "results.csv")
    theirs = fmpy.simulate_fmu(tmp_path / "fmi3.fmu", stop_time=1.0, output_interval=0.125)
    names = list(theirs.dtype.names[1:])
    assert {"d.x", "ft.Float64_discrete_output", "ft.Int32_output", "ft.Boolean_output"} <= set(names)
    column, difference = worst(ours, theirs, names)
    print(f"\nFMI 3.0 Reference FMUs in the FMI 2.0 container vs bridgelift run: max relative "
          f"difference {difference:.1e} ({column})")
    assert difference <= ROUND_OFF, column
    causality = {v.name: v.causality for v in fmpy.read_model_description(tmp_path / "fmi3.fmu").modelVariables}
    assert causality["ft.Float64_continuous_input"] == "input" and causality["d.k"] == "parameter"
    assert "ft.UInt8_input" not in causality  # left to the FMU's default


#: A logger that lives as long as the process, for fmpy's native log proxy (see below).
_LIVING_CALLBACKS = fmpy.fmi2.fmi2CallbackFunctions()
_LIVING_CALLBACKS.logger = fmpy.fmi2.fmi2CallbackLoggerTYPE(fmpy.fmi1.printLogMessage)


def _restore_fmpys_logger() -> None:
    """Point fmpy's log proxy at a living logger again.

    fmpy's proxy keeps the last logger given to it in one native global; simulate_fmu(logger=f)
    hands it a ctypes thunk that dies when simulate_fmu returns, and the next FMU that logs
    through fmpy's default callbacks (the oscillator tests' simulate_fmu) then calls freed code
    and the process dies of a segmentation fault.
    """
    fmpy.logging.addLoggerProxy(ctypes.byref(_LIVING_CALLBACKS))


def test_fmpys_builder_types_fmi2_connections_real_which_its_container_cannot_read(tmp_path):
    """Why master/container.py retypes the connections: given the FMUs' own variables, FMPy 0.3.32
    writes "Real" into container.json and the container FMU fails to instantiate. Should FMPy
    fix this, this test fails and the workaround can go."""
    source = reference_fmu(2, "Feedthrough")
    md = fmpy.read_model_description(source)
    variables = {v.name: v for v in md.modelVariables}
    components = []
    for name in ("a", "b"):
        shutil.copyfile(source, tmp_path / f"{name}.fmu")
        components.append(Component(name=name, filename=tmp_path / f"{name}.fmu", modelDescription=md))
    container_md = fmpy.model_description.ModelDescription(
        fmiVersion="2.0", modelName="raw", instantiationToken="{raw}",
        coSimulation=fmpy.model_description.CoSimulation(modelIdentifier="container_fmu",
                                                         fixedInternalStepSize=0.1),
        modelVariables=[fmpy.model_description.ModelVariable(
            name="time", type="Real", causality="independent", variability="continuous")])
    config = Configuration(parallelDoStep=False, modelDescription=container_md, components=components,
                           connections=[Connection(components[0], [variables["Float64_continuous_output"]],
                                                   components[1], [variables["Float64_continuous_input"]])],
                           variableMappings={})
    (tmp_path / "build").mkdir()
    create_container_fmu(config, tmp_path / "build", tmp_path / "raw.fmu")
    json = zipfile.ZipFile(tmp_path / "raw.fmu").read("resources/container.json").decode()
    assert '"variableType": "Real"' in json
    messages = []
    try:
        with pytest.raises(Exception, match="Failed to instantiate model"):
            fmpy.simulate_fmu(tmp_path / "raw.fmu", stop_time=0.2,
                              logger=lambda env, name, status, category, message: messages.append(message))
    finally:
        _restore_fmpys_logger()
    assert any(b"unknown variant `Real`" in m for m in messages), messages
    print("\n" + next(m.decode() for m in messages if b"unknown variant" in m))


REFUSED = """
[simulation]
algorithm = "iterative-jacobi"
step = 1e-3
stop = 1.0
extrapolation = 1
tolerance = 1e-4
[fmus.mechanics]
fmu = "Mechanics"
[fmus.hydraulics]
fmu = "Hydraulics"
substeps = 2
[[connections]]
from = "mechanics.psi"
to = "hydraulics.psi"
[[connections]]
from = "mechanics.psi_dot"
to = "hydraulics.psi_dot"
[[connections]]
from = "hydraulics.F_n"
to = "mechanics.F_n"
[[events]]
time = 0.5
variable = "hydraulics.Q1"
value = 0.0
"""


def test_what_the_container_cannot_carry_is_refused_with_the_reason(tmp_path, capsys, fmu_dir):
    path = tmp_path / "refused.toml"
    path.write_text(REFUSED)
    output = tmp_path / "refused.fmu"
    assert cli.main(["export-fmu", str(path), "-o", str(output), "--fmu-dir", str(fmu_dir)]) == 2
    err = capsys.readouterr().err
    assert "cannot be exported as one FMU" in err
    for reason in ("tolerance = 0.0001: the container has no error control",
                   "algorithm = 'iterative-jacobi': the container cannot repeat a step",
                   "[[events]] (1): the container has no timed events",
                   "substeps (hydraulics): the container steps every FMU with the same step",
                   "extrapolation > 0 (mechanics.psi -> hydraulics.psi, mechanics.psi_dot -> hydraulics.psi_dot, "
                   "hydraulics.F_n -> mechanics.F_n): the container holds every input over a step"):
        assert reason in err
    assert not output.exists()
    # Gauss-Seidel (the default lift's) is refused too: the container's step is Jacobi's.
    assert cli.main(["export-fmu", str(LIFT), "-o", str(output), "--fmu-dir", str(fmu_dir)]) == 2
    assert "algorithm = 'gauss-seidel': the container steps every FMU from the inputs at t" in capsys.readouterr().err
    assert not output.exists()


@pytest.mark.parametrize("output, says", [("/proc/bridgelift/lift.fmu", "cannot write into /proc/bridgelift"),
                                          ("lift.ssp", "the file name must end in .fmu"),
                                          (".", "the file name must end in .fmu")])
def test_an_output_that_cannot_be_written_is_one_line_and_exit_2(output, says, tmp_path, capsys, fmu_dir):
    # An absolute `output` replaces tmp_path.
    assert cli.main(["export-fmu", str(LIFT), "-o", str(tmp_path / output), *flags(fmu_dir)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: -o: ") and says in err and err.count("\n") == 1, err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("how", ['[fmus.d]\ninterface = "model-exchange"\n',
                                 '[[groups]]\nname = "g"\ninstances = ["d"]\n'])
def test_an_instance_the_master_integrates_is_refused(how, tmp_path, capsys):
    """A lone ME instance (no [[groups]]) was exported and ran through co-simulation inside the
    container, another model than `bridgelift run`'s."""
    fmu = reference_fmu(2, "Dahlquist").as_posix()
    path = tmp_path / "me.toml"
    path.write_text(f'[simulation]\nalgorithm = "jacobi"\nstep = 0.125\nstop = 1.0\n'
                    f'[fmus.d]\nfmu = "{fmu}"\n' + how.replace("[fmus.d]\n", ""))
    output = tmp_path / "me.fmu"
    assert cli.main(["export-fmu", str(path), "-o", str(output)]) == 2
    assert "model exchange (d): the container runs co-simulation FMUs only" in capsys.readouterr().err
    assert not output.exists()
