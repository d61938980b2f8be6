"""docs/fidelity.md stays true: its claims section is what the code measures today."""
from pathlib import Path

from bridgelift import fidelity

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "fidelity.md"


def test_claims_section_of_docs_fidelity_md_is_up_to_date(built_fmus, tmp_path):
    measured = {name: fidelity.runs(name, tmp_path, ROOT, built_fmus["Mechanics"].parent)
                for name in fidelity.SCENARIOS}
    fresh = fidelity.HEADER + "\n" + fidelity.claims_section(measured)
    committed = DOC.read_text()
    # The study section after the claims has wall times; only the claims must match exactly.
    assert committed.startswith(fresh), "docs/fidelity.md is stale: run `bridgelift fidelity`"
    (tmp_path / "docs" / "img").mkdir(parents=True)
    counterbalance = fidelity.counterbalance_section(
        fidelity.runs(fidelity.COUNTERBALANCE, tmp_path, ROOT, built_fmus["Mechanics"].parent),
        measured["tmm3m_lift"], tmp_path / "docs")
    assert committed.startswith(fresh + "\n" + counterbalance), \
        "docs/fidelity.md is stale: run `bridgelift fidelity`"
    assert (tmp_path / "docs" / "img" / f"fidelity_{fidelity.COUNTERBALANCE}.png").is_file()


def test_claims_are_measured_as_documented(built_fmus, tmp_path):
    cosim, ref, run, ref_run, _ = fidelity.runs("tmm3m_lift", tmp_path, ROOT, built_fmus["Mechanics"].parent)
    m = fidelity.measure(ref)
    assert abs(m["psi_start"] - 143.93) < 0.01 and 48 < m["psi_end"] < 53
    assert 19 < m["lift_time"] < 20 and m["damping_time"] < 7
    assert -14 < m["y_settled"] < -11 and m["psi_dot_rises"][1] > m["psi_dot_rises"][0]
    assert run.status == ref_run.status == "completed"
