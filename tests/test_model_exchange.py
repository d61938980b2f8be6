"""Model Exchange instances (master/me.py, master/groups.py): a lone ME FMU against FMPy's
simulate_fmu, solvers, rollback under error control, mixed with co-simulation, and the errors.

The ME-only FMUs are copies of the vendored Reference FMUs with <CoSimulation> taken out of
their modelDescription.xml, made here; the two-mass oscillator FMUs are built from fmus/c/,
the Switch FMU (events that chatter, fail or terminate) from tests/data/me-switch.
"""
from __future__ import annotations

import csv
import re
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

from bridgelift.catalogue import BUILTIN
from bridgelift.fmus import oscillator
from bridgelift.master import loader, runner
from bridgelift.master import slaves as opening
from bridgelift.master.groups import Group
from bridgelift.master.me import Me2Model, open_model
from bridgelift.master.scenario import ScenarioError
from bridgelift.master.ssp_writer import export_ssp

import c_fmus
from conftest import reference_fmu

NAMES = ("BouncingBall", "Dahlquist", "VanDerPol", "Stair", "Feedthrough")
OSCILLATOR = Path(__file__).resolve().parents[1] / "scenarios" / "two_mass_oscillator.toml"
#: Largest difference from simulate_fmu per FMU, |ours - fmpy| / max(1, |fmpy|) over every
#: output and point (measured: 5e-15 at most; the same CVode calls in the same order).
AGREEMENT = 1e-12


