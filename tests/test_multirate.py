"""Multirate: `substeps = k` makes one instance take k equal sub-steps per communication step,
its inputs following the algorithm's polynomial (or the iterative line) within the step."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bridgelift.master.timegrid import TimeGrid
from bridgelift.master.algorithms import Connection
from bridgelift.master.execution import Execution
from bridgelift.master.runner import run_scenario
from bridgelift.master.scenario import ScenarioError
from builtin_models import load
from bridgelift.master.slave import ConfigurationError

from test_iterative import SCENARIO, _psi_error, _scenario
from test_master import bridge_like, run
from toy_slaves import Clock, LinearSlave

A0, B0 = 1.0, 3.0  # the source u = A0 + B0 t


def lag(name="lag"):
    """x' = -x + u, y = x, from x = 0."""
    return LinearSlave(name, A=[[-1.0]], B=[[1.0]], C=[[1.0]], D=[[0.0]], inputs=["u"], outputs=["y"])


def lag_exact(t):
    """x of the lag under u = A0 + B0 t from x(0) = 0."""
    return A0 - B0 + B0 * t + (B0 - A0) * np.exp(-t)


def test_sub_steps_tile_the_communication_step():
    slaves = bridge_like()
    result, _ = run(slaves, "gauss-seidel", 0.1, 0.3, extrapolation=1, algorithm_options={"substeps": {"hyd": 3}})
    assert result.status == "completed", result.reason
    steps = [c[1:] for c in slaves["hyd"].calls if isinstance(c, tuple) and c[0] == "do_step"]
    assert len(steps) == 9
    assert len([c for c in slaves["mech"].calls if isinstance(c, tuple) and c[0] == "do_step"]) == 3
    for n in range(3):
        t = n * 0.1
        for j in range(3):
            tj, hj = steps[3 * n + j]
            assert tj == pytest.approx(t + j * 0.1 / 3, abs=1e-15) and hj == pytest.approx(0.1 / 3, abs=1e-15)
        assert steps[3 * n + 2][0] + steps[3 * n + 2][1] == t + 0.1  # lands on the step's end exactly
    assert result.counters["n_do_step_calls"] == 12


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_with_held_inputs_sub_steps_change_nothing(algorithm):
    # The toy slaves are exact under a held input, and order 0 holds it over every sub-step.
    _, one = run(bridge_like(), algorithm, 0.02, 1.0)
    _, four = run(bridge_like(), algorithm, 0.02, 1.0, algorithm_options={"substeps": {"hyd": 4, "mech": 2}})
    np.testing.assert_allclose(four.rows, one.rows, rtol=0, atol=1e-12)


@pytest.mark.parametrize("algorithm, extrapolation", [("gauss-seidel", 1), ("iterative-jacobi", 0)])
def test_sub_steps_follow_the_input_line_within_the_step(algorithm, extrapolation):
    # A linear source into a lag: Gauss-Seidel interpolates the source's line from the first
    # step on, the converged iteration finds it; each sub-step takes the line's mean, so the
    # error against the exact response is that of the midpoint rule: it falls as k^-2.
    h, stop, errors = 0.1, 2.0, []
    for k in (1, 2, 4):
        slaves = {"c": Clock("c", A0, B0), "lag": lag()}
        options = {"substeps": {"lag": k}}
        if algorithm.startswith("iterative"):
            options["iteration_tolerance"] = 1e-12
        result, memory = run(slaves, algorithm, h, stop, connections=[Connection("c", "y", "lag", "u")],
                             columns=[("lag", "y")], start_values={}, extrapolation=extrapolation,
                             algorithm_options=options)
        assert result.status == "completed", result.reason
        errors.append(np.max(np.abs(np.array(memory.rows)[:, 0] - lag_exact(np.array(memory.times)))))
    orders = np.log2(np.array(errors[:-1]) / errors[1:])
    assert np.all((1.9 < orders) & (orders < 2.1)), (errors, orders)


