"""The ends of the stroke: HydraulicsCounterbalance's end stops (and pump relief valve) on a run
past the lift, against the reference; the paper's models' warning when x_cy leaves [0, stroke]."""
import re
from pathlib import Path

import numpy as np
import pytest

from bridgelift import coupled, monolithic, parameters, validity
from bridgelift.hydraulics import counterbalance as cb, cylinder, end_stop
from bridgelift.master import runner
from bridgelift.master.resultsfile import read_results
from bridgelift.monitors import region_monitors
import builtin_models

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
P = {**parameters.defaults(), **{k: v[0] for k, v in cb.DEFAULTS.items()}}


# ------------------------------------------------------------------ the law

def test_stop_pushes_back_past_either_end_and_nowhere_inside():
    stroke, k, w = P["stroke"], P["k_stop"], P["dx_stop"]
    for x in (0.0, 0.3, stroke):
        assert end_stop.force(x, 0.5, P) == 0.0 and end_stop.force(x, -0.5, P) == 0.0
    # Past full extension it pulls the rod back in, past the tail it pushes it out: k_stop
    # beyond the onset band, with the band's half width lost.
    assert end_stop.force(stroke + 3 * w, 0.0, P) == pytest.approx(-k * 2.5 * w, rel=1e-12)
    assert end_stop.force(-3 * w, 0.0, P) == pytest.approx(k * 2.5 * w, rel=1e-12)
    # Pressing in, the damper adds c_stop d_dot (in full beyond the band).
    assert end_stop.force(stroke + 3 * w, 0.01, P) == pytest.approx(-(k * 2.5 * w + P["c_stop"] * 0.01))


def test_stop_sets_in_continuously_and_never_pulls():
    stroke, w = P["stroke"], P["dx_stop"]
    # At 1 um of penetration, pressed in at 0.1 m/s, the force is a thousandth of the damper's
    # full c_stop * 0.1: no jump where the piston touches.
    touch = end_stop.force(stroke + 1e-6, 0.1, P)
    assert -1e-3 * P["c_stop"] * 0.1 * 1.01 < touch < 0.0
    # Leaving the stop fast, the damper would pull: the stop lets go instead (one-sided).
    assert end_stop.force(stroke + w, -10.0, P) == 0.0
    assert end_stop.force(-w, 10.0, P) == 0.0


def test_force_and_held_power_include_the_stop_exactly():
    p = dict(P)
    psi, psi_dot, p1, p2 = 0.55, -0.05, 3e6, 4e7  # x_cy = 0.971 m, 2.1 cm past the stroke
    x = cylinder.x_cy(psi, p)
    S_dot = cylinder.S_dot(psi, psi_dot, p)
    assert x > p["stroke"]
    F = cb.F_n(p1, psi, psi_dot, p, p2)
    assert F == pytest.approx(p1 * p["A1"] - p2 * p["A2"] - p["f_v"] * S_dot + end_stop.force(x, S_dot, p),
                              rel=1e-14)
    rates = cb.held_rates(p["V01"] + p["A1"] * x, cb.V2(x, p), S_dot, p)
    assert rates(0.0, [p1, p2, 0.0])[2] == pytest.approx(F * S_dot, rel=1e-9)


def test_relief_valve_bounds_p1_on_the_stop():
    # The piston at rest, the pump running: eq. (12) rises by E_o Q1 / V1; above p_set the valve
    # returns the pump's flow, so p1 levels off within Q1 / K_v + dp_open / 2 above it.
    p = dict(P)
    level = p["p_set"] + p["Q1"] / p["K_v"] + p["dp_open"] / 2
    assert cb.inflow(0.0, level, p) == pytest.approx(0.0, abs=1e-12)
    assert cb.inflow(0.0, p["p_set"] - 1.0, p) == p["Q1"]


@pytest.mark.parametrize("name, value, message", [
    ("k_stop", -1.0, "k_stop: expected a finite value >= 0 [N/m], got -1.0"),
    ("dx_stop", 0.0, "dx_stop: expected a finite value > 0 [m], got 0.0"),
    ("p_set", float("nan"), "p_set: expected a finite value [Pa], got nan"),
])
def test_stop_and_relief_parameters_are_checked(name, value, message):
    with pytest.raises(ValueError) as err:
        cb.check({**P, name: value})
    assert message in err.value.problems


# ------------------------------------------------------------------ a run past the lift

STOP = 25.0  # s: the block reaches the stop at 21.58 s and rests on it from about 23 s


@pytest.fixture(scope="module")
def long_run(built_fmus, tmp_path_factory):
    """(parameters, co-simulation results, reference states, run result) of the counterbalance
    scenario run to STOP, past the end of the stroke."""
    sc = builtin_models.load(SCENARIOS / "tmm3m_lift_counterbalance.toml", stop=STOP,
                       fmu_dir=built_fmus["Mechanics"].parent)
    folder = tmp_path_factory.mktemp("end_stop")
    result = runner.run_scenario(sc, folder, monitors=[region_monitors])
    assert result.status == "completed", result.reason
    rp = monolithic.problem(sc)
    ref = coupled.solve(rp.parameters, rp.t, model=rp.model, changes=rp.changes)
    return rp.parameters, read_results(folder / "results.csv"), ref, result


