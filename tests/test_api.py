"""bridgelift.simulate / bridgelift.reference: the same numbers as the CLI, bit for bit, with and without `out`."""
import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

import bridgelift
from bridgelift import cli
from bridgelift.master import scenario
import builtin_models

ROOT = Path(__file__).resolve().parents[1]
LIFT = ROOT / "scenarios" / "tmm3m_lift.toml"
MIXED = ROOT / "scenarios" / "tmm3m_lift_mixed_fmi.toml"  # an FMI 3.0 Mechanics with FMI 2.0 Hydraulics
STOP = "0.3"


@pytest.fixture(scope="module")
def fmu_dir(built_fmus):
    return built_fmus["Mechanics"].parent


def _csv_rows(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], [[float(x) for x in r] for r in rows[1:]]


def _same_as_csv(data, path):
    """Every value of `data` equals the CSV's exactly (repr round-trips a float64)."""
    header, rows = _csv_rows(path)
    assert list(data.dtype.names) == header
    assert len(data) == len(rows)
    for name_index, name in enumerate(header):
        column = np.array([r[name_index] for r in rows])
        assert np.array_equal(data[name], column), name


def _without_wall(summary):
    return {k: v for k, v in summary.items() if k != "wall_time"}


@pytest.mark.parametrize("command, path", [("run", LIFT), ("reference", LIFT), ("run", MIXED)])
def test_api_gives_the_cli_numbers_bit_for_bit(command, path, fmu_dir, tmp_path):
    cli_out = tmp_path / "cli"
    assert cli.main([command, str(path), "--stop", STOP, "--out", str(cli_out), "--fmu-dir", str(fmu_dir)]) == 0
    function = bridgelift.simulate if command == "run" else bridgelift.reference
    in_memory = function(path, stop=float(STOP), fmu_dir=fmu_dir)
    on_disk = function(path, stop=float(STOP), fmu_dir=fmu_dir, out=tmp_path / "api")
    _same_as_csv(in_memory.data, cli_out / "results.csv")
    assert np.array_equal(in_memory.data, on_disk.data)
    assert (tmp_path / "api" / "results.csv").read_bytes() == (cli_out / "results.csv").read_bytes()
    cli_summary = json.loads((cli_out / "summary.json").read_text())
    assert _without_wall(on_disk.summary) == _without_wall(cli_summary)
    assert _without_wall(in_memory.summary) == _without_wall(cli_summary)
    assert in_memory.ok and in_memory.warnings == cli_summary["warnings"]
    assert len(in_memory.data) == 301 and in_memory.data["time"][-1] == 0.3