def test_bad_substeps_are_refused():
    with pytest.raises(ConfigurationError) as err:
        Execution(bridge_like(), [Connection("hyd", "F", "mech", "F")], "jacobi", grid=TimeGrid.from_seconds(0, 0.1, 1),
                  algorithm_options={"substeps": {"hyd": 0, "pump": 2}})
    text = " ".join(err.value.problems)
    assert "substeps of hyd: expected a whole number of sub-steps >= 1, got 0" in text
    assert "unknown instance 'pump'" in text


def test_scenario_substeps(built_fmus, tmp_path):
    fmu_dir = built_fmus["Mechanics"].parent
    sc = load(_scenario(tmp_path, fmus="substeps = 4"), fmu_dir=fmu_dir)
    assert sc.algorithm_options() == {"substeps": {"hydraulics": 4}}
    with pytest.raises(ScenarioError, match=r"\[fmus.hydraulics\] substeps: expected a whole number"):
        load(_scenario(tmp_path, fmus="substeps = 2.5"), fmu_dir=fmu_dir)


def _lift(folder, instance=None, k=1, stop=0.5):
    """The default scenario stopped at `stop` [s] in `folder`, `instance` taking k sub-steps."""
    folder.mkdir()
    text = SCENARIO.read_text().replace("stop = 20.0", f"stop = {stop}")
    if instance:
        text = text.replace(f"[fmus.{instance}]\n", f"[fmus.{instance}]\nsubsteps = {k}\n")
    (folder / "lift.toml").write_text(text)
    return folder / "lift.toml"


def test_on_the_lift_hydraulics_sub_steps_buy_no_accuracy_and_mechanics_ones_little(built_fmus, tmp_path):
    # docs/scenarios.md: at 8 ms, Gauss-Seidel with extrapolation 1, over the first 0.5 s:
    # 1.38e-4 rad with or without 4 Hydraulics sub-steps, 1.15e-4 with 2 Mechanics sub-steps,
    # where halving the step gives 4 times less (second order).
    fmu_dir, h, stop = built_fmus["Mechanics"].parent, 0.008, 0.5
    errors = {}
    for instance, k in ((None, 1), ("hydraulics", 4), ("mechanics", 2)):
        path = _lift(tmp_path / str(instance), instance, k, stop)
        sc = load(path, step=h, extrapolation=1, fmu_dir=fmu_dir)
        assert sc.algorithm_options() == ({"substeps": {instance: k}} if instance else {})
        result = run_scenario(sc, path.parent / "out")
        assert result.ok, result.reason
        assert result.counters["n_do_step_calls"] == (k + 1) * result.n_steps
        errors[instance] = _psi_error(path.parent / "out", path, h, stop, fmu_dir)
    assert math.isclose(errors["hydraulics"], errors[None], rel_tol=0.01), errors
    assert 0.7 * errors[None] < errors["mechanics"] < 0.95 * errors[None], errors


def test_too_many_substeps_exit_2_at_the_scenario_check(built_fmus, tmp_path, capsys):
    # A sub-step below the 1 ns time grid, or so many that one step would run for hours where
    # no signal can stop it, is bad input: refused before anything runs or is written.
    from bridgelift import cli

    fmu_dir = str(built_fmus["Mechanics"].parent)
    for k, expected in ((10**20, "expected a whole number of sub-steps per communication step from 1 to 100000"),
                        (100_000, "100000 sub-steps of --step 1e-05 s are shorter than the master's 1 ns time grid; "
                                  "expected at most 10000")):
        path = _lift(tmp_path / str(k), "hydraulics", k)
        out = path.parent / "out"
        assert cli.main(["run", str(path), "--step", "1e-5", "--fmu-dir", fmu_dir, "--out", str(out)]) == cli.EXIT_USAGE
        err = capsys.readouterr().err
        assert str(path) in err and "[fmus.hydraulics] substeps: " + expected in err, err
        assert not out.exists()
    sc = load(_lift(tmp_path / "grid", "hydraulics", 10_000), step=1e-5, fmu_dir=built_fmus["Mechanics"].parent)
    assert sc.algorithm_options() == {"substeps": {"hydraulics": 10_000}}  # exactly 1 ns sub-steps
