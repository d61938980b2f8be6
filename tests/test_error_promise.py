"""What `--tolerance` promises, on FMUs whose outputs step at times the master is not told (issue 21).

The pair (sources in tests/promise_fmus/, built here with pythonfmu): Plant, x' = -a x + u,
and Valve, u = G cmd(t) + z with z' = -b z + c x, where the valve command cmd steps from 0
to 1 at t_on and back at t_off inside the FMU. Both integrate exactly over a step with
their input held, so every error is the coupling's, against the exact solution of the
coupled linear system (matrix exponential, piecewise in the command). The achieved error is
max |x - x_exact| / max(1, max |x_exact|), the scale the indicators use.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pythonfmu import FmuBuilder
from pythonfmu3 import FmuBuilder as Fmu3Builder
from scipy.linalg import expm

from bridgelift import cli
from bridgelift.master import Connection, Execution, indicators, loader, monitors, runner
from bridgelift.master.results import ArrayRecorder
from bridgelift.master.slaves import open_slave
from bridgelift.master.stepcontrol import StepControl
from bridgelift.master.timegrid import TimeGrid
from bridgelift.master.variant import variant

import c_fmus
from conftest import reference_fmu
from test_master import CONNECTIONS as TOY_CONNECTIONS, Memory, bridge_like
from toy_slaves import LinearSlave

SOURCES = Path(__file__).resolve().parent / "promise_fmus"
TOL = 1e-4
CONNECTIONS = [Connection("valve", "u", "plant", "u"), Connection("plant", "x", "valve", "x")]
#: Valve's defaults (tests/promise_fmus/Valve.py) and Plant's a.
A, B, C, G = 1.0, 0.5, -1.0, 3.0


def build_c_fmu(name, root):
    """The FMI 2.0 co-simulation FMU `name` from tests/promise_fmus/<name>.c and .xml, in root/<name>.fmu."""
    return c_fmus.build(name, SOURCES / f"{name}.c", (SOURCES / f"{name}.xml").read_text(), root)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """name -> .fmu: Plant, Valve (both with FMU state), ValveNoState (without), and the plants
    that discard long steps: Plant2C (FMI 2.0, C) and Plant3 (FMI 3.0, pythonfmu3)."""
    root = tmp_path_factory.mktemp("promise")
    built = {name: FmuBuilder.build_FMU(SOURCES / f"{name}.py", dest=root, canGetAndSetFMUstate=True)
             for name in ("Plant", "Valve")}
    (root / "nostate").mkdir()
    built["ValveNoState"] = FmuBuilder.build_FMU(SOURCES / "Valve.py", dest=root / "nostate")
    built["Plant3"] = Fmu3Builder.build_FMU(SOURCES / "Plant3.py", dest=root, canGetAndSetFMUState=True,
                                            canHandleVariableCommunicationStepSize=True)
    built["Plant2C"] = build_c_fmu("Plant2C", root)
    return {name: Path(path) for name, path in built.items()}


def exact_x(times, t_on, t_off, x0):
    """Plant's x of the coupled pair at `times` [s]: (x, z)' = M (x, z) + (G cmd, 0), cmd piecewise."""
    x = []
    for t in times:
        y = np.array([x0, 0.0, 1.0])  # (x, z, 1): the forcing as a third, constant state
        for t0, t1, g in ((0.0, t_on, 0.0), (t_on, t_off, G), (t_off, math.inf, 0.0)):
            if t <= t0:
                break
            M = np.array([[-A, 1.0, g], [C, -B, 0.0], [0.0, 0.0, 0.0]])
            y = expm(M * (min(t, t1) - t0)) @ y
        x.append(y[0])
    return np.array(x)


def achieved(times, x, t_on, t_off, x0):
    """The achieved error of Plant's x against the exact solution, relative to its scale."""
    ref = exact_x(times, t_on, t_off, x0)
    return float(np.max(np.abs(x - ref)) / max(1.0, np.max(np.abs(ref))))


def run_pair(fmus, *, algorithm, step, t_on, x0, slope_test=True, stop=10.0, plant="Plant", valve="Valve",
             plant_parameters=None, step_min=None):
    """The pair under error control at TOL, extrapolation 2: (RunResult, achieved error)."""
    slaves = {"plant": open_slave(fmus[plant], "plant"), "valve": open_slave(fmus[valve], "valve")}
    recorder = ArrayRecorder([("plant", "x")])
    result = Execution(slaves, CONNECTIONS, algorithm, grid=TimeGrid.from_seconds(0.0, step, stop),
                       extrapolation=2, observers=[recorder],
                       parameters={"plant": {"x0": x0, **(plant_parameters or {})},
                                   "valve": {"t_on": t_on, "t_off": t_on + 4.0}},
                       step_control=StepControl(TOL, step_min=step_min, slope_test=slope_test)).run()
    data = recorder.data()
    return result, achieved(data["time"], data["plant.x"], t_on, t_on + 4.0, x0)


