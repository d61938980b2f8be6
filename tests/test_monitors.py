"""Warnings of a run: a coupling going unstable, the bridge model outside its physics."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from bridgelift import cli, parameters
from bridgelift.master import runner
from bridgelift.master.monitors import SwingTracker
from bridgelift.master.results import Observer
from bridgelift.monitors import RegionMonitor, region_monitors
import builtin_models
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
        # (Gauss-Seidel at 0.2 s, omega h = 0.4, gets the coupling-error warning instead: 0.113.)
        assert _unstable(result) == [], (algorithm, h)


@pytest.mark.parametrize("algorithm, step, stop, unstable", [
    ("jacobi", 0.016, 20.0, True), ("jacobi", 0.016, 4.0, True), ("jacobi", 0.008, 20.0, False),
    ("gauss-seidel", 0.05, 20.0, False), ("gauss-seidel", 2.5e-4, 0.5, False)])
def test_bridge_divergence_is_flagged_only_past_jacobis_limit(built_fmus, tmp_path, algorithm, step, stop,
                                                              unstable):
    out = tmp_path / "out"
    cli.main(["run", str(SCENARIOS / "tmm3m_lift.toml"), "--algorithm", algorithm, "--step", str(step),
              "--stop", str(stop), "--out", str(out), "--fmu-dir", str(built_fmus["Mechanics"].parent)])
    warnings = json.loads((out / "summary.json").read_text())["warnings"]
    flagged = [w for w in warnings if w.startswith("coupling looks unstable")]
    assert bool(flagged) == unstable, warnings
    if unstable:  # measured: F_n from 0.69 s to 1.73 s
        assert any(w.startswith("coupling looks unstable: hydraulics.F_n oscillates") for w in flagged)


T = np.linspace(0.0, 20.0, 20001)


def _first_flag(u, t=T):
    tracker = SwingTracker(t[0], u[0])
    return next((tk for tk, uk in zip(t[1:], u[1:]) if tracker.update(tk, uk)), None)


@pytest.mark.parametrize("signal, flagged", [
    (1 + T ** 2 / 2, False),                                                    # motion from rest
    (np.where(T < 1, 0.0, T - 1), False),                                       # at rest, then a ramp
    (40e6 + 1e6 * np.exp(-0.5 * T) * np.sin(2 * np.pi * 1.3 * T), False),     # decaying oscillation
    (1.0 + 1e-12 * np.random.default_rng(1).standard_normal(T.size), False),  # round-off noise
    (40e6 + 1e3 * np.exp(0.5 * T) * np.sin(2 * np.pi * 1.3 * T), True),       # growing, on an offset
    (1.0 + 1e-6 * (-1.01) ** np.arange(T.size), True),                          # growing step-to-step chatter
])
def test_swings_that_grow_are_flagged_and_smooth_or_decaying_signals_are_not(signal, flagged):
    assert (_first_flag(signal) is not None) == flagged


def test_region_check_reports_first_time_duration_and_extreme():
    check = RegionCheck(parameters.values())
    upright = 3.14159265 / 2 - parameters.ALL["alpha3"].value
    for t, p1, psi in [(0.0, 1e6, 2.5), (0.1, -2e6, 2.5), (0.2, -5e6, 2.5), (0.3, 1e6, 2.5),
                       (0.4, -1e6, upright - 0.1), (0.5, -1e6, upright - 0.2)]:
        check.update(t, p1, psi, 0.0)
    f = check.findings()
    # Each point inside stands for the output interval that ends at it.
    assert f["p1_negative"]["first"] == 0.1 and f["p1_negative"]["last"] == 0.5
    assert f["p1_negative"]["spells"] == 2 and f["p1_negative"]["duration"] == pytest.approx(0.4)
    assert f["p1_negative"]["extreme"] == -5e6 and f["p1_negative"]["t_extreme"] == 0.2
    assert f["past_upright"]["first"] == 0.4 and f["past_upright"]["duration"] == pytest.approx(0.2)
    assert f["past_upright"]["extreme"] == pytest.approx(0.2)
    messages = check.messages(hydraulics="hyd", mechanics="mech")
    assert messages[0].startswith("hyd.p1 < 0 (below vacuum) in 2 spells between t=0.1 s and t=0.5 s "
                                  "(0.4 s in all), lowest -5 MPa at t=0.2 s")
    assert messages[1].startswith("mech.psi past upright (the block's centre of mass beyond hinge E: psi below "
                                  "72.5 deg - phi) from t=0.4 s to t=0.5 s (0.2 s), at most 11.5 deg past it "
                                  "(psi 61.0 deg against 72.5 deg at phi 0.0 deg, t=0.5 s)"), messages[1]
    assert check.spans() == [{"what": "p1 < 0", "from": 0.1, "to": 0.2}, {"what": "p1 < 0", "from": 0.4, "to": 0.5},
                             {"what": "past upright", "from": 0.4, "to": 0.5}]
    assert RegionCheck(parameters.values()).messages() == []


def test_past_upright_does_not_depend_on_which_turn_the_angles_are_on():
    from bridgelift.mechanics import multibody

    p = parameters.values()
    upright = multibody.psi_upright(0.0, p)
    for turns in (-2, 0, 3):
        shift = 2 * np.pi * turns
        assert multibody.past_upright(0.0, upright - 0.1 + shift, p)
        assert not multibody.past_upright(0.0, upright + 0.1 + shift, p)
        assert multibody.past_upright(shift, upright - 0.1, p)  # the chassis turned over


def test_the_runner_calls_each_monitor_factory_once_the_slaves_are_open(built_fmus):
    sc = builtin_models.load(SCENARIOS / "tmm3m_lift.toml", stop=0.01, fmu_dir=built_fmus["Mechanics"].parent)
    calls = []

    class Spans(Observer):
        regions = [{"what": "watched", "from": 0.0, "to": 0.01}]

        def on_step(self, t):
            self.last = t

    def factory(sc_given, slaves):
        calls.append((sc_given, {name: slave.get("psi_0" if name == "mechanics" else "Q1")
                                 for name, slave in slaves.items()}))
        return [watcher]

    watcher = Spans()
    result, extra = runner.execute(sc, [], monitors=[factory])
    assert result.ok and watcher.last == pytest.approx(0.01)
    assert len(calls) == 1 and calls[0][0] is sc and set(calls[0][1]) == {"mechanics", "hydraulics"}
    assert extra["regions"] == Spans.regions  # summary.json's regions: from any monitor that has some
    # The master alone warns of no model region: that monitor is the application's.
    assert runner.execute(sc, [])[1]["regions"] == []


def test_region_monitors_watch_a_bridge_of_built_in_models_only(built_fmus):
    sc = builtin_models.load(SCENARIOS / "tmm3m_lift.toml", stop=0.01, fmu_dir=built_fmus["Mechanics"].parent)
    slaves = {"mechanics": object(), "hydraulics": object()}
    [monitor] = region_monitors(sc, slaves)
    assert isinstance(monitor, RegionMonitor) and monitor.names == ("mechanics", "hydraulics")
    other = dataclasses.replace(sc, connections=[c for c in sc.connections if c[1] != "psi_dot"])  # not the bridge
    assert region_monitors(other, slaves) == []


def _pointwise(tracker, t, u):
    return [(k, tracker.run_start[0], found) for k, (tk, uk) in enumerate(zip(t, u))
            if (found := tracker.update(tk, uk)) is not None]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_swing_tracker_in_blocks_finds_what_a_pointwise_pass_finds(seed):
    # A growing oscillation with noise, flat stretches (no change: no direction) and repeated values.
    rng = np.random.default_rng(seed)
    t = list(np.linspace(0.0, 20.0, 4001))
    u = np.exp(0.3 * np.array(t)) * np.sin(3.0 * np.array(t))
    u[2000:2300] += 0.05 * rng.standard_normal(300)
    u[1000:1100] = u[1000]
    u = np.round(u, 3)
    one = SwingTracker(t[0], float(u[0]))
    expected = _pointwise(one, t[1:], [float(x) for x in u[1:]])
    assert expected  # the signal is one that gets flagged
    blocks = SwingTracker(t[0], float(u[0]))
    found, k = [], 1
    while k < len(t):
        n = int(rng.integers(1, 700))
        found += [(k - 1 + j, t0, what) for j, t0, what in blocks.update_many(t[k:k + n], u[k:k + n])]
        k += n
    assert found == expected
    assert [getattr(blocks, s) for s in SwingTracker.__slots__] == [getattr(one, s) for s in SwingTracker.__slots__]


def test_region_check_in_blocks_is_the_pointwise_check():
    p = parameters.values()
    t = np.linspace(0.0, 10.0, 2001)
    # p1 dips below zero twice, the block swings past upright and back, x_cy leaves the stroke once.
    points = list(zip((2e6 * np.cos(1.3 * t) + 5e5).tolist(), (1.2 + 0.6 * np.sin(0.7 * t)).tolist(),
                      (0.01 * np.sin(t)).tolist(), (0.5 + 0.6 * np.sin(0.4 * t)).tolist()))
    times = t.tolist()
    one, blocks = RegionCheck(p), RegionCheck(p)
    for tk, point in zip(times, points):
        one.update(tk, *point)
    for k in range(0, len(times), 333):
        blocks.update_many(times[k:k + 333], points[k:k + 333])
    assert set(one.findings()) == {"p1_negative", "past_upright", "past_stroke"}
    assert blocks.findings() == one.findings() and blocks.spans() == one.spans()
    assert blocks.messages() == one.messages()


def test_block_size_changes_no_warning_nor_its_place():
    from bridgelift.master.monitors import DivergenceMonitor
    from bridgelift.master.execution import Execution

    outcomes = []
    for block in (1, 7, Execution.BLOCK):
        monitor = DivergenceMonitor()
        original = Execution.BLOCK
        Execution.BLOCK = block
        try:
            result, _ = run(bridge_like(), "jacobi", 0.2, 20.0, observers=[monitor])
        finally:
            Execution.BLOCK = original
        outcomes.append((result.warnings, monitor.regions))
    warnings, regions = outcomes[0]
    # The coupling-error warning of the step policy comes before the instability seen later.
    kinds = [w.split(":")[0] for w in warnings]
    assert kinds[0] == "coupling error" and len(kinds) > 1 and set(kinds[1:]) == {"coupling looks unstable"}
    assert regions and all(o == outcomes[0] for o in outcomes)