def me_only(src: Path, dst: Path) -> Path:
    """A copy of the FMU `src` at `dst` whose modelDescription.xml has no <CoSimulation>."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data, n = re.subn(rb"<CoSimulation\b[^>]*?/>|<CoSimulation\b.*?</CoSimulation>", b"", data,
                                  count=1, flags=re.S)
                assert n == 1
            zout.writestr(item, data)
    return dst


def _run(tmp_path, fmus: str, simulation: str = "step = 0.01\n", name="s"):
    """Run a scenario of `fmus` tables to 3 s; (RunResult, header, rows as text)."""
    path = tmp_path / f"{name}.toml"
    path.write_text(f"[simulation]\n{simulation}stop = 3.0\n{fmus}")
    sc = loader.load(path, tmp_path / "fmus", catalogue=BUILTIN)
    out = tmp_path / f"out_{name}"
    result = runner.run_scenario(sc, out)
    with open(out / "results.csv") as f:
        rows = list(csv.reader(f))
    return result, rows[0], rows[1:]


def _numbers(header, rows):
    keep = [k for k, x in enumerate(rows[0]) if re.fullmatch(r"[-+0-9.einfa]+", x)]
    return [header[k] for k in keep], np.array([[float(r[k]) for k in keep] for r in rows])


@pytest.mark.parametrize("version, name", [(v, n) for v in (2, 3) for n in NAMES])
def test_lone_me_instance_agrees_with_simulate_fmu(tmp_path, version, name):
    # FMI 2.0: an ME-only copy; FMI 3.0: the original, told interface = "model-exchange".
    if version == 2:
        fmu = me_only(reference_fmu(2, name), tmp_path / f"{name}.fmu")
        table = f'[fmus.m]\nfmu = "{fmu}"\nrtol = 1e-6\n'
    else:
        fmu = reference_fmu(3, name)
        table = f'[fmus.m]\nfmu = "{fmu}"\ninterface = "model-exchange"\nrtol = 1e-6\n'
    result, header, rows = _run(tmp_path, table)
    assert result.status == "completed", result.reason
    columns, ours = _numbers(header, rows)
    ref = fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-6,
                            output_interval=0.01, stop_time=3.0, record_events=False,
                            output=[c.split(".", 1)[1] for c in columns[1:]])
    assert len(ref) == len(ours) == 301
    assert np.abs(ours[:, 0] - ref["time"]).max() < 1e-12
    worst = max(float(np.max(np.abs(ours[:, k] - ref[c.split(".", 1)[1]]) /
                             np.maximum(1.0, np.abs(ref[c.split(".", 1)[1]]))))
                for k, c in enumerate(columns) if k)
    print(f"FMI {version}.0 {name}: max difference from simulate_fmu {worst:.3g} over {columns[1:]}")
    assert worst <= AGREEMENT


def test_solve_ivp_solver_bounces_the_ball_as_cvode_does(tmp_path):
    fmu = me_only(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu")
    cvode = fmpy.simulate_fmu(str(fmu), fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-9,
                              output_interval=0.01, stop_time=3.0, record_events=False, output=["h", "v"])
    for method in ("RK45", "LSODA"):
        result, header, rows = _run(tmp_path, f'[fmus.m]\nfmu = "{fmu}"\nsolver = "{method}"\nrtol = 1e-9\n',
                                    name=method)
        assert result.status == "completed", result.reason
        _, ours = _numbers(header, rows)
        difference = np.abs(ours[:, 1] - cvode["h"]).max()
        print(f"BouncingBall h, solve_ivp {method} against CVode, rtol 1e-9: {difference:.3g} m")
        assert difference < 1e-5
        assert ours[:, 1].min() > -1e-6  # every bounce found: the ball never falls through the floor


def _oscillator(tmp_path, name, *, simulation="", mass1="", mass2="", extra="", stop=None):
    text = OSCILLATOR.read_text()
    text = text.replace('fmu = "Oscillator1"\n', f'fmu = "Oscillator1"\n{mass1}')
    text = text.replace('fmu = "Oscillator2"\n', f'fmu = "Oscillator2"\n{mass2}')
    text = text.replace("[simulation]\n", f"[simulation]\n{simulation}")
    if stop is not None:
        text = text.replace("stop = 10.0", f"stop = {stop}")
    path = tmp_path / f"{name}.toml"
    path.write_text(text + extra)
    return loader.load(path, tmp_path / "fmus", catalogue=BUILTIN)


def _results(out):
    with open(out / "results.csv") as f:
        rows = list(csv.reader(f))
    data = np.array([[float(x) for x in r] for r in rows[1:]])
    return rows[0], data


def _error(header, data):
    """Largest difference [m, m/s, N] of the recorded columns from the analytic solution."""
    exact = oscillator.analytic(data[:, 0])
    return max(float(np.abs(data[:, k] - exact[h.split(".")[1]]).max()) for k, h in enumerate(header) if k)


ME = 'interface = "model-exchange"\nrtol = 1e-9\n'


def test_me_instances_mixed_with_co_simulation_match_the_all_co_simulation_run(tmp_path):
    errors = {}
    for name, mass1, mass2 in (("cs", "", ""), ("mixed", "", ME), ("me", ME, ME)):
        sc = _oscillator(tmp_path, name, mass1=mass1, mass2=mass2, stop=1.0)
        result = runner.run_scenario(sc, tmp_path / name)
        assert result.status == "completed", result.reason
        errors[name] = _error(*_results(tmp_path / name))
    print("coupling error against the analytic solution, Gauss-Seidel h = 1 ms:", errors)
    # The coupling error (about 0.05 N in F) dominates; the FMUs' own solvers (RK4 at 1 ms,
    # CVode at rtol 1e-9) differ far less.
    assert all(1e-3 < e < 0.1 for e in errors.values())
    assert abs(errors["me"] - errors["cs"]) < 0.05 * errors["cs"]
    assert abs(errors["mixed"] - errors["cs"]) < 0.05 * errors["cs"]


def test_me_inputs_follow_the_extrapolation_polynomial(tmp_path):
    # Extrapolation 2: the master hands the ME instances the polynomial's derivatives
    # (set_real_input_derivatives) and the solver evaluates it at every right-hand side.
    errors = {}
    for order in (0, 2):
        sc = _oscillator(tmp_path, f"x{order}", simulation=f"extrapolation = {order}\n", mass1=ME, mass2=ME, stop=0.5)
        result = runner.run_scenario(sc, tmp_path / f"x{order}")
        assert result.status == "completed", result.reason
        errors[order] = _error(*_results(tmp_path / f"x{order}"))
    print(f"ME instances, Gauss-Seidel 1 ms, error against the analytic solution by extrapolation order: {errors}")
    assert errors[2] < 0.01 * errors[0]


def test_me_instances_roll_back_under_error_control(tmp_path):
    # Step doubling restores every slave's saved state twice per checked step: the ME
    # instances' FMU states, time and inputs; rejected steps are rolled back too.
    sc = _oscillator(tmp_path, "tol", simulation="tolerance = 1e-4\nextrapolation = 2\nstep_max = 0.05\n",
                     mass1=ME, mass2=ME, stop=3.0)
    result = runner.run_scenario(sc, tmp_path / "tol")
    assert result.status == "completed", result.reason
    assert result.stepping["steps_rejected"] > 0
    header, data = _results(tmp_path / "tol")
    error = _error(header, data)
    print(f"ME instances, tolerance 1e-4: {result.stepping['steps_accepted']} steps accepted, "
          f"{result.stepping['steps_rejected']} rejected, error {error:.3g} against the analytic solution")
    assert error < 5e-3
    # The same under the FMUs' own RK4 (co-simulation): about the same error.
    cs = runner.run_scenario(_oscillator(tmp_path, "tol_cs", simulation="tolerance = 1e-4\nextrapolation = 2\n"
                                         "step_max = 0.05\n", stop=3.0), tmp_path / "tol_cs")
    assert cs.status == "completed"
    assert abs(_error(*_results(tmp_path / "tol_cs")) - error) < 0.2 * error + 1e-4


def test_iterative_algorithm_converges_on_me_instances(tmp_path):
    sc = _oscillator(tmp_path, "it", simulation='iteration_tolerance = 1e-10\nmax_iterations = 50\n',
                     mass1=ME, mass2=ME, stop=1.0)
    sc.algorithm = "iterative-gauss-seidel"
    result = runner.run_scenario(sc, tmp_path / "it")
    assert result.status == "completed", result.reason
    # Converged iteration (inputs the means of a line over the step, second order) at h = 1 ms:
    # about 4e-4 N, against 0.047 N of plain Gauss-Seidel (test above).
    error = _error(*_results(tmp_path / "it"))
    print(f"iterative Gauss-Seidel on ME instances: error {error:.3g} against the analytic solution")
    assert error < 1e-3
    assert result.counters["iterations_total"] > result.n_steps


def test_group_state_restores_to_the_same_trajectory(tmp_path):
    fmu = me_only(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu")
    group = Group("ball", {"ball": open_model(fmu, "ball")}, prefixed=False)
    try:
        group.rolls_back = True
        group.setup(0.0, 3.0)
        group.enter_initialization_mode()
        group.exit_initialization_mode()
        h = group.real_refs(["h", "v"])
        group.do_step(0.0, 0.5)
        state = group.get_state()
        trajectory = []
        for k in range(3):
            group.do_step(0.5 + 0.5 * k, 0.5)
            trajectory.append(group.get_reals(h))
        group.set_state(state)
        assert group.time == 0.5
        again = []
        for k in range(3):
            group.do_step(0.5 + 0.5 * k, 0.5)
            again.append(group.get_reals(h))
        group.free_state(state)
        assert again == trajectory  # a bounce (t ~ 0.45 s, 1.2 s ...) in between, found again
        assert isinstance(group.models["ball"], Me2Model)
    finally:
        group.free()


def test_next_event_time_is_the_announced_time_event(tmp_path):
    # Stair counts up once a second through time events (nextEventTime). open_slave opens an
    # ME-only FMU as a group of one.
    stair = opening.open_slave(me_only(reference_fmu(2, "Stair"), tmp_path / "S.fmu"), "m")
    assert isinstance(stair, Group) and stair.inputs == [] and "counter" in stair.outputs
    try:
        stair.setup(0.0, 3.0)
        stair.enter_initialization_mode()
        stair.exit_initialization_mode()
        assert stair.next_event_time() == pytest.approx(1.0)
        stair.do_step(0.0, 1.5)
        assert stair.next_event_time() == pytest.approx(2.0)
        assert stair.get("counter") == 2
    finally:
        stair.free()


def _toml(tmp_path, body, simulation="step = 0.01\nstop = 3.0\n"):
    path = tmp_path / "x.toml"
    path.write_text(f"[simulation]\n{simulation}\n{body}")
    return path


# --------------------------------------------------------------------------- errors, not tracebacks

def test_a_solver_that_gives_up_ends_the_run_with_the_instance_and_time(tmp_path):
    # x' = -k x with k = 1e300: the derivatives overflow and CVode's error test fails.
    fmu = me_only(reference_fmu(2, "Dahlquist"), tmp_path / "Dahlquist.fmu")
    result, _, rows = _run(tmp_path, f'[fmus.d]\nfmu = "{fmu}"\n[fmus.d.parameters]\nk = 1e300\n')
    assert result.status == "failed"
    assert result.reason.startswith("d: the solver (cvode, rtol 1e-06) gave up: "), result.reason
    assert "at t=0 s" in result.reason
    assert len(rows) == 1


# --------------------------------------------------------------------------- the scenario keys

def test_me_keys_are_checked(tmp_path):
    ball = me_only(reference_fmu(2, "BouncingBall"), tmp_path / "B.fmu")
    body = (f'[fmus.a]\nfmu = "{ball}"\nsolver = "euler"\nrtol = 2\n'
            f'[fmus.b]\nfmu = "{reference_fmu(2, "Dahlquist")}"\ninterface = "me"\n'
            f'[fmus.c]\nfmu = "{reference_fmu(2, "Dahlquist")}"\nrtol = 1e-6\n'
            f'[fmus.d]\nfmu = "{ball}"\ninterface = "co-simulation"\n')
    with pytest.raises(ScenarioError) as raised:
        loader.load(_toml(tmp_path, body))
    problems = raised.value.problems
    assert problems[0].startswith("[fmus.a] solver: expected one of cvode, RK45, RK23, DOP853, Radau, BDF, "
                                  "LSODA"), problems
    assert "[fmus.a] rtol: expected a relative tolerance between 0 and 1, got 2" in problems
    assert problems[2].startswith("[fmus.b] interface: expected one of 'co-simulation', 'model-exchange'")
    assert f"[fmus.d] fmu: {ball} is FMI 2.0 without co-simulation; interface = 'co-simulation' expects it" \
        in problems
    assert "[fmus.c] rtol: only for an instance the master integrates (interface = 'model-exchange')" in problems


SWITCH = Path(__file__).resolve().parent / "data" / "me-switch"


@pytest.fixture(scope="module")
def switch_fmu(tmp_path_factory):
    """tests/data/me-switch built into an ME-only FMI 2.0 FMU."""
    return c_fmus.build("Switch", SWITCH / "Switch.c", (SWITCH / "modelDescription.xml").read_text(),
                        tmp_path_factory.mktemp("switch"))


def _switch(tmp_path, fmu, mode):
    return _run(tmp_path, f'[fmus.sw]\nfmu = "{fmu}"\n[fmus.sw.parameters]\nmode = {mode}\n', name=f"mode{mode}")


def test_a_chattering_state_event_ends_the_run(tmp_path, switch_fmu):
    result, _, rows = _switch(tmp_path, switch_fmu, 0.0)
    assert result.status == "failed"
    assert re.fullmatch(r"sw: more than 1000 events in one communication step \(chattering.*\) at t=1(\.0*\d*)? s",
                        result.reason), result.reason
    assert len(rows) == 101  # every point up to t = 1 s kept


def test_an_fmu_failing_in_its_event_handling_ends_the_run(tmp_path, switch_fmu):
    result, _, rows = _switch(tmp_path, switch_fmu, 1.0)
    assert result.status == "failed"
    assert re.fullmatch(r"sw: fmi2NewDiscreteStates returned fmi2Error at t=1(\.0*\d*)? s; "
                        r"FMU log: \[fmi2Error\] cannot handle the event", result.reason), result.reason
    assert len(rows) == 101


def test_an_event_iteration_that_does_not_converge_ends_the_run(tmp_path, switch_fmu):
    result, _, rows = _switch(tmp_path, switch_fmu, 3.0)
    assert result.status == "failed"
    assert re.fullmatch(r"sw: the event iteration did not converge in 100 rounds of the discrete-state update "
                        r"at t=1(\.0*\d*)? s", result.reason), result.reason
    assert len(rows) == 101


def test_an_fmu_error_inside_the_solver_ends_the_run(tmp_path, switch_fmu):
    # Raised inside CVode's right-hand side (a ctypes callback): kept, CVode stopped, reported.
    result, _, rows = _switch(tmp_path, switch_fmu, 4.0)
    assert result.status == "failed"
    assert re.fullmatch(r"sw: fmi2GetDerivatives returned fmi2Error at t=0\.5\d* s; "
                        r"FMU log: \[fmi2Error\] no derivatives past 0\.5 s", result.reason), result.reason
    # CVode's steps reach past the communication points: it asked at t >= 0.5 s from an earlier step.
    assert 40 < len(rows) <= 51 and float(rows[-1][0]) < 0.5


def test_a_terminate_request_at_an_event_ends_the_run_as_terminated(tmp_path, switch_fmu):
    result, _, rows = _switch(tmp_path, switch_fmu, 2.0)
    assert result.status == "terminated"
    assert result.reason.startswith("sw requested termination at t=1"), result.reason
    assert len(rows) == 101


@pytest.mark.parametrize("version", [2, 3])
def test_events_set_continuous_and_discrete_inputs_of_an_me_instance_as_of_co_simulation(tmp_path, version):
    # [[events]] set Feedthrough's inputs at 1 s: the continuous one at once, the discrete ones
    # (Float64 discrete, Int32, Boolean) in the event mode of the next step; the outputs follow
    # exactly as the co-simulation FMU's do.
    cs = reference_fmu(version, "Feedthrough")
    me = me_only(cs, tmp_path / "Feedthrough_me.fmu")
    events = "".join(f'[[events]]\ntime = 1.0\nvariable = "f.{n}"\nvalue = {v}\n' for n, v in (
        ("Float64_continuous_input", 2.5), ("Float64_discrete_input", 3.5), ("Int32_input", 4),
        ("Boolean_input", "true")))
    # g takes f's outputs through connections (set_reals and set_values at communication points).
    chain = "".join(f'[[connections]]\nfrom = "f.{n}_output"\nto = "g.{n}_input"\n' for n in (
        "Float64_continuous", "Float64_discrete", "Int32", "Boolean"))
    runs = {}
    for name, fmu in (("cs", cs), ("me", me)):
        result, header, rows = _run(tmp_path, f'[fmus.f]\nfmu = "{fmu}"\n[fmus.g]\nfmu = "{fmu}"\n{events}{chain}',
                                    name=name)
        assert result.status == "completed", result.reason
        runs[name] = (header, rows)
    assert runs["me"] == runs["cs"]
    header, rows = runs["me"]
    last = dict(zip(header, rows[-1]))
    for i in "fg":
        assert (last[f"{i}.Float64_continuous_output"], last[f"{i}.Float64_discrete_output"],
                last[f"{i}.Int32_output"], last[f"{i}.Boolean_output"]) == ("2.5", "3.5", "4", "1")


def test_an_me_only_fmu_in_an_ssp_runs_as_a_lone_me_instance(tmp_path):
    fmu = me_only(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu")
    result, header, rows = _run(tmp_path, f'[fmus.ball]\nfmu = "{fmu}"\n', name="toml")
    assert result.status == "completed", result.reason
    sc = loader.load(tmp_path / "toml.toml")
    export_ssp(sc, tmp_path / "ball.ssp")
    from_ssp = loader.load(tmp_path / "ball.ssp")
    assert from_ssp.instances["ball"].model_exchange
    assert runner.run_scenario(from_ssp, tmp_path / "out_ssp").status == "completed"
    with open(tmp_path / "out_ssp" / "results.csv") as f:
        assert list(csv.reader(f)) == [header, *rows]


def test_export_ssp_refuses_the_model_exchange_settings_ssp_cannot_hold(tmp_path):
    grouped = tmp_path / "grouped.toml"
    grouped.write_text(OSCILLATOR.read_text() + '\n[[groups]]\nname = "pair"\ninstances = ["mass1", "mass2"]\n')
    sc = loader.load(grouped, tmp_path / "fmus", catalogue=BUILTIN)
    sc.instances["mass1"].rtol = 1e-8
    with pytest.raises(ValueError, match=r"SSP 1.0 has no place for \[\[groups\]\] 'pair'; \[fmus.mass1\] rtol"):
        export_ssp(sc, tmp_path / "pair.ssp")
    assert not (tmp_path / "pair.ssp").exists()


def test_interface_co_simulation_of_an_fmi3_fmu_without_it_says_so(tmp_path):
    """It was told 'offers Model Exchange but not Co-Simulation or Model Exchange' (FMI 2.0's
    case: test_me_keys_are_checked)."""
    version = 3
    ball = me_only(reference_fmu(version, "BouncingBall"), tmp_path / "B.fmu")
    path = tmp_path / "cs.toml"
    path.write_text(f'[simulation]\nstep = 0.01\nstop = 0.1\n[fmus.b]\nfmu = "{ball.as_posix()}"\n'
                    f'interface = "co-simulation"\n')
    with pytest.raises(ScenarioError) as err:
        loader.load(path)
    assert err.value.problems == [f"[fmus.b] fmu: {ball} is FMI {version}.0 without co-simulation; "
                                  f"interface = 'co-simulation' expects it"]


def test_export_ssp_keeps_an_interface_that_is_the_fmus_default(tmp_path):
    """interface = 'co-simulation' on an FMU offering it is what the read-back SSP runs anyway:
    it was refused as lost; 'model-exchange' on it still is."""
    path = tmp_path / "cs.toml"
    fmu = reference_fmu(2, "Dahlquist").as_posix()
    path.write_text(f'[simulation]\nstep = 0.1\nstop = 1.0\n[fmus.d]\nfmu = "{fmu}"\ninterface = "co-simulation"\n')
    export_ssp(loader.load(path), tmp_path / "cs.ssp")
    assert not loader.load(tmp_path / "cs.ssp").instances["d"].model_exchange
    path.write_text(path.read_text().replace('"co-simulation"', '"model-exchange"'))
    with pytest.raises(ValueError, match=r"SSP 1.0 has no place for \[fmus.d\] interface"):
        export_ssp(loader.load(path), tmp_path / "me.ssp")
