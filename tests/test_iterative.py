"""Iterative coupling (master/iterative.py, master/acceleration.py): on the toy pair of test_master,
whose converged scheme has a closed form, and on the lift against the monolithic reference."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bridgelift import cli, coupled, monolithic
from bridgelift.master.timegrid import TimeGrid
from bridgelift.master.acceleration import IQNILS, Aitken, NoAcceleration
from bridgelift.master.algorithms import Connection
from bridgelift.master.execution import Execution
from bridgelift.master.iterative import IterativeGaussSeidel
from bridgelift.master.resultsfile import read_results
from bridgelift.master.runner import run_scenario
from bridgelift.master.scenario import ScenarioError
from builtin_models import load
from bridgelift.master.slave import ConfigurationError
from bridgelift.study import compare

from test_master import HYD, MECH, X0, V0, P0, Memory, bridge_like, discrete, monolithic as exact, run
from toy_slaves import LinearSlave

ITERATIVE = ["iterative-jacobi", "iterative-gauss-seidel"]
SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "tmm3m_lift.toml"


def implicit_recursion(h: float) -> np.ndarray:
    """The converged scheme's map z_{n+1} = M z_n, z = (x, v, p): each slave holds its input at
    the mean of its values at t_n and t_{n+1}, and those are consistent with the outputs."""
    P1, G1 = discrete(MECH["A"], MECH["B"], h)
    P2, G2 = discrete(HYD["A"], HYD["B"], h)
    C1, C2, D2 = MECH["C"], np.array(HYD["C"]), np.array(HYD["D"])
    # F = C2 p + D2 C1 X at both ends; hyd's input is C1 X at both ends.
    lhs = np.block([[np.eye(2) - G1 @ D2 @ C1 / 2, -G1 @ C2 / 2], [-G2 @ C1 / 2, np.eye(1)]])
    rhs = np.block([[P1 + G1 @ D2 @ C1 / 2, G1 @ C2 / 2], [G2 @ C1 / 2, P2]])
    return np.linalg.solve(lhs, rhs)


def options(**kw):
    return {"algorithm_options": {"iteration_tolerance": 1e-12, **kw}}


@pytest.mark.parametrize("algorithm", ITERATIVE)
@pytest.mark.parametrize("acceleration", ["none", "aitken", "iqn-ils"])
def test_converged_iteration_is_the_closed_form_of_the_implicit_scheme(algorithm, acceleration):
    h, n = 0.01, 100
    result, memory = run(bridge_like(), algorithm, h, n * h, **options(acceleration=acceleration))
    assert result.status == "completed", result.reason
    M, z = implicit_recursion(h), np.array([X0, V0, P0])
    for row in memory.rows:
        np.testing.assert_allclose(row, z, rtol=0, atol=1e-10)
        z = M @ z


@pytest.mark.parametrize("algorithm", ITERATIVE)
def test_converged_iteration_is_second_order_where_explicit_coupling_is_first(algorithm):
    errors = []
    for h in (0.02, 0.01, 0.005):
        _, memory = run(bridge_like(), algorithm, h, 2.0, **options(acceleration="iqn-ils"))
        errors.append(np.max(np.abs(np.array(memory.rows)[:, 0] - exact(memory.times)[:, 0])))
    orders = np.log2(np.array(errors[:-1]) / errors[1:])
    assert np.all((1.9 < orders) & (orders < 2.1)), (errors, orders)
    _, explicit = run(bridge_like(), algorithm.removeprefix("iterative-"), 0.005, 2.0)
    assert errors[-1] < np.max(np.abs(np.array(explicit.rows)[:, 0] - exact(explicit.times)[:, 0])) / 50


def _iterations(algorithm, acceleration, h=0.01):
    result, _ = run(bridge_like(), algorithm, h, 2.0, **options(acceleration=acceleration))
    assert result.status == "completed", result.reason
    c = result.counters
    assert c["iterations_mean"] == pytest.approx(c["iterations_total"] / c["n_steps"])
    # Every iteration steps each slave once.
    assert c["n_do_step_calls"] == 2 * c["iterations_total"]
    return c["iterations_total"]


def test_aitken_and_iqn_ils_need_fewer_iterations_than_none():
    gs = {a: _iterations("iterative-gauss-seidel", a) for a in ("none", "aitken", "iqn-ils")}
    assert gs["aitken"] < 0.6 * gs["none"] and gs["iqn-ils"] < 0.6 * gs["none"], gs
    jacobi = {a: _iterations("iterative-jacobi", a) for a in ("none", "iqn-ils")}
    assert jacobi["iqn-ils"] < 0.7 * jacobi["none"], jacobi


def test_aitken_on_a_scalar_linear_map_is_the_secant_method():
    # x = 0.9 x + 1 (fixed point 10): plain iteration contracts by 0.9, the secant step is exact.
    G = lambda x: 0.9 * x + 1.0
    for acceleration in (Aitken(), IQNILS()):
        acceleration.start_step()
        x = np.array([0.0])
        x = acceleration.next(x, G(x))
        x = acceleration.next(x, G(x))
        assert x[0] == pytest.approx(10.0, rel=1e-12)
    none = NoAcceleration()
    assert none.next(np.array([0.0]), G(np.array([0.0])))[0] == 1.0


def test_iqn_ils_reuses_the_columns_of_past_steps():
    # The same linear map in the next step: the kept secant makes its first update exact.
    A = np.array([[0.5, 0.3], [-0.2, 0.4]])
    G = lambda x, b: A @ x + b
    iqn = IQNILS(reused_steps=2)
    for b in (np.array([1.0, 2.0]), np.array([1.5, 1.0])):
        iqn.start_step()
        x, first = np.zeros(2), None
        for k in range(6):
            x = iqn.next(x, G(x, b))
            first = x if first is None else first
        iqn.converged()
    fixed = np.linalg.solve(np.eye(2) - A, b)
    np.testing.assert_allclose(first, fixed, rtol=1e-10)  # second step, first update


def test_iqn_ils_keeps_the_small_columns_of_a_step_next_to_the_large_reused_ones():
    # A first step from far off leaves O(1) columns; the next step has another map and starts
    # 1e-9 from its fixed point. Its own columns, 1e-9 small, are the only right secants: a
    # filter relative to the largest column dropped them and stalled on the stale ones.
    A1 = np.array([[0.0, -0.9], [0.9, 0.0]])
    A2 = np.array([[0.0, 0.9], [0.8, 0.0]])
    iqn = IQNILS(reused_steps=2)
    for A, b, start in ((A1, np.array([1.0, 2.0]), None), (A2, np.array([1.5, 1.0]), 1e-9)):
        fixed = np.linalg.solve(np.eye(2) - A, b)
        x = np.zeros(2) if start is None else fixed + start
        iqn.start_step()
        for k in range(1, 21):
            g = A @ x + b
            if np.max(np.abs(g - x)) <= 1e-14:
                break
            x = iqn.next(x, g)
        iqn.converged()
        assert k <= 5, (k, x - fixed)


class Gain(LinearSlave):
    """y = k u with k = 1 before `t_switch` [s] and `k_late` after: a feedthrough that can make
    the iteration's map expand."""

    def __init__(self, name, t_switch, k_late):
        super().__init__(name, A=[[0.0]], B=[[0.0]], C=[[0.0]], D=[[1.0]], inputs=["u"], outputs=["y"])
        self.t_switch, self.k_late = t_switch, k_late

    def _update_outputs(self) -> None:
        k = 1.0 if self.time < self.t_switch - 1e-12 else self.k_late
        self.values["y"] = k * self.values["u"]


