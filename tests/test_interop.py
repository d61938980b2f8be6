"""Our FMUs in other FMI tools, and SSP: libcosim, Ecos, FMPy's simulate_fmu, SSP export and import,
and a host process that is not Python. docs/interop.md has the table and the figures.

The figures the tests measure are printed: `python -m pytest tests/test_interop.py -s -q`.
"""
import math
import os
import shlex
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

from bridgelift import cli, parameters
from bridgelift.master import runner, scenario, ssp
from bridgelift.master.timegrid import TimeGrid
from bridgelift.master.algorithms import Connection, JacobiLibcosimOrder
from bridgelift.master.execution import Execution
from bridgelift.master.resultsfile import read_results
from bridgelift.master.fmi2 import FmuSlave

from test_master import Memory
import builtin_models
from bridgelift.master import ssp_writer

REPO = Path(__file__).resolve().parents[1]
LIFT = REPO / "scenarios" / "tmm3m_lift.toml"
STOP = 3.0
"""Stop time [s] of the coupled runs: the chassis transient (where couplings differ most) and a
second of lift."""
DYADIC_STEP = 2.0 ** -9
"""1.953125 ms: a whole number of nanoseconds whose multiples are exact doubles, so that FMPy's
`n * h` and our integer-nanosecond clock give every fmi2DoStep the same t and h."""


# --------------------------------------------------------------------------- helpers

def run_ours(sc, algorithm, columns=(("mechanics", "psi"),)):
    """(times, {column: values}) of scenario `sc` run by our master with `algorithm`."""
    slaves = {n: FmuSlave(i.fmu, n) for n, i in sc.instances.items()}
    memory = Memory(columns)
    execution = Execution(slaves, [Connection(*c) for c in sc.connections], algorithm=algorithm,
                          grid=TimeGrid.from_seconds(sc.start, sc.step, sc.stop), order=sc.order,
                          parameters={n: i.parameters for n, i in sc.instances.items()},
                          start_values={n: i.start for n, i in sc.instances.items()},
                          events=[], observers=[memory])
    result = execution.run()
    assert result.ok, result.reason
    return memory.times, {c: np.array([row[k] for row in memory.rows]) for k, c in enumerate(columns)}


def libcosim():
    """libcosimpy's modules, with libcosim's logging at warnings (it logs every call at debug)."""
    pytest.importorskip("libcosimpy")
    from libcosimpy import CosimLogging
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    CosimLogging.log_output_level(CosimLogging.CosimLogLevel.WARNING)
    return CosimExecution, CosimObserver, CosimLocalSlave, CosimVariableType


def simulate_libcosim(execution, stop, step, observe=("mechanics", "psi"), read_back=()):
    """Run a libcosim execution to `stop` [s]; (times [s], values of `observe` at points 1..n, read_back values).

    `read_back` lists (instance, variable) whose last values libcosim holds after the run
    (to see that it applied the parameters). Samples are read from step 1: libcosimpy 0.0.6
    trims as many samples as it finds step numbers equal to 0, so a read from step 0 loses one.
    """
    _, CosimObserver, _, CosimVariableType = libcosim()
    index = {}
    for info in execution.slave_infos():
        index[info.name.decode()] = info.index
    refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
            for name, i in index.items()}
    n_steps = round(stop / step)
    series = CosimObserver.create_time_series(buffer_size=n_steps + 1)
    last = CosimObserver.create_last_value()
    assert execution.add_observer(series) and execution.add_observer(last)
    inst, var = observe
    assert series.start_time_series(index[inst], refs[inst][var], CosimVariableType.REAL)
    assert execution.simulate_until(round(stop * 1e9))
    times, steps, values = series.time_series_real_samples(index[inst], refs[inst][var], from_step=1,
                                                           sample_count=n_steps)
    assert list(steps) == list(range(1, n_steps + 1))
    back = [last.last_real_values(index[i], [refs[i][v]])[0] for i, v in read_back]
    return [t / 1e9 for t in times], np.array(values), back


def fmu_dir(built_fmus):
    return built_fmus["Mechanics"].parent


# --------------------------------------------------------------------------- libcosim

@pytest.fixture(scope="module")
def lift_jacobi(built_fmus):
    """The default scenario to STOP, Jacobi."""
    return builtin_models.load(LIFT, stop=STOP, algorithm="jacobi", fmu_dir=fmu_dir(built_fmus))


@pytest.fixture(scope="module")
def libcosim_by_api(lift_jacobi):
    """libcosim (its default fixed-step algorithm) on our two FMUs, connected by name through its API."""
    CosimExecution, _, CosimLocalSlave, _ = libcosim()
    sc = lift_jacobi
    execution = CosimExecution.from_step_size(round(sc.step * 1e9))
    local, index = [], {}
    for name, inst in sc.instances.items():
        local.append(CosimLocalSlave(str(inst.fmu), name))
        index[name] = execution.add_local_slave(local[-1])
        assert index[name] >= 0
    refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
            for name, i in index.items()}
    for name, inst in sc.instances.items():
        for var, value in inst.parameters.items():
            assert execution.real_initial_value(index[name], refs[name][var], value)
    for si, sv, di, dv in sc.connections:
        assert execution.connect_real_variables(index[si], refs[si][sv], index[di], refs[di][dv]) == 0
    times, psi, _ = simulate_libcosim(execution, sc.stop, sc.step)
    return times, psi


