"""Scenario files: the shipped ones load, and every kind of bad input is reported at once, by file and key."""
from pathlib import Path

import pytest

from bridgelift import cli
from bridgelift.master import scenario
import builtin_models

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"

GOOD = """
description = "toy"
[simulation]
algorithm = "jacobi"
step = 1e-3
start = 0.0
stop = 0.01
[fmus.mechanics]
fmu = "{mech}"
[fmus.mechanics.parameters]
k3 = 1e6
[fmus.hydraulics]
fmu = "{hyd}"
[fmus.hydraulics.parameters]
Q1 = 4.6e-4
[[connections]]
from = "mechanics.psi"
to = "hydraulics.psi"
[[connections]]
from = "mechanics.psi_dot"
to = "hydraulics.psi_dot"
[[connections]]
from = "hydraulics.F_n"
to = "mechanics.F_n"
[record]
variables = ["mechanics.psi", "hydraulics.*"]
[[events]]
time = 0.005
variable = "hydraulics.Q1"
value = 0.0
"""


@pytest.fixture
def write(tmp_path, built_fmus):
    """Write a scenario text (with {mech}/{hyd} placeholders for the built FMUs) and return its path."""
    def _write(text, name="s.toml"):
        path = tmp_path / name
        path.write_text(text.replace("{mech}", str(built_fmus["Mechanics"]))
                        .replace("{hyd}", str(built_fmus["Hydraulics"])))
        return path
    return _write


def test_shipped_scenarios_load(built_fmus, tmp_path):
    for path in sorted(SCENARIOS.glob("*.toml")):
        sc = builtin_models.load(path, fmu_dir=built_fmus["Mechanics"].parent)
        assert sc.step > 0 and sc.stop > sc.start, path
        assert len(sc.connections) == 3


def test_good_scenario(write):
    sc = builtin_models.load(write(GOOD))
    assert sc.algorithm == "jacobi" and sc.step == 1e-3 and sc.stop == 0.01
    assert sc.instances["mechanics"].parameters == {"k3": 1e6}
    assert ("mechanics", "psi") in sc.record and ("hydraulics", "F_n") in sc.record
    assert ("hydraulics", "p1") in sc.record and ("mechanics", "q") not in sc.record
    assert sc.events == [(0.005, "hydraulics", "Q1", 0.0)]
    assert ("hydraulics", "F_n", "mechanics", "F_n") in sc.connections


def test_command_line_overrides(write):
    sc = builtin_models.load(write(GOOD), step=2e-3, algorithm="gauss-seidel", stop=0.02)
    assert (sc.step, sc.algorithm, sc.stop) == (2e-3, "gauss-seidel", 0.02)


