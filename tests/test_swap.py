"""Swappable hydraulic FMUs: the Q1(t) profile and the relief valve, as functions, as FMUs and
swapped into the default scenario through the same master run, against the monolithic reference."""
import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from bridgelift import cli, coupled, monolithic, parameters
from bridgelift.hydraulics import chamber, cylinder, flow, relief_valve
from bridgelift.master import runner, scenario
from bridgelift.master.resultsfile import read_results
from bridgelift.master.slave import FmuError
from bridgelift.master.fmi2 import FmuSlave
import builtin_models

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
NEW = ("HydraulicsVariableFlow", "HydraulicsReliefValve")
P = {**parameters.values(), "k3": 1e6, "Q1": 4.6e-4, "b3": 2e4}
DT = 1e-3


# ------------------------------------------------------------------ the flow table

def test_table_parses_rows_separated_by_semicolons_or_lines_numbers_by_blanks_or_commas():
    assert flow.parse_table("0 0; 2 5e-4;18 5e-4 ; 20 0;") == ((0.0, 0.0), (2.0, 5e-4), (18.0, 5e-4),
                                                              (20.0, 0.0))
    assert flow.parse_table("0, 1e-4\n  3.5,2e-4\n\n") == ((0.0, 1e-4), (3.5, 2e-4))
    assert flow.parse_table("") == () and flow.parse_table("  ;\n ") == ()
    points = ((0.0, 0.0), (2.0, 5.111e-4), (18.0, 5.111e-4), (20.0, 0.0))
    assert flow.parse_table(flow.format_table(points)) == points


@pytest.mark.parametrize("text, row, expected", [
    ("0 0; 2", "row 2 '2'", "expected two numbers 'time flow'"),
    ("0 0 1", "row 1 '0 0 1'", "expected two numbers 'time flow'"),
    ("0 0; two 1e-4", "row 2 'two 1e-4'", "expected two numbers 'time flow'"),
    ("0 nan", "row 1 '0 nan'", "must be finite"),
    ("0 0; inf 1e-4", "row 2 'inf 1e-4'", "must be finite"),
    ("0 0; 2 5e-4; 1 5e-4", "row 3 '1 5e-4'", "times must not decrease"),
    ("0 0; 1 0; 1 1e-4; 1 2e-4", "row 4 '1 2e-4'", "at most two rows may share a time"),
])
def test_a_malformed_table_names_the_parameter_the_row_and_what_was_expected(text, row, expected):
    with pytest.raises(flow.ProfileError) as info:
        flow.parse_table(text)
    message = str(info.value)
    assert message.startswith(f"Q1_table: {row}: ") and expected in message, message


def test_a_table_that_is_not_text_is_refused():
    with pytest.raises(flow.ProfileError, match="Q1_table: expected a string"):
        flow.parse_table(4.6e-4)


def test_evaluation_is_linear_between_points_and_holds_the_end_values():
    points = flow.parse_table("1 0; 3 4e-4; 5 4e-4; 6 1e-4")
    assert [flow.evaluate(points, t) for t in (1.0, 3.0, 5.0, 6.0)] == [0.0, 4e-4, 4e-4, 1e-4]
    assert flow.evaluate(points, 2.0) == pytest.approx(2e-4, rel=1e-15)
    assert flow.evaluate(points, 5.5) == pytest.approx(2.5e-4, rel=1e-15)
    # Outside the table the end values hold: the first before it, the last after it.
    assert flow.evaluate(points, -10.0) == 0.0 and flow.evaluate(points, 0.999) == 0.0
    assert flow.evaluate(points, 6.001) == 1e-4 and flow.evaluate(points, 1e6) == 1e-4
    assert flow.evaluate(flow.parse_table("7 3e-4"), 0.0) == flow.evaluate(((7.0, 3e-4),), 99.0) == 3e-4


def test_two_points_at_one_time_are_a_step_that_applies_from_that_time_on():
    points = flow.parse_table("0 1e-4; 2 1e-4; 2 5e-4; 4 5e-4")
    assert flow.evaluate(points, 2.0 - 1e-12) == pytest.approx(1e-4)
    assert flow.evaluate(points, 2.0) == 5e-4 and flow.evaluate(points, 3.0) == 5e-4


