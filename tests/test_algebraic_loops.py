"""Algebraic loops between FMUs solved at initialization and at every communication point
(master/loops.py), on small PythonFMU FMUs built at test time (tests/loop_fmus.py)."""
import csv
import json
import math

import pytest
from scipy.optimize import brentq

from bridgelift.master import loader, runner
from bridgelift.master.algorithms import Connection
from bridgelift.master.slaves import open_slave

import loop_fmus

pytest.importorskip("pythonfmu.builder")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("loop_fmus")
    built = {name: loop_fmus.build(name, folder) for name in loop_fmus.SOURCES}
    built["AffineDeclared"] = loop_fmus.declare(built["Affine"], folder / "AffineDeclared.fmu", {"y": ["u"]})
    built["CubicDeclared"] = loop_fmus.declare(built["Cubic"], folder / "CubicDeclared.fmu", {"y1": ["u1", "y2"]})
    built["SquareDeclared"] = loop_fmus.declare(built["Square"], folder / "SquareDeclared.fmu", {"y": ["u"]})
    # y = x while stepping; y = u (x starts at u) in initialization mode.
    built["LagDeclared"] = loop_fmus.declare(built["Lag"], folder / "LagDeclared.fmu", {"y": []}, {"y": ["u"]})
    return built


def scenario(tmp_path, fmus, instances, connections, simulation="", name="loop"):
    """Write and load a scenario: instances {name: (fmu, parameters, start)}, connections "a.y -> b.u"."""
    text = f"[simulation]\nstep = 0.1\nstop = 1.0\n{simulation}\n"
    for inst, (fmu, parameters, start) in instances.items():
        text += f'[fmus.{inst}]\nfmu = "{fmus[fmu]}"\n'
        for table, values in (("parameters", parameters), ("start", start)):
            if values:
                text += f"[fmus.{inst}.{table}]\n" + "".join(f"{k} = {v!r}\n" for k, v in values.items())
    for c in connections:
        src, dst = c.split(" -> ")
        text += f'[[connections]]\nfrom = "{src}"\nto = "{dst}"\n'
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return loader.load(path)


def run(tmp_path, sc, name="loop"):
    """Run `sc` into tmp_path/name: (result, rows of results.csv as dicts, summary)."""
    out = tmp_path / name
    result = runner.run_scenario(sc, out)
    with open(out / "results.csv", newline="") as fh:
        rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]
    return result, rows, json.loads((out / "summary.json").read_text())


LINEAR = {"a": ("AffineDeclared", {"a": 2.0, "b": 1.0, "c": 1.0}, {}),
          "b": ("AffineDeclared", {"a": -1.5, "b": 3.0}, {})}
LINEAR_LOOP = ["a.y -> b.u", "b.y -> a.u"]


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel", "iterative-jacobi", "iterative-gauss-seidel"])
def test_a_linear_loop_has_its_exact_solution_at_every_point(tmp_path, fmus, algorithm):
    """y_a = 2 y_b + 1 + t, y_b = -1.5 y_a + 3: y_a = (7 + t) / 4 (plain iteration diverges: |2 * 1.5| > 1)."""
    sc = scenario(tmp_path, fmus, LINEAR, LINEAR_LOOP, f'algorithm = "{algorithm}"')
    result, rows, summary = run(tmp_path, sc)
    assert result.status == "completed", result.reason
    assert len(rows) == 11
    for row in rows:
        ya = (7 + row["time"]) / 4
        assert row["a.y"] == pytest.approx(ya, rel=1e-8)
        assert row["b.y"] == pytest.approx(-1.5 * ya + 3, rel=1e-8, abs=1e-8)
    counters = summary["counters"]
    assert counters["loops"] == 1 and counters["loop_residual_max"] <= 1e-8
    if not algorithm.startswith("iterative"):  # there every iteration of a step solves it again
        assert counters["loop_solves"] == 11  # one exchange after initialization, one per step
        assert counters["loop_iterations_max"] <= 2  # linear: one Newton step, a second for round-off
    init = summary["initialization"]
    assert init["inputs"]["b.u"] == pytest.approx(7 / 4, rel=1e-8)
    assert init["loops"][0]["connections"] == ["a.y -> b.u", "b.y -> a.u"]
    assert init["loops"][0]["residual"] <= 1e-8


