"""The Modelica Association's FMI 2.0 Reference FMUs through our master, against FMPy's simulate_fmu.

The FMUs are read-only fixtures vendored in tests/data/reference-fmus/fmi2 (README there),
found through conftest.reference_fmu. Each runs as a scenario written to a temporary
TOML file, through `loader.load` and `runner.run_scenario`, so that the scenario check, the
recording (String quoted by the csv module) and the summary are exercised as a user meets them.
"""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from bridgelift.master import runner, scenario
from conftest import reference_fmu
import builtin_models

#: FMU -> (stop [s], step [s]): each one's DefaultExperiment, or 1 s with steps of 0.01 where it has none.
CASES = {"BouncingBall": (3.0, 1e-2), "Dahlquist": (10.0, 0.1), "VanDerPol": (20.0, 1e-2),
         "Feedthrough": (2.0, 1e-2), "Stair": (10.0, 0.2), "Resource": (1.0, 1e-2)}


def fmu(name: str) -> str:
    """Path of FMI 2.0 Reference FMU `name`."""
    return str(reference_fmu(2, name))


def run(tmp_path, text: str, name: str = "scenario"):
    """Load and run the scenario `text` (TOML); (RunResult, header, rows of results.csv, summary)."""
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    out = tmp_path / name
    result = runner.run_scenario(builtin_models.load(path), out)
    with open(out / "results.csv", newline="") as fh:
        header, *rows = list(csv.reader(fh))
    return result, header, rows, json.loads((out / "summary.json").read_text())


def instances(step: float, stop: float, simulation: str = "", **fmus: str) -> str:
    """The [simulation] and [fmus] tables of a scenario: instance name = Reference FMU name."""
    return (f"[simulation]\nstep = {step!r}\nstop = {stop!r}\n{simulation}"
            + "".join(f'[fmus.{n}]\nfmu = "{fmu(name)}"\n' for n, name in fmus.items()))


def single(name: str, stop: float, step: float) -> str:
    """A scenario of one instance `m` of Reference FMU `name`."""
    return instances(step, stop, m=name)


@pytest.mark.parametrize("name", list(CASES))
def test_reference_fmu_gives_fmpys_results(name, tmp_path):
    """Every output at every communication point equals FMPy's simulate_fmu to 0.0 (both step alike)."""
    from fmpy import simulate_fmu

    stop, step = CASES[name]
    result, header, rows, _ = run(tmp_path, single(name, stop, step))
    assert result.status == ("terminated" if name == "Stair" else "completed"), result.reason
    expected = simulate_fmu(fmu(name), stop_time=stop, step_size=step, output_interval=step,
                            fmi_type="CoSimulation")
    # FMPy adds a row at fmi2LastSuccessfulTime after a terminate request; ours end at the
    # last communication point every slave reached (see test_stair_terminates_cleanly).
    expected = expected[:len(rows)]
    assert len(rows) == len(expected) >= 2
    for j, column in enumerate(header):
        field = "time" if column == "time" else column.split(".", 1)[1]
        if field not in expected.dtype.names:  # FMPy records no String variables
            assert field.startswith("String"), column
            continue
        ours, theirs = [r[j] for r in rows], expected[field]
        if column == "time":  # FMPy's grid is a float sum, ours integer ns: an ulp apart
            assert np.allclose(np.array(ours, dtype=float), theirs, rtol=0, atol=1e-12)
        else:
            difference = float(np.max(np.abs(np.array(ours, dtype=float) - theirs.astype(float))))
            print(f"{name} {column}: max |ours - FMPy| = {difference!r}")
            assert difference == 0.0, column


def test_stair_terminates_cleanly(tmp_path):
    """fmi2Discard + fmi2Terminated: status terminated, the time and instance named, rows kept."""
    result, header, rows, summary = run(tmp_path, single("Stair", 10.0, 0.2))
    assert (result.status, summary["status"]) == ("terminated", "terminated")
    assert summary["reason"].startswith("m requested termination at t=9 s")
    assert result.t_end == pytest.approx(8.8) and float(rows[-1][0]) == pytest.approx(8.8)
    assert header == ["time", "m.counter"] and rows[-1][1] == "9" and len(rows) == 45


def test_stair_run_exits_0_from_the_command_line(tmp_path, capsys):
    from bridgelift import cli

    path = tmp_path / "stair.toml"
    path.write_text(single("Stair", 10.0, 0.2))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    assert "terminated at t = 8.8 s: m requested termination at t=9 s" in capsys.readouterr().err