def test_stop_holds_the_piston_at_the_end_with_pressures_above_the_floor(long_run):
    p, r, ref, result = long_run
    t, x = r["time"], r["hydraulics.x_cy"]
    # Measured: on the stop from 21.58 s; x_cy at most 0.9526 m, 2.6 mm in (the relief valve's
    # 1.29 MN and the load press it there).
    assert t[np.argmax(x > p["stroke"])] == pytest.approx(21.58, abs=0.05)
    on = t > 23.0
    assert np.all(x[on] > p["stroke"]) and np.max(x) < p["stroke"] + 5e-3
    for name in ("p1", "p2"):
        assert np.min(r[f"hydraulics.{name}"]) >= p["p_vap"], name
        assert np.min(ref[name]) >= p["p_vap"], name
    # p1 levels off at the relief valve's setting; p2 falls to tank once the pilot opens the valve.
    p1 = r["hydraulics.p1"][t > 24.0]
    assert np.all(np.abs(p1 - p["p_set"]) < 2e6), (p1.min(), p1.max())
    assert np.max(r["hydraulics.p1"]) < p["p_set"] + 2e6
    assert np.all(np.abs(r["hydraulics.p2"][t > 24.0] - p["p_T"]) < 0.1e6)
    # No word about regions: the stop is the model's physics.
    assert not [w for w in result.warnings if "x_cy" in w or "p_vap" in w]


def test_long_run_agrees_with_the_reference(long_run):
    p, r, ref, _ = long_run
    x_ref = np.array([cylinder.x_cy(a, p) for a in ref["psi"]])
    # Gauss-Seidel at 1 ms; measured over 0-25 s: 1.8e-4 rad (at the impact, 21.58 s), x_cy
    # 3.9e-5 m; on the stop after 23 s 4.1e-7 m in x_cy and 26 kPa in p1.
    assert np.max(np.abs(r["mechanics.psi"] - ref["psi"])) < 5e-4
    assert np.max(np.abs(r["hydraulics.x_cy"] - x_ref)) < 1e-4
    on = r["time"] > 23.0
    assert np.max(np.abs(r["hydraulics.x_cy"][on] - x_ref[on])) < 2e-6
    assert np.max(np.abs(r["hydraulics.p1"][on] - ref["p1"][on])) < 0.1e6
    # The reference's F_n has the stop's force too (measured: within 265 N of 0.5-0.8 MN).
    F_ref = monolithic.outputs(ref, p, "HydraulicsCounterbalance")["F_n"]
    assert np.max(np.abs(r["hydraulics.F_n"][on] - F_ref[on])) < 2e3


# ------------------------------------------------------------------ the paper's models: a warning

def test_region_check_names_the_times_past_either_end():
    p = parameters.values()
    check = validity.RegionCheck(p)
    for t, x in ((0.0, 0.5), (1.0, 0.96), (1.5, 0.97), (2.0, 0.5), (3.0, -0.01), (3.5, 0.2)):
        check.update(t, 5e6, 2.0, 0.0, x)
    (message,) = check.messages()
    assert message.startswith(f"hydraulics.x_cy outside the stroke [0, {validity.STROKE:g} m] in 2 spells "
                              f"between t=1 s and t=3 s"), message
    assert "farthest out 0.97 m at t=1.5 s" in message
    assert {s["what"] for s in check.spans()} == {"past the stroke"}
    # A model with end stops rests on them within its physics: shaded, not warned of.
    stops = validity.RegionCheck(p, stroke=0.9, end_stops=True)
    stops.update(0.0, 5e6, 2.0, 0.0, 0.95)
    assert stops.messages() == [] and stops.spans()[0]["what"] == "on an end stop"


def _stroke_warning(warnings):
    (found,) = [w for w in warnings if w.startswith("hydraulics.x_cy outside the stroke")]
    return float(re.search(r"t=([0-9.]+) s", found).group(1))


def test_papers_model_warns_of_the_stroke_in_a_run_and_in_the_reference(built_fmus, tmp_path):
    # The default scenario passes x_cy = 0.95 m at 21.38 s (both ways of solving it).
    sc = builtin_models.load(SCENARIOS / "tmm3m_lift.toml", stop=22.0, fmu_dir=built_fmus["Mechanics"].parent)
    result = runner.run_scenario(sc, tmp_path / "run", monitors=[region_monitors])
    assert result.status == "completed", result.reason
    ref = monolithic.run_reference(sc, tmp_path / "reference")
    assert ref.status == "completed", ref.reason
    t_run, t_ref = _stroke_warning(result.warnings), _stroke_warning(ref.warnings)
    assert t_run == pytest.approx(21.38, abs=0.02) and abs(t_run - t_ref) <= 2e-3
