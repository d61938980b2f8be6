"""The two-mass oscillator's C FMUs (fmus/c/, fmus/cbuild.py): their model descriptions, each
FMU alone (ME with CVode, CS) against its exact solution, their FMU state, the builder's cache,
and the coupled scenario run by the master against `fmus.oscillator.analytic`."""
import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from bridgelift import api
from bridgelift.catalogue import BUILTIN
from bridgelift.cli import main
from bridgelift.fmus import build, cbuild, oscillator
from bridgelift.master import loader
from bridgelift.master.scenario import ScenarioError

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "two_mass_oscillator.toml"
#: results.csv column -> key of oscillator.analytic
COLUMNS = {"mass1.x1": "x1", "mass1.v1": "v1", "mass2.x2": "x2", "mass2.v2": "v2", "mass2.F": "F"}


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory):
    """A folder with both C FMUs built."""
    directory = tmp_path_factory.mktemp("cfmus")
    for name in cbuild.C_FMUS:
        cbuild.ensure_built(name, directory)
    return directory


@pytest.mark.parametrize("name", cbuild.C_FMUS)
def test_model_description_is_valid_and_declares_what_the_master_needs(fmu_dir, name):
    fmu = fmu_dir / f"{name}.fmu"
    assert validate_fmu(str(fmu)) == []
    md = fmpy.read_model_description(str(fmu), validate=True)
    assert md.modelExchange is not None and md.coSimulation is not None
    assert md.modelExchange.canGetAndSetFMUstate and md.coSimulation.canGetAndSetFMUstate
    assert md.numberOfEventIndicators == 0 and len(md.derivatives) == 2
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["F"] == "N" and units[oscillator.PARAMETERS[name][0]] == "kg"
    outputs = {o.variable.name: sorted(d.name for d in o.dependencies) for o in md.outputs}
    if name == "Oscillator1":
        assert outputs == {"x1": [], "v1": []}
    else:  # F has direct feedthrough from the inputs x1, v1 and depends on the states
        assert outputs == {"x2": [], "v2": [], "F": ["v1", "v2", "x1", "x2"]}
    parameters = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    assert parameters == {k: oscillator.DEFAULTS[k] for k in oscillator.PARAMETERS[name]}


#: Largest difference from the exact solution over 5 s, measured: ME (FMPy's CVode, rtol 1e-10)
#: 4.3e-8 m/s on the states and 2.8e-7 N on F; CS (RK4 at 1e-3 s) 7.4e-11 m/s and 4.8e-10 N.
#: The bounds are several times those.
BOUNDS = {"ModelExchange": 2e-6, "CoSimulation": 5e-9}


@pytest.mark.parametrize("fmi_type", BOUNDS)
@pytest.mark.parametrize("name, inputs, parameters", [
    ("Oscillator1", {"F": 1.0}, {"x1_0": 0.2, "d1": 0.5}),  # equilibrium x1 = 0.1 m
    ("Oscillator2", {"x1": 0.05, "v1": 0.2}, {"v2_0": -0.3, "c12": 50.0}),
])
def test_fmu_alone_matches_its_exact_solution(fmu_dir, name, inputs, parameters, fmi_type):
    options = {"solver": "CVode", "relative_tolerance": 1e-10} if fmi_type == "ModelExchange" else {}
    result = fmpy.simulate_fmu(str(fmu_dir / f"{name}.fmu"), fmi_type=fmi_type, stop_time=5.0,
                               output_interval=1e-2, start_values={**inputs, **parameters}, **options)
    exact = oscillator.alone(name, result["time"], inputs, **parameters)
    assert len(result) == 501
    for variable, values in exact.items():
        assert np.max(np.abs(result[variable] - values)) < BOUNDS[fmi_type], variable