def test_out_none_writes_nothing(fmu_dir, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sc = builtin_models.load(LIFT, stop=0.05, fmu_dir=fmu_dir)
    bridgelift.simulate(sc)
    bridgelift.reference(sc)
    assert list(tmp_path.iterdir()) == []


def test_parameters_are_those_of_a_scenario_file(fmu_dir, tmp_path):
    text = LIFT.read_text().replace("Q1 = 4.6e-4", "Q1 = 5.2e-4")
    assert "Q1 = 5.2e-4" in text
    edited = tmp_path / "edited.toml"
    edited.write_text(text)
    from_file = bridgelift.simulate(edited, stop=0.2, fmu_dir=fmu_dir)
    from_api = bridgelift.simulate(builtin_models.load(LIFT, fmu_dir=fmu_dir), stop=0.2,
                                   parameters={"hydraulics.Q1": 5.2e-4})
    assert np.array_equal(from_file.data, from_api.data)
    assert from_api.summary["instances"]["hydraulics"]["parameters"]["Q1"] == 5.2e-4
    ref = bridgelift.reference(LIFT, stop=0.2, fmu_dir=fmu_dir, parameters={"hydraulics.Q1": 5.2e-4})
    assert ref.summary["parameters"]["Q1"] == 5.2e-4


def test_a_loaded_scenario_is_not_changed(fmu_dir):
    sc = builtin_models.load(LIFT, fmu_dir=fmu_dir)
    bridgelift.simulate(sc, stop=0.01, step=2e-3, parameters={"hydraulics.Q1": 5e-4})
    assert sc.stop == 20.0 and sc.step == 1e-3 and sc.instances["hydraulics"].parameters["Q1"] == 4.6e-4


def test_bad_parameters_are_all_named(fmu_dir):
    with pytest.raises(scenario.ScenarioError) as err:
        bridgelift.simulate(builtin_models.load(LIFT, fmu_dir=fmu_dir), step=-1.0, max_iterations=0,
                            parameters={"hydraulics.Q2": 1.0, "hydraulics.p1": 1.0, "pump.Q1": 1.0,
                                        "hydraulics.Q1": "fast", "mechanics.psi_0": 2.0})
    text = str(err.value)
    assert "step: expected a positive number" in text
    assert "max_iterations: expected a whole number of iterations >= 1" in text
    assert re.search(r"'hydraulics.Q2'.*no parameter 'Q2'", text)
    assert "'hydraulics.p1'" in text and "not a parameter" in text
    assert "'pump.Q1'" in text and "'hydraulics.Q1': expected a number" in text
    # psi_0 is shared by both models: setting it on one only is refused, as in a file.
    with pytest.raises(scenario.ScenarioError, match="psi_0"):
        bridgelift.simulate(LIFT, fmu_dir=fmu_dir, parameters={"mechanics.psi_0": 2.0})


def test_iterative_settings_reach_the_run(fmu_dir):
    result = bridgelift.simulate(builtin_models.load(LIFT, fmu_dir=fmu_dir), stop=0.02, algorithm="iterative-gauss-seidel",
                                 max_iterations=3, acceleration="aitken")
    assert result.ok and result.summary["algorithm"] == "iterative-gauss-seidel"
    assert result.summary["algorithm_options"] == {"max_iterations": 3, "acceleration": "aitken"}


def test_to_dataframe(fmu_dir):
    import pandas

    frame = bridgelift.simulate(LIFT, stop=0.01, fmu_dir=fmu_dir).to_dataframe()
    assert isinstance(frame, pandas.DataFrame) and frame["time"].iloc[-1] == 0.01


def test_api_doc_python_example(fmu_dir, tmp_path, monkeypatch):
    """docs/api.md's Python example runs as it is written (with a shorter stop and the test FMUs)."""
    text = (ROOT / "docs" / "api.md").read_text()
    block = re.search(r"# The Python API.*?```python\n(.*?)```", text, re.S).group(1)
    monkeypatch.chdir(ROOT)
    from bridgelift.fmus import build

    monkeypatch.setattr(build, "default_cache_dir", lambda: fmu_dir)
    namespace = {}
    exec(compile(block.replace("stop=20.0", "stop=0.5"), "docs/api.md", "exec"), namespace)
    assert namespace["result"].ok


def test_a_whole_number_setting_given_as_a_float_is_bad_input(fmu_dir):
    sc = builtin_models.load(LIFT, fmu_dir=fmu_dir)
    with pytest.raises(scenario.ScenarioError, match=r"extrapolation: expected an extrapolation order 0, 1, 2, got 1.0"):
        bridgelift.simulate(sc, stop=0.01, extrapolation=1.0)
    assert bridgelift.simulate(sc, stop=0.01, extrapolation=1).ok


@pytest.mark.parametrize("interval", [0, -1.0, "x", True, float("nan")])
def test_a_bad_record_interval_is_bad_input(interval, fmu_dir, tmp_path):
    with pytest.raises(scenario.ScenarioError, match="record_interval: expected a positive number of seconds"):
        bridgelift.simulate(LIFT, stop=0.01, record_interval=interval, fmu_dir=fmu_dir, out=tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_the_summary_records_the_record_interval(fmu_dir, tmp_path):
    thinned = bridgelift.simulate(LIFT, stop=0.01, record_interval=0.005, fmu_dir=fmu_dir, out=tmp_path)
    assert json.loads((tmp_path / "summary.json").read_text())["record_interval"] == 0.005
    assert thinned.summary["record_interval"] == 0.005 and len(thinned.data) == 3
    assert bridgelift.simulate(LIFT, stop=0.01, fmu_dir=fmu_dir).summary["record_interval"] is None
