"""The error-controlled step and the fixed-step indicator on the lift (short stops)."""
import json
from pathlib import Path

import numpy as np
import pytest

from bridgelift import cli, coupled, monolithic, study
from bridgelift.master import runner
from bridgelift.master.resultsfile import read_results
from bridgelift.master.scenario import ScenarioError
from bridgelift.master.scenario_check import step_control_problems
from builtin_models import load

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "tmm3m_lift.toml"


def lift(tmp_path, name, built_fmus, **overrides):
    """Run the default scenario with overrides into tmp_path/name: (summary, results)."""
    sc = load(SCENARIO, fmu_dir=built_fmus["Mechanics"].parent, **overrides)
    runner.run_scenario(sc, tmp_path / name)
    return json.loads((tmp_path / name / "summary.json").read_text()), read_results(tmp_path / name / "results.csv"), sc


def psi_error(sc, results):
    p = monolithic.problem(sc, times=results["time"])
    states = coupled.solve(p.parameters, p.t, rtol=1e-10, model=p.model, changes=p.changes)
    return float(np.max(np.abs(results["mechanics.psi"] - states["psi"])))


def indicator_warnings(summary):
    return [w for w in summary["warnings"] if w.startswith("coupling error")]


def test_the_two_nonsense_runs_warn_and_the_default_stays_silent(built_fmus, tmp_path):
    jacobi, _, _ = lift(tmp_path, "jacobi", built_fmus, algorithm="jacobi", step=0.1)
    gs, _, _ = lift(tmp_path, "gs", built_fmus, algorithm="gauss-seidel", step=0.3, stop=1.0)
    default, _, _ = lift(tmp_path, "default", built_fmus, stop=2.0)
    assert len(indicator_warnings(jacobi)) == 1 and "t=0.1 s" in indicator_warnings(jacobi)[0]
    assert len(indicator_warnings(gs)) == 1 and "t=0.3 s" in indicator_warnings(gs)[0]
    assert indicator_warnings(default) == []
    # Measured: 0.18 and 0.25 of the scale at the warning, 6.5e-3 at most for the default (its first step).
    assert default["error_indicator_max"] < 0.2 * jacobi["error_indicator_max"]
    assert default["steps_accepted"] == 2000 and default["steps_rejected"] == 0


def test_error_control_with_zero_order_hold_says_it_is_first_order(built_fmus, tmp_path):
    zoh, _, _ = lift(tmp_path, "zoh", built_fmus, stop=0.05, tolerance=1e-3, extrapolation=0)
    x2, _, _ = lift(tmp_path, "x2", built_fmus, stop=0.05, tolerance=1e-3)  # no order given: 2
    first_order = lambda s: [w for w in s["warnings"] if "first order" in w]
    assert len(first_order(zoh)) == 1 and "extrapolation 0" in first_order(zoh)[0]
    assert first_order(x2) == [] and x2["extrapolation"] == 2 and x2["extrapolation_chosen"]


@pytest.fixture(scope="module")
def tolerances(built_fmus, tmp_path_factory):
    """Gauss-Seidel, extrapolation 2, step doubling over 2 s at three tolerances, and fixed steps."""
    tmp = tmp_path_factory.mktemp("tolerances")
    runs = {}
    for tol in (1e-3, 1e-4, 1e-5):
        summary, results, sc = lift(tmp, f"tol{tol}", built_fmus, stop=2.0, extrapolation=2, step=0.004,
                                    tolerance=tol)
        runs[("tolerance", tol)] = summary, psi_error(sc, results), results
    for h in (0.002, 0.001):
        summary, results, sc = lift(tmp, f"h{h}", built_fmus, stop=2.0, extrapolation=2, step=h)
        runs[("step", h)] = summary, psi_error(sc, results), results
    return runs