def test_cs_fmu_state_restores_and_serializes(fmu_dir):
    fmu = fmu_dir / "Oscillator1.fmu"
    md = fmpy.read_model_description(str(fmu))
    unzipped = fmpy.extract(str(fmu))
    try:
        slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="Oscillator1",
                          instanceName="mass1")
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        x1 = [v.valueReference for v in md.modelVariables if v.name == "x1"]
        slave.doStep(0.0, 0.25)
        state = slave.getFMUstate()
        serialized = slave.serializeFMUstate(state)
        slave.doStep(0.25, 0.25)
        at_half = slave.getReal(x1)
        slave.setFMUstate(state)
        slave.doStep(0.25, 0.25)
        assert slave.getReal(x1) == at_half
        slave.doStep(0.5, 0.5)
        slave.setFMUstate(slave.deSerializeFMUstate(serialized))
        slave.doStep(0.25, 0.25)
        assert slave.getReal(x1) == at_half
        assert at_half[0] == pytest.approx(oscillator.alone("Oscillator1", 0.5, {})["x1"][0], abs=1e-10)
        slave.freeFMUstate(state)
        slave.terminate()
        slave.freeInstance()
    finally:
        shutil.rmtree(unzipped, ignore_errors=True)


def test_fmu_refuses_a_mass_of_zero_when_initialization_ends(fmu_dir):
    with pytest.raises(Exception, match="fmi2ExitInitializationMode"):
        fmpy.simulate_fmu(str(fmu_dir / "Oscillator2.fmu"), stop_time=0.1, start_values={"m2": 0.0})


def test_builder_caches_by_sources_and_rebuilds_when_they_change(tmp_path, monkeypatch):
    first = cbuild.ensure_built("Oscillator1", tmp_path)
    stamp, original = first.stat().st_mtime_ns, fmpy.read_model_description(str(first)).guid
    assert cbuild.ensure_built("Oscillator1", tmp_path).stat().st_mtime_ns == stamp
    with zipfile.ZipFile(first) as zf:
        assert sorted(zf.namelist()) == ["binaries/linux64/Oscillator1.so", "modelDescription.xml",
                                         "sources/Oscillator1.c", "sources/fmi2_common.c", "sources/model.h"]
    sources = tmp_path / "c"
    shutil.copytree(cbuild.SOURCE_DIR, sources)
    (sources / "Oscillator1.c").write_text((sources / "Oscillator1.c").read_text() + "\n/* changed */\n")
    monkeypatch.setattr(cbuild, "SOURCE_DIR", sources)
    rebuilt = fmpy.read_model_description(str(cbuild.ensure_built("Oscillator1", tmp_path))).guid
    assert rebuilt == cbuild.guid("Oscillator1") != original


def test_pythonfmu_fmus_do_not_carry_the_c_builder_or_the_exact_solution():
    # oscillator.py imports numpy and scipy, which an FMU's embedded copy may not.
    rels = {rel for rel, _ in build.source_files()}
    assert "fmus/base.py" in rels and not {"fmus/cbuild.py", "fmus/oscillator.py"} & rels


def test_builder_says_gcc_is_missing_and_keeps_using_a_current_fmu(tmp_path, fmu_dir, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(cbuild.BuildError, match="gcc not found on PATH"):
        cbuild.ensure_built("Oscillator2", tmp_path)
    assert cbuild.ensure_built("Oscillator2", fmu_dir) == fmu_dir / "Oscillator2.fmu"


def test_catalogue_checks_the_oscillators_parameters_and_inputs(tmp_path, fmu_dir):
    text = SCENARIO.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("m1 = 1.0", "m1 = 0.0").replace("c12 = 100.0", "c12 = -1.0"))
    with pytest.raises(ScenarioError) as err:
        loader.load(bad, fmu_dir, catalogue=BUILTIN)
    assert "[fmus.mass1.parameters] m1: 0.0 kg; expected a mass > 0 kg" in str(err.value)
    assert "[fmus.mass2.parameters] c12: -1.0 N/m; expected a stiffness >= 0" in str(err.value)
    alone = tmp_path / "alone.toml"
    alone.write_text(text.split("[[connections]]")[0])
    sc = loader.load(alone, fmu_dir, catalogue=BUILTIN)  # an unconnected input holds its start 0
    assert "input mass1.F is not connected: it holds its start value 0.0 N for the whole run" in sc.warnings
    fmi3 = tmp_path / "fmi3.toml"
    fmi3.write_text(text.replace('fmu = "Oscillator1"', 'fmu = "Oscillator1"\nfmi_version = 3'))
    with pytest.raises(ScenarioError, match="Oscillator1 is an FMI 2.0 FMU only"):
        loader.load(fmi3, fmu_dir, catalogue=BUILTIN)


