"""Warnings of a run: a coupling going unstable, the bridge model outside its physics."""
import json
from pathlib import Path

import pytest

from bridgelift import parameters
from bridgelift.master import cli
from bridgelift.validity import RegionCheck

from test_master import bridge_like, run

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def _unstable(result):
    return [w for w in result.warnings if w.startswith("coupling looks unstable")]


def test_toy_jacobi_past_its_stability_limit_is_flagged_and_gauss_seidel_is_not():
    from bridgelift.master.monitors import DivergenceMonitor

    jacobi, _ = run(bridge_like(), "jacobi", 0.2, 20.0, observers=[DivergenceMonitor()])
    assert jacobi.status == "completed"  # a warning, not a failure: the rows stay
    assert _unstable(jacobi) and "mech.x" in " ".join(jacobi.warnings)
    for algorithm, h in (("gauss-seidel", 0.2), ("jacobi", 0.01)):
        result, _ = run(bridge_like(), algorithm, h, 20.0, observers=[DivergenceMonitor()])
        assert result.warnings == [], (algorithm, h)


@pytest.mark.parametrize("algorithm, step, unstable", [("jacobi", 0.016, True), ("jacobi", 0.008, False),
                                                       ("gauss-seidel", 0.05, False)])
def test_bridge_divergence_is_flagged_only_past_jacobis_limit(built_fmus, tmp_path, algorithm, step, unstable):
    out = tmp_path / "out"
    cli.main(["run", str(SCENARIOS / "tmm3m_lift.toml"), "--algorithm", algorithm, "--step", str(step),
              "--out", str(out), "--fmu-dir", str(built_fmus["Mechanics"].parent)])
    warnings = json.loads((out / "summary.json").read_text())["warnings"]
    flagged = [w for w in warnings if w.startswith("coupling looks unstable")]
    assert bool(flagged) == unstable, warnings
    if unstable:
        assert "hydraulics.F_n" in " ".join(flagged) and "from t=0.5" in flagged[0]


def test_region_check_reports_first_time_duration_and_extreme():
    check = RegionCheck(parameters.values())
    upright = 3.14159265 / 2 - parameters.ALL["alpha3"].value
    for t, p1, psi in [(0.0, 1e6, 2.5), (0.1, -2e6, 2.5), (0.2, -5e6, 2.5), (0.3, 1e6, 2.5),
                       (0.4, -1e6, upright - 0.1), (0.5, -1e6, upright - 0.2)]:
        check.update(t, p1, psi, 0.0)
    f = check.findings()
    assert f["p1_negative"] == {"first": 0.1, "duration": pytest.approx(0.2), "extreme": -5e6}
    assert f["past_upright"]["first"] == 0.4 and f["past_upright"]["duration"] == pytest.approx(0.1)
    messages = check.messages(hydraulics="hyd", mechanics="mech")
    assert messages[0].startswith("hyd.p1 < 0 (below vacuum) from t=0.1 s, 0.2 s in all, down to -5 MPa")
    assert messages[1].startswith("mech.psi past upright (below 72.5 deg")
    assert RegionCheck(parameters.values()).messages() == []