def test_an_explicit_order_breaks_the_loop(tmp_path, fmus):
    """With `order`, no loop is solved: b gets a's value, a gets b's from the exchange before."""
    sc = scenario(tmp_path, fmus, LINEAR, LINEAR_LOOP, 'order = ["a", "b"]')
    result, rows, summary = run(tmp_path, sc)
    assert result.status == "completed", result.reason
    assert "loops" not in summary["counters"] and summary["initialization"]["loops"] == []
    assert rows[-1]["a.y"] != pytest.approx((7 + 1.0) / 4, rel=1e-3)


NONLINEAR = {"src": ("AffineDeclared", {"a": 0.0, "b": 1.0, "c": 1.0}, {}),  # u1 = 1 + t
             "cubic": ("CubicDeclared", {}, {}), "b": ("AffineDeclared", {"a": 1.0, "b": 1.0}, {})}
NONLINEAR_LOOP = ["src.y -> cubic.u1", "cubic.y1 -> b.u", "b.y -> cubic.y2"]


def cubic_root(u1: float) -> float:
    """The y1 of the nonlinear loop: y1 + 0.5 (y1 + 1)^3 = u1."""
    return brentq(lambda y: y + 0.5 * (y + 1) ** 3 - u1, -2.0, 2.0, xtol=1e-15)


@pytest.mark.parametrize("simulation", ['algorithm = "jacobi"', 'algorithm = "gauss-seidel"\nextrapolation = 2'])
def test_the_nonlinear_loop(tmp_path, fmus, simulation):
    """y1 = u1 - 0.5 y2^3 against y2 = u2 + 1, with u1 = 1 + t from a third FMU: plain iteration
    diverges (|dy1/du2| = 1.5 (y1 + 1)^2 > 1); Newton meets the root at every point (also when
    the members step with extrapolated inputs: the loop is solved from the sources' own values)."""
    sc = scenario(tmp_path, fmus, NONLINEAR, NONLINEAR_LOOP, simulation)
    result, rows, summary = run(tmp_path, sc)
    assert result.status == "completed", result.reason
    for row in rows:
        exact = cubic_root(1 + row["time"])
        assert row["cubic.y1"] == pytest.approx(exact, rel=1e-8)
        assert row["b.y"] == pytest.approx(exact + 1, rel=1e-8)
    counters = summary["counters"]
    assert counters["loop_residual_max"] <= 1e-8
    assert counters["loop_solves"] == 11 and 1 <= counters["loop_iterations_max"] <= 4
    init = summary["initialization"]["loops"][0]
    assert init["connections"] == ["cubic.y1 -> b.u", "b.y -> cubic.y2"] and 2 <= init["iterations"] <= 8
    print(f"nonlinear loop: initialization {init['iterations']} Newton iterations, residual {init['residual']:.2e}; "
          f"steps {counters['loop_iterations_total']} iterations in {counters['loop_solves']} solves, "
          f"largest residual {counters['loop_residual_max']:.2e}")


def test_a_loop_that_closes_only_at_initialization(tmp_path, fmus):
    """lag.y = lag.u in initialization mode only; aff.y = -lag.y + 3 + t: y = 1.5 there (plain
    iteration oscillates). While stepping lag.y is its state: no loop, nothing solved."""
    instances = {"lag": ("LagDeclared", {"tau": 0.5}, {}),
                 "aff": ("AffineDeclared", {"a": -1.0, "b": 3.0, "c": 1.0}, {})}
    sc = scenario(tmp_path, fmus, instances, ["lag.y -> aff.u", "aff.y -> lag.u"])
    result, rows, summary = run(tmp_path, sc)
    assert result.status == "completed", result.reason
    assert rows[0]["lag.y"] == pytest.approx(1.5, rel=1e-8) and rows[0]["aff.y"] == pytest.approx(1.5, rel=1e-8)
    init = summary["initialization"]
    assert init["inputs"] == {"aff.u": pytest.approx(1.5, rel=1e-8), "lag.u": pytest.approx(1.5, rel=1e-8)}
    assert init["loops"][0]["connections"] == ["lag.y -> aff.u", "aff.y -> lag.u"]
    assert "loops" not in summary["counters"]
    # Stepping (Jacobi): lag's explicit Euler step with u held at aff.y = 3 + t - x of the step's start.
    for before, row in zip(rows, rows[1:]):
        x = before["lag.y"]
        assert before["aff.y"] == pytest.approx(3 + before["time"] - x, rel=1e-12)
        assert row["lag.y"] == pytest.approx(x + (3 + before["time"] - 2 * x) * 0.1 / 0.5, rel=1e-12)
    assert rows[-1]["lag.y"] > 1.6