BAD = {
    "unknown key": (GOOD.replace("stop = 0.01", "stop = 0.01\nsteps = 1"),
                    "[simulation]: unknown key 'steps' (did you mean 'step'?)"),
    "missing fmu": (GOOD.replace('fmu = "{hyd}"', 'fmu = "nowhere/Hydraulics.fmu"'),
                    "[fmus.hydraulics] fmu: file not found"),
    "unknown variable": (GOOD.replace('to = "hydraulics.psi"\n', 'to = "hydraulics.psy"\n'),
                         "[[connections]] #1 to: Hydraulics.fmu has no variable 'psy' (did you mean 'psi'?)"),
    "unknown parameter": (GOOD.replace("k3 = 1e6", "k33 = 1e6"),
                          "[fmus.mechanics.parameters] k33: Mechanics.fmu has no variable 'k33' (did you mean 'k3'?)"),
    "wrong causality": (GOOD.replace('from = "mechanics.psi"', 'from = "hydraulics.psi"'),
                        "[[connections]] #1 from: 'hydraulics.psi' has causality 'input'; expected output"),
    "non-positive step": (GOOD.replace("step = 1e-3", "step = 0.0"),
                          "[simulation] step: expected a positive number of seconds (at least 1e-9), got 0.0"),
    "stop before start": (GOOD.replace("stop = 0.01", "stop = -1.0"),
                          "[simulation] stop: stop time -1.0 s must be after start time 0.0 s"),
    "wrong type": (GOOD.replace("k3 = 1e6", 'k3 = "stiff"'),
                   "[fmus.mechanics.parameters] k3: expected a number (Real, N/m), got str 'stiff'"),
    "step as string": (GOOD.replace("step = 1e-3", 'step = "1ms"'),
                       "[simulation] step: expected a number of seconds, got str '1ms'"),
    "unknown algorithm": (GOOD.replace('"jacobi"', '"newton"'),
                          "[simulation] algorithm: expected one of"),
    "fixed parameter event": (GOOD.replace('variable = "hydraulics.Q1"', 'variable = "hydraulics.A1"'),
                              "[[events]] #1 variable: 'hydraulics.A1' is a fixed parameter"),
    "input driven twice": (GOOD + '[[connections]]\nfrom = "mechanics.q"\nto = "hydraulics.psi"\n',
                           "[[connections]] #4 to: input 'hydraulics.psi' is already driven by [[connections]] #1"),
    "not a parameter": (GOOD.replace("k3 = 1e6", "psi = 1.0"),
                        "[fmus.mechanics.parameters] psi: 'psi' of Mechanics.fmu has causality 'output'; expected a parameter"),
    "bad toml": ("[simulation\n", "not valid TOML"),
    "shared parameter differs": (GOOD.replace("k3 = 1e6", "k3 = 1e6\npsi_0 = 2.0"),
                                 "[fmus.mechanics.parameters] psi_0: 2.0 differs from 2.512 (default) in "
                                 "hydraulics"),
    "event at the stop time": (GOOD.replace("time = 0.005", "time = 0.01"),
                               "[[events]] #1 time: 0.01 s would take effect at the stop time"),
    "event between the last point and stop": (GOOD.replace("time = 0.005", "time = 0.0095"),
                                              "expected at most 0.009 s"),
    "order not names": (GOOD.replace('algorithm = "jacobi"', 'algorithm = "jacobi"\norder = [1, "a"]'),
                        "[simulation] order: expected a list naming every instance once"),
    "dotted instance": (GOOD.replace("[fmus.mechanics]\n", '[fmus."mech.anics"]\nfmu = "{mech}"\n'
                                     '[fmus.mechanics]\n'),
                        "[fmus.mech.anics]: an instance name must be non-empty and without '.'"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_named(write, case):
    text, expected = BAD[case]
    path = write(text)
    with pytest.raises(scenario.ScenarioError) as info:
        builtin_models.load(path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert expected in message, message


def test_every_problem_is_listed_at_once(write):
    text = GOOD.replace("step = 1e-3", "step = -1").replace("k3 = 1e6", "k33 = 1e6") \
               .replace('to = "hydraulics.psi"\n', 'to = "hydraulics.psy"\n')
    with pytest.raises(scenario.ScenarioError) as info:
        builtin_models.load(write(text))
    assert len(info.value.problems) == 3, info.value.problems


def test_cli_bad_input_exits_2_and_writes_nothing(write, tmp_path, capsys):
    path = write(GOOD.replace("step = 1e-3", "step = -1"))
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "[simulation] step" in err
    assert not out.exists()


def test_cli_step_override_is_validated(write, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["run", str(write(GOOD)), "--step", "-0.5", "--out", str(out)]) == 2
    assert "--step: expected a positive number of seconds (at least 1e-9), got -0.5" in capsys.readouterr().err
    assert not out.exists()


def test_missing_scenario_file(tmp_path):
    with pytest.raises(scenario.ScenarioError, match="file not found"):
        builtin_models.load(tmp_path / "none.toml")


def test_scenario_path_that_is_a_folder(tmp_path):
    with pytest.raises(scenario.ScenarioError, match="cannot be read"):
        builtin_models.load(tmp_path)


def test_an_algebraic_loop_is_no_bad_input(write, built_fmus):
    # Two cylinders driving each other's inputs through direct feedthrough: a loop the
    # algorithms solve (tests/test_algebraic_loops.py), so only the unconnected inputs are refused.
    text = GOOD.split("[fmus.mechanics]")[0] + """
[fmus.a]
fmu = "{hyd}"
[fmus.b]
fmu = "{hyd}"
[[connections]]
from = "a.F_n"
to = "b.psi"
[[connections]]
from = "b.F_n"
to = "a.psi"
"""
    with pytest.raises(scenario.ScenarioError) as info:
        builtin_models.load(write(text))
    assert "algebraic loop" not in str(info.value) and "psi_dot': not connected" in str(info.value)


def test_the_documented_example_is_valid(built_fmus, tmp_path):
    doc = (SCENARIOS.parent / "docs" / "scenarios.md").read_text()
    example = doc.split("```toml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "example.toml"
    path.write_text(example)
    sc = builtin_models.load(path, fmu_dir=built_fmus["Mechanics"].parent)
    assert sc.events == [(10.0, "hydraulics", "Q1", 0.0)]
    assert sc.algorithm == "gauss-seidel" and len(sc.connections) == 3


def test_cli_out_that_is_a_file_is_bad_input(write, tmp_path, capsys):
    out = tmp_path / "taken"
    out.write_text("")
    assert cli.main(["run", str(write(GOOD)), "--out", str(out)]) == 2
    assert f"--out: {out} exists and is not a folder" in capsys.readouterr().err


def test_extrapolation_orders_global_and_per_connection(write):
    text = GOOD.replace('stop = 0.01', 'stop = 0.01\nextrapolation = 1').replace(
        'to = "hydraulics.psi_dot"', 'to = "hydraulics.psi_dot"\nextrapolation = 2')
    sc = builtin_models.load(write(text))
    assert sc.extrapolation == 1
    orders = {str(c): c.extrapolation for c in sc.master_connections()}
    assert orders == {"mechanics.psi -> hydraulics.psi": None,
                      "mechanics.psi_dot -> hydraulics.psi_dot": 2,
                      "hydraulics.F_n -> mechanics.F_n": None}
    assert builtin_models.load(write(text), extrapolation=0).extrapolation == 0  # the command line wins


def test_bad_extrapolation_orders_are_reported_with_their_keys(write):
    text = GOOD.replace('stop = 0.01', 'stop = 0.01\nextrapolation = 3').replace(
        'to = "hydraulics.psi_dot"', 'to = "hydraulics.psi_dot"\nextrapolation = "linear"')
    with pytest.raises(scenario.ScenarioError) as err:
        builtin_models.load(write(text))
    problems = err.value.problems
    assert "[simulation] extrapolation: expected an extrapolation order 0, 1, 2, got 3" in problems
    assert "[[connections]] #2 extrapolation: expected an extrapolation order 0, 1, 2, got 'linear'" in problems