def test_ramp_hold_ramp_shortcut():
    Q = 5e-4
    assert flow.ramp_hold_ramp(Q, 2.0, 16.0, 2.0) == ((0.0, 0.0), (2.0, Q), (18.0, Q), (20.0, 0.0))
    assert flow.ramp_hold_ramp(Q, 0.0, 0.0, 0.0) == ((0.0, Q),)  # constant Q1, as Hydraulics
    ramp_only = flow.ramp_hold_ramp(Q, 3.0, 0.0, 0.0)           # t_hold = 0: held to the end
    assert flow.evaluate(ramp_only, 1.5) == pytest.approx(Q / 2) and flow.evaluate(ramp_only, 1e4) == Q
    stop = flow.ramp_hold_ramp(Q, 0.0, 5.0, 0.0)                # t_ramp_down = 0: stops at once
    assert flow.evaluate(stop, 4.999) == Q and flow.evaluate(stop, 5.0) == 0.0


@pytest.mark.parametrize("durations, message", [
    ((-1.0, 0.0, 0.0), "t_ramp_up: expected a duration >= 0 s"),
    ((0.0, math.nan, 0.0), "t_hold: expected a duration >= 0 s"),
    ((0.0, 1.0, math.inf), "t_ramp_down: expected a duration >= 0 s"),
    ((2.0, 0.0, 2.0), "t_ramp_down = 2.0 s has no effect with t_hold = 0 s"),
])
def test_a_shortcut_that_makes_no_sense_is_refused(durations, message):
    with pytest.raises(flow.ProfileError, match=message.replace("(", r"\(")):
        flow.ramp_hold_ramp(4.6e-4, *durations)


def test_a_non_empty_table_wins_over_the_shortcut():
    p = {"Q1": 4.6e-4, "Q1_table": "", "t_ramp_up": 2.0, "t_hold": 16.0, "t_ramp_down": 2.0}
    assert flow.profile(p) == flow.ramp_hold_ramp(4.6e-4, 2.0, 16.0, 2.0)
    assert flow.Q1(1.0, p) == pytest.approx(2.3e-4)
    p["Q1_table"] = "0 1e-4; 10 3e-4"
    assert flow.profile(p) == ((0.0, 1e-4), (10.0, 3e-4))
    assert flow.Q1(5.0, p) == pytest.approx(2e-4)


def test_variable_flow_pressure_law_is_eq12_with_Q1_of_t():
    p = {**P, "Q1_table": "0 0; 2 5e-4", "t_ramp_up": 0.0, "t_hold": 0.0, "t_ramp_down": 0.0}
    for t, psi, psi_dot in [(0.5, 2.5, -0.01), (1.7, 2.2, -0.07), (3.0, 1.5, 0.02)]:
        expected = chamber.p1_dot(3e7, psi, psi_dot, p, Q1=flow.evaluate(((0, 0), (2, 5e-4)), t))
        assert flow.p1_dot(t, 3e7, psi, psi_dot, p) == expected
    assert coupled.PRESSURE_RATES["HydraulicsVariableFlow"] is flow.p1_dot


# ------------------------------------------------------------------ the relief valve

def _valve(**kw):
    return {**P, **{k: v[0] for k, v in relief_valve.DEFAULTS.items()}, **kw}


def test_relief_valve_is_shut_up_to_p_set_and_linear_with_gain_K_v_above_the_opening_band():
    p = _valve()
    p_set, K_v, w = p["p_set"], p["K_v"], p["dp_open"]
    assert (p_set, K_v, w) == (45e6, 4.6e-10, 1e5)
    assert relief_valve.Q_relief(0.0, p) == relief_valve.Q_relief(p_set, p) == 0.0
    for d in (w, 2 * w, 1e6, 5e6):
        assert relief_valve.Q_relief(p_set + d, p) == pytest.approx(K_v * (d - w / 2), rel=1e-12)
    # The default gain returns the default pump flow 1 MPa above p_set (plus half the band).
    assert relief_valve.Q_relief(p_set + 1e6 + w / 2, p) == pytest.approx(4.6e-4, rel=1e-12)


def test_relief_valve_characteristic_is_continuously_differentiable():
    p = _valve()
    p_set, K_v, w = p["p_set"], p["K_v"], p["dp_open"]
    h = 1.0  # Pa

    def slope(x):
        return (relief_valve.Q_relief(x + h, p) - relief_valve.Q_relief(x - h, p)) / (2 * h)

    for x, expected in [(p_set, 0.0), (p_set + w, K_v), (p_set + w / 2, K_v / 2)]:
        assert slope(x) == pytest.approx(expected, abs=1e-4 * K_v), x
    # dp_open = 0 is the plain kinked linear law.
    kinked = _valve(dp_open=0.0)
    assert relief_valve.Q_relief(p_set + 1e5, kinked) == pytest.approx(K_v * 1e5, rel=1e-12)


