"""A new user's first hour has no surprises (issue 13): run and reference side by side and
compared, unconnected inputs, events and regions on record, the small things."""
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from bridgelift import cli, fidelity
from bridgelift.master.resultsfile import read_results
import builtin_models

ROOT = Path(__file__).resolve().parents[1]
LIFT = ROOT / "scenarios" / "tmm3m_lift.toml"


@pytest.fixture
def fmu_dir(built_fmus):
    return str(built_fmus["Mechanics"].parent)


def test_run_and_reference_have_their_own_folders_and_compare(tmp_path, monkeypatch, fmu_dir, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", str(LIFT), "--stop", "0.2", "--fmu-dir", fmu_dir]) == 0
    assert cli.main(["reference", str(LIFT), "--stop", "0.2", "--fmu-dir", fmu_dir]) == 0
    run, ref = tmp_path / "out" / "tmm3m_lift", tmp_path / "out" / "tmm3m_lift" / "reference"
    assert json.loads((run / "summary.json").read_text())["algorithm"] == "gauss-seidel"
    assert json.loads((ref / "summary.json").read_text())["algorithm"] == "monolithic"
    capsys.readouterr()
    assert cli.main(["compare", str(run), str(ref)]) == 0
    table = capsys.readouterr().out
    assert "| mechanics.psi |" in table and "| hydraulics.p1 |" in table
    rows = {r.split(",")[0]: r.split(",")[1:] for r in (run / "compare" / "compare.csv").read_text().splitlines()[1:]}
    a, b = read_results(run / "results.csv"), read_results(ref / "results.csv")
    d = a["mechanics.psi"] - b["mechanics.psi"]
    assert float(rows["mechanics.psi"][0]) == pytest.approx(np.max(np.abs(d)))
    assert float(rows["mechanics.psi"][2]) == pytest.approx(np.sqrt(np.mean(d * d)))
    assert float(rows["mechanics.psi"][3]) == pytest.approx(d[-1])
    assert (run / "compare" / "differences.png").is_file()
    assert cli.main(["compare", str(run), str(tmp_path / "nothing")]) == 2
    assert "REFERENCE_DIR" in capsys.readouterr().err


def test_a_run_into_a_folder_of_another_run_says_it_replaces_it(tmp_path, fmu_dir, capsys):
    out = tmp_path / "o"
    assert cli.main(["run", str(LIFT), "--stop", "0.01", "--out", str(out), "--fmu-dir", fmu_dir]) == 0
    assert "replacing" not in capsys.readouterr().err
    assert cli.main(["reference", str(LIFT), "--stop", "0.01", "--out", str(out), "--fmu-dir", fmu_dir]) == 0
    assert f"replacing the results of an earlier run in {out}" in capsys.readouterr().err


def _renamed_model(src, dst, name):
    """A copy of an FMU whose modelDescription.xml gives another model name (not a built-in one)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'modelName="Hydraulics"', f'modelName="{name}"'.encode())
            zout.writestr(item, data)
    return dst


def test_unconnected_inputs_of_other_fmus_are_named_with_the_value_they_hold(tmp_path, built_fmus, capsys):
    fmu = _renamed_model(built_fmus["Hydraulics"], tmp_path / "Other.fmu", "SomeoneElsesCylinder")
    path = tmp_path / "other.toml"
    path.write_text(f'[simulation]\nstep = 1e-3\nstop = 0.01\n[fmus.cyl]\nfmu = "{fmu}"\n'
                    f'[fmus.cyl.start]\npsi_dot = 0.0\n')
    sc = builtin_models.load(path)
    assert sc.warnings == ["input cyl.psi is not connected: it holds its start value 2.512 rad for the whole run"]
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out)]) == 0
    assert "warning: input cyl.psi is not connected" in capsys.readouterr().err
    assert json.loads((out / "summary.json").read_text())["warnings"] == sc.warnings


def test_summary_lists_the_events_and_the_figures_show_only_recorded_panels(tmp_path, fmu_dir, capsys):
    import matplotlib.image

    path = tmp_path / "s.toml"
    path.write_text(LIFT.read_text() + '\n[record]\nvariables = ["mechanics.psi"]\n'
                    '[[events]]\ntime = 0.0105\nvariable = "hydraulics.Q1"\nvalue = 1e-4\n')
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--stop", "0.03", "--out", str(out), "--fmu-dir", fmu_dir]) == 0
    assert "and 1 figure\n" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["events"] == [
        {"time": 0.0105, "acts_at": 0.011, "variable": "hydraulics.Q1", "value": 1e-4, "applied": True}]
    assert [p.name for p in out.glob("*.png")] == ["fig7_bridge_block.png"]
    height, width, _ = matplotlib.image.imread(out / "fig7_bridge_block.png").shape
    assert width < 1.5 * height  # one panel, not two with one left empty


def test_fidelity_no_study_keeps_the_study_section(tmp_path, monkeypatch, capsys):
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "fidelity.md").write_text("# old\n\nclaims\n")
    assert cli.main(["fidelity", "--root", str(tmp_path), "--no-study"]) == 2
    assert "has no study section to keep" in capsys.readouterr().err
    assert (tmp_path / "docs" / "fidelity.md").read_text() == "# old\n\nclaims\n"
    committed = fidelity.existing_study(ROOT)
    assert committed.startswith(fidelity.STUDY_HEADING + "\n") and "| jacobi |" in committed
    # The runs are replaced by cheap stand-ins: what matters is what is kept of the file.
    (tmp_path / "docs" / "fidelity.md").write_text("# old\n\nclaims\n\n" + committed)
    monkeypatch.setattr(fidelity, "runs", lambda name, *a, **k: (None, None, None, None, None))
    monkeypatch.setattr(fidelity, "plot_overlay", lambda *a, **k: None)
    monkeypatch.setattr(fidelity, "claims_section", lambda measured: "new claims\n")
    monkeypatch.setattr(fidelity, "counterbalance_section", lambda measured, default, docs: "new lift\n")
    fidelity.generate(tmp_path, with_study=False)
    assert (tmp_path / "docs" / "fidelity.md").read_text() == (fidelity.HEADER + "\nnew claims\n\nnew lift\n\n"
                                                               + committed)


def test_version_and_quiet_third_party_logging(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.startswith("bridgelift ")
    # matplotlib's INFO messages ("generated new fontManager") must not reach the user; ours do.
    code = ("import logging; from bridgelift import cli; cli.main(['fidelity', '--root', '/nonexistent']); "
            "print(logging.getLogger('matplotlib').isEnabledFor(logging.INFO), "
            "logging.getLogger('bridgelift.fmus.build').isEnabledFor(logging.INFO))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout
    assert out.split() == ["False", "True"], out


def test_an_exported_ssp_at_the_root_is_ignored_by_git():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    r = subprocess.run(["git", "check-ignore", "-q", "lift.ssp"], cwd=ROOT)
    assert r.returncode == 0
