"""The monolithic reference of a scenario: converged, same columns as a run, events, refusals."""
import json
from pathlib import Path

import numpy as np
import pytest

from bridgelift import cli, coupled, monolithic, parameters
from bridgelift.master import scenario
from bridgelift.master.resultsfile import read_results
from bridgelift.master import ssp_writer
import builtin_models

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
LIFT = {**parameters.values(), "k3": 1e6, "Q1": 4.6e-4, "b3": 2e4}


def test_reference_converges_as_rtol_tightens():
    t = np.linspace(0.0, 20.0, 2001)
    default = coupled.solve(LIFT, t)  # rtol 1e-10
    tight = coupled.solve(LIFT, t, rtol=1e-12, atol=1e-12)
    # Measured: 3.5e-11 rad against rtol 1e-13 (p1: 0.064 Pa).
    assert np.max(np.abs(default["psi"] - tight["psi"])) < 1e-9
    assert np.max(np.abs(default["p1"] - tight["p1"])) < 1.0
    loose = coupled.solve(LIFT, t, rtol=1e-8, atol=1e-8)
    assert np.max(np.abs(loose["psi"] - tight["psi"])) > 1e-10  # the comparison can tell rtols apart


def test_parameter_change_restarts_the_integration():
    t = np.linspace(0.0, 8.0, 801)
    same = coupled.solve(LIFT, t, changes=[(4.0, "Q1", LIFT["Q1"])])
    plain = coupled.solve(LIFT, t)
    assert np.max(np.abs(same["psi"] - plain["psi"])) < 1e-9
    stop = coupled.solve(LIFT, t, changes=[(4.0, "Q1", 0.0)])
    before, after = t <= 4.0, t > 6.0
    np.testing.assert_array_equal(stop["psi"][before], same["psi"][before])
    # Pump stopped: the block only rings on the oil column about where it was at 4 s.
    assert np.ptp(stop["psi"][after]) < 0.01 < np.ptp(plain["psi"][after])


def _scenario(tmp_path, built_fmus, extra=""):
    text = (SCENARIOS / "tmm3m_lift.toml").read_text().replace("stop = 20.0", "stop = 2.0")
    path = tmp_path / "lift.toml"
    path.write_text(text + extra)
    return path