def _gain_loop(t_switch=0.5, k_late=-1000.0):
    # Integrator x' = u, y = x, fed back through the gain: G(x) = k (x_t + h (u_t + x) / 2).
    integrator = LinearSlave("i", A=[[0.0]], B=[[1.0]], C=[[1.0]], D=[[0.0]], inputs=["u"], outputs=["y"],
                             x0=[1.0])
    slaves = {"i": integrator, "g": Gain("g", t_switch, k_late)}
    connections = [Connection("i", "y", "g", "u"), Connection("g", "y", "i", "u")]
    return slaves, connections


def test_a_step_that_does_not_converge_fails_the_run_and_keeps_the_rows_before_it():
    slaves, connections = _gain_loop()
    memory = Memory([("i", "y")])
    result = Execution(slaves, connections, "iterative-gauss-seidel", grid=TimeGrid.from_seconds(0.0, 0.01, 1.0),
                       observers=[memory], algorithm_options={"max_iterations": 8}).run()
    assert result.status == "failed"
    # The gain switches for the outputs at 0.5 s: the step from 0.49 s is the one that fails.
    assert "did not converge at t=0.49 s" in result.reason and "after 8 iterations" in result.reason
    assert "largest change in g.y" in result.reason
    assert result.t_end == pytest.approx(0.49) and memory.times[-1] == pytest.approx(0.49)
    assert len(memory.rows) == 50
    assert all(np.isfinite(memory.rows[-1]))


