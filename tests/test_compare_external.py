"""`bridgelift compare RUN REFERENCE.csv`: a reference from elsewhere (another tool, a paper) with
its own time column name (--time), column names (--map), header lines (--skip) and values as given,
compared at the run's own times with the reference interpolated; one-line errors naming the file,
the line and the column (exit 2, nothing written)."""
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from bridgelift import cli
from conftest import reference_fmu


def _run_folder(tmp_path, times, columns, name="run"):
    """A run's output folder whose results.csv has `times` [s] and `columns` {name: values}."""
    folder = tmp_path / name
    folder.mkdir()
    names = ["time", *columns]
    rows = zip(times, *columns.values())
    (folder / "results.csv").write_text(",".join(names) + "\n"
                                        + "".join(",".join(repr(float(v)) for v in row) + "\n" for row in rows))
    return folder


def _compare(capsys, run, reference, *options, out=None):
    out = out or run.parent / "cmp"
    code = cli.main(["compare", str(run), str(reference), "--out", str(out), *options])
    captured = capsys.readouterr()
    return code, captured, out


def _json(out):
    return json.loads((out / "compare.json").read_text())


OTHER_TOOL = ("# exported by some other tool\n# x in m, t in s\n"
              "t;pos_7;comment\n" + "".join(f"{t!r};{t * t!r};row {k}\n"
                                           for k, t in enumerate(np.linspace(0.0, 2.0, 201).tolist())))


def test_a_reference_from_another_tool_is_read_with_its_own_names(tmp_path, capsys):
    run = _run_folder(tmp_path, [0.0, 0.5, 1.0, 2.0], {"m.x": [0.0, 0.3, 1.0, 4.0], "m.v": [0, 1, 2, 4]})
    ref = tmp_path / "other.csv"
    ref.write_text(OTHER_TOOL)
    code, captured, out = _compare(capsys, run, ref, "--skip", "2", "--time", "t", "--map", "m.x=pos_7")
    assert code == 0, captured.err
    stats = _json(out)["variables"]
    # Only the mapped column is compared (m.v has no partner; the text column is not read); at the
    # run's times the reference is t^2 exactly (its rows fall on them), so the error is the run's 0.05 at 0.5 s.
    assert list(stats) == ["m.x"]
    assert stats["m.x"]["max"] == pytest.approx(0.05, abs=1e-12) and stats["m.x"]["t_max"] == 0.5
    assert stats["m.x"]["rms"] == pytest.approx(0.05 / 2, abs=1e-12)
    assert _json(out)["map"] == {"m.x": "pos_7"}
    assert captured.out.startswith("compared on the run's 4 times in 0-2 s; the reference's 201 there "
                                   "interpolated linearly onto them")
    assert (out / "differences.png").stat().st_size > 0


def test_a_variable_step_runs_long_steps_are_not_counted_as_error(tmp_path, capsys):
    """A run exact at its points but with a long step (1 s) and many short ones: interpolating the
    run across the long step would show an error of up to 1/8 of x'' h^2 = 0.125; the reference,
    interpolated at the run's points, differs from sin(t) by at most h_ref^2/8 = 1.25e-5."""
    times = np.concatenate([np.linspace(0.0, 1.0, 401), [2.0], np.linspace(2.0, 3.0, 401)[1:]])
    run = _run_folder(tmp_path, times, {"m.x": np.sin(times)})
    # Fewer rows than the run (301 against 802): folder against folder would use these times.
    t_ref = np.linspace(0.0, 3.0, 301)
    ref = tmp_path / "ref.csv"
    ref.write_text("time,x_exact\n" + "".join(f"{t!r},{math.sin(t)!r}\n" for t in t_ref.tolist()))
    code, captured, out = _compare(capsys, run, ref, "--map", "m.x=x_exact")
    assert code == 0, captured.err
    assert _json(out)["grid"].startswith("on the run's 802 times in 0-3 s")
    assert 0 < _json(out)["variables"]["m.x"]["max"] < 1.25e-5


def test_a_spreadsheets_file_with_a_byte_order_mark_and_crlf_is_read(tmp_path, capsys):
    run = _run_folder(tmp_path, [0.0, 1.0], {"m.x": [0.0, 1.0]})
    ref = tmp_path / "sheet.csv"
    ref.write_bytes("\ufefftime;\"x, in m\"\r\n0;0.5\r\n1;1.5\r\n".encode("utf-8"))
    code, captured, out = _compare(capsys, run, ref, "--map", "m.x=x, in m")
    assert code == 0, captured.err
    assert _json(out)["variables"]["m.x"]["max"] == 0.5


def test_only_the_time_both_cover_is_compared(tmp_path, capsys):
    run = _run_folder(tmp_path, [0.0, 1.0, 2.0, 3.0], {"m.x": [0.0, 1.0, 2.0, 30.0]})
    ref = tmp_path / "ref.csv"
    ref.write_text("time,m.x\n0.5,0.5\n2.5,2.5\n")  # the same name: paired without --map
    code, captured, out = _compare(capsys, run, ref)
    assert code == 0, captured.err
    assert _json(out)["grid"].startswith("on the run's 2 times in 1-2 s")
    assert _json(out)["variables"]["m.x"]["max"] == pytest.approx(0.0, abs=1e-12)


