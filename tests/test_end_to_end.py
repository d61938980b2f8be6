"""Both shipped scenarios end to end through the CLI, checked against the paper and a monolithic solution."""
import json
from pathlib import Path

import numpy as np
import pytest

from bridgelift import cli, coupled, parameters
from bridgelift.hydraulics import chamber
from bridgelift.master import runner
from bridgelift.master.resultsfile import read_results
from bridgelift.mechanics import multibody
import builtin_models

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
FIGURES = {"fig4_front_axle.png", "fig5_chassis.png", "fig6_pitch.png", "fig7_bridge_block.png", "cylinder.png"}


@pytest.fixture(scope="module")
def lift(built_fmus, tmp_path_factory):
    """The default scenario, run once by the CLI: (exit code, output folder)."""
    out = tmp_path_factory.mktemp("lift")
    code = cli.main(["run", str(SCENARIOS / "tmm3m_lift.toml"), "--out", str(out),
                     "--fmu-dir", str(built_fmus["Mechanics"].parent)])
    return code, out


def test_default_scenario_lifts_the_bridge(lift):
    code, out = lift
    assert code == 0
    r = read_results(out / "results.csv")
    t, psi = r["time"], np.degrees(r["mechanics.psi"])
    assert t[0] == 0.0 and t[-1] == pytest.approx(20.0, abs=1e-12) and len(t) == 20001
    assert psi[0] == pytest.approx(143.93, abs=0.01)
    # The paper's headline: 144 deg -> about 53 deg in about 20 s.
    assert 48.0 < psi[-1] < 53.0
    assert 19.0 < t[np.argmax(psi < 53.0)] < 20.0
    # Chassis oscillations die out within about 5-7 s: after 7 s the rates stay below 5 % of
    # their peaks in the first second (what is left is mostly the slow drift of the lift).
    late, early = t > 7.0, t < 1.0
    for rate in ("mechanics.q_dot", "mechanics.y_dot", "mechanics.phi_dot"):
        assert np.max(np.abs(r[rate][late])) < 0.05 * np.max(np.abs(r[rate][early])), rate
    assert np.max(np.abs(np.degrees(r["mechanics.phi"]))) < 2.0


def test_default_scenario_matches_the_monolithic_solution(lift):
    _, out = lift
    r = read_results(out / "results.csv")
    p = {**parameters.values(), "k3": 1e6, "Q1": 4.6e-4, "b3": 2e4}
    ref = coupled.solve(p, r["time"][::100])
    err_psi = np.max(np.abs(r["mechanics.psi"][::100] - ref["psi"]))
    err_p1 = np.max(np.abs(r["hydraulics.p1"][::100] - ref["p1"]))
    # Gauss-Seidel at 1 ms: measured 7.3e-5 rad and 0.28 MPa (Jacobi: 4.4e-4 rad, 1.3 MPa).
    assert err_psi < 1.5e-4, err_psi
    assert err_p1 < 0.5e6, err_p1


def test_default_scenario_outputs(lift):
    _, out = lift
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed"
    # The lift goes past upright and p1 below vacuum; nothing looks unstable.
    warnings = summary["warnings"]
    assert len(warnings) == 2 and not any("unstable" in w for w in warnings), warnings
    assert warnings[0].startswith("hydraulics.p1 < 0 (below vacuum) from t=16.7"), warnings
    assert warnings[1].startswith("mechanics.psi past upright (the block's centre of mass beyond hinge E: "
                                  "psi below 72.5 deg - phi) from t=16.0"), warnings
    # The figures shade what the warnings are about: summary.json has the spans.
    assert [(r["what"], round(r["from"], 1), r["to"]) for r in summary["regions"]] == [
        ("p1 < 0", 16.7, 20.0), ("past upright", 16.1, 20.0)]
    assert summary["algorithm"] == "gauss-seidel" and summary["step"] == 1e-3
    assert summary["steps"] == 20000
    mech = summary["instances"]["mechanics"]
    assert mech["parameters"]["k3"] == 1e6 and mech["parameters"]["k1"] == 800000.0
    assert set(multibody.PARAMETERS) <= set(mech["parameters"])
    hyd = summary["instances"]["hydraulics"]
    assert hyd["parameters"]["Q1"] == 4.6e-4 and set(chamber.PARAMETERS) <= set(hyd["parameters"])
    assert Path(mech["fmu"]).is_file()
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "mechanics.psi" in header and "hydraulics.F_n" in header
    assert FIGURES <= {p.name for p in out.glob("*.png")}


