"""HydraulicsCounterbalance: the valve laws, the FMU, the paper's model as its limit, the vapour
floor, and the whole 20 s lift against the monolithic reference."""
import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from bridgelift import cli, coupled, monolithic, parameters
from bridgelift.hydraulics import chamber, counterbalance as cb, cylinder, models
from bridgelift.master import runner, scenario
from bridgelift.master.resultsfile import read_results
import builtin_models

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
SCENARIO = SCENARIOS / "tmm3m_lift_counterbalance.toml"
P = {**parameters.defaults(), **{k: v[0] for k, v in cb.DEFAULTS.items()}}
DT = 1e-3


# ------------------------------------------------------------------ the laws

def test_counterbalance_valve_opens_from_its_setting_over_its_band_driven_by_the_pilot():
    p = dict(P)
    p_cb, r, band = p["p_cb"], p["r_pilot"], p["dp_cb"]
    p1 = 5e6
    shut = p_cb - r * p1  # the p2 at which the valve cracks with this pilot pressure
    assert cb.y_cb(p1, shut, p) == 0.0 and cb.y_cb(p1, shut - 1e6, p) == 0.0
    assert cb.y_cb(p1, shut + band / 2, p) == pytest.approx(0.5, rel=1e-12)
    assert cb.y_cb(p1, shut + band, p) == pytest.approx(1.0, rel=1e-12)
    assert cb.y_cb(p1, shut + 3 * band, p) == 1.0
    # Wide open it is an orifice of gain K_cb to tank; a higher pilot pressure opens it earlier.
    assert cb.Q_cb(p1, shut + 2 * band, p) == pytest.approx(p["K_cb"] * (shut + 2 * band - p["p_T"]))
    assert cb.y_cb(p1 + 1e6, shut, p) > 0.0


def test_valve_laws_are_continuously_differentiable():
    p = dict(P)
    h = 1.0  # Pa

    def slope(f, x):
        return (f(x + h) - f(x - h)) / (2 * h)

    p1 = 5e6
    crack = p["p_cb"] - p["r_pilot"] * p1
    for x in (crack, crack + p["dp_cb"] / 2, crack + p["dp_cb"]):
        f = lambda p2: cb.y_cb(p1, p2, p)
        left, right = (f(x) - f(x - 100 * h)) / (100 * h), (f(x + 100 * h) - f(x)) / (100 * h)
        assert abs(left - right) < 1e-3 * (2 / p["dp_cb"]), x
    assert slope(lambda p2: cb.Q_check(p2, p), p["p_T"]) == pytest.approx(0.0, abs=1e-3 * p["K_check"])
    assert slope(lambda x: cb.Q_vap(x, p), p["p_vap"] + p["dp_vap"]) == pytest.approx(
        0.0, abs=1e-3 * p["K_vap"])
    # The check valve and the vapour flow are shut above their pressures: eq. (12) untouched.
    assert cb.Q_check(p["p_T"], p) == cb.Q_vap(p["p_vap"] + p["dp_vap"], p) == 0.0
    # At the floor the anti-cavitation flow already supplies K_vap dp_vap / 2 (1e-2 m^3/s),
    # far above what the piston can free (A1 at 0.1 m/s: 1.3e-3 m^3/s).
    assert cb.Q_vap(p["p_vap"], p) == pytest.approx(p["K_vap"] * p["dp_vap"] / 2)
    assert cb.Q_vap(p["p_vap"], p) > 5 * p["A1"] * 0.1


def test_held_rates_are_the_plain_equations_exactly():
    p = dict(P)
    for psi, psi_dot in ((2.5, -0.01), (1.6, -0.08), (0.95, 0.02)):
        V1, S_dot = chamber.volume(psi, p), cylinder.S_dot(psi, psi_dot, p)
        rates = cb.held_rates(V1, cb.V2(cylinder.x_cy(psi, p), p), S_dot, p)
        for p1, p2 in ((1e7, 3e5), (4.6e7, 2e7), (3e6, 4.5e7), (1.5e4, 1.2e4)):
            assert rates(0.0, [p1, p2, 0.0]) == [
                models.MODELS["HydraulicsCounterbalance"].p1_dot(0.0, p1, psi, psi_dot, p),
                cb.p2_dot(0.0, p1, p2, psi, psi_dot, p),
                chamber.F_n(p1, psi, psi_dot, p, p2) * S_dot]


@pytest.mark.parametrize("name, value, message", [
    ("K_cb", -1e-9, "K_cb: expected a finite value > 0 [m3/(s.Pa)], got -1e-09"),
    ("dp_cb", 0.0, "dp_cb: expected a finite value > 0 [Pa], got 0.0"),
    ("r_pilot", -3.0, "r_pilot: expected a finite value >= 0 [1], got -3.0"),
    ("p_cb", math.inf, "p_cb: expected a finite value [Pa], got inf"),
    ("p_vap", 0.5e6, "p_vap: expected a vapour pressure below the tank pressure p_T"),
    ("stroke", 0.1, "stroke: expected a stroke longer than x0 = 0.15 m"),
])
def test_parameters_the_model_cannot_use_are_refused(name, value, message):
    with pytest.raises(ValueError) as err:
        cb.check({**P, name: value})
    assert str(err.value).startswith(message), str(err.value)