def test_an_expanding_map_converges_with_acceleration():
    # |dG/dx| = 1000 * 0.005 = 5: plain iteration diverges, the secant solves the linear map.
    slaves, connections = _gain_loop()
    result = Execution(slaves, connections, "iterative-gauss-seidel", grid=TimeGrid.from_seconds(0.0, 0.01, 1.0),
                       algorithm_options={"acceleration": "aitken"}).run()
    assert result.status == "completed", result.reason
    assert result.counters["iterations_max"] <= 4


def test_a_slave_without_state_support_is_refused_at_construction():
    slaves = bridge_like()
    slaves["hyd"].can_get_set_state = False
    for algorithm in ITERATIVE:
        with pytest.raises(ConfigurationError, match="hyd declares no canGetAndSetFMUstate"):
            Execution(slaves, [Connection("mech", "x", "hyd", "x"), Connection("mech", "v", "hyd", "v"),
                               Connection("hyd", "F", "mech", "F")], algorithm, grid=TimeGrid.from_seconds(0, 0.01, 1))


def test_bad_settings_are_refused_with_their_names():
    with pytest.raises(ConfigurationError) as err:
        IterativeGaussSeidel(bridge_like(), [Connection("hyd", "F", "mech", "F")],
                             iteration_tolerance=0.0, max_iterations=0, acceleration="newton")
    text = str(err.value.problems)
    assert "iteration tolerance" in text and "max iterations" in text and "acceleration" in text


# -- scenario and command line ---------------------------------------------------------

def _scenario(tmp_path, simulation="", stop=0.5, fmus=""):
    text = SCENARIO.read_text().replace("stop = 20.0", f"stop = {stop}\n{simulation}")
    text = text.replace('fmu = "Hydraulics"', f'fmu = "Hydraulics"\n{fmus}')
    path = tmp_path / "lift.toml"
    path.write_text(text)
    return path


def test_scenario_checks_the_iteration_settings(built_fmus, tmp_path):
    path = _scenario(tmp_path, 'iteration_tolerance = -1\nmax_iterations = 2.5\nacceleration = "broyden"')
    with pytest.raises(ScenarioError) as err:
        load(path, fmu_dir=built_fmus["Mechanics"].parent)
    problems = "\n".join(err.value.problems)
    assert "[simulation] iteration_tolerance: expected a number between 0 and 1" in problems
    assert "[simulation] max_iterations: expected a whole number" in problems
    assert "[simulation] acceleration: expected one of none, aitken, iqn-ils, got 'broyden'" in problems
    assert str(path) in str(err.value)