@pytest.fixture(scope="module")
def ours_libcosim_order(lift_jacobi):
    return run_ours(lift_jacobi, JacobiLibcosimOrder)


def test_libcosim_agrees_with_jacobi_in_libcosims_exchange_order(lift_jacobi, libcosim_by_api,
                                                                ours_libcosim_order):
    t_lc, psi_lc = libcosim_by_api
    t, ours = ours_libcosim_order
    psi = ours[("mechanics", "psi")]
    assert len(t_lc) == round(STOP / lift_jacobi.step) and t[1:] == t_lc  # the same points, exactly
    diff = np.max(np.abs(psi[1:] - psi_lc))
    print(f"\nlibcosim vs our Jacobi in libcosim's exchange order, 0-{STOP:g} s: max |d psi| = {diff:.2e} rad")
    assert diff < 1e-9  # measured 1.3e-14 rad (3.0e-13 rad over 0-20 s)


def test_our_default_jacobi_differs_from_libcosim_by_the_feedthrough_lag(lift_jacobi, libcosim_by_api):
    """Our Jacobi reads F_n after setting psi, psi_dot (respecting F_n's declared dependency on
    them), libcosim before: from the second step on, Mechanics sees F_n one exchange apart."""
    _, psi_lc = libcosim_by_api
    _, ours = run_ours(lift_jacobi, "jacobi")
    psi = ours[("mechanics", "psi")][1:]
    diff = np.abs(psi - psi_lc)
    print(f"\nlibcosim vs our default Jacobi, 0-{STOP:g} s: max |d psi| = {diff.max():.2e} rad, "
          f"at t = {STOP:g} s {diff[-1]:.2e} rad")
    # The first step starts from the same consistent initial values on both sides: equal.
    assert psi[0] == psi_lc[0]
    # The second step's F_n differs (F_n(p1, psi(h)) here, F_n(p1, psi(0)) in libcosim).
    assert psi[1] != psi_lc[1]
    # A coupling difference of the order of the coupling error, not a bug: measured 2.0e-5 rad
    # (during the chassis transient), against 4.4e-4 rad of Jacobi's own error at 1 ms.
    assert 1e-7 < diff.max() < 1e-4


# --------------------------------------------------------------------------- FMPy simulate_fmu

def events_toml(fmu, step, stop, parameters_, inputs, t, record):
    """A one-FMU scenario feeding `inputs` ({name: values at t}) through start values and events.

    FMPy's simulate_fmu sets its input table at every communication point before fmi2DoStep,
    and in initialization mode at the start time; here the start values set the inputs before
    initialization and an event at every later point sets them before the step that starts
    there. With the table on the communication grid FMPy's interpolation returns the table
    values themselves, so both sides see the same values at the same calls.
    """
    lines = ["[simulation]", f"step = {step!r}", f"stop = {stop!r}", "[fmus.x]", f'fmu = "{fmu}"',
             "[fmus.x.parameters]", *(f"{k} = {float(v)!r}" for k, v in parameters_.items()),
             "[fmus.x.start]", *(f"{k} = {float(v[0])!r}" for k, v in inputs.items()),
             "[record]", "variables = [" + ", ".join(f'"x.{v}"' for v in record) + "]"]
    for k in range(1, len(t) - 1):
        for name, values in inputs.items():
            lines += ["[[events]]", f"time = {float(t[k])!r}", f'variable = "x.{name}"',
                      f"value = {float(values[k])!r}"]
    return "\n".join(lines) + "\n"


def fmpy_vs_ours(tmp_path, fmu, step, stop, parameters_, inputs, t, outputs):
    """max |difference| per output between fmpy.simulate_fmu and our master, same inputs."""
    signals = np.array(list(zip(t, *inputs.values())),
                       dtype=[("time", np.float64)] + [(n, np.float64) for n in inputs])
    theirs = fmpy.simulate_fmu(str(fmu), fmi_type="CoSimulation", start_time=0.0, stop_time=stop,
                               output_interval=step, start_values=dict(parameters_), input=signals,
                               output=list(outputs))
    path = tmp_path / "inputs.toml"
    path.write_text(events_toml(fmu, step, stop, parameters_, inputs, t, outputs))
    out = tmp_path / "out"
    result = runner.run_scenario(builtin_models.load(path), out)
    assert result.ok, result.reason
    ours = read_results(out / "results.csv")
    assert np.array_equal(theirs["time"], ours["time"]) or step != DYADIC_STEP
    assert len(theirs) == len(ours["time"]) == len(t)
    return {v: float(np.max(np.abs(theirs[v] - ours[f"x.{v}"]) / np.maximum(1.0, np.abs(ours[f"x.{v}"]))))
            for v in outputs}


def grid(step, stop):
    return np.arange(round(stop / step) + 1) * step  # what FMPy computes: start + n * h