def test_cli_reference_writes_the_columns_of_a_run(tmp_path, built_fmus):
    path = _scenario(tmp_path, built_fmus)
    fmu_dir = str(built_fmus["Mechanics"].parent)
    assert cli.main(["reference", str(path), "--out", str(tmp_path / "ref"), "--fmu-dir", fmu_dir]) == 0
    assert cli.main(["run", str(path), "--out", str(tmp_path / "run"), "--fmu-dir", fmu_dir]) == 0
    ref, run = (read_results(tmp_path / d / "results.csv") for d in ("ref", "run"))
    assert list(ref) == list(run)
    np.testing.assert_array_equal(ref["time"], run["time"])
    # Gauss-Seidel at 1 ms over 2 s: coupling error only.
    assert np.max(np.abs(ref["mechanics.psi"] - run["mechanics.psi"])) < 1e-4
    assert np.max(np.abs(ref["hydraulics.F_n"] - run["hydraulics.F_n"])) < 1e4
    summary = json.loads((tmp_path / "ref" / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["algorithm"] == "monolithic"
    assert summary["solver"]["rtol"] == 1e-10 and summary["parameters"]["k3"] == 1e6
    assert summary["parameters"]["Q1"] == 4.6e-4 and summary["parameters"]["m_s"] == parameters.ALL["m_s"].value
    assert (tmp_path / "ref" / "fig7_bridge_block.png").is_file()


def test_scenario_events_become_parameter_changes(tmp_path, built_fmus):
    # 0.5 s is no communication point of a 0.3 s grid: the master applies it at 0.6 s.
    path = _scenario(tmp_path, built_fmus, '\n[[events]]\ntime = 0.5\nvariable = "hydraulics.Q1"\nvalue = 0.0\n')
    sc = builtin_models.load(path, step=0.3, fmu_dir=built_fmus["Mechanics"].parent)
    assert monolithic.problem(sc).changes == [(0.6, "Q1", 0.0)]


def test_reference_summary_lists_the_events_as_a_run_does_and_its_figures_get_them(tmp_path, built_fmus):
    path = _scenario(tmp_path, built_fmus, '\n[[events]]\ntime = 0.5004\nvariable = "hydraulics.Q1"\nvalue = 0.0\n')
    fmu_dir = str(built_fmus["Mechanics"].parent)
    assert cli.main(["reference", str(path), "--out", str(tmp_path / "ref"), "--fmu-dir", fmu_dir,
                     "--no-plots"]) == 0
    assert cli.main(["run", str(path), "--out", str(tmp_path / "run"), "--fmu-dir", fmu_dir, "--no-plots"]) == 0
    ref, run = (json.loads((tmp_path / d / "summary.json").read_text())["events"] for d in ("ref", "run"))
    assert ref == run == [{"time": 0.5004, "acts_at": pytest.approx(0.501), "variable": "hydraulics.Q1",
                           "value": 0.0, "applied": True}]
    assert cli._summary_marks(tmp_path / "ref" / "summary.json")["events"] == ref


def test_solver_failure_keeps_the_rows_computed_before_it(tmp_path, built_fmus, monkeypatch):
    real = coupled.solve_ivp

    def gives_up_after_one_second(fun, span, y0, **kw):
        sol = real(fun, span, y0, **kw)
        keep = sol.t <= 1.0
        sol.t, sol.y, sol.success, sol.message = sol.t[keep], sol.y[:, keep], False, "step size too small"
        return sol

    monkeypatch.setattr(coupled, "solve_ivp", gives_up_after_one_second)
    sc = builtin_models.load(_scenario(tmp_path, built_fmus), fmu_dir=built_fmus["Mechanics"].parent)
    result = monolithic.run_reference(sc, tmp_path / "out")
    assert result.status == "failed" and "step size too small" in result.reason
    assert result.t_end == pytest.approx(1.0)
    rows = read_results(tmp_path / "out" / "results.csv")
    assert len(rows["time"]) == 1001 and np.all(np.isfinite(rows["mechanics.psi"]))
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["status"] == "failed"


def test_scenarios_that_are_not_the_bridge_are_refused(tmp_path, built_fmus):
    text = _scenario(tmp_path, built_fmus).read_text()
    text = text.replace('[[connections]]\nfrom = "mechanics.psi_dot"\nto = "hydraulics.psi_dot"\n', "")
    path = tmp_path / "broken.toml"
    path.write_text(text)
    # An input of a built-in model left unconnected is refused by the scenario check already ...
    with pytest.raises(scenario.ScenarioError, match="input 'psi_dot': not connected"):
        builtin_models.load(path, fmu_dir=built_fmus["Mechanics"].parent)
    # ... and held at a constant on purpose, by the reference, which solves the bridge only.
    path.write_text(text + "\n[fmus.hydraulics.start]\npsi_dot = 0.0\n")
    sc = builtin_models.load(path, fmu_dir=built_fmus["Mechanics"].parent)
    with pytest.raises(scenario.ScenarioError, match="missing mechanics.psi_dot -> hydraulics.psi_dot"):
        monolithic.problem(sc)
    assert cli.main(["reference", str(path), "--out", str(tmp_path / "o"),
                     "--fmu-dir", str(built_fmus["Mechanics"].parent)]) == 2


def test_the_reference_of_an_ssp_is_that_of_its_toml(tmp_path, built_fmus):
    fmu_dir = built_fmus["Mechanics"].parent
    sc = builtin_models.load(_scenario(tmp_path, built_fmus), fmu_dir=fmu_dir)
    ssp_writer.export_ssp(sc, tmp_path / "lift.ssp")
    monolithic.run_reference(sc, tmp_path / "toml")
    monolithic.run_reference(builtin_models.load(tmp_path / "lift.ssp"), tmp_path / "ssp")
    assert (tmp_path / "toml" / "results.csv").read_bytes() == (tmp_path / "ssp" / "results.csv").read_bytes()


def test_recorded_parameters_follow_events_and_each_instance_its_own_values(tmp_path, built_fmus):
    text = (_scenario(tmp_path, built_fmus).read_text()
            .replace("[fmus.hydraulics.parameters]\n", "[fmus.hydraulics.parameters]\nrtol = 1e-9\n")
            + '\n[record]\nvariables = ["mechanics.psi", "hydraulics.Q1", "hydraulics.rtol", "mechanics.rtol"]\n'
            + '\n[[events]]\ntime = 0.3\nvariable = "hydraulics.Q1"\nvalue = 1e-4\n')
    path = tmp_path / "ev.toml"
    path.write_text(text)
    fmu_dir = str(built_fmus["Mechanics"].parent)
    assert cli.main(["reference", str(path), "--out", str(tmp_path / "ref"), "--fmu-dir", fmu_dir]) == 0
    assert cli.main(["run", str(path), "--out", str(tmp_path / "run"), "--fmu-dir", fmu_dir]) == 0
    ref, run = (read_results(tmp_path / d / "results.csv") for d in ("ref", "run"))
    for column in ("hydraulics.Q1", "hydraulics.rtol", "mechanics.rtol"):
        np.testing.assert_array_equal(ref[column], run[column], err_msg=column)
    assert ref["hydraulics.rtol"][0] == 1e-9 != ref["mechanics.rtol"][0]


def test_an_unknown_recorded_variable_is_refused_before_solving(tmp_path, built_fmus, monkeypatch):
    sc = builtin_models.load(_scenario(tmp_path, built_fmus), fmu_dir=built_fmus["Mechanics"].parent)
    sc.record.append(("hydraulics", "solver.n_accepted"))
    monkeypatch.setattr(coupled, "solve", lambda *a, **k: pytest.fail("solved before checking"))
    with pytest.raises(scenario.ScenarioError, match="hydraulics.solver.n_accepted: not a state"):
        monolithic.run_reference(sc, tmp_path / "out")