def test_relief_valve_pressure_law_is_eq12_with_the_relieved_flow_taken_off():
    p = _valve()
    for p1 in (12.5e6, 45.05e6, 47e6, 90e6):
        expected = chamber.p1_dot(p1, 2.4, -0.05, p, Q1=p["Q1"] - relief_valve.Q_relief(p1, p))
        assert relief_valve.p1_dot(0.3, p1, 2.4, -0.05, p) == expected
    assert relief_valve.p1_dot(0.3, 12.5e6, 2.4, -0.05, p) == chamber.p1_dot(12.5e6, 2.4, -0.05, p)
    assert coupled.PRESSURE_RATES["HydraulicsReliefValve"] is relief_valve.p1_dot


@pytest.mark.parametrize("name, value", [("p_set", math.inf), ("K_v", -1e-10), ("dp_open", -1.0),
                                         ("dp_open", math.nan)])
def test_relief_valve_refuses_parameters_it_cannot_use(name, value):
    with pytest.raises(ValueError, match=f"^{name}: expected"):
        relief_valve.check(_valve(**{name: value}))


# ------------------------------------------------------------------ the FMUs

@pytest.mark.parametrize("name", NEW)
def test_new_fmus_validate_and_keep_the_hydraulics_interface(built_fmus, name):
    assert validate_fmu(str(built_fmus[name])) == []
    md = read_model_description(str(built_fmus[name]))
    assert md.modelName == name and md.coSimulation.modelIdentifier == name
    assert md.coSimulation.canGetAndSetFMUstate
    base = read_model_description(str(built_fmus["Hydraulics"]))

    def interface(m):
        return [(v.name, v.causality, v.unit) for v in m.modelVariables
                if v.causality in ("input", "output")]

    assert interface(md) == interface(base)
    own = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    inherited = {v.name for v in base.modelVariables if v.causality == "parameter"}
    assert inherited <= set(own)
    extra = set(own) - inherited
    assert extra == set(flow.PARAMETERS if name == "HydraulicsVariableFlow" else relief_valve.PARAMETERS)
    assert own["Q1"].variability == "tunable"
    assert all(own[n].variability == "fixed" for n in extra)


def test_Q1_table_is_a_string_parameter(built_fmus):
    md = read_model_description(str(built_fmus["HydraulicsVariableFlow"]))
    v = {v.name: v for v in md.modelVariables}
    assert (v["Q1_table"].type, v["Q1_table"].start) == ("String", "")
    assert (v["t_ramp_up"].unit, v["t_hold"].unit, v["t_ramp_down"].unit) == ("s", "s", "s")
    assert {u.name for u in read_model_description(
        str(built_fmus["HydraulicsReliefValve"])).unitDefinitions} >= {"Pa", "m3/(s.Pa)"}


def _steps(slave, n, t0=0.0):
    for k in range(n):
        slave.do_step(t0 + k * DT, DT)
    return slave.get("p1")


def test_variable_flow_with_default_parameters_is_the_hydraulics_fmu(open_slave):
    plain = open_slave("Hydraulics", psi=2.45, psi_dot=-0.03, Q1=4.6e-4)
    swapped = open_slave("HydraulicsVariableFlow", psi=2.45, psi_dot=-0.03, Q1=4.6e-4)
    assert _steps(swapped, 50) == _steps(plain, 50)
    assert swapped.get("F_n") == plain.get("F_n") and swapped.get("x_cy") == plain.get("x_cy")


def test_variable_flow_fmu_follows_Q1_of_t_inside_each_step(open_slave):
    # The block held at psi_0 (x_cy = x0, dS/dt = 0): p1 - p1_0 = E_o/V times the pumped volume,
    # the integral of the profile. Dormand-Prince integrates a linear Q1(t) exactly when it is
    # evaluated at the stage times; holding Q1 over each step would be off by Q1' DT / 2 per step.
    h = open_slave("HydraulicsVariableFlow", psi_dot=0.0, Q1_table="0 0; 0.02 4e-4; 0.03 4e-4; 0.05 1e-4")
    p = parameters.values()
    V = p["V01"] + p["A1"] * p["x0"]
    volume = 0.5 * 0.02 * 4e-4 + 0.01 * 4e-4 + 0.5 * 0.02 * (4e-4 + 1e-4) + 0.01 * 1e-4
    p1 = _steps(h, 60)
    assert p1 == pytest.approx(p["p1_0"] + p["E_o"] / V * volume, rel=1e-12)


