"""The calibrated cheap estimate between step-doubling checks (master/indicators.CalibratedDoubling).

On the 20 s lift (Gauss-Seidel, extrapolation 2, tolerance 1e-4) the cheap estimate, scaled by
its calibration, is checked against step doubling at every check; where it cannot be calibrated
the indicator is step doubling itself, step for step.
"""
import json
from pathlib import Path

import numpy as np
import pytest

from bridgelift.master import indicators, runner, stepcontrol
from bridgelift.master.resultsfile import read_results
from builtin_models import load
from conftest import reference_fmu
from test_adaptive_lift import psi_error

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
TOL = 1e-4


class Kept(indicators.CalibratedDoubling):
    """The indicator itself, each one made kept in `made`, so that a test can read its checks."""

    made: list = []

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        Kept.made.append(self)


def run(tmp_path, name, scenario, fmu_dir, **settings):
    """Run `scenario` with a tolerance; (summary, results, the scenario, the indicator)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(stepcontrol, "CalibratedDoubling", Kept)
        sc = load(scenario, fmu_dir=fmu_dir, tolerance=TOL, **settings)
        runner.run_scenario(sc, tmp_path / name)
    summary = json.loads((tmp_path / name / "summary.json").read_text())
    return summary, read_results(tmp_path / name / "results.csv"), sc, Kept.made[-1]


@pytest.fixture(scope="module")
def lift(built_fmus, tmp_path_factory):
    """The 20 s lift at tolerance 1e-4, extrapolation 2: (summary, results, scenario, indicator)."""
    return run(tmp_path_factory.mktemp("lift"), "lift", SCENARIOS / "tmm3m_lift.toml",
               built_fmus["Mechanics"].parent, extrapolation=2)


def test_the_cheap_estimate_tracks_doubling_within_its_calibration_on_the_lift(lift):
    summary, _, _, indicator = lift
    checks = [(e, predicted) for _, _, e, predicted in indicator.checks if predicted is not None]
    ratio = np.array([predicted / e for e, predicted in checks])
    agreed = (ratio >= 1 / indicators.TRACK_UNDER) & (ratio <= indicators.TRACK_OVER)
    # Measured: 677 checks with a prediction, 91 % agreed, median 1.05 times doubling's, 5 % below 0.32.
    assert len(checks) > 200 and agreed.mean() > 0.65
    assert 0.5 < np.median(ratio) < 2
    # The cheap estimate stood in for doubling on most steps (4064 accepted, 678 checks).
    assert len(indicator.checks) < 0.3 * summary["steps_accepted"]
    assert indicator.calibrated and summary["steps_over_tolerance"] == 0


def test_the_error_stays_within_two_tolerances_on_the_lift(lift):
    summary, results, sc, _ = lift
    assert summary["status"] == "completed" and results["time"][-1] == 20.0
    # Measured: 4.0e-5 rad in 11 454 do_step calls (step doubling on every step: 5.1e-5 rad in 12 492).
    assert psi_error(sc, results) <= 2 * TOL
    calls = summary["counters"]["n_do_step_calls"]
    assert calls < 4 * summary["steps_accepted"]  # step doubling costs 6 per step (two FMUs)


def test_where_no_prediction_agrees_it_is_step_doubling_step_for_step(built_fmus, tmp_path, monkeypatch):
    lift_2s = SCENARIOS / "tmm3m_lift.toml"
    fmu_dir = built_fmus["Mechanics"].parent
    monkeypatch.setattr(indicators, "CHECK_EVERY", 1)
    doubling, doubled, _, _ = run(tmp_path, "doubling", lift_2s, fmu_dir, extrapolation=2, stop=2.0)
    monkeypatch.setattr(indicators, "CHECK_EVERY", 12)
    monkeypatch.setattr(indicators, "TRACK_OVER", 1e-9)  # no prediction can agree
    never, rows, _, indicator = run(tmp_path, "never", lift_2s, fmu_dir, extrapolation=2, stop=2.0)
    assert not indicator.calibrated and len(indicator.checks) >= never["steps_accepted"]
    assert never["counters"]["n_do_step_calls"] == doubling["counters"]["n_do_step_calls"]
    assert never["steps_accepted"] == doubling["steps_accepted"]
    assert (tmp_path / "never" / "results.csv").read_text() == (tmp_path / "doubling" / "results.csv").read_text()


def test_it_falls_back_to_doubling_where_doubling_sees_nothing_to_calibrate_on(tmp_path):
    # Van der Pol's outputs do not depend on the coupling: whole step and halves agree exactly, so
    # the cheap estimate (the outputs' change, not zero) has no ratio to be scaled by.
    text = (f'[simulation]\nstep = 0.01\nstop = 20.0\nalgorithm = "gauss-seidel"\nextrapolation = 2\n'
            f'[fmus.vdp]\nfmu = "{reference_fmu(2, "VanDerPol")}"\n'
            f'[fmus.through]\nfmu = "{reference_fmu(2, "Feedthrough")}"\n'
            f'[[connections]]\nfrom = "vdp.x0"\nto = "through.Float64_continuous_input"\n')
    path = tmp_path / "vdp.toml"
    path.write_text(text)
    summary, results, _, indicator = run(tmp_path, "vdp", path, None)
    assert summary["status"] == "completed" and not indicator.calibrated and indicator.checks == []
    # Every accepted step was a whole step and two halves of both FMUs.
    assert summary["counters"]["n_do_step_calls"] == 6 * (summary["steps_accepted"] + summary["steps_rejected"])
    assert len(results["time"]) == summary["steps_accepted"] + 1


def test_the_error_stays_within_two_tolerances_where_the_boom_swings(built_fmus, tmp_path):
    # Table 1 verbatim, to 14 s: the chassis falls and spins, psi swings by 0.4 rad, psi_dot reaches
    # 7 rad/s and F_n 1.8e7 N, then stay at a quarter of those peaks. Calibrated on the halves (the
    # whole steps between checks carry 2^p times their error) and judged against the run's peaks,
    # the default was 6.8 tolerances off at 14 s (21 at 20 s), with the tolerance "met".
    summary, results, sc, indicator = run(tmp_path, "table1", SCENARIOS / "paper_table1.toml",
                                          built_fmus["Mechanics"].parent, extrapolation=2, stop=14.0)
    assert summary["status"] == "completed" and summary["tolerance_met"] and indicator.calibrated
    # Measured: 1.52 tolerances in 60 484 do_step calls (20 s: 1.89; doubling on every step 1.70).
    assert psi_error(sc, results) <= 2 * TOL