TYPES = ["Float64_continuous", "Float64_discrete", "Int32", "Boolean", "String", "Enumeration"]


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_feedthrough_with_every_type_connected_set_by_events_and_recorded(algorithm, tmp_path):
    text = instances(0.1, 1.0, f'algorithm = "{algorithm}"\nextrapolation = 1\n',
                     ft1="Feedthrough", ft2="Feedthrough") + """
[fmus.ft1.start]
Float64_continuous_input = 1.5
Float64_discrete_input = -2.0
Int32_input = 7
Boolean_input = true
String_input = 'he said, "hi"'
Enumeration_input = 2
""" + "".join(f'[[connections]]\nfrom = "ft1.{t}_output"\nto = "ft2.{t}_input"\n' for t in TYPES) + """
[[events]]
time = 0.5
variable = "ft1.Int32_input"
value = 9
[[events]]
time = 0.5
variable = "ft1.String_input"
value = "after"
[[events]]
time = 0.7
variable = "ft1.Boolean_input"
value = false
[[events]]
time = 0.7
variable = "ft1.Enumeration_input"
value = 1
"""
    result, header, rows, _ = run(tmp_path, text)
    assert result.status == "completed", result.reason
    at = {float(r[0]): dict(zip(header, r)) for r in rows}
    for instance in ("ft1", "ft2"):  # ft2 gets every value of ft1 at the same communication point
        col = lambda t: f"{instance}.{t}_output"
        assert [at[0.0][col(t)] for t in TYPES] == ["1.5", "-2.0", "7", "1", 'he said, "hi"', "2"]
        assert [at[0.5][col(t)] for t in ("Int32", "String")] == ["7", 'he said, "hi"']
        assert [at[0.6][col(t)] for t in ("Int32", "String")] == ["9", "after"]
        assert [at[1.0][col(t)] for t in ("Boolean", "Enumeration")] == ["0", "1"]
    # The csv module quoted the string with a comma and quotes.
    assert '"he said, ""hi"""' in (tmp_path / "scenario" / "results.csv").read_text()


def test_connection_types_must_match_and_only_real_extrapolates(tmp_path):
    text = instances(0.1, 1.0, a="Feedthrough", b="Feedthrough") + """
[[connections]]
from = "a.Int32_output"
to = "b.Boolean_input"
[[connections]]
from = "a.String_output"
to = "b.String_input"
extrapolation = 1
"""
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(scenario.ScenarioError) as info:
        builtin_models.load(path)
    problems = info.value.problems
    assert "[[connections]] #1: 'a.Int32_output' is Integer but 'b.Boolean_input' is Boolean" in problems
    assert any(p.startswith("[[connections]] #2 extrapolation: a String connection") for p in problems)


LOOP_FREE = instances(0.01, 1.0, vdp="VanDerPol", ft1="Feedthrough", ft2="Feedthrough") + """
[[connections]]
from = "vdp.x0"
to = "ft1.Float64_continuous_input"
[[connections]]
from = "ft1.Float64_continuous_output"
to = "ft2.Float64_continuous_input"
"""


def test_no_loop_between_variables_runs(tmp_path):
    """vdp -> ft1 -> ft2 -> ft1's discrete input, which feeds only an unconnected output."""
    text = LOOP_FREE + ('[[connections]]\nfrom = "ft2.Float64_continuous_output"\n'
                        'to = "ft1.Float64_discrete_input"\n')
    result, header, rows, _ = run(tmp_path, text)
    assert result.status == "completed", result.reason
    at = dict(zip(header, rows[-1]))
    x0 = at["vdp.x0"]
    assert at["ft1.Float64_continuous_output"] == at["ft2.Float64_continuous_output"] == x0
    # The discrete output follows the value fed back at the same communication point.
    assert at["ft1.Float64_discrete_output"] == x0


def test_a_real_loop_between_variables_is_solved(tmp_path):
    path = tmp_path / "loop.toml"
    path.write_text(LOOP_FREE + ('[[connections]]\nfrom = "ft2.Float64_continuous_output"\n'
                                 'to = "ft1.Float64_tunable_parameter"\n'))
    with pytest.raises(scenario.ScenarioError):  # a parameter is no input
        builtin_models.load(path)
    text = LOOP_FREE.replace('from = "vdp.x0"', 'from = "ft2.Float64_continuous_output"')
    # ft1 and ft2 feed each other through: a loop, solved at every point. Any u1 = u2 solves
    # it (singular); Newton's least-squares step finds one at once.
    result, header, rows, summary = run(tmp_path, text, "loop")
    assert result.status == "completed", result.reason
    at = dict(zip(header, rows[-1]))
    assert at["ft1.Float64_continuous_output"] == at["ft2.Float64_continuous_output"]
    assert summary["counters"]["loops"] == 1 and summary["counters"]["loop_residual_max"] <= 1e-8


def test_a_fixed_step_fmu_refuses_a_step_that_does_not_fit(tmp_path):
    import zipfile

    fixed = tmp_path / "FixedDahlquist.fmu"
    with zipfile.ZipFile(fmu("Dahlquist")) as src, zipfile.ZipFile(fixed, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'canHandleVariableCommunicationStepSize="true"',
                                    b'canHandleVariableCommunicationStepSize="false"')
            dst.writestr(item, data)
    path = tmp_path / "fixed.toml"
    path.write_text(f'[simulation]\nstep = 0.3\nstop = 1.0\n[fmus.d]\nfmu = "{fixed}"\n')
    with pytest.raises(scenario.ScenarioError) as info:
        builtin_models.load(path)
    assert ("d cannot change the communication step (canHandleVariableCommunicationStepSize="
            "\"false\"), but stop - start = 1.0 s is not a whole number of steps of 0.3 s") in str(info.value)
    result, _, rows, _ = run(tmp_path, f'[simulation]\nstep = 0.25\nstop = 1.0\n[fmus.d]\nfmu = "{fixed}"\n')
    assert result.status == "completed" and len(rows) == 5
