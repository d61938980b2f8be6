"""Coupling-error studies: observed orders, monotone errors, instability found, failures tabulated."""
import csv
import json
from pathlib import Path

import numpy as np
import pytest

from bridgelift import cli, study
from bridgelift.master import loader
from bridgelift.master.engine import Engine, SchedulerLost
from bridgelift.master.results import ArrayRecorder

from conftest import reference_fmu

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.fixture(scope="module")
def engine():
    """One local cluster for the studies of this module: started once, as a study reuses it."""
    with Engine(None, 2) as started:
        yield started


@pytest.fixture(scope="module")
def orders(built_fmus, tmp_path_factory, engine):
    """A 10 s study at 0.5, 1 and 2 ms, both algorithms, extrapolation orders 0 and 1."""
    out = tmp_path_factory.mktemp("study")
    rows, pairs = study.run_study(SCENARIOS / "tmm3m_lift.toml", steps=[0.5e-3, 1e-3, 2e-3],
                                  algorithms=["jacobi", "gauss-seidel"], orders=[0, 1], out=out, stop=10.0,
                                  fmu_dir=built_fmus["Mechanics"].parent, progress=lambda line: None,
                                  engine=engine)
    return out, rows, {(p["algorithm"], p["extrapolation"]): p for p in pairs}


def test_zero_order_hold_is_first_order_and_extrapolation_second(orders):
    _, _, pairs = orders
    # Measured (10 s): Jacobi 1.11 / 2.00, Gauss-Seidel 1.00 / 2.00.
    for algorithm in ("jacobi", "gauss-seidel"):
        assert 0.85 < pairs[(algorithm, 0)]["order_psi"] < 1.25, pairs[(algorithm, 0)]
        assert 1.8 < pairs[(algorithm, 1)]["order_psi"] < 2.2, pairs[(algorithm, 1)]
        for k in (0, 1):
            assert pairs[(algorithm, k)]["monotone"] and pairs[(algorithm, k)]["largest_stable_step"] == 2e-3


