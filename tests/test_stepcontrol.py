"""Error-controlled step (master/stepcontrol.py) and the indicators, on toy slaves with closed forms.

The ramp: a source integrator y = x, x' = 1 (x(0) = 0, so y = t) feeds a sink's input
through a zero-order-hold connection. Jacobi gives the sink y(t) over [t, t + h]; the
source's mean over the step is (y(t) + y(t + h)) / 2, so the connection defect is exactly
(h / 2) / (nominal + |y(t + h)|), nominal = max(1, largest |y|) = 1 while y < 1.
"""
from __future__ import annotations

import math

import pytest

from bridgelift.master.timegrid import TimeGrid
from bridgelift.master import ConfigurationError, Connection, Event, Execution, GaussSeidel
from bridgelift.master.rollback import CouplingNotConverged
from bridgelift.master.stepcontrol import MAX_GROWTH, SAFETY, PIController, StepControl

from test_master import Memory
from toy_slaves import LinearSlave


def integrator(name):
    """x' = u, y = x."""
    return LinearSlave(name, A=[[0.0]], B=[[1.0]], C=[[1.0]], D=[[0.0]], inputs=["u"], outputs=["y"])


def ramp(**source_attributes):
    """Source integrator (input u = 1) -> sink integrator; the connection and the slaves."""
    slaves = {"src": integrator("src"), "sink": integrator("sink")}
    for key, value in source_attributes.items():
        setattr(slaves["src"], key, value)
    return slaves, [Connection("src", "y", "sink", "u")]


def run_ramp(step, stop, control, algorithm="jacobi", slaves=None, events=()):
    """Run the ramp; (RunResult, Memory of src.y, sink.y)."""
    if slaves is None:
        slaves, connections = ramp()
    else:
        connections = [Connection("src", "y", "sink", "u")]
    memory = Memory([("src", "y"), ("sink", "y")])
    result = Execution(slaves, connections, algorithm, grid=TimeGrid.from_seconds(0.0, step, stop),
                       start_values={"src": {"u": 1.0}}, observers=[memory], events=events,
                       step_control=control).run()
    return result, memory


def steps_of(memory):
    return [b - a for a, b in zip(memory.times, memory.times[1:])]


def test_pi_controller_doubles_at_zero_error_halves_where_the_formula_says():
    c = PIController(order=1)
    assert c.factor(0.0, accepted=True, after_rejection=False) == MAX_GROWTH
    # I controller (no previous error yet): SAFETY / err for order 1.
    assert PIController(order=1).factor(2 * SAFETY, accepted=False, after_rejection=True) == 0.5
    assert PIController(order=2).factor(4 * SAFETY ** 2, accepted=False, after_rejection=True) == pytest.approx(0.5)
    # Accepted after a rejection: never grows.
    assert PIController(order=1).factor(1e-6, accepted=True, after_rejection=True) == 1.0
    assert PIController(order=1).factor(math.inf, accepted=False, after_rejection=True) == 0.2


def test_a_small_error_doubles_the_step_each_time():
    h0 = 1e-3
    # defect (h/2)/(1 + t + h) <= 8e-3 over these steps: err <= 0.08 at tolerance 0.1, factor clipped at 2.
    result, memory = run_ramp(h0, 0.015, StepControl(0.1, indicator="connections"))
    assert result.status == "completed"
    assert memory.times == [0.0, 0.001, 0.003, 0.007, 0.015]
    assert result.stepping["steps_rejected"] == 0
    assert result.stepping["step_min_used"] == 0.001 and result.stepping["step_max_used"] == 0.008


def test_an_error_of_twice_the_safety_factor_halves_the_step_and_the_retry_is_bit_identical():
    h0 = 1e-3
    # First attempt: err = (h0/2) / ((1 + h0) tol) = 2 SAFETY, so the I controller gives exactly 1/2.
    tol = (h0 / 2) / ((1 + h0) * 2 * SAFETY)
    result, memory = run_ramp(h0, 2 * h0, StepControl(tol, indicator="connections"))
    assert result.status == "completed"
    assert result.stepping["steps_rejected"] >= 1
    assert memory.times[1] == h0 / 2
    # The same step taken directly, fixed-step: bit-identical values.
    _, direct = run_ramp(h0 / 2, h0 / 2, None)
    assert memory.rows[1] == direct.rows[-1]
    # And the closed form: the sink integrated y = 0 (held), the source y = t.
    assert memory.rows[1] == [h0 / 2, 0.0]


