"""FMI 3.0: our models as FMI 3.0 FMUs (fmus/fmi3.py), the master running FMI 3.0 FMUs
(master/fmi3.py) beside FMI 2.0 ones, and the FMI 3.0 Reference FMUs against FMPy."""
from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from bridgelift.fmus import build
from bridgelift.master import runner, scenario
from bridgelift.master.registry import ALGORITHMS
from bridgelift.master.rollback import Snapshot, enable_rollback, missing_state_support
from bridgelift.master.fmi3 import Fmu3Slave, expand_arrays
from bridgelift.master.slaves import open_slave
from conftest import reference_fmu
import builtin_models

ROOT = Path(__file__).resolve().parents[1]
DYADIC_STEP = 2.0 ** -7  # on the integer-nanosecond grid and in binary: both masters step identically
LIFT = {"mechanics": {"k3": 1.0e6, "b3": 2.0e4}, "hydraulics": {"Q1": 4.6e-4}}


@pytest.fixture(scope="session")
def fmi3_fmus(request, tmp_path_factory):
    """name -> Path of every built-in FMU as FMI 3.0, built once (cached like `built_fmus`)."""
    cache = getattr(request.config, "cache", None)
    if cache is not None:
        directory = Path(cache.mkdir(f"bridgelift-fmus-{build.source_hash()[:16]}"))
    else:
        directory = tmp_path_factory.mktemp("fmus")
    return {name: build.ensure_built(name, directory, 3) for name in build.BUILTIN}


def read_csv(path):
    rows = list(csv.reader(open(path)))
    return rows[0], rows[1:]


# --------------------------------------------------------------------------- our FMI 3.0 FMUs

def test_our_fmi3_fmus_pass_fmpy_validate(fmi3_fmus):
    for name, path in fmi3_fmus.items():
        md = fmpy.read_model_description(str(path))
        assert md.fmiVersion == "3.0" and md.coSimulation is not None, name
        assert validate_fmu(str(path)) == [], name


def _description(path):
    """Everything a user of the FMU sees, by variable name (FMI 3.0 types as FMI 2.0 ones)."""
    md = fmpy.read_model_description(str(path))
    fmi2 = {"Float64": "Real", "Int32": "Integer"}
    variables = {v.name: (v.valueReference, fmi2.get(v.type, v.type), v.causality, v.variability,
                          v.initial, v.start, v.unit, v.nominal, v.description)
                 for v in md.modelVariables if v.causality != "independent"}
    outputs = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    initial = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.initialUnknowns}
    units = {u.name: (u.baseUnit.kg, u.baseUnit.m, u.baseUnit.s, u.baseUnit.rad) for u in md.unitDefinitions}
    cs = md.coSimulation
    capabilities = (cs.canGetAndSetFMUstate, cs.canSerializeFMUstate,
                    cs.canHandleVariableCommunicationStepSize, cs.needsExecutionTool)
    de = md.defaultExperiment
    experiment = (de.startTime, de.stopTime, de.tolerance, de.stepSize)
    return md.modelName, variables, outputs, initial, units, capabilities, experiment


def test_fmi3_fmus_have_the_variables_units_parameters_and_defaults_of_the_fmi2_ones(
        built_fmus, fmi3_fmus):
    for name in build.BUILTIN:
        assert _description(fmi3_fmus[name]) == _description(built_fmus[name]), name
    md = fmpy.read_model_description(str(fmi3_fmus["Mechanics"]))
    (time,) = [v for v in md.modelVariables if v.causality == "independent"]
    assert (time.name, time.type, time.unit) == ("time", "Float64", "s")