# ------------------------------------------------------------------ the FMU

def test_fmu_validates_and_keeps_the_hydraulics_interface_plus_p2(built_fmus):
    assert validate_fmu(str(built_fmus["HydraulicsCounterbalance"])) == []
    md = read_model_description(str(built_fmus["HydraulicsCounterbalance"]))
    base = read_model_description(str(built_fmus["Hydraulics"]))

    def interface(m):
        return [(v.name, v.causality, v.unit) for v in m.modelVariables if v.causality in ("input", "output")]

    assert interface(md) == interface(base) + [("p2", "output", "Pa")]
    own = {v.name for v in md.modelVariables if v.causality == "parameter"}
    inherited = {v.name for v in base.modelVariables if v.causality == "parameter"}
    assert own == (inherited - {"p2"}) | set(cb.PARAMETERS)


@pytest.mark.parametrize("chamber_, motion", [("p1", dict(Q1=0.0, psi_dot=-0.2)),
                                              ("p2", dict(psi_dot=0.2, K_check=0.0))])
def test_fmu_pressures_stay_at_or_above_the_vapour_floor(open_slave, chamber_, motion):
    # p1: no pump flow while the piston is pulled out at 0.08 m/s (the chamber's volume grows);
    # p2: the piston pushed in with the check valve shut. Eq. (12) alone falls to -70 MPa in 0.1 s.
    s = open_slave("HydraulicsCounterbalance", psi=2.2, **motion)
    seen = []
    for k in range(300):
        s.do_step(k * DT, DT)
        seen.append(s.get(chamber_))
    assert min(seen) >= P["p_vap"], min(seen)
    assert seen[-1] < P["p_vap"] + P["dp_vap"]  # it did reach the floor


# ------------------------------------------------------------------ limit case: the paper's model

WIDE_OPEN = {"p_cb": 0.0, "dp_cb": 1.0, "p_T": 3.0e6, "p2_0": 3.0e6}


@pytest.mark.parametrize("K_cb", [1e-6, 1e-5])
def test_reference_of_the_wide_open_valve_converges_to_the_papers_model(K_cb):
    # Setting 0 and a 1 Pa band: wide open at any pressure, to a tank at the paper's p2 = 3 MPa.
    # p2 stays within A2 dS/dt / K_cb of the tank; the difference from eq. (12) shrinks as 1/K_cb
    # (measured: 6.6e-8 rad and 3.0e-6 of p1 at 1e-6; ten times less at 1e-5).
    t = np.linspace(0.0, 0.3, 301)
    plain = {**parameters.defaults(), "k3": 1e6, "b3": 2e4}
    a = coupled.solve(plain, t, model="Hydraulics")
    b = coupled.solve({**plain, **{k: v[0] for k, v in cb.DEFAULTS.items()}, **WIDE_OPEN, "K_cb": K_cb},
                        t, model="HydraulicsCounterbalance")
    scale = 1e-6 / K_cb
    assert np.max(np.abs(b["p2"] - 3e6)) < 300.0 * scale
    assert np.max(np.abs(a["psi"] - b["psi"])) < 1e-7 * scale
    assert np.max(np.abs(a["p1"] - b["p1"])) < 5e-6 * scale * np.max(a["p1"])


def test_valve_held_wide_open_to_a_tank_at_the_papers_p2_is_the_papers_model(built_fmus, tmp_path):
    # The same limit through the FMUs, with a gain of 1e-7 m^3/(s Pa) (p2 within 3 kPa of the
    # tank; a wider valve only makes the embedded explicit integrator take shorter steps).
    text = SCENARIO.read_text().replace("p_cb = 50.0e6", "p_cb = 0.0\ndp_cb = 1.0\nK_cb = 1e-7\n"
                                        "p_T = 3.0e6\np2_0 = 3.0e6")
    path = tmp_path / "wide_open.toml"
    path.write_text(text)
    stop = 0.3
    runs = {}
    for name, file in (("paper", SCENARIOS / "tmm3m_lift.toml"), ("wide_open", path)):
        sc = builtin_models.load(file, stop=stop, fmu_dir=built_fmus["Mechanics"].parent)
        result = runner.run_scenario(sc, tmp_path / name)
        assert result.status == "completed", result.reason
        runs[name] = read_results(tmp_path / name / "results.csv")
    a, b = runs["paper"], runs["wide_open"]
    assert np.max(np.abs(b["hydraulics.p2"] - 3e6)) < 3e3
    assert np.max(np.abs(a["mechanics.psi"] - b["mechanics.psi"])) < 1e-6
    assert np.max(np.abs(a["hydraulics.p1"] - b["hydraulics.p1"])) < 1e-4 * np.max(a["hydraulics.p1"])
    assert np.max(np.abs(a["hydraulics.F_n"] - b["hydraulics.F_n"])) < 1e-4 * np.max(np.abs(a["hydraulics.F_n"]))