def test_step_doubling_estimates_the_local_error_and_lands_on_events_and_stop():
    slaves, _ = ramp()
    event = Event(0.0123, "src", "u", 2.0)
    result, memory = run_ramp(1e-3, 0.05, StepControl(1e-3), slaves=slaves, events=[event])
    assert result.status == "completed", result.reason
    assert 0.0123 in memory.times and memory.times[-1] == 0.05
    # After the event the source's slope is 2: y = t + (t - 0.0123), exactly, at every point.
    for t, (y, _) in zip(memory.times, memory.rows):
        assert y == pytest.approx(t + max(0.0, t - 0.0123), abs=1e-12)
    assert result.stepping["error_indicator"] == "doubling"
    assert result.stepping["error_indicator_max"] <= 1e-3


def test_without_state_support_steps_are_accepted_counted_and_warned_once():
    slaves, _ = ramp(can_get_set_state=False)
    tol = 1e-4
    result, memory = run_ramp(1e-2, 0.05, StepControl(tol, indicator="connections", step_min=1e-2), slaves=slaves)
    assert result.status == "completed"
    assert result.stepping["steps_rejected"] == 0
    assert result.stepping["steps_over_tolerance"] == 5
    warnings = [w for w in result.warnings if w.startswith("error control without rollback")]
    assert len(warnings) == 1 and "src" in warnings[0]


def test_step_doubling_without_state_support_falls_back_to_the_connection_defect():
    slaves, _ = ramp(can_get_set_state=False)
    result, _ = run_ramp(1e-3, 0.01, StepControl(0.1), slaves=slaves)
    assert result.status == "completed"
    assert any("step doubling needs every FMU's state" in w for w in result.warnings)


def test_an_fmu_with_a_fixed_step_is_refused():
    slaves, _ = ramp(fixed_step=True)
    with pytest.raises(ConfigurationError, match="canHandleVariableCommunicationStepSize"):
        run_ramp(1e-3, 0.01, StepControl(1e-3), slaves=slaves)


class NotConvergedAbove(GaussSeidel):
    """Gauss-Seidel that gives up on steps longer than `limit` [s], as an iterative one would."""

    name = "gives-up"
    limit = 2e-3

    def _step_impl(self, t, h):
        if h > self.limit + 1e-15:
            raise CouplingNotConverged(t, h, 20, 1.0)
        super()._step_impl(t, h)


def test_a_step_that_does_not_converge_is_retried_smaller_and_fails_a_fixed_step_run():
    result, memory = run_ramp(8e-3, 0.02, StepControl(0.5, indicator="connections"), algorithm=NotConvergedAbove)
    assert result.status == "completed", result.reason
    assert result.stepping["steps_rejected"] >= 1
    assert max(steps_of(memory)) <= NotConvergedAbove.limit + 1e-12
    fixed, _ = run_ramp(8e-3, 0.02, None, algorithm=NotConvergedAbove)
    assert fixed.status == "failed" and "did not converge" in fixed.reason


def test_fixed_step_runs_report_the_indicator_at_no_extra_fmu_call():
    slaves, _ = ramp()
    reads = []
    get_reals = slaves["src"].get_reals
    slaves["src"].get_reals = lambda handle: reads.append(handle) or get_reals(handle)
    plain, _ = run_ramp(1e-2, 0.1, None, slaves=slaves)
    # The ramp's defect is largest at the first step: (h/2) / (1 + y(h)).
    assert plain.stepping["error_indicator_max"] == pytest.approx(0.005 / 1.01)
    assert plain.stepping["steps_accepted"] == 10
    assert len(reads) == 2 + 10  # the two initial exchanges and Jacobi's one read per step: no more
    assert not [w for w in plain.warnings if w.startswith("coupling error")]
    coarse, _ = run_ramp(0.25, 1.0, None)
    warned = [w for w in coarse.warnings if w.startswith("coupling error")]
    assert len(warned) == 1 and "t=0.25 s" in warned[0] and "sink.u" in warned[0]