def test_a_loop_that_cannot_converge_fails_there(tmp_path, fmus):
    """u = u^2 - 0.5 + t has a real solution only while t <= 0.75: the run fails at t = 0.8,
    naming the loop and the residual, and keeps the rows up to 0.7."""
    instances = {"sq": ("SquareDeclared", {"c0": -0.5, "c1": 1.0}, {}),
                 "id": ("AffineDeclared", {"a": 1.0, "b": 0.0}, {})}
    sc = scenario(tmp_path, fmus, instances, ["sq.y -> id.u", "id.y -> sq.u"])
    result, rows, summary = run(tmp_path, sc)
    assert result.status == "failed"
    assert result.reason.startswith("algebraic loop sq.y -> id.u, id.y -> sq.u did not converge at t=0.8 s: "
                                    "normalized residual "), result.reason
    assert "after 20 Newton iterations" in result.reason
    assert [row["time"] for row in rows] == pytest.approx([0.1 * k for k in range(8)])
    for row in rows:
        c = -0.5 + row["time"]
        assert row["sq.y"] == pytest.approx((1 - math.sqrt(1 - 4 * c)) / 2, rel=1e-7)
    assert summary["status"] == "failed" and summary["t_end"] == pytest.approx(0.7)
    # The failed solve's 20 Newton steps count; the point before it converged below tolerance.
    assert summary["counters"]["loop_iterations_max"] == 20 and summary["counters"]["loop_residual_max"] <= 1e-8


def test_the_cli_exits_1_and_keeps_the_rows(tmp_path, fmus, capsys):
    from bridgelift import cli

    instances = {"sq": ("SquareDeclared", {"c0": -0.5, "c1": 1.0}, {}),
                 "id": ("AffineDeclared", {"a": 1.0, "b": 0.0}, {})}
    scenario(tmp_path, fmus, instances, ["sq.y -> id.u", "id.y -> sq.u"], name="fails")
    assert cli.main(["run", str(tmp_path / "fails.toml"), "--out", str(tmp_path / "out"), "--no-plots"]) == 1
    assert "algebraic loop sq.y -> id.u, id.y -> sq.u did not converge at t=0.8 s" in capsys.readouterr().err
    assert len((tmp_path / "out" / "results.csv").read_text().splitlines()) == 1 + 8


def test_pythonfmu_loops_say_they_may_come_from_missing_declarations(tmp_path, fmus):
    """Plain PythonFMU FMUs declare no output dependencies: the loop is solved like any other,
    and the warning says where it may come from and how to declare the dependencies."""
    undeclared = {"a": ("Affine", {"a": 2.0, "b": 1.0, "c": 1.0}, {}), "b": ("Affine", {"a": -1.5, "b": 3.0}, {})}
    sc = scenario(tmp_path, fmus, undeclared, LINEAR_LOOP)
    result, rows, summary = run(tmp_path, sc)
    assert result.status == "completed", result.reason
    assert rows[-1]["a.y"] == pytest.approx(2.0, rel=1e-8)
    warning, = [w for w in summary["warnings"] if "algebraic loop" in w]
    assert warning.startswith("algebraic loop a.y -> b.u, b.y -> a.u: solved at every communication point; "
                              "a, b declare no output dependencies (PythonFMU 0.7 writes none)")
    assert "the loop may come only from the missing declarations" in warning
    assert '<Unknown index="..." dependencies="..."/>' in warning