# ------------------------------------------------------------------ the whole lift

@pytest.fixture(scope="module")
def lift(built_fmus, tmp_path_factory):
    """(scenario, co-simulation results, reference states, run result) of the 20 s lift."""
    sc = builtin_models.load(SCENARIO, fmu_dir=built_fmus["Mechanics"].parent)
    folder = tmp_path_factory.mktemp("counterbalance")
    result = runner.run_scenario(sc, folder)
    assert result.status == "completed", result.reason
    rp = monolithic.problem(sc)
    assert rp.model == "HydraulicsCounterbalance"
    ref = coupled.solve(rp.parameters, rp.t, model=rp.model, changes=rp.changes)
    return sc, read_results(folder / "results.csv"), ref, result


def test_whole_lift_keeps_both_pressures_above_the_floor_and_warns_of_nothing(lift):
    _, r, ref, result = lift
    for name in ("p1", "p2"):
        assert np.min(r[f"hydraulics.{name}"]) >= P["p_vap"], name
        assert np.min(ref[name]) >= P["p_vap"], name
    # Measured: p1 stays above 2.99 MPa (the pilot holds it there), p2 above 0.19 MPa (the check valve).
    assert np.min(r["hydraulics.p1"]) > 2.5e6
    assert result.warnings == []


def test_whole_lift_agrees_with_the_reference(lift):
    _, r, ref, _ = lift
    err_psi = np.max(np.abs(r["mechanics.psi"] - ref["psi"]))
    err_p1 = np.max(np.abs(r["hydraulics.p1"] - ref["p1"]))
    err_p2 = np.max(np.abs(r["hydraulics.p2"] - ref["p2"]))
    # Gauss-Seidel at 1 ms, as for the other variants (tests/test_swap.py): measured 7.3e-5 rad,
    # 0.29 MPa (p1, at 0.23 s) and 0.48 MPa (p2, at 0.86 s, in the start-up swing; below 1 kPa after 2 s).
    assert err_psi < 2e-4, err_psi
    assert err_p1 < 0.45e6, err_p1
    assert err_p2 < 0.6e6, err_p2


def test_lift_keeps_the_default_pace_and_the_valve_carries_the_load_past_upright(lift):
    sc, r, _, _ = lift
    default = coupled.solve({**monolithic.problem(sc).parameters, "p2": 3e6}, np.array([0.0, 16.0]))
    psi = r["mechanics.psi"]
    k16 = int(round(16.0 / DT))
    # Measured: 74.75 deg against the default's 74.24 deg at 16 s; 51.8 deg at 20 s.
    assert abs(math.degrees(psi[k16] - default["psi"][-1])) < 3.0
    assert math.degrees(psi[-1]) < 53.0
    # Past upright (16.1 s) the load pulls: p2 rises steadily, to about 41 MPa, and holds it.
    p2 = r["hydraulics.p2"][k16:]
    assert np.all(np.diff(p2[::100]) > 0.0)
    assert p2[-1] > 35e6 and p2[0] < 20e6
    assert np.all(r["hydraulics.F_n"][-1000:] < 0.0)
    # Lowered at a controlled rate: the pump's, Q1 / A1 of piston speed.
    p = monolithic.problem(sc).parameters
    x = np.array([cylinder.x_cy(a, p) for a in psi[k16::500]])
    assert np.diff(x) / (500 * DT) == pytest.approx(p["Q1"] / p["A1"], rel=0.05)


def test_bad_valve_parameters_in_a_scenario_are_bad_input(built_fmus, tmp_path):
    path = tmp_path / "bad_valve.toml"
    path.write_text(SCENARIO.read_text().replace("r_pilot = 3.0", "r_pilot = 3.0\nK_cb = -1e-9"))
    with pytest.raises(scenario.ScenarioError) as err:
        builtin_models.load(path, fmu_dir=built_fmus["Mechanics"].parent)
    assert err.value.problems == [
        "[fmus.hydraulics.parameters] K_cb: expected a finite value > 0 [m3/(s.Pa)], got -1e-09"]
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out"),
                     "--fmu-dir", str(built_fmus["Mechanics"].parent)]) == 2
    assert not (tmp_path / "out").exists()


def test_region_check_uses_the_models_floor_and_knows_it_holds_the_block_past_upright():
    from bridgelift.validity import RegionCheck

    p = parameters.values()
    upright = 1.0  # rad: well past upright (72.5 deg) at phi = 0
    plain, two = RegionCheck(p), RegionCheck(p, floor=P["p_vap"], holds_overrun=True)
    for check in (plain, two):
        check.update(0.0, 5e3, upright, 0.0)   # below the floor, above vacuum
        check.update(0.001, 2e6, upright, 0.0)
    assert [m.split(" ")[0] for m in plain.messages()] == ["mechanics.psi"]  # 5 kPa is no warning there
    (message,) = two.messages()
    assert message.startswith("hydraulics.p1 < p_vap = 0.01 MPa (below the vapour floor)"), message
    assert {s["what"] for s in two.spans()} == {"p1 < p_vap", "past upright"}  # still shaded in figures