#: (algorithm, first step [s], t_on [s], x0): quiet until the valve opens (x0 = 0), so that the
#: step grows to about 1 s, or a transient first; the valve steps at different fractions of the
#: steps the controller has grown to.
HISTORIES = [("gauss-seidel", 1e-3, 2.0, 0.0), ("jacobi", 1e-3, 2.37, 0.0), ("gauss-seidel", 1e-3, 3.1, 0.5),
             ("jacobi", 0.1, 5.55, 0.5), ("gauss-seidel", 0.01, 2.9, 0.5)]


@pytest.mark.parametrize("algorithm, step, t_on, x0", HISTORIES)
def test_with_the_slope_test_the_error_stays_within_two_tolerances_or_the_run_says_so(
        fmus, algorithm, step, t_on, x0):
    result, error = run_pair(fmus, algorithm=algorithm, step=step, t_on=t_on, x0=x0)
    assert result.status == "completed", result.reason
    st = result.stepping
    assert error <= 2 * TOL or st["tolerance_met"] is False, (error, st)
    # Measured: 0.10-0.21 TOL, the tolerance met, both valve steps located to within 1 us.
    assert error <= 2 * TOL and st["tolerance_met"] is True
    located = st["discontinuities"]
    assert len(located) == 2 and located[0] == pytest.approx(t_on, abs=1e-5)
    assert located[1] == pytest.approx(t_on + 4.0, abs=1e-5)


@pytest.mark.parametrize("algorithm, step, t_on, x0", HISTORIES)
def test_without_the_slope_test_the_same_runs_miss_the_tolerance_and_claim_it(fmus, algorithm, step, t_on, x0,
                                                                             monkeypatch):
    # Step doubling on every step: CalibratedDoubling's cheap estimate between its checks happens
    # to see one of these jumps (gauss-seidel, 1 ms, 3.1 s), which is luck, not a promise.
    monkeypatch.setattr(indicators, "CHECK_EVERY", 1)
    result, error = run_pair(fmus, algorithm=algorithm, step=step, t_on=t_on, x0=x0, slope_test=False)
    assert result.status == "completed", result.reason
    # Measured: 10 to 1400 tolerances, with no step over the tolerance and no warning, except on
    # (gauss-seidel, 10 ms, 2.9 s): there step doubling alone, its scale no longer x's peak of the
    # transient long past (StepDoubling), is over the tolerance at step_min at the valve's closing
    # (6.9 s) and says so, 83 tolerances.
    assert error > 2 * TOL
    claimed = (algorithm, step, t_on) != ("gauss-seidel", 0.01, 2.9)
    assert result.stepping["tolerance_met"] is claimed
    assert any("tolerance" in w for w in result.warnings) is not claimed


def test_a_step_min_too_long_to_locate_the_jump_says_tolerance_met_false(fmus):
    result, error = run_pair(fmus, algorithm="gauss-seidel", step=1e-3, t_on=2.37, x0=0.5, step_min=0.01)
    st = result.stepping
    assert error > 2 * TOL and st["tolerance_met"] is False
    assert st["tolerance_unmet_steps"] >= 1 and any(abs(t - 2.37) < 0.05 for t in st["tolerance_unmet_times"])
    [line] = [w for w in result.warnings if w.startswith("tolerance 0.0001 not met")]
    assert "step_min 0.01 s" in line and "tolerance_unmet_times" in line


def test_without_fmu_state_a_jump_cannot_be_retried_and_the_run_says_tolerance_met_false(fmus):
    result, error = run_pair(fmus, algorithm="gauss-seidel", step=1e-3, t_on=2.0, x0=0.0, valve="ValveNoState")
    st = result.stepping
    assert result.status == "completed" and st["steps_rejected"] == 0
    assert error > 2 * TOL and st["tolerance_met"] is False
    assert any(abs(t - 2.0) < 1.0 for t in st["tolerance_unmet_times"])
    assert any(w.startswith("tolerance 0.0001 not met") and "could not be retried" in w for w in result.warnings)


# -- a Discard is the FMU asking for a smaller step -------------------------------------------

#: The plants that discard steps longer than h_discard, and the names of their Discard.
DISCARDING = [("Plant2C", "fmi2DoStep returned fmi2Discard"), ("Plant3", "fmi3DoStep returned fmi3Discard")]


@pytest.mark.parametrize("plant, _", DISCARDING)
def test_a_discarded_step_is_retried_smaller_under_error_control(fmus, plant, _):
    result, error = run_pair(fmus, algorithm="gauss-seidel", step=1e-3, t_on=2.0, x0=0.5, plant=plant,
                             plant_parameters={"h_discard": 0.05})
    st = result.stepping
    assert result.status == "completed", result.reason
    assert st["step_max_used"] <= 0.05 and st["steps_rejected"] > 0
    assert error <= 2 * TOL and st["tolerance_met"] is True


