"""The monolithic reference of a scenario whose FMUs all offer Model Exchange (one strongly
coupled group, `bridgelift reference`), against the two-mass oscillator's exact solution, and its
coupling-error study end to end: the FMUs' own co-simulation solvers and ME instances one by one."""
import csv
import json
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

import bridgelift
from bridgelift import cli, monolithic
from bridgelift.master.resultsfile import read_results
from conftest import reference_fmu
from fmus.oscillator import analytic

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "two_mass_oscillator.toml"
#: results.csv column -> analytic()'s name.
COLUMNS = {"mass1.x1": "x1", "mass1.v1": "v1", "mass2.x2": "x2", "mass2.v2": "v2", "mass2.F": "F"}
#: Bound of the reference at rtol 1e-10 over the 10 s [m, m/s, N] (measured: 2.6e-9 m, 3.8e-8 m/s, 5.2e-7 N,
#: on amplitudes of 0.1 m, 0.7 m/s and 10 N).
BOUND = {"x1": 1e-8, "x2": 1e-8, "v1": 2e-7, "v2": 2e-7, "F": 2e-6}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """`bridgelift reference` of the example into a folder, and the columns it wrote."""
    out = tmp_path_factory.mktemp("ref") / "reference"
    assert cli.main(["reference", str(SCENARIO), "--out", str(out), "--no-plots"]) == 0
    return out, read_results(out / "results.csv")


def test_the_one_group_reference_is_the_exact_solution(reference):
    out, ref = reference
    assert len(ref["time"]) == 10001 and ref["time"][-1] == 10.0  # the scenario's step, 1 ms
    exact = analytic(ref["time"])
    for column, name in COLUMNS.items():
        err = float(np.max(np.abs(ref[column] - exact[name])))
        assert err < BOUND[name], (column, err)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["algorithm"] == "monolithic"
    assert summary["solver"]["rtol"] == 1e-10