@pytest.mark.parametrize("step", [DYADIC_STEP, 1e-3], ids=["dyadic-step", "1ms"])
def test_fmpy_simulate_fmu_runs_hydraulics_alone_like_our_master(built_fmus, tmp_path, step):
    stop = 2.0
    t = grid(step, stop)
    w = 2 * math.pi * 1.3
    psi_0 = parameters.ALL["psi_0"].value
    inputs = {"psi": psi_0 - 0.08 * t + 0.003 * np.sin(w * t), "psi_dot": -0.08 + 0.003 * w * np.cos(w * t)}
    diff = fmpy_vs_ours(tmp_path, built_fmus["Hydraulics"], step, stop, {"Q1": 4.6e-4}, inputs, t,
                        ("F_n", "p1", "x_cy"))
    print(f"\nHydraulics alone, step {step:g} s: FMPy vs ours, max relative difference {diff}")
    if step == DYADIC_STEP:
        assert diff == {"F_n": 0.0, "p1": 0.0, "x_cy": 0.0}
    else:
        # FMPy steps from t_n = n * h with h_n = t_(n+1) - t_n, a few ulps off ours: measured 1.4e-13.
        assert max(diff.values()) < 1e-11 and diff["x_cy"] == 0.0


@pytest.mark.parametrize("step", [DYADIC_STEP, 1e-3], ids=["dyadic-step", "1ms"])
def test_fmpy_simulate_fmu_runs_mechanics_alone_like_our_master(built_fmus, tmp_path, step):
    stop = 2.0
    t = grid(step, stop)
    # The cylinder force of the coupled lift, at the same points.
    sc = builtin_models.load(LIFT, step=step, stop=stop, fmu_dir=fmu_dir(built_fmus))
    _, coupled = run_ours(sc, "gauss-seidel", [("hydraulics", "F_n")])
    mech = sc.instances["mechanics"].parameters
    diff = fmpy_vs_ours(tmp_path, built_fmus["Mechanics"], step, stop, mech,
                        {"F_n": coupled[("hydraulics", "F_n")]}, t, ("psi", "psi_dot", "q", "y", "phi"))
    print(f"\nMechanics alone, step {step:g} s: FMPy vs ours, max relative difference {diff}")
    if step == DYADIC_STEP:
        assert set(diff.values()) == {0.0}
    else:
        assert max(diff.values()) < 1e-11  # measured 8.7e-14


# --------------------------------------------------------------------------- SSP export

@pytest.fixture(scope="module")
def exported(built_fmus, tmp_path_factory):
    """The default scenario to STOP, exported by `bridgelift export-ssp`: path of the .ssp."""
    path = tmp_path_factory.mktemp("ssp") / "tmm3m_lift.ssp"
    code = cli.main(["export-ssp", str(LIFT), "-o", str(path), "--stop", str(STOP),
                     "--fmu-dir", str(fmu_dir(built_fmus))])
    assert code == 0 and path.is_file()
    return path