def test_study_table_and_figures(orders):
    out, rows, _ = orders
    with open(out / "study.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 12 and list(table[0]) == study.COLUMNS
    assert [(r["algorithm"], r["extrapolation"], float(r["step"])) for r in table[:3]] == [
        ("gauss-seidel", "0", 0.5e-3), ("gauss-seidel", "0", 1e-3), ("gauss-seidel", "0", 2e-3)]
    for r in table:
        assert r["status"] == "completed" and r["stable"] == "True" and int(r["steps"]) == round(10 / float(r["step"]))
        for v, _ in study.VARIABLES:
            assert 0 < float(r[f"rms_{v}"]) <= float(r[f"max_{v}"]), (r, v)
    # The interface energy residual shrinks with the step, and faster with extrapolation.
    gs = {(int(r["extrapolation"]), float(r["step"])): float(r["energy_residual_max"])
          for r in table if r["algorithm"] == "gauss-seidel"}
    assert gs[(0, 0.5e-3)] < gs[(0, 1e-3)] < gs[(0, 2e-3)]
    assert gs[(1, 2e-3)] / gs[(1, 0.5e-3)] > 1.5 * gs[(0, 2e-3)] / gs[(0, 0.5e-3)]
    summary = json.loads((out / "study.json").read_text())
    assert len(summary["pairs"]) == 4 and summary["reference_rtol"] == 1e-10
    for name in ("error_vs_step.png", "error_vs_wall.png", "energy_residual.png"):
        assert (out / name).stat().st_size > 10_000


def test_jacobi_well_past_its_limit_is_unstable_and_a_broken_run_is_a_row(built_fmus, tmp_path, engine,
                                                                          monkeypatch):
    workers = set(engine.client.scheduler_info()["workers"])

    def no_second_cluster(*args, **kwargs):
        raise AssertionError("the study started a cluster of its own")

    monkeypatch.setattr(study, "Engine", no_second_cluster)
    rows, pairs = study.run_study(SCENARIOS / "tmm3m_lift.toml", steps=[4e-3, 32e-3],
                                  algorithms=["jacobi", "no-such-algorithm"], orders=[0], out=tmp_path,
                                  stop=10.0, fmu_dir=built_fmus["Mechanics"].parent, progress=lambda line: None,
                                  engine=engine)
    # A study on a given engine leaves it running, with the same workers, for the next one.
    assert engine.client.status == "running" and set(engine.client.scheduler_info()["workers"]) == workers
    by = {(r["algorithm"], r["step"]): r for r in rows}
    assert by[("jacobi", 4e-3)]["stable"] and not by[("jacobi", 32e-3)]["stable"]
    assert by[("jacobi", 32e-3)]["status"] == "completed"
    assert "coupling looks unstable" in by[("jacobi", 32e-3)]["reason"]
    jacobi = next(p for p in pairs if p["algorithm"] == "jacobi")
    assert jacobi["largest_stable_step"] == 4e-3 and jacobi["unstable_steps"] == [32e-3]
    broken = by[("no-such-algorithm", 4e-3)]
    assert broken["status"] == "error" and "no-such-algorithm" in broken["reason"]


def test_cli_study_refuses_bad_lists(tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.main(["study", str(SCENARIOS / "tmm3m_lift.toml"), "--extrapolation", "0,3"])
    assert "expected a comma-separated list of one or more of 0, 1, 2" in capsys.readouterr().err


def test_cli_study_ends_with_one_line_when_the_scheduler_is_lost(tmp_path, monkeypatch, capsys):
    def lost(*args, **kwargs):
        raise SchedulerLost("tcp://127.0.0.1:1")

    monkeypatch.setattr(study, "run_study", lost)
    code = cli.main(["study", str(SCENARIOS / "tmm3m_lift.toml"), "--out", str(tmp_path / "out")])
    assert code == 1
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "error: lost the connection to the Dask scheduler at tcp://127.0.0.1:1")


def _scenario(tmp_path, extra_parameters="", stop=0.05):
    text = (SCENARIOS / "tmm3m_lift.toml").read_text().replace("stop = 20.0", f"stop = {stop}")
    text = text.replace("[fmus.hydraulics.parameters]\n", "[fmus.hydraulics.parameters]\n" + extra_parameters)
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_a_run_that_fails_before_its_first_row_is_a_row(built_fmus, tmp_path, engine):
    # p1_0 A1 overflows: F_n is infinite at the initial point, where the run fails.
    path = _scenario(tmp_path, "p1_0 = 1.7e308\nA1 = 10.0\n")
    rows, pairs = study.run_study(path, steps=[1e-3], algorithms=["jacobi"], orders=[0], out=tmp_path / "out",
                                  fmu_dir=built_fmus["Mechanics"].parent, progress=lambda line: None,
                                  engine=engine)
    assert len(rows) == 1 and rows[0]["status"] == "failed" and not rows[0]["stable"]
    assert "hydraulics.F_n is inf at t=0 s" in rows[0]["reason"], rows[0]["reason"]
    assert not (tmp_path / "out" / "runs" / "jacobi_x0_h0.001" / "results.csv").exists()
    assert (tmp_path / "out" / "study.json").is_file()


def test_runs_compared_to_a_reference_that_stopped_early_are_not_fitted(built_fmus, tmp_path, monkeypatch,
                                                                         engine):
    from bridgelift import coupled

    real = coupled.solve_ivp

    def gives_up_at_a_tenth(fun, span, y0, **kw):
        sol = real(fun, span, y0, **kw)
        keep = sol.t <= span[0] + 0.1 * (span[1] - span[0])
        sol.t, sol.y, sol.success, sol.message = sol.t[keep], sol.y[:, keep], False, "gave up"
        return sol

    monkeypatch.setattr(coupled, "solve_ivp", gives_up_at_a_tenth)
    rows, pairs = study.run_study(_scenario(tmp_path, stop=0.2), steps=[1e-3, 2e-3], algorithms=["gauss-seidel"],
                                  orders=[0], out=tmp_path / "out", fmu_dir=built_fmus["Mechanics"].parent,
                                  progress=lambda line: None, engine=engine)
    for r in rows:
        assert r["stable"] and r["t_end"] == pytest.approx(0.2) and r["compared_to"] == pytest.approx(0.02)
    assert pairs[0]["order_psi"] is None and pairs[0]["fitted_steps"] == []
    assert pairs[0]["largest_stable_step"] == 2e-3


def test_the_fidelity_study_and_race_share_one_cluster(tmp_path, monkeypatch):
    from bridgelift import fidelity
    from bridgelift.master import engine as engine_mod

    started, given = [], []

    class OneEngine(engine_mod.Engine):
        def start(self):
            started.append(self)
            return self  # nothing to run: run_study is replaced below

    def run_study(path, **options):
        given.append(options["engine"])
        return [], []

    monkeypatch.setattr(engine_mod, "Engine", OneEngine)
    monkeypatch.setattr(study, "run_study", run_study)
    fidelity.study_section(tmp_path / "study", SCENARIOS.parent)
    assert len(started) == 1 and given == [started[0], started[0]]


def test_a_columns_unit_is_its_declared_types_when_it_has_none_of_its_own(tmp_path):
    """BouncingBall's h has no unit attribute, only declaredType Position (m): the figures said [SI]."""
    path = tmp_path / "ball.toml"
    path.write_text(f'[simulation]\nstep = 0.01\nstop = 0.1\n[fmus.b]\nfmu = "{reference_fmu(2, "BouncingBall").as_posix()}"\n')
    sc = loader.load(path)
    assert study.column_unit(sc, "b.h") == "m"
    assert study.column_unit(sc, "b.e") == "SI"  # declares no unit at all


def test_a_reference_that_failed_before_its_first_row_compares_nothing():
    """A Model Exchange reference that failed at initialization has no rows (ArrayRecorder never
    started): the row says nothing was compared; it was an IndexError that ended the study."""
    empty = ArrayRecorder([("a", "x")]).data()
    ref = {name: np.asarray(empty[name], float) for name in ("time", "a.x")}
    run = {"time": np.array([0.0, 0.1]), "a.x": np.array([1.0, 2.0])}
    assert study.compare_columns(run, ref) == {"compared_to": None}