def test_a_run_and_the_reference_have_the_same_columns_and_times(reference, tmp_path, capsys):
    out, ref = reference
    run = tmp_path / "run"
    assert cli.main(["run", str(SCENARIO), "--out", str(run), "--no-plots", "--stop", "10"]) == 0
    capsys.readouterr()
    assert cli.main(["compare", str(run), str(out), "--out", str(tmp_path / "cmp")]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("compared on the 10001 times in 0-10 s both files have; nothing interpolated")
    stats = json.loads((tmp_path / "cmp" / "compare.json").read_text())["variables"]
    assert list(stats) == list(COLUMNS)
    # Gauss-Seidel at 1 ms with zero-order hold: a coupling error of mm, far above the reference's.
    assert 1e-3 < stats["mass1.x1"]["max"] < 1e-2


def test_the_rtol_option_reaches_the_solver():
    loose = bridgelift.reference(SCENARIO, rtol=1e-5, stop=2.0)
    tight = bridgelift.reference(SCENARIO, stop=2.0)
    exact = analytic(tight.data["time"])
    e_loose, e_tight = (float(np.max(np.abs(r.data["mass1.x1"] - exact["x1"]))) for r in (loose, tight))
    assert e_loose > 100 * e_tight and loose.summary["solver"]["rtol"] == 1e-5


def _without_model_exchange(fmu, path):
    """A copy of `fmu` at `path` whose modelDescription.xml offers Co-Simulation only."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(path, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = re.sub(rb"<ModelExchange\b[^>]*/>|<ModelExchange\b.*?</ModelExchange>", b"", data, flags=re.S)
                assert b"<ModelExchange" not in data and b"<CoSimulation" in data
            dst.writestr(item, data)
    return path


def test_a_scenario_with_no_monolithic_form_is_refused_naming_the_instance(tmp_path, capsys):
    fmu = _without_model_exchange(reference_fmu(2, "Dahlquist"), tmp_path / "DahlquistCS.fmu")
    scenario = tmp_path / "cs_only.toml"
    scenario.write_text(f'[simulation]\nstep = 0.1\nstop = 1.0\n[fmus.d]\nfmu = "{fmu}"\n')
    out = tmp_path / "out"
    assert cli.main(["reference", str(scenario), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "[fmus.d]: DahlquistCS.fmu offers no Model Exchange, so the scenario cannot be solved as one system" in err
    assert "nor is it a bridge of the built-in models" in err and "--reference FILE.csv" in err
    assert not out.exists()
    # With every FMU offering Model Exchange the same scenario has its reference.
    scenario.write_text(f'[simulation]\nstep = 0.1\nstop = 1.0\n[fmus.d]\nfmu = "{reference_fmu(2, "Dahlquist")}"\n')
    loaded = bridgelift.api.prepare(str(scenario))
    assert monolithic.reference_kind(loaded) == monolithic.MODEL_EXCHANGE
    ref = bridgelift.reference(loaded)
    assert ref.ok and np.max(np.abs(ref.data["d.x"] - np.exp(-ref.data["time"]))) < 1e-8


def test_the_study_measures_both_interfaces_against_the_one_group_reference(tmp_path, capsys):
    out = tmp_path / "study"
    code = cli.main(["study", str(SCENARIO), "--steps", "2e-3,4e-3", "--algorithms", "gauss-seidel",
                     "--extrapolation", "0,1", "--stop", "2", "--jobs", "1", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "| interface | algorithm | extrapolation | observed order (mass1.x1) | observed order (mass1.v1) |" \
        in captured.out
    with open(out / "study.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {(r["interface"], r["extrapolation"], float(r["step"])) for r in rows} == {
        (i, k, h) for i in ("co-simulation", "model-exchange") for k in ("0", "1") for h in (2e-3, 4e-3)}
    summary = json.loads((out / "study.json").read_text())
    assert summary["headline"] == ["mass1.x1", "mass1.v1"] and summary["reference_wall_time"] > 0
    # Measured (2 s): 1.03 with zero-order hold, 2.00 (CS) and 2.01 (ME) with linear extrapolation.
    orders = {(p["interface"], p["extrapolation"]): p["order_mass1.x1"] for p in summary["pairs"]}
    for interface in ("co-simulation", "model-exchange"):
        assert 0.9 < orders[(interface, 0)] < 1.2 and 1.8 < orders[(interface, 1)] < 2.2, orders
    # Each error is the run's own against the exact solution, to the reference's bound.
    for r in rows:
        assert r["status"] == "completed" and r["stable"] == "True"
        run = read_results(out / "runs" / f"gauss-seidel_x{r['extrapolation']}_h{r['step']}_{r['interface']}"
                           / "results.csv")
        exact = float(np.max(np.abs(run["mass1.x1"] - analytic(run["time"])["x1"])))
        assert abs(float(r["max_mass1.x1"]) - exact) < BOUND["x1"], (r, exact)
    for name in ("error_vs_step.png", "error_vs_wall.png"):
        assert (out / name).stat().st_size > 10_000


def test_a_study_through_an_interface_an_fmu_lacks_is_refused(tmp_path, capsys):
    fmu = _without_model_exchange(reference_fmu(2, "Dahlquist"), tmp_path / "DahlquistCS.fmu")
    scenario = tmp_path / "cs_only.toml"
    scenario.write_text(f'[simulation]\nstep = 0.1\nstop = 1.0\n[fmus.d]\nfmu = "{fmu}"\n')
    ref = tmp_path / "exact.csv"
    ref.write_text("time,d.x\n0,1\n1,0.37\n")
    out = tmp_path / "study"
    code = cli.main(["study", str(scenario), "--interfaces", "model-exchange", "--reference", str(ref),
                     "--jobs", "1", "--out", str(out)])
    assert code == 2
    assert "--interfaces model-exchange: [fmus.d] DahlquistCS.fmu does not offer it" in capsys.readouterr().err
    assert not out.exists()


def test_an_error_controlled_run_is_measured_against_a_finer_reference(tmp_path, capsys):
    """Its points are not the reference's: the reference at 1 ms / study.REFINEMENT, interpolated
    linearly, is off by at most |x1''| h^2 / 8 = 11 m/s^2 x (125 us)^2 / 8 ~ 2e-8 m there (at 1 ms
    it would be 1.4e-6 m, above this run's own error, 1.6e-7 m with CalibratedDoubling)."""
    out = tmp_path / "study"
    code = cli.main(["study", str(SCENARIO), "--steps", "1e-3", "--algorithms", "gauss-seidel", "--extrapolation", "2",
                     "--tolerances", "1e-6", "--interfaces", "co-simulation", "--stop", "2", "--jobs", "1",
                     "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    with open(out / "study.csv", newline="") as fh:
        row = next(r for r in csv.DictReader(fh) if r["tolerance"])
    run = read_results(out / "runs" / "gauss-seidel_x2_h0.001_tol1e-06_co-simulation" / "results.csv")
    own = float(np.max(np.abs(run["mass1.x1"] - analytic(run["time"])["x1"])))
    assert own < 2e-6 and abs(float(row["max_mass1.x1"]) - own) < 2.5e-8, (row["max_mass1.x1"], own)