def test_exported_ssd_is_valid_ssp_1_0(exported):
    with zipfile.ZipFile(exported) as zf:
        assert sorted(zf.namelist()) == ["SystemStructure.ssd", "resources/Hydraulics.fmu",
                                         "resources/Mechanics.fmu"]
        ssd = zf.read("SystemStructure.ssd")
    assert ssp.validate_ssd(ssd) == []
    # The validation is real: inline parameter values are checked too.
    assert ssp.validate_ssd(ssd.replace(b'value="0.00046"', b'value="fast"'))
    # FMPy's own SSP reader validates it against SystemStructureDescription.xsd and reads it.
    from fmpy.ssp.ssd import read_ssd

    system = read_ssd(str(exported), validate=True).system
    assert [c.name for c in system.elements] == ["mechanics", "hydraulics"]
    assert [(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in system.connections] == [
        ("mechanics", "psi", "hydraulics", "psi"), ("mechanics", "psi_dot", "hydraulics", "psi_dot"),
        ("hydraulics", "F_n", "mechanics", "F_n")]
    values = {(c.name, p.name): float(p.value) for c in system.elements
              for b in c.parameterBindings for s in b.parameterValues for p in s.parameters}
    assert values == {("mechanics", "k3"): 1e6, ("mechanics", "b3"): 2e4, ("hydraulics", "Q1"): 4.6e-4}


def same_scenario(a, b):
    for key in ("description", "connections", "algorithm", "step", "start", "stop", "order", "record", "events"):
        assert getattr(a, key) == getattr(b, key), key
    assert list(a.instances) == list(b.instances)
    for name in a.instances:
        assert a.instances[name].parameters == b.instances[name].parameters
        assert a.instances[name].start == b.instances[name].start
        assert a.instances[name].fmu.read_bytes() == b.instances[name].fmu.read_bytes()


def test_export_then_load_gives_the_same_scenario(built_fmus, tmp_path, monkeypatch):
    # Everything the annotation carries: order, events, start values, a recorded subset.
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    text = (LIFT.read_text().replace('algorithm = "gauss-seidel"', 'algorithm = "gauss-seidel"\n'
                                     'order = ["hydraulics", "mechanics"]')
            + '\n[fmus.mechanics.start]\nF_n = 1.0e5\n'
            + '[record]\nvariables = ["mechanics.psi", "hydraulics.*"]\n'
            + '[[events]]\ntime = 1.5\nvariable = "hydraulics.Q1"\nvalue = 0.0\n')
    toml = tmp_path / "rich.toml"
    toml.write_text(text)
    sc = builtin_models.load(toml, fmu_dir=fmu_dir(built_fmus))
    first, second = ssp_writer.export_ssp(sc, tmp_path / "a.ssp"), ssp_writer.export_ssp(sc, tmp_path / "b.ssp")
    assert first.read_bytes() == second.read_bytes()  # reproducible
    loaded = builtin_models.load_ssp(first)
    same_scenario(sc, loaded)
    assert loaded.path == first
    assert Path(loaded.instances["mechanics"].fmu).is_relative_to(tmp_path / "cache" / "bridgelift" / "ssp")
    again = builtin_models.load_ssp(first)  # unpacked once
    assert again.instances["mechanics"].fmu == loaded.instances["mechanics"].fmu
    assert len(list((tmp_path / "cache" / "bridgelift" / "ssp").iterdir())) == 1
    # Overrides win, as with TOML.
    over = builtin_models.load_ssp(first, step=2e-3, algorithm="jacobi", stop=4.0)
    assert (over.step, over.algorithm, over.stop) == (2e-3, "jacobi", 4.0)
    # A bare .ssd reads its sources relative to itself, unpacked nowhere.
    with zipfile.ZipFile(first) as zf:
        zf.extractall(tmp_path / "unzipped")
    bare = builtin_models.load_ssp(tmp_path / "unzipped" / "SystemStructure.ssd")
    same_scenario(sc, bare)
    assert bare.instances["mechanics"].fmu == tmp_path / "unzipped" / "resources" / "Mechanics.fmu"
    # The command line wants an .ssp name.
    assert cli.main(["export-ssp", str(toml), "-o", str(tmp_path / "rich.zip"),
                     "--fmu-dir", str(fmu_dir(built_fmus))]) == cli.EXIT_USAGE


def test_bridgelift_run_ssp_gives_the_toml_results(built_fmus, exported, tmp_path):
    from_toml, from_ssp = tmp_path / "toml", tmp_path / "ssp"
    assert runner.run_scenario(builtin_models.load(LIFT, stop=STOP, fmu_dir=fmu_dir(built_fmus)), from_toml).ok
    assert cli.main(["run", str(exported), "--out", str(from_ssp)]) == 0
    # Same FMUs, parameters, algorithm, step and recording: the same numbers, bit for bit.
    assert (from_ssp / "results.csv").read_bytes() == (from_toml / "results.csv").read_bytes()
    assert len(read_results(from_ssp / "results.csv")["time"]) == round(STOP / 1e-3) + 1


def test_libcosim_applies_a_non_default_value(built_fmus, tmp_path):
    CosimExecution, *_ = libcosim()
    toml = slow_lift(tmp_path, 0.1)
    assert cli.main(["export-ssp", str(toml), "-o", str(tmp_path / "slow.ssp"), "--stop", "0.1",
                     "--fmu-dir", str(fmu_dir(built_fmus))]) == 0
    execution = CosimExecution.from_ssp_file(str(tmp_path / "slow.ssp"))
    # libcosim only warns when it cannot apply an SSP parameter: check it did.
    _, _, (q1,) = simulate_libcosim(execution, 0.01, 1e-3, read_back=[("hydraulics", "Q1")])
    assert q1 == 3.0e-4


def test_libcosim_runs_the_exported_ssp(exported, libcosim_by_api, ours_libcosim_order):
    CosimExecution, *_ = libcosim()
    # No step given: libcosim takes it from the osp:FixedStepAlgorithm annotation.
    execution = CosimExecution.from_ssp_file(str(exported))
    times, psi, (k3, b3, q1) = simulate_libcosim(
        execution, STOP, 1e-3, read_back=[("mechanics", "k3"), ("mechanics", "b3"), ("hydraulics", "Q1")])
    # These equal the FMUs' defaults: test_libcosim_applies_a_non_default_value checks that
    # libcosim applies what the SSP binds.
    assert (k3, b3, q1) == (1e6, 2e4, 4.6e-4)
    t_api, psi_api = libcosim_by_api
    assert times == t_api and np.array_equal(psi, psi_api)
    diff = np.max(np.abs(psi - ours_libcosim_order[1][("mechanics", "psi")][1:]))
    print(f"\nlibcosim from the exported .ssp vs our Jacobi in libcosim's order: max |d psi| = {diff:.2e} rad")
    assert diff < 1e-9


# --------------------------------------------------------------------------- SSP import: errors

def rewrite(source, target, edit=None, drop=(), add=None):
    """Copy archive `source` to `target` with SystemStructure.ssd edited by `edit(text) -> text`."""
    with zipfile.ZipFile(source) as zi, zipfile.ZipFile(target, "w") as zo:
        for name in zi.namelist():
            if name in drop:
                continue
            data = zi.read(name)
            if name == ssp.SSD_FILE and edit is not None:
                data = edit(data.decode()).encode()
            zo.writestr(name, data)
        for name, data in (add or {}).items():
            zo.writestr(name, data)
    return target


BROKEN = {
    "parameter-typo": (lambda s: s.replace('name="k3"', 'name="k33"'),
                       ["line ", "<ssv:Parameter name='k33'>", "has no variable 'k33' (did you mean 'k3'?)"]),
    "missing-fmu": (lambda s: s.replace("resources/Mechanics.fmu", "resources/Mech.fmu"),
                    ["<ssd:Component name='mechanics'>", "source 'resources/Mech.fmu': no such file in the archive"]),
    "unknown-connector": (lambda s: s.replace('endConnector="psi_dot"', 'endConnector="psi_dott"'),
                          ["<ssd:Connection>", "endConnector 'psi_dott'", "declares no such connector",
                           "did you mean 'psi_dot'"]),
    "wrong-kind": (lambda s: s.replace('<ssd:Connector name="F_n" kind="input">', '<ssd:Connector name="F_n" kind="output">'),
                   ["<ssd:Connector name='F_n'> of component 'mechanics'", "kind 'output'", "expected kind 'input'"]),
    "wrong-type": (lambda s: s.replace('<ssv:Real value="0.00046" unit="m3/s"/>', '<ssv:Integer value="3"/>'),
                   ["<ssv:Parameter name='Q1'>", "<ssv:Integer> for 'Q1' of component 'hydraulics', which is Real"]),
    "unit": (lambda s: s.replace('unit="m3/s"/>', 'unit="l/min"/>'),
             ["unit 'l/min'", "is in 'm3/s'", "unit conversion is not supported"]),
    "no-step": (lambda s: s.replace('baseStepSize="0.001"', 'name="x"').replace(' step="0.001"', ""),
                ["<ssd:DefaultExperiment>", "no communication step", "--step", "baseStepSize"]),
    "not-xml": (lambda s: s.replace("</ssd:System>", ""), ["SystemStructure.ssd: not well-formed XML"]),
    "shared-parameter": (lambda s: s.replace('<ssv:Parameter name="Q1">',
                                             '<ssv:Parameter name="psi_0"><ssv:Real value="2.4"/></ssv:Parameter>'
                                             '<ssv:Parameter name="Q1">'),
                         ["<ssd:Component name='mechanics'> parameters psi_0", "differs from 2.4 in hydraulics"]),
    "transformation": (lambda s: s.replace('endConnector="psi"/>', 'endConnector="psi">'
                                           '<ssc:LinearTransformation factor="2"/></ssd:Connection>'),
                       ["<ssd:Connection>", "<LinearTransformation> is not supported"]),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_load_ssp_names_the_file_element_and_expectation(exported, tmp_path, monkeypatch, case):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    edit, fragments = BROKEN[case]
    path = rewrite(exported, tmp_path / f"{case}.ssp", edit)
    with pytest.raises(scenario.ScenarioError) as info:
        builtin_models.load_ssp(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "SystemStructure.ssd" in message
    for fragment in fragments:
        assert fragment in message, message
    # Nothing of a broken archive stays in the cache.
    assert not any((tmp_path / "cache" / "bridgelift" / "ssp").glob("*/SystemStructure.ssd"))


def test_load_ssp_reports_every_problem_at_once(exported, tmp_path):
    edit = lambda s: BROKEN["unknown-connector"][0](BROKEN["parameter-typo"][0](BROKEN["unit"][0](s)))
    with pytest.raises(scenario.ScenarioError) as info:
        builtin_models.load_ssp(rewrite(exported, tmp_path / "many.ssp", edit))
    assert len(info.value.problems) == 3, info.value.problems


def test_load_ssp_rejects_what_is_not_an_ssp(exported, tmp_path):
    cases = {"missing.ssp": None, "text.ssp": b"not a zip archive",
             "empty.ssp": rewrite(exported, tmp_path / "src.ssp", drop=[ssp.SSD_FILE]).read_bytes()}
    expected = {"missing.ssp": "file not found", "text.ssp": "not an SSP archive",
                "empty.ssp": "no SystemStructure.ssd at the root of the archive"}
    for name, data in cases.items():
        path = tmp_path / name
        if data is not None:
            path.write_bytes(data)
        with pytest.raises(scenario.ScenarioError, match=expected[name]):
            builtin_models.load_ssp(path)
    # Through the command line: exit code 2 and the problem on stderr, nothing written.
    out = tmp_path / "out"
    assert cli.main(["run", str(tmp_path / "text.ssp"), "--out", str(out)]) == cli.EXIT_USAGE
    assert not out.exists()


# --------------------------------------------------------------------------- SSP made elsewhere

FOREIGN_SSD = """<?xml version="1.0" encoding="UTF-8"?>
<SystemStructureDescription xmlns="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:c="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:v="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    version="1.0" name="lift" generationTool="a hand, as another tool would write it">
  <System name="Bridge">
    <ParameterBindings>
      <ParameterBinding>
        <ParameterValues>
          <v:ParameterSet version="1.0" name="flow">
            <v:Parameters><v:Parameter name="hydraulics.Q1"><v:Real value="4.6e-4"/></v:Parameter></v:Parameters>
          </v:ParameterSet>
        </ParameterValues>
      </ParameterBinding>
    </ParameterBindings>
    <Elements>
      <Component name="mechanics" source="fmus/Mechanics.fmu">
        <Connectors>
          <Connector name="F_n" kind="input"><c:Real/></Connector>
          <Connector name="psi" kind="output"><c:Real unit="rad"/></Connector>
          <Connector name="psi_dot" kind="output"/>
        </Connectors>
        <ParameterBindings>
          <ParameterBinding source="parameters/mechanics.ssv"/>
        </ParameterBindings>
      </Component>
      <Component name="hydraulics" source="fmus/Hydraulics.fmu" implementation="CoSimulation">
        <Connectors>
          <Connector name="psi" kind="input"/>
          <Connector name="psi_dot" kind="input"/>
          <Connector name="F_n" kind="output"><c:Real unit="N"/></Connector>
        </Connectors>
      </Component>
    </Elements>
    <Connections>
      <Connection startElement="hydraulics" startConnector="F_n" endElement="mechanics" endConnector="F_n"/>
      <Connection startElement="mechanics" startConnector="psi" endElement="hydraulics" endConnector="psi"/>
      <Connection startElement="mechanics" startConnector="psi_dot" endElement="hydraulics" endConnector="psi_dot"/>
    </Connections>
  </System>
  <DefaultExperiment startTime="0" stopTime="1"/>
</SystemStructureDescription>
"""

FOREIGN_SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    version="1.0" name="lift">
  <ssv:Parameters>
    <ssv:Parameter name="k3"><ssv:Real value="1e6"/></ssv:Parameter>
    <ssv:Parameter name="b3"><ssv:Real value="2e4" unit="N.s/m"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""


def test_bridgelift_runs_an_ssp_made_elsewhere(built_fmus, tmp_path):
    """Another tool's idiom: no prefix for ssd, FMUs under fmus/, parameters in an .ssv file and
    at system level, only the connected connectors, no annotation (so no step in the file)."""
    assert ssp.validate_ssd(FOREIGN_SSD.encode()) == []
    path = tmp_path / "elsewhere.ssp"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("SystemStructure.ssd", FOREIGN_SSD)
        zf.writestr("parameters/mechanics.ssv", FOREIGN_SSV)
        zf.write(built_fmus["Mechanics"], "fmus/Mechanics.fmu")
        zf.write(built_fmus["Hydraulics"], "fmus/Hydraulics.fmu")

    with pytest.raises(scenario.ScenarioError, match="no communication step"):
        builtin_models.load_ssp(path)
    sc = builtin_models.load_ssp(path, step=1e-3)
    assert sc.algorithm == "jacobi" and sc.stop == 1.0 and sc.description == ""
    assert sc.instances["mechanics"].parameters == {"k3": 1e6, "b3": 2e4}
    assert sc.instances["hydraulics"].parameters == {"Q1": 4.6e-4}

    out, ref = tmp_path / "out", tmp_path / "ref"
    assert cli.main(["run", str(path), "--step", "1e-3", "--out", str(out)]) == 0
    toml = builtin_models.load(LIFT, algorithm="jacobi", stop=1.0, fmu_dir=fmu_dir(built_fmus))
    assert runner.run_scenario(toml, ref).ok
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()


# --------------------------------------------------------------------------- a host that is not Python

def documented_preload_line():
    """docs/fmus.md's line that preloads libpython for a host that is not Python."""
    lines = [line.strip() for line in (REPO / "docs" / "fmus.md").read_text().splitlines()
             if line.strip().startswith("LD_PRELOAD=")]
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.skipif(not sys.platform.startswith("linux") or shutil.which("cc") is None
                    or not sysconfig.get_config_var("Py_ENABLE_SHARED"),
                    reason="needs Linux, a C compiler and a Python built with a shared libpython")
def test_a_c_host_runs_the_fmu_with_libpython_preloaded(built_fmus, tmp_path):
    host = tmp_path / "fmi2_host"
    subprocess.run(["cc", "-O2", "-I", str(Path(fmpy.__file__).parent / "c-code"), "-o", str(host),
                    str(REPO / "tests" / "c_host" / "fmi2_host.c"), "-ldl"], check=True)
    fmu = built_fmus["Mechanics"]
    unzipped = tmp_path / "Mechanics"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzipped)
    md = fmpy.read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    step, n_steps, f_n = 1e-3, 500, 1.2e5
    args = [str(host), str(unzipped), md.coSimulation.modelIdentifier, md.guid, "1000000", str(n_steps),
            str(vr["psi"]), f"{vr['F_n']}={f_n!r}", f"{vr['k3']}=1e6", f"{vr['b3']}=2e4"]
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}

    bare = subprocess.run(args, env=env, capture_output=True, text=True)
    assert bare.returncode == 2 and "undefined symbol: _Py" in bare.stderr, bare.stderr

    # docs/fmus.md's command, run by the shell as a user would, with this interpreter as python3
    # and our host in place of the documented example host.
    line = documented_preload_line()
    assert line.startswith('LD_PRELOAD="$(python3 -c ') and line.endswith(" my-fmi-host"), line
    command = line.replace("python3", shlex.quote(sys.executable), 1).replace(
        "my-fmi-host", " ".join(shlex.quote(a) for a in args))
    preloaded = subprocess.run(["bash", "-c", command], env=env, capture_output=True, text=True)
    assert preloaded.returncode == 0, preloaded.stderr
    theirs = np.array([[float(x) for x in line.split()] for line in preloaded.stdout.splitlines()])

    toml = tmp_path / "alone.toml"
    toml.write_text(f'[simulation]\nstep = {step!r}\nstop = {n_steps * step!r}\n[fmus.m]\nfmu = "{fmu}"\n'
                    f"[fmus.m.parameters]\nk3 = 1e6\nb3 = 2e4\n[fmus.m.start]\nF_n = {f_n!r}\n"
                    '[record]\nvariables = ["m.psi"]\n')
    assert runner.run_scenario(builtin_models.load(toml), tmp_path / "out").ok
    ours = read_results(tmp_path / "out" / "results.csv")
    assert np.array_equal(theirs[:, 0], ours["time"]) and np.array_equal(theirs[:, 1], ours["m.psi"])


def test_extrapolation_orders_survive_the_ssp_round_trip(built_fmus, tmp_path):

    text = LIFT.read_text().replace(
        "stop = 20.0", "stop = 20.0\nextrapolation = 1").replace(
        'to = "hydraulics.psi_dot"', 'to = "hydraulics.psi_dot"\nextrapolation = 2')
    (tmp_path / "x.toml").write_text(text)
    sc = builtin_models.load(tmp_path / "x.toml", fmu_dir=built_fmus["Mechanics"].parent)
    ssp_writer.export_ssp(sc, tmp_path / "x.ssp")
    back = builtin_models.load_ssp(tmp_path / "x.ssp")
    assert back.extrapolation == 1
    assert back.master_connections() == sc.master_connections()


def test_a_toml_scenario_can_point_to_an_ssp(built_fmus, tmp_path):

    sc = builtin_models.load(LIFT, fmu_dir=built_fmus["Mechanics"].parent)
    ssp_writer.export_ssp(sc, tmp_path / "lift.ssp")
    (tmp_path / "via.toml").write_text('ssp = "lift.ssp"\n[simulation]\nstep = 2e-3\nextrapolation = 1\n')
    via = builtin_models.load(tmp_path / "via.toml")
    assert via.step == 2e-3 and via.extrapolation == 1 and via.stop == sc.stop
    assert via.connections == sc.connections and set(via.instances) == set(sc.instances)
    (tmp_path / "bad.toml").write_text('ssp = "lift.ssp"\n[fmus.x]\nfmu = "Mechanics"\n')
    with pytest.raises(scenario.ScenarioError, match="top level \\(with 'ssp'\\): unknown key 'fmus'"):
        builtin_models.load(tmp_path / "bad.toml")


def test_bad_settings_are_named_where_they_are_written(built_fmus, tmp_path):

    sc = builtin_models.load(LIFT, fmu_dir=built_fmus["Mechanics"].parent)
    ssp_writer.export_ssp(sc, tmp_path / "lift.ssp")
    (tmp_path / "via.toml").write_text('ssp = "lift.ssp"\n[simulation]\nalgorithm = "newton"\nstep = "fast"\n')
    with pytest.raises(scenario.ScenarioError) as err:
        builtin_models.load(tmp_path / "via.toml")
    assert err.value.path == tmp_path / "via.toml"
    assert err.value.problems == ["[simulation] algorithm: expected one of jacobi, gauss-seidel, iterative-jacobi, "
                                  "iterative-gauss-seidel, got 'newton'",
                                  "[simulation] step: expected a number of seconds, got str 'fast'"]
    # A bad order in our own annotation is reported at its element, with its line.
    folder = tmp_path / "x"
    with zipfile.ZipFile(tmp_path / "lift.ssp") as z:
        z.extractall(folder)
    ssd = folder / "SystemStructure.ssd"
    ssd.write_text(ssd.read_text().replace('<bl:Master ', '<bl:Master extrapolation="5" ', 1))
    with pytest.raises(scenario.ScenarioError) as err:
        builtin_models.load(ssd)
    assert len(err.value.problems) == 1
    assert "extrapolation '5': expected an extrapolation order 0, 1, 2" in err.value.problems[0]
    assert " line " in err.value.problems[0] and "bl:Master" in err.value.problems[0], err.value.problems


# --------------------------------------------------------------------------- Ecos

def ecospy():
    """The ecospy module, or skip saying what is missing."""
    try:
        import ecospy
    except ImportError:
        pytest.skip("ecospy (PyPI) is not installed")
    except OSError as e:  # its libecosc.so links libtbb.so.12
        pytest.skip(f"ecospy's library does not load ({e}); on Debian it needs the package libtbb12")
    return ecospy


def run_ecos_scenario(eco, sc):
    """psi after every step of scenario `sc` built in Ecos's API (its FMUs, Real connections and
    parameter values as one set), run at the scenario's step to its stop."""
    with eco.EcosSimulationStructure() as structure:
        for name, inst in sc.instances.items():
            structure.add_model(name, str(inst.fmu))
        for src, out, dst, inp in sc.connections:
            structure.make_real_connection(f"{src}::{out}", f"{dst}::{inp}")
        structure.add_parameter_set("lift", {f"{n}::{k}": float(v) for n, i in sc.instances.items()
                                             for k, v in i.parameters.items()})
        with eco.EcosSimulation(structure=structure, step_size=sc.step) as sim:
            return run_ecos(sim, sc.stop, "lift")[0]


def run_ecos(sim, stop, parameter_set=None, read_back=()):
    """psi after every step of an Ecos simulation to `stop` [s], and the `read_back` values at the end."""
    psi = []

    class Record(ecospy().SimulationListener):
        def post(self, info):
            psi.append(sim.get_real("mechanics::psi"))

    sim.add_listener("psi", Record())
    sim.init(parameter_set=parameter_set)
    sim.step_until(stop)
    values = [sim.get_real(name) for name in read_back]
    sim.terminate()
    return np.array(psi), values


def slow_lift(tmp_path, stop):
    """The default scenario with Q1 = 3e-4 m3/s, which is not the FMUs' default, as tmp_path/slow.toml."""
    text = LIFT.read_text().replace("Q1 = 4.6e-4", "Q1 = 3.0e-4")
    assert "Q1 = 3.0e-4" in text
    (tmp_path / "slow.toml").write_text(text)
    return tmp_path / "slow.toml"


def test_ecos_reproduces_our_jacobi_in_libcosims_order(built_fmus):
    eco = ecospy()
    sc = builtin_models.load(LIFT, stop=STOP, fmu_dir=fmu_dir(built_fmus))
    theirs = run_ecos_scenario(eco, sc)
    _, ours = run_ours(sc, JacobiLibcosimOrder)
    difference = float(np.max(np.abs(theirs - ours[("mechanics", "psi")][1:])))
    print(f"Ecos {eco.EcosLib.version()} in process vs our Jacobi in libcosim's order, 0-{STOP:g} s: "
          f"max |psi difference| = {difference!r} rad")
    assert len(theirs) == round(STOP / sc.step) and difference == 0.0


def test_ecos_runs_the_exported_ssp_with_its_parameter_set(built_fmus, tmp_path):
    eco = ecospy()
    stop = 1.0
    toml = slow_lift(tmp_path, stop)
    assert cli.main(["export-ssp", str(toml), "-o", str(tmp_path / "slow.ssp"), "--stop", str(stop),
                     "--fmu-dir", str(fmu_dir(built_fmus))]) == 0
    results = {}
    for parameter_set in (None, "slow"):  # our export names the set after the scenario
        with eco.EcosSimulation(ssp_path=str(tmp_path / "slow.ssp"), step_size=1e-3) as sim:
            results[parameter_set] = run_ecos(sim, stop, parameter_set, ["hydraulics::Q1", "mechanics::k3"])
    # Ecos applies a parameter set only when it is named: without it the FMUs keep their defaults.
    assert results[None][1] == [4.6e-4, 1e6] and results["slow"][1] == [3.0e-4, 1e6]
    _, ours = run_ours(builtin_models.load(toml, stop=stop, fmu_dir=fmu_dir(built_fmus)), JacobiLibcosimOrder)
    theirs = results["slow"][0]  # Ecos sums its steps: it may stop one step short of `stop`
    assert len(theirs) >= round(stop / 1e-3) - 1
    difference = float(np.max(np.abs(theirs - ours[("mechanics", "psi")][1:len(theirs) + 1])))
    print(f"Ecos on the exported SSP with its parameter set, 0-{stop:g} s: max |psi difference| = "
          f"{difference!r} rad")
    assert difference == 0.0


@pytest.mark.skipif(not sys.platform.startswith("linux") or not sysconfig.get_config_var("Py_ENABLE_SHARED"),
                    reason="needs Linux and a Python built with a shared libpython")
def test_ecos_command_line_needs_libpython_preloaded(built_fmus, tmp_path):
    eco = ecospy()
    toml = slow_lift(tmp_path, 0.1)
    assert cli.main(["export-ssp", str(toml), "-o", str(tmp_path / "slow.ssp"), "--stop", "0.1",
                     "--fmu-dir", str(fmu_dir(built_fmus))]) == 0
    binaries = tmp_path / "ecos-bin"  # pip installs the executables without their x bit
    shutil.copytree(Path(eco.__file__).parent / "binaries", binaries)
    for name in ("ecos", "proxyfmu"):
        (binaries / name).chmod(0o755)
    args = [str(binaries / "ecos"), "simulate", "--path", str(tmp_path / "slow.ssp"), "--stepSize",
            "0.001", "--stopTime", "0.1", "--parameterSet", "slow"]
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    bare = subprocess.run(args, env=env, capture_output=True, text=True, cwd=tmp_path)
    # It dies without a word (SIGSEGV), not with the loader's "undefined symbol" of a plain dlopen.
    assert bare.returncode != 0 and "undefined symbol" not in bare.stdout + bare.stderr
    command = documented_preload_line().replace("python3", shlex.quote(sys.executable), 1).replace(
        "my-fmi-host", " ".join(shlex.quote(a) for a in args))
    preloaded = subprocess.run(["bash", "-c", command], env=env, capture_output=True, text=True, cwd=tmp_path)
    assert preloaded.returncode == 0, preloaded.stderr
    with open(tmp_path / "slow.csv") as fh:
        header = [h.strip() for h in fh.readline().split(",")]
        last = [x.strip() for x in fh.readlines()[-1].split(",")]
    assert float(last[header.index("hydraulics::Q1[REAL]")]) == 3.0e-4
    print(f"Ecos command line: without LD_PRELOAD exit {bare.returncode}, with it 0")