def test_relief_valve_fmu_settles_where_the_valve_returns_the_pump_flow(open_slave):
    # Block still: dp1/dt = E_o/V (Q1 - Q_relief(p1)), a lag of V/(E_o K_v) = 3 ms towards
    # the pressure at which the valve passes all of Q1.
    h = open_slave("HydraulicsReliefValve", psi_dot=0.0, Q1=4.6e-4, p1_0=44.9e6)
    p = _valve()
    p_end = p["p_set"] + p["dp_open"] / 2 + 4.6e-4 / p["K_v"]
    p1 = [_steps(h, 1, k * DT) for k in range(100)]
    assert max(p1) <= p_end * (1 + 1e-9) and p1[-1] == pytest.approx(p_end, rel=1e-9)
    plain = open_slave("Hydraulics", psi_dot=0.0, Q1=4.6e-4, p1_0=44.9e6)
    assert _steps(plain, 100) > 70e6  # eq. (12) alone: no limit


def test_variable_flow_state_round_trips_with_its_table(open_slave):
    h = open_slave("HydraulicsVariableFlow", psi_dot=-0.01, Q1_table="0 0; 0.01 4e-4; 0.02 1e-4")
    _steps(h, 5)
    state = h.get_state()
    blob = h._fmu.serializeFMUstate(state)  # pythonfmu writes JSON: the table must survive it
    h.free_state(state)
    first = _steps(h, 20, 5 * DT)
    h.set_state(h._fmu.deSerializeFMUstate(blob))
    assert h.get("Q1_table") == "0 0; 0.01 4e-4; 0.02 1e-4"
    assert _steps(h, 20, 5 * DT) == first

def test_a_malformed_table_fails_initialization_with_a_message_naming_it(built_fmus):
    s = FmuSlave(built_fmus["HydraulicsVariableFlow"], "vf")
    try:
        s.setup(0.0)
        s.set("Q1_table", "0 0; 2 5e-4 1")
        s.enter_initialization_mode()
        with pytest.raises(FmuError) as info:
            s.exit_initialization_mode()
    finally:
        s.free()
    assert info.value.call == "fmi2ExitInitializationMode"
    assert ("HydraulicsVariableFlow 'vf': Q1_table: row 2 '2 5e-4 1': expected two numbers "
            "'time flow' (time [s], flow [m^3/s]), got 3 fields") in str(info.value)


# ------------------------------------------------------------------ swapped into the scenario

STOP = 5.0  # s: the valve acts within the first 1.6 s, the ramp within the first 2 s


@pytest.fixture(scope="module")
def runs(built_fmus, tmp_path_factory):
    """name -> (scenario, results) of the default scenario and the two swaps, run to STOP by the same master."""
    out = {}
    for name in ("tmm3m_lift", "tmm3m_lift_variable_flow", "tmm3m_lift_relief_valve"):
        sc = builtin_models.load(SCENARIOS / f"{name}.toml", stop=STOP, fmu_dir=built_fmus["Mechanics"].parent)
        folder = tmp_path_factory.mktemp(name)
        result = runner.run_scenario(sc, folder)
        assert result.status == "completed", result.reason
        out[name] = sc, read_results(folder / "results.csv")
    return out


def _reference(sc, r):
    # As `bridgelift reference` poses it: every parameter as the FMUs use it (start values,
    # strings included, overridden by the scenario) and the hydraulic FMU's own pressure law.
    rp = monolithic.problem(sc)
    assert rp.model == sc.instances["hydraulics"].model_description.modelName
    assert np.array_equal(rp.t, r["time"])
    return coupled.solve(rp.parameters, rp.t, model=rp.model, changes=rp.changes)


def _at(r, t):
    return r["mechanics.psi"][int(round(t / DT))]


def test_the_scenarios_pick_the_fmu_and_change_nothing_else(runs):
    default = runs["tmm3m_lift"][0]
    for name, fmu in (("tmm3m_lift_variable_flow", "HydraulicsVariableFlow"),
                      ("tmm3m_lift_relief_valve", "HydraulicsReliefValve")):
        sc = runs[name][0]
        assert sc.instances["hydraulics"].fmu.name == f"{fmu}.fmu"
        assert (sc.algorithm, sc.step, sc.connections) == (default.algorithm, default.step,
                                                           default.connections)
        assert sc.instances["mechanics"].parameters == default.instances["mechanics"].parameters