def test_newton_on_the_fmus_directly(fmus):
    """Loop.solve from a poor guess, on opened slaves: the solution, its iterations, its residual."""
    from bridgelift.master.loops import Loop, LoopNotConverged

    slaves = {"cubic": open_slave(fmus["CubicDeclared"], "cubic"), "b": open_slave(fmus["AffineDeclared"], "b")}
    try:
        for s in slaves.values():
            s.setup(0.0)
        slaves["b"].set("b", 1.0)
        slaves["cubic"].set("u1", 1.0)
        for s in slaves.values():
            s.enter_initialization_mode()
        loop = Loop(slaves, [Connection("cubic", "y1", "b", "u"), Connection("b", "y", "cubic", "y2")])
        u, n, residual = loop.solve(0.0, [5.0, -5.0])
        exact = cubic_root(1.0)
        assert u == pytest.approx([exact, exact + 1], rel=1e-9)
        assert residual <= 1e-8 and 1 <= n <= 20
        print(f"from (5, -5): {n} Newton iterations, residual {residual:.2e}")
        loop.max_iterations = 1
        with pytest.raises(LoopNotConverged, match="after 1 Newton iterations"):
            loop.solve(0.0, [5.0, -5.0])
    finally:
        for s in slaves.values():
            s.free()


@pytest.fixture(scope="module")
def c_cubic(tmp_path_factory):
    return loop_fmus.build_c_cubic(tmp_path_factory.mktemp("ccubic"))


def test_the_jacobian_from_fmi2_get_directional_derivative(tmp_path, fmus, c_cubic):
    """The nonlinear loop with y1 = u1 - 0.5 y2^3 in C, which provides its partial derivatives:
    Newton takes them (no difference quotients for it) and reaches the same solution."""
    from bridgelift.master.loops import Loop

    slaves = {"cubic": open_slave(c_cubic, "cubic"), "b": open_slave(fmus["AffineDeclared"], "b")}
    try:
        assert slaves["cubic"].provides_directional_derivative
        assert not slaves["b"].provides_directional_derivative
        for s in slaves.values():
            s.setup(0.0, 1.0)
        slaves["b"].set("b", 1.0)
        slaves["cubic"].set("u1", 1.0)
        for s in slaves.values():
            s.enter_initialization_mode()
        assert slaves["cubic"].directional_derivative(["y1"], ["y2"], [2.0]) == [0.0]  # y2 = 0
        loop = Loop(slaves, [Connection("cubic", "y1", "b", "u"), Connection("b", "y", "cubic", "y2")])
        u, n, residual = loop.solve(0.0, [5.0, -5.0])
        exact = cubic_root(1.0)
        assert u == pytest.approx([exact, exact + 1], rel=1e-9) and residual <= 1e-8
        assert loop.n_directional == n  # one column (y2) of cubic per Newton iteration
        print(f"with directional derivatives, from (5, -5): {n} Newton iterations, residual {residual:.2e}")
    finally:
        for s in slaves.values():
            s.free()
    instances = {**NONLINEAR, "cubic": ("CCubic", {}, {})}
    result, rows, summary = run(tmp_path, scenario(tmp_path, {**fmus, "CCubic": c_cubic}, instances, NONLINEAR_LOOP))
    assert result.status == "completed", result.reason
    assert [row["cubic.y1"] for row in rows] == pytest.approx([cubic_root(1 + row["time"]) for row in rows],
                                                              rel=1e-8)


def test_a_loop_through_an_integer_connection_is_bad_input(tmp_path):
    """Newton needs Real values: the scenario check refuses such a loop (exit 2), naming it."""
    from conftest import reference_fmu
    from bridgelift.master.scenario import ScenarioError

    feedthrough = reference_fmu(2, "Feedthrough")
    path = tmp_path / "ints.toml"
    path.write_text(f'[simulation]\nstep = 0.1\nstop = 1.0\n[fmus.a]\nfmu = "{feedthrough}"\n'
                    f'[fmus.b]\nfmu = "{feedthrough}"\n'
                    '[[connections]]\nfrom = "a.Int32_output"\nto = "b.Int32_input"\n'
                    '[[connections]]\nfrom = "b.Int32_output"\nto = "a.Int32_input"\n')
    with pytest.raises(ScenarioError) as info:
        loader.load(path)
    assert ("[[connections]]: algebraic loop a.Int32_output -> b.Int32_input, b.Int32_output -> "
            "a.Int32_input: a.Int32_output -> b.Int32_input, b.Int32_output -> a.Int32_input not Real, "
            "so the loop cannot be solved; break it or give an explicit order") in str(info.value)
    text = path.read_text().replace("stop = 1.0\n", 'stop = 1.0\norder = ["a", "b"]\n')
    path.write_text(text)
    assert loader.load(path).order == ["a", "b"]