def _max_errors(data):
    exact = oscillator.analytic(data["time"])
    return {c: float(np.max(np.abs(data[c] - exact[k]))) for c, k in COLUMNS.items()}


def test_coupled_scenario_converges_to_the_analytic_solution(fmu_dir):
    # Gauss-Seidel with inputs held (extrapolation 0) is first order in the step. Measured
    # over 10 s: |x1 - x1_exact| <= 4.15e-3 m at 1e-3 s, 2.01e-3 m at 5e-4 s, 3.9e-4 m at
    # 1e-4 s (amplitude 0.1 m); F within 4.7e-2, 2.3e-2, 4.7e-3 N.
    coarse = _max_errors(api.simulate(SCENARIO, step=1e-3, fmu_dir=fmu_dir).data)
    fine = _max_errors(api.simulate(SCENARIO, step=5e-4, fmu_dir=fmu_dir).data)
    assert fine["mass1.x1"] < 2.2e-3 and fine["mass2.x2"] < 2.2e-3 and fine["mass2.F"] < 2.5e-2
    for column in COLUMNS:
        assert 1.8 < coarse[column] / fine[column] < 2.2, column
    # Quadratic extrapolation of the inputs: 3.3e-6 m and 2.9e-4 N at 1e-3 s, measured.
    extrapolated = _max_errors(api.simulate(SCENARIO, step=1e-3, extrapolation=2, fmu_dir=fmu_dir).data)
    assert extrapolated["mass1.x1"] < 1e-5 and extrapolated["mass2.F"] < 1e-3


def test_cli_runs_the_scenario_without_the_bridges_figures_or_monitors(tmp_path, fmu_dir, capsys):
    out = tmp_path / "run"
    assert main(["run", str(SCENARIO), "--out", str(out), "--fmu-dir", str(fmu_dir), "--stop", "1"]) == 0
    err = capsys.readouterr().err
    assert "completed: 1000 steps" in err and "warning" not in err
    assert sorted(p.name for p in out.iterdir()) == ["results.csv", "summary.json"]
    assert (out / "results.csv").read_text().splitlines()[0] == "time," + ",".join(COLUMNS)


def test_a_c_host_runs_the_cs_fmu_without_python(fmu_dir, tmp_path):
    # tests/c_host/fmi2_host.c: a process that is not Python loads the binary as any tool would.
    host = tmp_path / "fmi2_host"
    subprocess.run(["gcc", "-O2", "-I", str(cbuild.INCLUDE_DIR), "-o", str(host),
                    str(Path(__file__).resolve().parent / "c_host" / "fmi2_host.c"), "-ldl"], check=True)
    fmu = fmu_dir / "Oscillator1.fmu"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(tmp_path / "unzipped")
    md = fmpy.read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    done = subprocess.run([str(host), str(tmp_path / "unzipped"), "Oscillator1", md.guid, "2000000", "500",
                           str(vr["x1"]), f"{vr['F']}=1.5", f"{vr['x1_0']}=-0.05"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    t, x1 = np.array([[float(x) for x in line.split()] for line in done.stdout.splitlines()]).T
    assert len(t) == 501 and t[-1] == pytest.approx(1.0)
    exact = oscillator.alone("Oscillator1", t, {"F": 1.5}, x1_0=-0.05)["x1"]
    assert np.max(np.abs(x1 - exact)) < 1e-10  # RK4 at 1e-3 s: 2.9e-13 measured