def test_ramped_flow_starts_the_lift_more_slowly_and_matches_the_reference(runs):
    _, const = runs["tmm3m_lift"]
    sc, ramp = runs["tmm3m_lift_variable_flow"]
    psi_0 = ramp["mechanics.psi"][0]
    # psi decreases while lifting: the ramp has lifted less at every point of the first seconds.
    for t in (1.0, 2.0, 3.0, 5.0):
        assert psi_0 - _at(ramp, t) < psi_0 - _at(const, t) - math.radians(1.0), t
    # Measured: 4.7 deg (ramp) against 8.8 deg (constant flow) at 2 s.
    assert math.degrees(psi_0 - _at(ramp, 2.0)) == pytest.approx(4.67, abs=0.05)
    ref = _reference(sc, ramp)
    err_psi = np.max(np.abs(ramp["mechanics.psi"] - ref["psi"]))
    err_p1 = np.max(np.abs(ramp["hydraulics.p1"] - ref["p1"]))
    # Gauss-Seidel at 1 ms: measured 4.9e-5 rad and 0.29 MPa, as the default scenario's coupling
    # error. A ramp 50 ms longer in the reference alone moves psi by 2.4e-3 rad.
    assert err_psi < 2e-4, err_psi
    assert err_p1 < 0.45e6, err_p1


def test_relief_valve_caps_p1_and_matches_the_reference(runs):
    _, const = runs["tmm3m_lift"]
    sc, valve = runs["tmm3m_lift_relief_valve"]
    p = monolithic.problem(sc).parameters
    p1 = valve["hydraulics.p1"]
    S_dot = np.array([cylinder.S_dot(a, b, p) for a, b in zip(valve["mechanics.psi"],
                                                                valve["mechanics.psi_dot"])])
    # At the peak dp1/dt = 0: the valve passes Q1 plus the oil the falling piston pushes out.
    allowed = p["p_set"] + p["dp_open"] / 2 + (p["Q1"] + p["A1"] * np.max(-S_dot)) / p["K_v"]
    assert p["p_set"] < np.max(p1) <= allowed + 0.05e6, (np.max(p1), allowed)
    assert np.max(p1) < 50e6 and np.max(const["hydraulics.p1"]) > 85e6
    # The relieved oil is missing from the lift, but the block is held and rises.
    assert _at(valve, 5.0) < valve["mechanics.psi"][0] - math.radians(10.0)
    assert _at(valve, 5.0) > _at(const, 5.0)
    ref = _reference(sc, valve)
    err_psi = np.max(np.abs(valve["mechanics.psi"] - ref["psi"]))
    err_p1 = np.max(np.abs(p1 - ref["p1"]))
    # Measured: 7.4e-5 rad and 0.28 MPa. p_set 0.05 MPa higher in the reference alone moves
    # psi by 1.2e-3 rad.
    assert err_psi < 2e-4, err_psi
    assert err_p1 < 0.45e6, err_p1



def test_a_malformed_table_in_a_scenario_is_bad_input_named_by_its_key(built_fmus, tmp_path):
    path = tmp_path / "bad_table.toml"
    path.write_text((SCENARIOS / "tmm3m_lift_variable_flow.toml").read_text()
                    .replace("t_ramp_up = 2.0", 'Q1_table = "0 0; 2 5e-4; 1 5e-4"'))
    with pytest.raises(scenario.ScenarioError) as err:
        builtin_models.load(path, fmu_dir=built_fmus["Mechanics"].parent)
    assert err.value.problems == [
        "[fmus.hydraulics.parameters] Q1_table: row 3 '1 5e-4': time 1.0 s is before the previous "
        "row's 2.0 s; times must not decrease"]
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out"),
                     "--fmu-dir", str(built_fmus["Mechanics"].parent)]) == 2
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ several models in one process

_ONE_AFTER_THE_OTHER = r"""
import json, sys
from bridgelift.master.fmi2 import FmuSlave

out = []
for name, path in json.loads(sys.argv[1]).items():
    s = FmuSlave(path, name)
    s.setup(0.0); s.enter_initialization_mode(); s.exit_initialization_mode()
    s.do_step(0.0, 1e-3)
    out.append(s.get(s.outputs[0]))
    s.free()  # deletes the extracted folder, whose copy of the model code was imported
print(json.dumps(out))
"""


def test_an_fmu_of_another_model_loads_after_the_first_ones_folder_is_gone(built_fmus, tmp_path):
    # A fresh process, so that no model's slave class has been imported yet. All FMUs share
    # one embedded package (same sources); each next model's class must come from its own
    # FMU's copy, the first one's having been deleted by free().
    import json
    import subprocess
    import sys

    paths = {name: str(path) for name, path in built_fmus.items()}
    run = subprocess.run([sys.executable, "-c", _ONE_AFTER_THE_OTHER, json.dumps(paths)],
                         cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert len(json.loads(run.stdout.strip().splitlines()[-1])) == len(built_fmus)