def test_two_fmi3_builds_are_byte_identical_with_a_token_from_the_content(built_fmus, tmp_path):
    import time
    import uuid

    first = build.build_fmu("Hydraulics", tmp_path / "a", 3).read_bytes()
    time.sleep(1.1)  # a time stamp or a uuid1 would differ now
    assert build.build_fmu("Hydraulics", tmp_path / "b", 3).read_bytes() == first
    token = fmpy.read_model_description(str(tmp_path / "a" / "Hydraulics.fmu")).guid
    assert uuid.UUID(token).version == 5
    assert token != fmpy.read_model_description(str(built_fmus["Hydraulics"])).guid


def test_bridgelift_fmus_builds_fmi3_fmus(tmp_path):
    out = tmp_path / "fmus"
    # This checkout's bridgelift, whatever the environment has installed, from another folder.
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    done = subprocess.run([sys.executable, "-m", "bridgelift.cli", "fmus", "--fmi-version", "3",
                           "--out", str(out)], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert done.returncode == 0, done.stderr
    assert sorted(p.stem for p in out.glob("*.fmu")) == sorted(build.BUILTIN)
    assert {build.fmi_version_of(p) for p in out.glob("*.fmu")} == {3}
    assert "(FMI 3.0)" in done.stdout


def test_fmi3_fmu_runs_in_a_python_without_bridgelift_pythonfmu_or_pythonfmu3(fmi3_fmus, tmp_path):
    # Another host's Python has none of our packages: the FMU brings the model code, pythonfmu
    # and pythonfmu3 in its resources. Only FMPy and what it imports are linked in here.
    import importlib.util

    isolated = tmp_path / "site"
    isolated.mkdir()
    for name in ("fmpy", "attr", "attrs", "numpy", "numpy.libs", "lxml"):
        spec = importlib.util.find_spec(name) if name != "numpy.libs" else None
        folder = (Path(spec.submodule_search_locations[0]) if spec is not None else
                  Path(importlib.util.find_spec("numpy").origin).parents[1] / name)
        if folder.exists():
            (isolated / name).symlink_to(folder)

    def run(python_args, path_line):
        script = (f"import sys; {path_line}import fmpy\n"
                  f"r = fmpy.simulate_fmu({str(fmi3_fmus['Mechanics'])!r}, stop_time=0.1, "
                  f"output_interval=0.05, start_values={{'k3': 1e6}}, output=['psi'])\n"
                  f"print(repr(float(r['psi'][-1])), sys.modules['pythonfmu3'].__file__, "
                  f"sys.modules['pythonfmu'].__file__)")
        done = subprocess.run([sys.executable, *python_args, "-c", script], capture_output=True,
                              text=True, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        return done.stdout.split()[-3:]

    psi, pythonfmu3_file, pythonfmu_file = run(["-S"], f"sys.path.append({str(isolated)!r}); ")
    assert "resources" in pythonfmu3_file and "resources" in pythonfmu_file
    # The same run in a Python with everything installed, also in a process of its own:
    # unloading pythonfmu3's library after simulate_fmu has been seen to corrupt the heap of
    # a process that had loaded other FMUs before, an abort that takes the whole test run down.
    here = run([], "")[0]
    assert float(psi) == float(here) != 2.512  # the block has moved, in both


# --------------------------------------------------------------------------- the lift

def _lift(tmp_path, versions, stop=1.0, algorithm="gauss-seidel", fmu_dir=None):
    """results.csv rows of the default lift with Mechanics and Hydraulics of FMI `versions`."""
    text = (ROOT / "scenarios" / "tmm3m_lift.toml").read_text()
    text = text.replace('fmu = "Mechanics"\n', f'fmu = "Mechanics"\nfmi_version = {versions[0]}\n')
    text = text.replace('fmu = "Hydraulics"\n', f'fmu = "Hydraulics"\nfmi_version = {versions[1]}\n')
    path = tmp_path / f"lift{versions[0]}{versions[1]}.toml"
    path.write_text(text)
    sc = builtin_models.load(path, stop=stop, algorithm=algorithm, fmu_dir=fmu_dir)
    out = tmp_path / f"out{versions[0]}{versions[1]}{algorithm}"
    result = runner.run_scenario(sc, out)
    assert result.ok, result.reason
    return read_csv(out / "results.csv")


@pytest.mark.parametrize("algorithm", sorted(ALGORITHMS))
def test_fmi3_and_mixed_lift_equal_the_fmi2_lift_bit_for_bit(built_fmus, fmi3_fmus, tmp_path, algorithm):
    fmu_dir = built_fmus["Mechanics"].parent  # FMI 3.0 builds live in its fmi3/ subfolder
    fmi2 = _lift(tmp_path, (2, 2), algorithm=algorithm, fmu_dir=fmu_dir)
    assert len(fmi2[1]) == 1001
    assert _lift(tmp_path, (3, 3), algorithm=algorithm, fmu_dir=fmu_dir) == fmi2
    assert _lift(tmp_path, (3, 2), algorithm=algorithm, fmu_dir=fmu_dir) == fmi2


def test_shipped_fmi3_scenarios_load_with_their_versions(built_fmus, fmi3_fmus):
    fmu_dir = built_fmus["Mechanics"].parent
    for file, versions in (("tmm3m_lift_fmi3.toml", ("3.0", "3.0")),
                           ("tmm3m_lift_mixed_fmi.toml", ("3.0", "2.0"))):
        sc = builtin_models.load(ROOT / "scenarios" / file, fmu_dir=fmu_dir)
        assert tuple(sc.instances[n].model_description.fmiVersion
                     for n in ("mechanics", "hydraulics")) == versions, file
        assert sc.connections == builtin_models.load(ROOT / "scenarios" / "tmm3m_lift.toml",
                                               fmu_dir=fmu_dir).connections


def test_mixed_lift_travels_as_ssp_and_runs_the_same(built_fmus, fmi3_fmus, tmp_path):
    from bridgelift import cli

    mixed = ROOT / "scenarios" / "tmm3m_lift_mixed_fmi.toml"
    fmu_dir = built_fmus["Mechanics"].parent
    archive = tmp_path / "mixed.ssp"
    assert cli.main(["export-ssp", str(mixed), "-o", str(archive), "--stop", "0.5",
                     "--fmu-dir", str(fmu_dir)]) == 0
    sc = builtin_models.load(archive)
    assert [sc.instances[n].model_description.fmiVersion for n in ("mechanics", "hydraulics")] \
        == ["3.0", "2.0"]
    assert runner.run_scenario(sc, tmp_path / "ssp").ok
    assert runner.run_scenario(builtin_models.load(mixed, stop=0.5, fmu_dir=fmu_dir), tmp_path / "toml").ok
    assert (tmp_path / "ssp" / "results.csv").read_bytes() == \
        (tmp_path / "toml" / "results.csv").read_bytes()


def test_fmi3_only_types_travel_in_ssp_as_real_and_integer_values(tmp_path, capsys):
    from bridgelift import cli

    feedthrough = reference_fmu(3, "Feedthrough")
    start = {"Float32_continuous_input": 1.5, "Int8_input": -3, "UInt64_input": 7,
             "Float64_continuous_input": 2.5}
    path = _scenario(tmp_path, {"a": {"fmu": str(feedthrough)}},
                     "[fmus.a.start]\n" + "".join(f"{k} = {v!r}\n" for k, v in start.items()))
    archive = tmp_path / "ft.ssp"
    assert cli.main(["export-ssp", str(path), "-o", str(archive)]) == 0
    assert builtin_models.load(archive).instances["a"].start == start
    path.write_text(path.read_text().replace("UInt64_input = 7", "UInt64_input = 5000000000"))
    assert cli.main(["export-ssp", str(path), "-o", str(tmp_path / "big.ssp")]) == 2
    assert ("UInt64_input = 5000000000: an SSP 1.0 Integer has 32 bits; this UInt64 value cannot "
            "travel in an .ssp") in capsys.readouterr().err
    assert not (tmp_path / "big.ssp").exists()


def test_fmi3_state_save_and_restore_is_bit_exact(fmi3_fmus):
    slaves = {n: open_slave(fmi3_fmus[m], n) for n, m in (("mechanics", "Mechanics"),
                                                          ("hydraulics", "Hydraulics"))}
    assert all(isinstance(s, Fmu3Slave) for s in slaves.values())
    assert missing_state_support(slaves) == []
    algorithm = ALGORITHMS["gauss-seidel"](slaves, builtin_models.load(
        ROOT / "scenarios" / "tmm3m_lift_fmi3.toml", fmu_dir=fmi3_fmus["Mechanics"].parent.parent
    ).master_connections(), None, 1)
    enable_rollback(slaves)
    try:
        for name, values in LIFT.items():
            for k, v in values.items():
                slaves[name].set(k, v)
        for s in slaves.values():
            s.setup(0.0)
            s.enter_initialization_mode()
        algorithm.initialize(0.0)
        for s in slaves.values():
            s.exit_initialization_mode()
        algorithm.initialize(0.0)
        h = 1e-3
        for n in range(200):
            algorithm.step(n * h, h)
        snapshot = Snapshot(slaves, algorithm)
        outputs = [("mechanics", "psi"), ("mechanics", "W_psi"), ("hydraulics", "p1"),
                   ("hydraulics", "F_n")]

        def run_on():
            for n in range(200, 400):
                algorithm.step(n * h, h)
            return [slaves[i].get(v) for i, v in outputs]

        first = run_on()
        snapshot.restore()
        second = run_on()
        snapshot.restore()
        third = run_on()
        snapshot.free()
        assert first == second == third
        assert first[0] < 2.512  # the block has moved since the snapshot
    finally:
        for s in slaves.values():
            s.free()


def test_fmi3_state_serializes_and_deserializes_bit_exactly(fmi3_fmus):
    # canSerializeFMUState: the state travels as JSON, whose floats round-trip exactly.
    md = fmpy.read_model_description(str(fmi3_fmus["Hydraulics"]))
    assert md.coSimulation.canSerializeFMUstate
    unzipped = fmpy.extract(str(fmi3_fmus["Hydraulics"]))
    fmu = fmpy.fmi3.FMU3Slave(guid=md.guid, unzipDirectory=unzipped,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="h")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.instantiate()
    try:
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.setFloat64([vr["psi"], vr["psi_dot"]], [2.5, -0.05])
        for n in range(50):
            fmu.doStep(n * 1e-3, 1e-3)
        blob = fmu.serializeFMUState(fmu.getFMUState())
        for n in range(50, 100):
            fmu.doStep(n * 1e-3, 1e-3)
        expected = fmu.getFloat64([vr["p1"], vr["W_n"], vr["F_n"]])
        fmu.setFMUState(fmu.deserializeFMUState(blob))
        for n in range(50, 100):
            fmu.doStep(n * 1e-3, 1e-3)
        assert fmu.getFloat64([vr["p1"], vr["W_n"], vr["F_n"]]) == expected
    finally:
        fmu.terminate()
        fmu.freeInstance()


def test_fixed_parameter_set_after_initialization_fails_with_the_models_message(fmi3_fmus):
    with open_slave(fmi3_fmus["Mechanics"], "m") as m:
        m.setup(0.0)
        m.enter_initialization_mode()
        m.exit_initialization_mode()
        with pytest.raises(Exception, match=r"m: fmi3SetFloat64 returned fmi3(Error|Fatal).*k3 is a fixed parameter"):
            m.set("k3", 1e6)


# --------------------------------------------------------------------------- scenario check

def _scenario(tmp_path, fmus, extra=""):
    lines = ["[simulation]", f"step = {DYADIC_STEP!r}", "stop = 1.0"]
    for name, spec in fmus.items():
        lines += [f"[fmus.{name}]"] + [f"{k} = {v!r}".replace("'", '"') for k, v in spec.items()]
    path = tmp_path / "s.toml"
    path.write_text("\n".join(lines) + "\n" + extra)
    return path


def _problems(path):
    with pytest.raises(scenario.ScenarioError) as info:
        builtin_models.load(path)
    return info.value.problems


def test_fmi_version_key_is_checked(built_fmus, tmp_path):
    assert _problems(_scenario(tmp_path, {"m": {"fmu": "Mechanics", "fmi_version": 4}})) == [
        "[fmus.m] fmi_version: expected 2 or 3, got 4"]
    (problem,) = _problems(_scenario(tmp_path, {"m": {"fmu": str(built_fmus["Mechanics"]),
                                                      "fmi_version": 3}}))
    assert problem.startswith("[fmus.m] fmu: ") and problem.endswith(
        "is FMI 2.0; fmi_version = 3 expects FMI 3.0")


@pytest.mark.parametrize("name, message", [
    ("Clocks", "is FMI 3.0 and it offers Scheduled Execution but not Co-Simulation or Model "
               "Exchange; Scheduled Execution is not supported; clocks (and the event mode they "
               "need) are not supported: inClock1, inClock2, inClock3, outClock"),
])
def test_unsupported_fmi3_features_are_refused_by_name(tmp_path, name, message):
    path = reference_fmu(3, name)
    (problem,) = _problems(_scenario(tmp_path, {"x": {"fmu": str(path)}}))
    assert problem.startswith(f"[fmus.x] fmu: {path} {message}")
    with pytest.raises(ValueError, match="not supported"):
        Fmu3Slave(path, "x")


def test_fmi2_and_fmi3_ends_connect_by_the_ssp_rule(tmp_path):
    fmus = {"a": {"fmu": str(reference_fmu(3, "Feedthrough"))},
            "b": {"fmu": str(reference_fmu(2, "Feedthrough"))},
            "c": {"fmu": str(reference_fmu(3, "Feedthrough"))}}
    ok = ('[[connections]]\nfrom = "a.Float64_continuous_output"\nto = "b.Float64_continuous_input"\n'
          '[[connections]]\nfrom = "b.Int32_output"\nto = "c.Int32_input"\n'
          '[[connections]]\nfrom = "a.Float32_continuous_output"\nto = "c.Float32_continuous_input"\n'
          '[fmus.a.start]\nFloat64_continuous_input = 2.5\nFloat32_continuous_input = 1.5\n'
          '[fmus.b.start]\nInt32_input = -7\n'
          '[record]\nvariables = ["b.Float64_continuous_output", "c.Int32_output", '
          '"c.Float32_continuous_output"]\n')
    path = _scenario(tmp_path, fmus, ok)
    assert len(builtin_models.load(path).connections) == 3
    result = runner.run_scenario(builtin_models.load(path), tmp_path / "out")
    assert result.ok, result.reason
    header, rows = read_csv(tmp_path / "out" / "results.csv")
    assert header[1:] == ["b.Float64_continuous_output", "c.Int32_output", "c.Float32_continuous_output"]
    assert rows[-1][1:] == ["2.5", "-7", "1.5"]  # across the FMI 2.0 / 3.0 ends, as set
    bad = ('[[connections]]\nfrom = "a.Float32_continuous_output"\nto = "b.Float64_continuous_input"\n'
           '[[connections]]\nfrom = "a.Int64_output"\nto = "b.Int32_input"\n')
    assert _problems(_scenario(tmp_path, fmus, bad)) == [
        "[[connections]] #1: 'a.Float32_continuous_output' is Float32 but 'b.Float64_continuous_input' is Real",
        "[[connections]] #2: 'a.Int64_output' is Int64 but 'b.Int32_input' is Integer"]


def test_array_elements_are_variables_and_arrays_are_written_whole():
    with Fmu3Slave(reference_fmu(3, "StateSpace"), "s") as s:
        assert [n for n in s.variables if n.startswith("A[")] == [
            f"A[{i},{j}]" for i in (1, 2, 3) for j in (1, 2, 3)]
        assert s.feedthrough["y[2]"] == {"u[1]", "u[2]", "u[3]"}
        s.setup(0.0)
        s.set("A[1,1]", -2.0)
        s.set("D[2,2]", 0.5)  # D [1 0 0; 0 0.5 0; 0 0 1]
        s.enter_initialization_mode()
        s.exit_initialization_mode()
        inputs = s.real_refs(["u[3]", "u[1]"])
        s.set_reals(inputs, [30.0, 10.0])  # u[2] keeps its start value 2
        y = s.real_refs(["y[1]", "y[2]", "y[3]"])
        assert s.get_reals(y) == [10.0, 1.0, 30.0]  # x0 = 0: y = D u
        assert [s.get(f"u[{i}]") for i in (1, 2, 3)] == [10.0, 2.0, 30.0]
        assert s.get("A[1,1]") == -2.0 and s.get("A[2,2]") == 1.0


def test_every_fmi3_type_round_trips_through_fmu3slave():
    values = {"Float32_continuous": 1.5, "Float64_continuous": -2.25, "Int8": -7, "UInt8": 200,
              "Int16": -30000, "UInt16": 60000, "Int32": -2_000_000_000, "UInt32": 4_000_000_000,
              "Int64": -2 ** 62, "UInt64": 2 ** 63 + 5, "Boolean": True, "String": "grüß dich",
              "Enumeration": 2}
    with Fmu3Slave(reference_fmu(3, "Feedthrough"), "f") as f:
        assert f.variable("Float64_continuous_input").type == "Real"
        assert f.variable("Int32_input").type == "Integer"
        assert f.variable("UInt64_input").type == "UInt64"
        assert "Binary_input" not in f.variables  # the master cannot read or write Binary
        f.setup(0.0)
        f.enter_initialization_mode()
        f.exit_initialization_mode()
        for kind, value in values.items():
            f.set(f"{kind}_input", value)
        f.do_step(0.0, 0.5)
        got = {kind: f.get(f"{kind}_output") for kind in values}
        assert got == values
        handle = f.value_refs([f"{kind}_input" for kind in values])
        f.set_values(handle, [v if isinstance(v, (bool, str)) else v // 2 if isinstance(v, int) else v * 2
                              for v in values.values()])
        f.do_step(0.5, 0.5)
        assert f.get_values(f.value_refs([f"{kind}_output" for kind in values])) == f.get_values(handle)


# --------------------------------------------------------------------------- Reference FMUs

def _reference_run(tmp_path, name, stop, start=0.0):
    """(our results.csv rows, FMPy's simulate_fmu result) at DYADIC_STEP, every recordable output."""
    path = reference_fmu(3, name)
    md = fmpy.read_model_description(str(path))
    elements = expand_arrays(md)  # our columns: y[1], y[2], ...; FMPy's: y with 3 values
    # Strings are compared as numbers below, and the master cannot read Binary.
    recorded = [v.name for v in md.modelVariables if v.causality == "output"
                and v.type not in ("String", "Binary")]
    toml = _scenario(tmp_path, {"x": {"fmu": str(path)}},
                     "[record]\nvariables = [" + ", ".join(f'"x.{v}"' for v in recorded) + "]\n")
    text = toml.read_text().replace("stop = 1.0", f"stop = {stop!r}\nstart = {start!r}")
    toml.write_text(text)
    out = tmp_path / "out"
    result = runner.run_scenario(builtin_models.load(toml), out)
    header, rows = read_csv(out / "results.csv")
    theirs = fmpy.simulate_fmu(str(path), start_time=start, stop_time=stop,
                               output_interval=DYADIC_STEP,
                               output=list(dict.fromkeys(v.split("[")[0] for v in recorded)))
    assert header == ["time"] + [f"x.{v}" for v in recorded]
    ours = np.array([[float(x == "True") if x in ("True", "False") else float(x) for x in row]
                     for row in rows])

    def column(v):  # FMPy orders its columns as the model description does
        if v in elements:
            return theirs[v.split("[")[0]].reshape(len(theirs), -1)[:, elements[v].offset].astype(float)
        return theirs[v].astype(float)

    return result, ours, np.column_stack([column(v) for v in ["time"] + recorded])


@pytest.mark.parametrize("name, stop", [("BouncingBall", 3.0), ("Dahlquist", 10.0),
                                        ("VanDerPol", 20.0), ("Feedthrough", 2.0),
                                        ("Resource", 1.0), ("Roberts", 1.0),
                                        ("StateSpace", 5.0)])
def test_reference_fmus_agree_with_fmpy_simulate_fmu_exactly(tmp_path, name, stop):
    result, ours, theirs = _reference_run(tmp_path, name, stop)
    assert result.ok, result.reason
    assert ours.shape == theirs.shape and ours.shape[0] == round(stop / DYADIC_STEP) + 1
    assert np.max(np.abs(ours - theirs)) == 0.0


def test_roberts_agrees_with_fmpy_from_its_default_start_time(tmp_path):
    # Roberts' DefaultExperiment starts at 1e-5 s, which is not binary: FMPy's points
    # start + n h and ours (integer nanoseconds) differ by an ulp, and the stiff system's
    # adaptive internal solver turns that into 4.0e-8 (measured) on values of order 1.
    result, ours, theirs = _reference_run(tmp_path, "Roberts", 1.0, start=1e-5)
    assert result.ok, result.reason
    assert ours.shape == theirs.shape
    assert np.max(np.abs(ours[:, 0] - theirs[:, 0])) < 1e-15
    assert np.max(np.abs(ours[:, 1:] - theirs[:, 1:])) < 1e-6


def test_stair_requests_termination_and_agrees_with_fmpy_until_then(tmp_path):
    result, ours, theirs = _reference_run(tmp_path, "Stair", 10.0)
    assert result.status == "terminated" and result.t_end == pytest.approx(9.0, abs=DYADIC_STEP)
    assert "x requested termination at t=9 s (fmi3DoStep returned terminateSimulation = true)" \
        in result.reason
    # FMPy records the point where the FMU stopped as well; the rows before it are the same.
    assert theirs.shape[0] == ours.shape[0] + 1
    assert np.max(np.abs(ours - theirs[:-1])) == 0.0


# --------------------------------------------------------------------------- Ecos

@pytest.mark.parametrize("file", ["tmm3m_lift_fmi3.toml", "tmm3m_lift_mixed_fmi.toml"])
def test_ecos_runs_our_fmi3_lift_like_our_master(built_fmus, fmi3_fmus, file):
    from test_interop import ecospy, run_ecos_scenario, run_ours

    from bridgelift.master.algorithms import JacobiLibcosimOrder

    eco = ecospy()
    fmu_dir = built_fmus["Mechanics"].parent
    theirs = run_ecos_scenario(eco, builtin_models.load(ROOT / "scenarios" / file, stop=1.0, fmu_dir=fmu_dir))
    # Ours with the FMI 2.0 FMUs, which give the same numbers as the FMI 3.0 ones.
    _, ours = run_ours(builtin_models.load(ROOT / "scenarios" / "tmm3m_lift.toml", stop=1.0, fmu_dir=fmu_dir),
                       JacobiLibcosimOrder)
    assert len(theirs) >= 999  # Ecos sums its steps: it may stop one step short
    assert float(np.max(np.abs(theirs - ours[("mechanics", "psi")][1:len(theirs) + 1]))) == 0.0