@pytest.mark.parametrize("plant, discard", DISCARDING)
def test_a_step_discarded_down_to_step_min_fails_naming_the_instance_and_the_time(fmus, plant, discard):
    result, _ = run_pair(fmus, algorithm="gauss-seidel", step=1e-3, t_on=2.0, x0=0.5, plant=plant,
                         plant_parameters={"h_discard": 1e-7})
    assert result.status == "failed" and result.t_end == 0.0
    assert result.reason.startswith(f"plant: {discard} at t=0 s")
    assert "retried smaller down to step_min 1e-06 s" in result.reason


@pytest.mark.parametrize("plant, discard", DISCARDING)
def test_without_a_tolerance_a_discard_fails_the_run_as_before(fmus, plant, discard):
    slaves = {"plant": open_slave(fmus[plant], "plant"), "valve": open_slave(fmus["Valve"], "valve")}
    result = Execution(slaves, CONNECTIONS, "gauss-seidel", grid=TimeGrid.from_seconds(0.0, 0.1, 1.0),
                       parameters={"plant": {"h_discard": 0.05}}).run()
    assert result.status == "failed" and result.reason == f"plant: {discard} at t=0 s"


# -- steps land on announced events ---------------------------------------------------------

class Announcing(LinearSlave):
    """An integrator that announces a time event at `at` [s] (as a Model Exchange slave does)."""

    at = 0.0123

    def next_event_time(self):
        """The announced event [s], None once passed."""
        return self.at if self.time < self.at else None


def test_error_controlled_steps_land_on_an_announced_event():
    slaves = {"src": Announcing("src", A=[[0.0]], B=[[1.0]], C=[[1.0]], D=[[0.0]], inputs=["u"], outputs=["y"]),
              "sink": LinearSlave("sink", A=[[0.0]], B=[[1.0]], C=[[1.0]], D=[[0.0]], inputs=["u"],
                                  outputs=["y"])}
    memory = Memory([("src", "y")])
    result = Execution(slaves, [Connection("src", "y", "sink", "u")], "jacobi",
                       grid=TimeGrid.from_seconds(0.0, 1e-3, 0.05), start_values={"src": {"u": 1.0}},
                       observers=[memory], step_control=StepControl(1e-3)).run()
    assert result.status == "completed"
    assert Announcing.at in memory.times
    # Without the announcement the steps pass it: the controller doubles them from 1 ms.
    plain = Memory([("src", "y")])
    slaves = {"src": LinearSlave("src", A=[[0.0]], B=[[1.0]], C=[[1.0]], D=[[0.0]], inputs=["u"], outputs=["y"]),
              "sink": LinearSlave("sink", A=[[0.0]], B=[[1.0]], C=[[1.0]], D=[[0.0]], inputs=["u"],
                                  outputs=["y"])}
    Execution(slaves, [Connection("src", "y", "sink", "u")], "jacobi", grid=TimeGrid.from_seconds(0.0, 1e-3, 0.05),
              start_values={"src": {"u": 1.0}}, observers=[plain], step_control=StepControl(1e-3)).run()
    assert Announcing.at not in plain.times


# -- the default extrapolation with a tolerance ----------------------------------------------

def scenario_file(tmp_path, fmus, simulation="", connection=""):
    """A TOML scenario of the pair, [simulation] with `simulation` added, the first connection with `connection`."""
    path = tmp_path / "pair.toml"
    path.write_text(f'''
[simulation]
algorithm = "gauss-seidel"
step = 1e-3
stop = 1.0
{simulation}
[fmus.plant]
fmu = "{fmus['Plant']}"
[fmus.valve]
fmu = "{fmus['Valve']}"
[fmus.valve.parameters]
t_on = 0.5
[[connections]]
from = "valve.u"
to = "plant.u"
{connection}
[[connections]]
from = "plant.x"
to = "valve.x"
[record]
variables = ["plant.x"]
''')
    return path