def test_paper_table1_runs_and_does_not_lift(built_fmus, tmp_path):
    out = tmp_path / "t1"
    code = cli.main(["run", str(SCENARIOS / "paper_table1.toml"), "--out", str(out),
                     "--fmu-dir", str(built_fmus["Mechanics"].parent)])
    assert code == 0
    r = read_results(out / "results.csv")
    assert r["time"][-1] == pytest.approx(20.0)
    # k3 = 107 N/m: the chassis sinks by hundreds of metres; the block never gets near 53 deg.
    assert r["mechanics.y"][-1] < -100.0
    assert np.min(np.degrees(r["mechanics.psi"])) > 100.0


def test_failed_run_keeps_its_rows_and_says_why(built_fmus, tmp_path):
    # An event floods the chamber at t = 0.5 s: the Hydraulics FMU's integration fails there.
    path = tmp_path / "flood.toml"
    path.write_text((SCENARIOS / "tmm3m_lift.toml").read_text()
                    + '\n[[events]]\ntime = 0.5\nvariable = "hydraulics.Q1"\nvalue = 1e300\n')
    out = tmp_path / "flood"
    code = cli.main(["run", str(path), "--stop", "2", "--out", str(out),
                     "--fmu-dir", str(built_fmus["Mechanics"].parent)])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed"
    assert "hydraulics" in summary["reason"] and "fmi2DoStep" in summary["reason"]
    assert "t=0.5 s" in summary["reason"], summary["reason"]
    assert summary["t_end"] == pytest.approx(0.5)
    r = read_results(out / "results.csv")
    assert len(r["time"]) == 501 and r["time"][-1] == pytest.approx(0.5)
    assert np.all(np.isfinite(r["mechanics.psi"]))


def test_set_up_failure_is_reported_and_leaves_no_stale_results(built_fmus, tmp_path):
    # The FMU file breaks between the scenario check and the run.
    fmu = tmp_path / "Hydraulics.fmu"
    fmu.write_bytes(built_fmus["Hydraulics"].read_bytes())
    path = tmp_path / "s.toml"
    path.write_text((SCENARIOS / "tmm3m_lift.toml").read_text().replace('fmu = "Hydraulics"', f'fmu = "{fmu}"'))
    sc = builtin_models.load(path, fmu_dir=built_fmus["Mechanics"].parent)
    fmu.write_bytes(b"not a zip archive")
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.csv").write_text("time\n0.0\n")  # left by an earlier run
    result = runner.run_scenario(sc, out)
    assert result.status == "failed" and result.reason.startswith("instantiating hydraulics"), result.reason
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["reason"] == result.reason
    assert not (out / "results.csv").exists()


def test_the_readme_and_the_scenario_list_quote_the_run(lift):
    _, out = lift
    r = read_results(out / "results.csv")
    readme = (SCENARIOS.parent / "README.md").read_text()
    shipped = (SCENARIOS.parent / "docs" / "scenarios.md").read_text()
    psi = np.degrees(r["mechanics.psi"])
    assert f"psi goes from {psi[0]:.1f} deg to {psi[-1]:.1f} deg at 20 s" in readme
    assert f"instead of {np.max(r['hydraulics.p1']) / 1e6:.1f} MPa" in shipped