def test_a_real_fmus_run_against_an_analytic_solution_from_elsewhere(tmp_path, capsys):
    """The Reference FMU Dahlquist (x' = -k x, k = 1, x(0) = 1; its co-simulation takes explicit
    Euler steps of the communication step h = 0.1 s) against exp(-t) written by another program
    every 0.01 s: the error is Euler's, max |0.9^n - exp(-0.1 n)|, to the reference's interpolation
    (exp(-t) h_ref^2 / 8 <= 1.25e-5)."""
    scenario = tmp_path / "dahlquist.toml"
    scenario.write_text(f'[simulation]\nstep = 0.1\nstop = 10.0\n[fmus.d]\nfmu = "{reference_fmu(2, "Dahlquist")}"\n')
    assert cli.main(["run", str(scenario), "--out", str(tmp_path / "run"), "--no-plots"]) == 0
    t = np.linspace(0.0, 10.0, 1001)
    ref = tmp_path / "exact.csv"
    ref.write_text("Dahlquist, exact solution\nseconds\tx [1]\n"
                   + "".join(f"{a!r}\t{b!r}\n" for a, b in zip(t.tolist(), np.exp(-t).tolist())))
    capsys.readouterr()
    code, captured, out = _compare(capsys, tmp_path / "run", ref, "--skip", "1", "--time", "seconds",
                                   "--map", "d.x=x [1]")
    assert code == 0, captured.err
    n = np.arange(101)
    euler = float(np.max(np.abs(0.9 ** n - np.exp(-0.1 * n))))
    assert abs(_json(out)["variables"]["d.x"]["max"] - euler) < 1.25e-5
    assert _json(out)["grid"].startswith("on the run's 101 times in 0-10 s")


GOOD_RUN = {"m.x": [0.0, 1.0, 4.0], "m.v": [0.0, 2.0, 4.0]}


@pytest.mark.parametrize("text, options, words", [
    ("t,x\n0,0\n1,1\n", [], "line 1 (the header): no 'time' column; the columns are 't', 'x'; name the time "
                            "column with --time COLUMN"),
    ("t,x\n0,0\n1,1\n", ["--time", "t"], "no variable column in common with the run: the run has m.x, m.v"),
    ("t,x\n0,0\n1,1\n", ["--time", "t", "--map", "m.x=pos"], "--map m.x=pos: "),
    ("t,x\n0,0\n1,1\n", ["--time", "t", "--map", "m.q=x"], "--map m.q=x: the run has no column 'm.q'"),
    ("t,x\n0,0\n1,oops\n", ["--time", "t", "--map", "m.x=x"], "line 3, column 'x': 'oops' is not a finite number"),
    ("t,x\n0,0\n1,\n", ["--time", "t", "--map", "m.x=x"], "line 3, column 'x': '' is not a finite number"),
    ("t,x\n0,0\n1,nan\n", ["--time", "t", "--map", "m.x=x"], "line 3, column 'x': 'nan' is not a finite number"),
    ("t,x\n0,0\n1\n", ["--time", "t", "--map", "m.x=x"], "line 3: 1 values; column 'x' is the 2nd"),
    ("t,x\n0,0\n2,2\n1,1\n", ["--time", "t", "--map", "m.x=x"],
     "line 4: time 1.0 (column 't') does not follow 2.0 of the row before"),
    ("t,x\n", ["--time", "t", "--map", "m.x=x"], "only a header (line 1), no rows of values"),
    ("a\nb\n", ["--skip", "5"], "no header line after the 5 skipped (the file has 2 lines)"),
    ("t,x,x\n0,0,0\n", ["--time", "t", "--map", "m.x=x"], "column 'x' appears 2 times"),
    ("t,x\n0,0\n1,1\n", ["--time", "t", "--map", "m.x"], "--map 'm.x': expected RUN_COLUMN=REFERENCE_COLUMN"),
    ("t,x\n0,0\n1,1\n", ["--time", "t", "--map", "m.x=x", "--map", "m.x=t"], "m.x is already mapped to 'x'"),
    ("t,x\n5,0\n6,1\n", ["--time", "t", "--map", "m.x=x"], "no common time: the run covers 0-2 s, the reference 5-6 s"),
])
def test_a_reference_file_that_cannot_be_compared_gives_one_line_naming_it(tmp_path, capsys, text, options, words):
    run = _run_folder(tmp_path, [0.0, 1.0, 2.0], GOOD_RUN)
    ref = tmp_path / "ref.csv"
    ref.write_text(text)
    code, captured, out = _compare(capsys, run, ref, *options)
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), captured.err
    assert words in lines[0]
    if not words.startswith("--map") and "already" not in words and "common time" not in words:
        assert str(ref) in lines[0]
    assert not out.exists()