def test_the_error_falls_with_the_tolerance_and_stays_near_it(tolerances):
    errors = [tolerances[("tolerance", tol)][1] for tol in (1e-3, 1e-4, 1e-5)]
    assert errors[0] > errors[1] > errors[2]
    # The tolerance bounds the local error per unit step; over the lift the max psi error is
    # about 0.4 tol over 20 s (docs/scenarios.md); over these 2 s it is about 2e-5, 4.3e-6, 1e-6.
    for tol, err in zip((1e-3, 1e-4, 1e-5), errors):
        assert tol / 100 < err < 3 * tol, (tol, err)


def test_tolerance_1e4_needs_fewer_fmu_steps_than_the_fixed_step_of_the_same_accuracy(tolerances):
    summary, err, results = tolerances[("tolerance", 1e-4)]
    # The fixed step as accurate: the largest of 2 and 1 ms whose error is at most the adaptive run's.
    fixed = [h for h in (0.002, 0.001) if tolerances[("step", h)][1] <= err]
    assert fixed, {h: tolerances[("step", h)][1] for h in (0.002, 0.001)}
    # Measured: 598 steps, 1748 do_step calls, 4.3e-6 rad, against the 2 ms step's 2000 calls,
    # 3.4e-6 rad (calibrated on the halves, before issue 21's follow-up: 448 steps, 4.2e-6 rad).
    calls = summary["counters"]["n_do_step_calls"]
    assert calls < tolerances[("step", fixed[0])][0]["counters"]["n_do_step_calls"]
    assert summary["steps_rejected"] >= 1 and summary["step_max_used"] > 4 * summary["step_min_used"]
    # One row per accepted point, non-uniform times, exactly to the stop.
    assert len(results["time"]) == summary["steps_accepted"] + 1 and results["time"][-1] == 2.0


def test_a_rejected_lift_step_is_bit_identical_to_taking_the_smaller_step(built_fmus, tmp_path):
    sc = load(SCENARIO, fmu_dir=built_fmus["Mechanics"].parent, stop=0.02, extrapolation=2, step=0.004,
              tolerance=1e-6)
    sc.error_indicator = "connections"
    runner.run_scenario(sc, tmp_path / "adaptive")
    summary = json.loads((tmp_path / "adaptive" / "summary.json").read_text())
    assert summary["steps_rejected"] >= 1
    rows = (tmp_path / "adaptive" / "results.csv").read_text().splitlines()
    h1 = float(rows[2].split(",")[0])
    assert h1 < 0.004
    sc_direct = load(SCENARIO, fmu_dir=built_fmus["Mechanics"].parent, stop=h1, extrapolation=2, step=h1)
    runner.run_scenario(sc_direct, tmp_path / "direct")
    direct = (tmp_path / "direct" / "results.csv").read_text().splitlines()
    assert len(direct) == 3 and direct[2] == rows[2]


def test_tolerance_settings_are_checked(built_fmus, tmp_path, capsys):
    fmu_dir = str(built_fmus["Mechanics"].parent)
    for args, expected in [(["--tolerance", "2"], "error: "), (["--tolerance", "1e-3", "--step-min", "0.1",
                                                                  "--step-max", "0.01"], "larger than step_max")]:
        code = cli.main(["run", str(SCENARIO), "--fmu-dir", fmu_dir, "--out", str(tmp_path / "x"), *args])
        assert code == 2
        assert expected in capsys.readouterr().err
        assert not (tmp_path / "x" / "summary.json").exists()
    sc = load(SCENARIO, fmu_dir=built_fmus["Mechanics"].parent, tolerance=1e-4)
    sc.instances["hydraulics"].model_description.coSimulation.canHandleVariableCommunicationStepSize = False
    problems = step_control_problems(sc, {k: f"[simulation] {k}" for k in
                                          ("tolerance", "step_min", "step_max", "check_every")})
    assert problems == ['[simulation] tolerance: hydraulics declares canHandleVariableCommunicationStepSize="false" '
                        '(its step cannot change), so the communication step cannot be error-controlled; run '
                        'without a tolerance']