def test_a_tolerance_without_an_extrapolation_order_runs_extrapolation_2_and_says_so(fmus, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["run", str(scenario_file(tmp_path, fmus)), "--tolerance", "1e-4", "--out", str(out),
                     "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["extrapolation"] == 2 and "chosen for the tolerance" in summary["extrapolation_chosen"]
    assert summary["tolerance_met"] is True and summary["discontinuities"]
    assert not any("zero-order hold" in w for w in summary["warnings"])
    assert "extrapolation order 2 (chosen for the tolerance: no order was given" in capsys.readouterr().err


def test_an_explicit_extrapolation_0_keeps_zero_order_hold_and_its_warning(fmus, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["run", str(scenario_file(tmp_path, fmus)), "--tolerance", "1e-4", "--extrapolation", "0",
                     "--out", str(out), "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["extrapolation"] == 0 and summary["extrapolation_chosen"] is None
    assert any("zero-order hold" in w for w in summary["warnings"])
    assert "chosen for the tolerance" not in capsys.readouterr().err


def test_an_order_in_the_file_or_on_a_connection_counts_as_given(fmus, tmp_path):
    for simulation, connection in (("tolerance = 1e-4\nextrapolation = 1", ""),
                                   ("tolerance = 1e-4", "extrapolation = 1")):
        sc = loader.load(scenario_file(tmp_path, fmus, simulation, connection))
        assert sc.run_extrapolation() == (0 if connection else 1, None)
    sc = loader.load(scenario_file(tmp_path, fmus))
    assert sc.run_extrapolation() == (0, None)  # no tolerance: the scenario's hold
    assert variant(sc, tolerance=1e-4).run_extrapolation()[0] == 2  # the API's tolerance
    assert variant(sc, tolerance=1e-4, extrapolation=0).run_extrapolation() == (0, None)
    result, extra = runner.execute(variant(sc, tolerance=1e-4), [])
    assert extra["extrapolation"] == 2 and result.stepping["tolerance_met"] is True


# -- the divergence monitor -------------------------------------------------------------------

def growing_sine_run(fmus, tmp_path):
    """The pair at a fixed 1 ms Gauss-Seidel step, the valve's sinusoid growing on purpose: summary.json."""
    path = scenario_file(tmp_path, fmus)
    path.write_text(path.read_text().replace("t_on = 0.5", "t_on = 100.0\nk = 1.0\nomega = 2.0")
                    .replace("stop = 1.0", "stop = 20.0"))
    result, _ = runner.run_into(loader.load(path), tmp_path / "out")
    assert result.status == "completed", result.reason
    return result


def test_a_stable_run_whose_input_grows_on_purpose_gets_no_instability_warning(fmus, tmp_path, monkeypatch):
    result = growing_sine_run(fmus, tmp_path)
    assert not any(w.startswith("coupling looks unstable") for w in result.warnings), result.warnings
    # Judged by the swings alone (as before issue 21), the same run is flagged.
    monkeypatch.setattr(monitors, "UNSTABLE_INDICATOR", 0.0)
    result = growing_sine_run(fmus, tmp_path)
    assert any(w.startswith("coupling looks unstable: plant.x") for w in result.warnings), result.warnings


def _options(advice):
    return advice.removeprefix("try ").replace(" or ", ", ").split(", ")


@pytest.mark.parametrize("algorithm, extrapolation, expected, not_expected", [
    ("jacobi", 0, {"gauss-seidel", "iterative-jacobi"}, set()),
    ("gauss-seidel", 0, {"iterative-gauss-seidel"}, {"gauss-seidel"}),
    ("gauss-seidel", 2, {"iterative-gauss-seidel"}, {"gauss-seidel"}),
    ("iterative-gauss-seidel", 0, set(), {"gauss-seidel", "iterative-gauss-seidel"})])
def test_the_advice_names_what_this_run_can_change(algorithm, extrapolation, expected, not_expected):
    execution = Execution(bridge_like(), TOY_CONNECTIONS, algorithm, grid=TimeGrid.from_seconds(0.0, 0.1, 1.0),
                          extrapolation=extrapolation)
    options = _options(monitors.advice(execution))
    assert expected <= set(options) and not (not_expected & set(options)), options
    assert any("lower extrapolation order" in o for o in options) == (extrapolation > 0)


def test_error_controlled_steps_land_where_an_fmi3_fmu_returns_early_at_its_event():
    def run(control):
        memory = Memory([("ball", "h"), ("ball", "v")])
        result = Execution({"ball": open_slave(reference_fmu(3, "BouncingBall"), "ball")}, [], "jacobi",
                           grid=TimeGrid.from_seconds(0.0, 0.01, 1.2), observers=[memory],
                           step_control=control).run()
        assert result.status == "completed", result.reason
        bounces = [(t, h) for t, (h, v), (_, v_before) in zip(memory.times[1:], memory.rows[1:], memory.rows)
                   if v > 0 > v_before]
        return result, bounces

    result, bounces = run(StepControl(1e-3))
    # BouncingBall (mightReturnEarlyFromDoStep) returns early at each bounce: the steps, grown
    # past 0.1 s, end there, with the ball on the floor.
    assert result.stepping["step_max_used"] > 0.1 and result.stepping["steps_rejected"] >= 2
    assert len(bounces) == 2 and all(h < 1e-6 for _, h in bounces), bounces
    # A fixed step ends wherever its grid does.
    _, fixed = run(None)
    assert len(fixed) == 2 and all(h > 1e-3 for _, h in fixed), fixed