def test_command_line_overrides_and_bad_values_exit_2(built_fmus, tmp_path, capsys):
    path = _scenario(tmp_path, 'acceleration = "aitken"')
    sc = load(path, algorithm="iterative-jacobi", iteration_tolerance=1e-6, max_iterations=7,
              fmu_dir=built_fmus["Mechanics"].parent)
    assert sc.algorithm_options() == {"iteration_tolerance": 1e-6, "max_iterations": 7, "acceleration": "aitken"}
    # Explicit algorithms take no iteration settings.
    assert load(path, fmu_dir=built_fmus["Mechanics"].parent).algorithm_options() == {}
    out = tmp_path / "out"
    code = cli.main(["run", str(path), "--algorithm", "iterative-jacobi", "--iteration-tolerance", "2",
                     "--fmu-dir", str(built_fmus["Mechanics"].parent), "--out", str(out)])
    assert code == cli.EXIT_USAGE and not out.exists()
    assert "--iteration-tolerance: expected a number between 0 and 1" in capsys.readouterr().err


# -- on the lift -------------------------------------------------------------------------

def _psi_error(run_dir, path, step, stop, fmu_dir):
    p = monolithic.problem(load(path, step=step, stop=stop, fmu_dir=fmu_dir))
    ref = monolithic.outputs(coupled.solve(p.parameters, p.t, model=p.model, changes=p.changes), p.parameters, p.model)
    row = compare(read_results(run_dir / "results.csv"), ref, {"mechanics": "mechanics", "hydraulics": "hydraulics"})
    return row["max_psi"]


def test_iterative_coupling_at_8_ms_beats_explicit_gauss_seidel_on_the_lift(built_fmus, tmp_path):
    # Over 20 s (README): 9.6e-5 rad against 1.6e-4; over the first 0.5 s 6.6e-5 against 1.4e-4.
    fmu_dir, h, stop = built_fmus["Mechanics"].parent, 0.008, 0.5
    path = _scenario(tmp_path, stop=stop)
    explicit = load(path, step=h, extrapolation=1, fmu_dir=fmu_dir)
    assert run_scenario(explicit, tmp_path / "gs").ok
    iterative = load(path, step=h, algorithm="iterative-gauss-seidel", acceleration="aitken", fmu_dir=fmu_dir)
    result = run_scenario(iterative, tmp_path / "igs")
    assert result.ok, result.reason
    e_explicit = _psi_error(tmp_path / "gs", path, h, stop, fmu_dir)
    e_iterative = _psi_error(tmp_path / "igs", path, h, stop, fmu_dir)
    assert e_iterative < 0.6 * e_explicit, (e_iterative, e_explicit)
    summary = json.loads((tmp_path / "igs" / "summary.json").read_text())
    counters = summary["counters"]
    assert summary["algorithm"] == "iterative-gauss-seidel"
    assert summary["algorithm_options"] == {"acceleration": "aitken"}
    assert 1 < counters["iterations_mean"] <= counters["iterations_max"] <= 20
    assert counters["iterations_total"] == pytest.approx(counters["iterations_mean"] * summary["steps"])


def test_the_extrapolation_order_is_the_predictor_it_saves_iterations_not_accuracy():
    # At a loose tolerance a good predictor often converges in the first sweep.
    iterations, errors = [], []
    for k in (0, 1, 2):
        result, memory = run(bridge_like(), "iterative-gauss-seidel", 0.01, 2.0, extrapolation=k,
                             algorithm_options={"iteration_tolerance": 1e-5})
        assert result.status == "completed", result.reason
        iterations.append(result.counters["iterations_total"])
        errors.append(np.max(np.abs(np.array(memory.rows)[:, 0] - exact(memory.times)[:, 0])))
    assert iterations[2] < iterations[1] < iterations[0], iterations
    assert max(errors) < 1.1 * min(errors), errors