def test_reading_options_with_a_reference_folder_are_refused(tmp_path, capsys):
    run = _run_folder(tmp_path, [0.0, 1.0, 2.0], GOOD_RUN)
    ref = _run_folder(tmp_path, [0.0, 1.0, 2.0], GOOD_RUN, name="reference")
    code, captured, out = _compare(capsys, run, ref, "--map", "m.x=m.v")
    assert code == 2 and "--map: for a reference CSV file from elsewhere" in captured.err
    assert not out.exists()
    code, captured, out = _compare(capsys, run, ref)
    assert code == 0 and "map" not in _json(out)  # folder against folder: as before


def test_study_against_a_reference_from_elsewhere(tmp_path, capsys):
    """`study --reference`: the two-mass oscillator's co-simulation (the FMUs' own solvers)
    against its exact solution written by another program every 0.5 ms under other names;
    each run's error is its own against the exact solution, to the file's interpolation
    (|x''| h^2 / 8 <= 10 m/s^2 x 0.1 m x (0.5 ms)^2 / 8 ~ 3e-8 m)."""
    from bridgelift.master.resultsfile import read_results
    from fmus.oscillator import analytic

    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "two_mass_oscillator.toml"
    t = np.linspace(0.0, 1.0, 2001)
    exact = analytic(t)
    ref = tmp_path / "exact.csv"
    ref.write_text("# the exact solution\nseconds,pos1,vel1\n"
                   + "".join(f"{a!r},{b!r},{c!r}\n" for a, b, c in zip(t.tolist(), exact["x1"].tolist(),
                                                                        exact["v1"].tolist())))
    out = tmp_path / "study"
    code = cli.main(["study", str(scenario), "--steps", "1e-3,2e-3", "--algorithms", "jacobi", "--extrapolation", "1",
                     "--interfaces", "co-simulation", "--stop", "1", "--jobs", "1", "--out", str(out),
                     "--reference", str(ref), "--skip", "1", "--time", "seconds",
                     "--map", "mass1.x1=pos1", "--map", "mass1.v1=vel1"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads((out / "study.json").read_text())
    assert summary["headline"] == ["mass1.x1", "mass1.v1"] and str(ref) in summary["reference"]
    assert 1.8 < summary["pairs"][0]["order_mass1.x1"] < 2.2, summary["pairs"]
    with open(out / "study.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 and "max_mass2.x2" not in rows[0]  # only the mapped columns
    for r in rows:
        run = read_results(out / "runs" / f"jacobi_x1_h{r['step']}_co-simulation" / "results.csv")
        own = float(np.max(np.abs(run["mass1.x1"] - analytic(run["time"])["x1"])))
        assert abs(float(r["max_mass1.x1"]) - own) < 3e-8, (r, own)


def test_study_refuses_a_reference_file_it_cannot_read_and_runs_nothing(tmp_path, capsys):
    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "two_mass_oscillator.toml"
    ref = tmp_path / "exact.csv"
    ref.write_text("seconds,pos1\n0,0.1\n")
    out = tmp_path / "study"
    code = cli.main(["study", str(scenario), "--jobs", "1", "--out", str(out), "--reference", str(ref),
                     "--map", "mass1.x1=pos1"])
    assert code == 2
    assert capsys.readouterr().err.strip() == (f"error: {ref}, line 1 (the header): no 'time' column; the columns "
                                               f"are 'seconds', 'pos1'; name the time column with --time COLUMN "
                                               f"(or --skip the lines above the header)")
    assert not out.exists()


def test_a_bridge_study_against_its_reference_as_a_file_measures_what_it_measures_itself(built_fmus, tmp_path,
                                                                                          capsys):
    """The bridge's own reference written out and given back as a file from elsewhere: the same
    errors at the same times, the headline still psi and p1, the energy residual still the run's."""
    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "tmm3m_lift.toml"
    fmu_dir = str(built_fmus["Mechanics"].parent)
    common = ["--stop", "0.5", "--steps", "1e-3,2e-3", "--algorithms", "gauss-seidel", "--extrapolation", "0",
              "--jobs", "1", "--fmu-dir", fmu_dir]
    assert cli.main(["reference", str(scenario), "--stop", "0.5", "--out", str(tmp_path / "ref"), "--no-plots",
                     "--fmu-dir", fmu_dir]) == 0
    assert cli.main(["study", str(scenario), *common, "--out", str(tmp_path / "own")]) == 0
    assert cli.main(["study", str(scenario), *common, "--out", str(tmp_path / "file"),
                     "--reference", str(tmp_path / "ref" / "results.csv")]) == 0
    assert "| observed order (mechanics.psi) | observed order (hydraulics.p1) |" in capsys.readouterr().out
    tables = {}
    for name in ("own", "file"):
        with open(tmp_path / name / "study.csv", newline="") as fh:
            tables[name] = {float(r["step"]): r for r in csv.DictReader(fh)}
    for h in (1e-3, 2e-3):
        own, file = tables["own"][h], tables["file"][h]
        assert float(file["max_mechanics.psi"]) == pytest.approx(float(own["max_psi"]), rel=1e-12)
        assert float(file["max_hydraulics.p1"]) == pytest.approx(float(own["max_p1"]), rel=1e-12)
        assert file["energy_residual_max"] == own["energy_residual_max"]