def test_scenario_keys_and_per_connection_nominal(built_fmus, tmp_path):
    text = SCENARIO.read_text().replace("[simulation]", '[simulation]\ntolerance = 1e-4\nstep_max = 0.05\n'
                                        'error_indicator = "energy"\npower_bond = ["hydraulics.W_n", "mechanics.W_psi"]', 1)
    text = text.replace('to = "mechanics.F_n"', 'to = "mechanics.F_n"\nnominal = 5e5', 1)
    path = tmp_path / "adaptive.toml"
    path.write_text(text)
    sc = load(path, fmu_dir=built_fmus["Mechanics"].parent, stop=0.5)
    assert (sc.tolerance, sc.step_max, sc.error_indicator) == (1e-4, 0.05, "energy")
    assert sc.power_bond == (("hydraulics", "W_n"), ("mechanics", "W_psi"))
    assert [c.nominal for c in sc.master_connections() if c.dst_variable == "F_n"] == [5e5]
    result = runner.run_scenario(sc, tmp_path / "energy")
    assert result.status == "completed", result.reason
    assert result.stepping["error_indicator"] == "energy" and result.stepping["step_max_used"] <= 0.05
    bad = text.replace('error_indicator = "energy"', 'error_indicator = "psychic"').replace("nominal = 5e5", "nominal = -1")
    path.write_text(bad)
    with pytest.raises(ScenarioError) as info:
        load(path, fmu_dir=built_fmus["Mechanics"].parent)
    text = str(info.value)
    assert "[simulation] error_indicator: expected one of doubling, connections, energy, got 'psychic'" in text
    assert "nominal: expected a positive number" in text


def test_study_with_tolerances_compares_at_the_runs_own_times(built_fmus, tmp_path):
    rows, _ = study.run_study(SCENARIO, steps=[4e-3], algorithms=["gauss-seidel"], orders=[2], out=tmp_path,
                              stop=1.0, fmu_dir=built_fmus["Mechanics"].parent, progress=lambda line: None,
                              tolerances=[1e-3, 1e-4], jobs=1)
    by = {r["tolerance"]: r for r in rows}
    assert set(by) == {None, 1e-3, 1e-4}
    assert by[1e-3]["max_psi"] > by[1e-4]["max_psi"] and by[1e-4]["steps_rejected"] is not None
    adaptive = json.loads((tmp_path / "study.json").read_text())["adaptive"]
    assert adaptive == [{"algorithm": "gauss-seidel", "extrapolation": 2, "tolerances": [1e-3, 1e-4],
                         "max_psi": [by[1e-3]["max_psi"], by[1e-4]["max_psi"]],
                         "steps": [by[1e-3]["steps"], by[1e-4]["steps"]], "monotone": True}]
    assert (tmp_path / "error_vs_wall.png").stat().st_size > 10_000


def test_a_toml_pointing_to_an_ssp_takes_the_step_control_keys(built_fmus, tmp_path):
    from bridgelift.master.ssp_writer import export_ssp

    export_ssp(load(SCENARIO, fmu_dir=built_fmus["Mechanics"].parent, stop=0.05), tmp_path / "lift.ssp")
    via = tmp_path / "via.toml"
    via.write_text('ssp = "lift.ssp"\n[simulation]\ntolerance = 1e-3\nstep_max = 0.01\nextrapolation = 2\n')
    sc = load(via)
    assert (sc.tolerance, sc.step_max) == (1e-3, 0.01)
    assert load(via, tolerance=1e-4).tolerance == 1e-4  # the command line wins
    via.write_text('ssp = "lift.ssp"\n[simulation]\ntolerance = 2.0\n')
    with pytest.raises(ScenarioError, match=r"\[simulation\] tolerance: expected a number between 0 and 1"):
        load(via)