def test_a_scenario_with_an_fmu_without_state_support_is_bad_input(built_fmus, tmp_path, capsys):
    import zipfile

    source = built_fmus["Hydraulics"]
    stateless = tmp_path / "Stateless.fmu"
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(stateless, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'canGetAndSetFMUstate="true"', b'canGetAndSetFMUstate="false"')
            zout.writestr(item, data)
    path = _scenario(tmp_path)
    path.write_text(path.read_text().replace('fmu = "Hydraulics"', f'fmu = "{stateless}"')
                    .replace('algorithm = "gauss-seidel"', 'algorithm = "iterative-gauss-seidel"'))
    fmu_dir = built_fmus["Mechanics"].parent
    with pytest.raises(ScenarioError, match=r"\[simulation\] algorithm: iterative-gauss-seidel repeats each step "
                                            r"from saved FMU states, but \[fmus.hydraulics\] Stateless.fmu"):
        load(path, fmu_dir=fmu_dir)
    assert load(path, algorithm="gauss-seidel", fmu_dir=fmu_dir).algorithm == "gauss-seidel"
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--fmu-dir", str(fmu_dir), "--out", str(out)]) == cli.EXIT_USAGE
    assert not out.exists() and "canGetAndSetFMUstate" in capsys.readouterr().err


def test_bridgelift_run_iterative_writes_the_iterations_into_the_summary(built_fmus, tmp_path):
    out = tmp_path / "out"
    code = cli.main(["run", str(SCENARIO), "--algorithm", "iterative-jacobi", "--acceleration", "iqn-ils",
                     "--max-iterations", "12", "--step", "0.004", "--stop", "0.04",
                     "--fmu-dir", str(built_fmus["Mechanics"].parent), "--out", str(out)])
    assert code == cli.EXIT_OK
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algorithm_options"] == {"max_iterations": 12, "acceleration": "iqn-ils"}
    assert summary["counters"]["iterations_max"] <= 12 and summary["counters"]["iterations_total"] >= 20


@pytest.mark.parametrize("substeps", [1, 3])
def test_an_fmu_that_interpolates_inputs_gets_the_line_and_its_slope(substeps):
    from toy_slaves import Clock, InterpolatingIntegrator

    slaves = {"c": Clock("c", 1.0, 2.0), "i": InterpolatingIntegrator("i")}
    result, memory = run(slaves, "iterative-jacobi", 0.1, 1.0, connections=[Connection("c", "y", "i", "u")],
                         columns=[("i", "y")], start_values={},
                         algorithm_options={"iteration_tolerance": 1e-12, "substeps": {"i": substeps}})
    assert result.status == "completed", result.reason
    t = np.array(memory.times)
    np.testing.assert_allclose(np.array(memory.rows)[:, 0], t + t ** 2, atol=1e-12)  # the integral of 1 + 2t
    received = np.array(slaves["i"].received)
    # The last iteration of each step (and sub-step) had the line's value at its start and slope 2.
    np.testing.assert_allclose(received[-substeps:, 1], 1 + 2 * received[-substeps:, 0], atol=1e-12)
    np.testing.assert_allclose(received[-substeps:, 2], 2.0, atol=1e-9)


def test_iterative_jacobi_with_iqn_ils_converges_at_1_ms_on_the_lift(built_fmus, tmp_path):
    # At 1 ms the reused columns of earlier steps are far larger than a step's own: the run
    # failed at t = 0.467 s while the filter was relative to the largest column.
    fmu_dir = str(built_fmus["Mechanics"].parent)
    counters = {}
    for acceleration in ("none", "iqn-ils"):
        out = tmp_path / acceleration
        assert cli.main(["run", str(SCENARIO), "--algorithm", "iterative-jacobi", "--acceleration", acceleration,
                         "--stop", "0.6", "--no-plots", "--fmu-dir", fmu_dir, "--out", str(out)]) == cli.EXIT_OK
        counters[acceleration] = json.loads((out / "summary.json").read_text())["counters"]
    assert counters["iqn-ils"]["iterations_total"] < 0.8 * counters["none"]["iterations_total"], counters
