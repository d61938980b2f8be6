"""Master tests on toy linear subsystems with exact answers: no FMU build needed.

The bridge-like pair: "mech" is a damped mass (states x, v; input F; outputs
x, v, no feedthrough) and "hyd" an oil-column-like pressure state p with
p' = -a p - b v and output F = p - c v, which feeds through from v, like the
bridge's F_n from psi_dot.
"""

from __future__ import annotations

import csv
import json
import time

import numpy as np
import pytest
from scipy.linalg import expm

from bridgelift.master.timegrid import TimeGrid
from bridgelift.master import (
    ConfigurationError, Connection, CsvRecorder, Event, Execution, FmuError, GaussSeidel,
    Jacobi, Observer, write_summary)
from bridgelift.master.algorithms import dependency_order, derivative_weights, mean_weights
from bridgelift.master.loops import find_loops
from bridgelift.master.events import Manipulator
from bridgelift.master.interrupts import Interrupts, StopOnSignal
from toy_slaves import Clock, EchoSlave, InterpolatingIntegrator, LinearSlave, NanAfter, RaiseAt

M, K1, C1_, A_, B_, C_ = 1.0, 4.0, 0.1, 0.5, 20.0, 0.5
MECH = dict(A=[[0, 1], [-K1 / M, -C1_ / M]], B=[[0], [1 / M]], C=np.eye(2), D=np.zeros((2, 1)),
            inputs=["F"], outputs=["x", "v"])
HYD = dict(A=[[-A_]], B=[[0, -B_]], C=[[1.0]], D=[[0, -C_]], inputs=["x", "v"], outputs=["F"])
CONNECTIONS = [Connection("mech", "x", "hyd", "x"), Connection("mech", "v", "hyd", "v"),
               Connection("hyd", "F", "mech", "F")]
X0, V0, P0 = 0.1, 0.2, 0.05  # v0 != 0 so that the initial exchange must respect feedthrough
START = {"mech": {"x[0]": X0, "x[1]": V0}, "hyd": {"x[0]": P0}}
RECORDED = [("mech", "x"), ("mech", "v"), ("hyd", "x[0]")]


def bridge_like(mech_cls=LinearSlave, hyd_cls=LinearSlave, mech_kw=None, hyd_kw=None):
    """The toy pair, hydraulics listed first so that ordering has work to do."""
    return {"hyd": hyd_cls("hyd", **HYD, **(hyd_kw or {})),
            "mech": mech_cls("mech", **MECH, **(mech_kw or {}))}


class Memory(Observer):
    """Keeps every row in memory."""

    def __init__(self, columns):
        self.columns, self.times, self.rows, self.result = list(columns), [], [], None

    def on_start(self, execution):
        self.read = execution.reader(self.columns)
        self.on_step(execution.time)

    def on_step(self, t):
        self.times.append(t)
        self.rows.append(self.read())

    def on_end(self, result):
        self.result = result


def run(slaves, algorithm, step, stop, connections=CONNECTIONS, columns=RECORDED, **kw):
    """Run from 0 to `stop` [s]; returns the RunResult and a Memory of `columns`."""
    memory = Memory(columns)
    kw.setdefault("start_values", START)
    result = Execution(slaves, connections, algorithm, grid=TimeGrid.from_seconds(0.0, step, stop),
                       observers=[memory, *kw.pop("observers", [])], **kw).run()
    return result, memory


# -- closed forms computed here, independently of the toy slaves' code ---------

def discrete(A, B, h):
    """Zero-order-hold discretisation by the closed form A^-1 (e^{Ah} - I) B."""
    A, B = np.atleast_2d(A).astype(float), np.atleast_2d(B).astype(float)
    Phi = expm(A * h)
    return Phi, np.linalg.solve(A, Phi - np.eye(len(A))) @ B  # A is invertible here


def recursion(algorithm: str, h: float) -> np.ndarray:
    """Co-simulation map z_{n+1} = M z_n for z = (x, v, p)."""
    P1, G1 = discrete(MECH["A"], MECH["B"], h)
    P2, G2 = discrete(HYD["A"], HYD["B"], h)
    C1, C2, D2 = MECH["C"], np.array(HYD["C"]), np.array(HYD["D"])
    P, Q = P1 + G1 @ D2 @ C1, G1 @ C2  # mech under F held at its value at t_n
    if algorithm == "jacobi":
        return np.block([[P, Q], [G2 @ C1, P2]])
    return np.block([[P, Q], [G2 @ C1 @ P, P2 + G2 @ C1 @ Q]])  # hyd sees x, v at t_{n+1}


def monolithic(times) -> np.ndarray:
    """Exact solution (x, v, p) of the coupled system at `times` [s]."""
    C1, C2, D2 = MECH["C"], np.array(HYD["C"]), np.array(HYD["D"])
    A = np.block([[np.array(MECH["A"]) + np.array(MECH["B"]) @ D2 @ C1, np.array(MECH["B"]) @ C2],
                  [np.array(HYD["B"]) @ C1, np.array(HYD["A"])]])
    return np.array([expm(A * t) @ [X0, V0, P0] for t in times])


# -- accuracy -----------------------------------------------------------------

@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_result_is_the_closed_form_recursion(algorithm):
    h, n = 0.01, 200
    result, memory = run(bridge_like(), algorithm, h, n * h)
    assert result.status == "completed", result.reason
    Mz = recursion(algorithm, h)
    z = np.array([X0, V0, P0])
    for row in memory.rows:
        np.testing.assert_allclose(row, z, rtol=0, atol=1e-12)
        z = Mz @ z
    assert len(memory.rows) == n + 1


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_coupling_error_is_first_order(algorithm):
    errors = []
    for h in (0.02, 0.01, 0.005):
        _, memory = run(bridge_like(), algorithm, h, 2.0)
        exact = monolithic(memory.times)
        errors.append(np.max(np.abs(np.array(memory.rows)[:, 0] - exact[:, 0])))
    orders = np.log2(np.array(errors[:-1]) / errors[1:])
    assert np.all((0.8 < orders) & (orders < 1.2)), (errors, orders)
    assert errors[-1] < 0.02 * np.max(np.abs(exact[:, 0]))


def test_jacobi_goes_unstable_at_a_large_step_where_gauss_seidel_does_not():
    h, stop = 0.2, 20.0
    assert max(abs(np.linalg.eigvals(recursion("jacobi", h)))) > 1.2
    assert max(abs(np.linalg.eigvals(recursion("gauss-seidel", h)))) < 1
    amplitude = {}
    for algorithm in ("jacobi", "gauss-seidel"):
        result, memory = run(bridge_like(), algorithm, h, stop)
        assert result.status == "completed"
        x = np.abs(np.array(memory.rows)[:, 0])
        amplitude[algorithm] = x[-10:].max() / x[0]
    assert amplitude["jacobi"] > 1e3  # growing
    assert amplitude["gauss-seidel"] < 1


# -- input extrapolation ---------------------------------------------------------

def test_mean_weights_average_the_polynomial_over_the_step():
    # Through (0, u0), (1, u1): the mean over [1, 3] of the line is its value at 2.
    np.testing.assert_allclose(mean_weights([0.0, 1.0], 1.0, 2.0), [-1.0, 2.0])
    # A quadratic through three points is reproduced: mean of t^2 over [2, 3] is 19/3.
    w = mean_weights([0.0, 1.0, 2.0], 2.0, 1.0)
    assert sum(wj * tj ** 2 for wj, tj in zip(w, [0.0, 1.0, 2.0])) == pytest.approx(19 / 3)
    assert mean_weights([5.0], 5.0, 0.1) == [1.0]
    d = derivative_weights([0.0, 1.0, 2.0], 2.0)  # of t^2 at 2: 4, 4, 2
    for order, expected in enumerate([4.0, 4.0, 2.0]):
        assert sum(w * t ** 2 for w, t in zip(d[order], [0.0, 1.0, 2.0])) == pytest.approx(expected)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_first_order_extrapolation_makes_the_coupling_second_order(algorithm):
    # With a held input a scheme cannot do better than second order, so order 2 gives
    # order 2 too, only with a smaller error (measured 8e-6 against 3e-5 for order 1 at 5 ms).
    errors = {1: [], 2: []}
    for k in errors:
        for h in (0.02, 0.01, 0.005):
            _, memory = run(bridge_like(), algorithm, h, 2.0, extrapolation=k)
            errors[k].append(np.max(np.abs(np.array(memory.rows)[:, 0] - monolithic(memory.times)[:, 0])))
        orders = np.log2(np.array(errors[k][:-1]) / errors[k][1:])
        assert np.all((1.7 < orders) & (orders < 2.3)), (k, errors[k], orders)
    _, zoh = run(bridge_like(), algorithm, 0.005, 2.0)
    err0 = np.max(np.abs(np.array(zoh.rows)[:, 0] - monolithic(zoh.times)[:, 0]))
    assert errors[2][-1] < errors[1][-1] < err0 / 20


def test_extrapolated_values_are_the_step_mean_and_outputs_stay_consistent():
    # A quadratic source into a plain integrator: with order 2 every step from the third
    # on gets the exact mean of the source over the step, so the integral is exact.
    slaves = {"c": Clock("c", 1.0, 2.0, 3.0), "i": integrator()}
    h = 0.1
    result, memory = run(slaves, "jacobi", h, 1.0, connections=[Connection("c", "y", "i", "u", 2)],
                         columns=[("i", "y"), ("i", "u")], start_values={})
    assert result.status == "completed"
    t = np.array(memory.times)
    y, u = np.array(memory.rows).T
    exact = t + t ** 2 + t ** 3  # the integral of 1 + 2t + 3t^2
    # Steps 1 and 2 have fewer past points (orders 0 and 1); their error stays constant after.
    startup = (exact - y)[2]
    np.testing.assert_allclose(exact[2:] - y[2:], startup, atol=1e-12)
    assert startup > 1e-3
    # At the communication points the input holds the source's own value, not the mean.
    np.testing.assert_allclose(u, 1 + 2 * t + 3 * t ** 2, atol=1e-12)


def test_an_fmu_that_interpolates_inputs_gets_the_derivatives():
    slaves = {"c": Clock("c", 1.0, 2.0, 3.0), "i": InterpolatingIntegrator("i")}
    h = 0.1
    result, memory = run(slaves, "jacobi", h, 1.0, connections=[Connection("c", "y", "i", "u")],
                         columns=[("i", "y")], start_values={}, extrapolation=2)
    assert result.status == "completed"
    received = np.array(slaves["i"].received)
    t = received[:, 0]
    np.testing.assert_allclose(received[2:, 1], 1 + 2 * t[2:] + 3 * t[2:] ** 2, atol=1e-12)
    np.testing.assert_allclose(received[2:, 2], 2 + 6 * t[2:], atol=1e-9)
    np.testing.assert_allclose(received[2:, 3], 6.0, atol=1e-6)
    assert received[0, 2] == 0.0 and received[1, 3] == 0.0  # fewer points at the start


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_a_chain_with_mixed_orders_is_consistent_at_every_communication_point(algorithm):
    # a -> b extrapolates, b -> c does not; b and c pass their input straight through.
    def passthrough(name):
        return LinearSlave(name, A=[[0.0]], B=[[0.0]], C=[[0.0]], D=[[1.0]], inputs=["u"], outputs=["y"])

    slaves = {"a": Clock("a", 0.0, 1.0), "b": passthrough("b"), "c": passthrough("c")}
    connections = [Connection("a", "y", "b", "u", 1), Connection("b", "y", "c", "u", 0)]
    columns = [("a", "y"), ("b", "y"), ("c", "u"), ("c", "y")]
    result, memory = run(slaves, algorithm, 0.1, 1.0, connections=connections, columns=columns, start_values={})
    assert result.status == "completed"
    for t, row in zip(memory.times, memory.rows):
        np.testing.assert_allclose(row, [t] * 4, atol=1e-12, err_msg=f"t={t}")


def test_extrapolation_order_is_checked():
    with pytest.raises(ConfigurationError, match="extrapolation order 3"):
        Jacobi(bridge_like(), CONNECTIONS, extrapolation=3)
    with pytest.raises(ConfigurationError, match="extrapolation order -1"):
        Jacobi(bridge_like(), [Connection("mech", "x", "hyd", "x", -1)])


# -- ordering and cost ----------------------------------------------------------

def test_algorithm_given_as_instance_or_class():
    slaves = bridge_like()
    instance = GaussSeidel(slaves, CONNECTIONS)
    assert Execution(slaves, CONNECTIONS, instance, grid=TimeGrid.from_seconds(0, 0.1, 1)).algorithm is instance
    assert isinstance(Execution(slaves, CONNECTIONS, Jacobi, grid=TimeGrid.from_seconds(0, 0.1, 1)).algorithm, Jacobi)
    with pytest.raises(ConfigurationError, match="other slaves or connections"):
        Execution(slaves, CONNECTIONS[:2], instance, grid=TimeGrid.from_seconds(0, 0.1, 1))


def test_order_puts_the_slave_without_feedthrough_first():
    slaves = bridge_like()
    assert list(slaves) == ["hyd", "mech"]
    assert dependency_order(slaves, CONNECTIONS) == ["mech", "hyd"]
    assert GaussSeidel(slaves, CONNECTIONS).order == ["mech", "hyd"]
    assert Jacobi(slaves, CONNECTIONS, order=["hyd", "mech"]).order == ["hyd", "mech"]


def test_ties_keep_the_given_slave_order():
    a, b = EchoSlave("a"), EchoSlave("b")
    connections = [Connection("a", "y0", "b", "u0"), Connection("b", "y0", "a", "u0")]
    assert dependency_order({"b": b, "a": a}, connections) == ["b", "a"]


def test_an_algebraic_loop_is_found_and_an_explicit_order_breaks_it():
    both_feed_through = dict(A=[[-1.0]], B=[[1.0]], C=[[1.0]], D=[[0.5]], inputs=["u"], outputs=["y"])
    slaves = {"a": LinearSlave("a", **both_feed_through), "b": LinearSlave("b", **both_feed_through)}
    connections = [Connection("a", "y", "b", "u"), Connection("b", "y", "a", "u")]
    assert [lp.connections for lp in GaussSeidel(slaves, connections).loops] == [connections]
    assert GaussSeidel(slaves, connections, order=["a", "b"]).loops == []


def test_loops_are_found_per_variable_not_per_instance():
    # a.u1 -> a.y1 and a.u2 -> a.y2 feed through; b.u -> b.y too.
    a = LinearSlave("a", A=[[-1.0]], B=[[0.0, 0.0]], C=[[1.0], [1.0]], D=[[1.0, 0.0], [0.0, 1.0]],
                    inputs=["u1", "u2"], outputs=["y1", "y2"])
    b = LinearSlave("b", A=[[-1.0]], B=[[0.0]], C=[[1.0]], D=[[1.0]], inputs=["u"], outputs=["y"])
    slaves = {"b": b, "a": a}
    # a.y1 -> b.u -> b.y -> a.u2, which reaches only a.y2, connected nowhere: no loop.
    connections = [Connection("a", "y1", "b", "u"), Connection("b", "y", "a", "u2")]
    assert dependency_order(slaves, connections) == ["a", "b"]
    assert Jacobi(slaves, connections).order == ["a", "b"]
    # Fed back into a.u1, which reaches a.y1: a loop, of its two connections.
    looped = [Connection("a", "y1", "b", "u"), Connection("b", "y", "a", "u1")]
    assert find_loops(slaves, looped) == [looped]
    assert dependency_order(slaves, looped) == ["b", "a"]
    # No variable depends on itself, but a -> b and b -> a both reach connected outputs: no
    # order of the instances serves both, and none is guessed.
    b2 = LinearSlave("b", A=[[-1.0]], B=[[0.0, 0.0]], C=[[1.0], [1.0]], D=[[1.0, 0.0], [0.0, 1.0]],
                     inputs=["u1", "u2"], outputs=["y1", "y2"])
    crossed = [Connection("a", "y1", "b", "u1"), Connection("b", "y1", "a", "u2"),
               Connection("a", "y2", "b", "u2")]
    with pytest.raises(ConfigurationError, match="no stepping order of the instances .* although no "
                       "variable depends on itself .*; give an explicit order"):
        dependency_order({"a": a, "b": b2}, crossed)
    assert Jacobi({"a": a, "b": b2}, crossed, order=["a", "b"]).order == ["a", "b"]


def test_bad_connections_are_all_reported():
    slaves = bridge_like()
    bad = [Connection("mech", "psi", "hyd", "x"), Connection("mech", "x", "hyd", "v"),
           Connection("mech", "v", "hyd", "v"), Connection("hyd", "x", "mech", "F"),
           Connection("pump", "q", "mech", "x")]
    with pytest.raises(ConfigurationError) as info:
        Jacobi(slaves, bad)
    problems = info.value.problems
    assert any("mech has no variable 'psi'" in p for p in problems)
    assert any("input already fed by mech.x -> hyd.v" in p for p in problems)
    assert any("hyd.x is input, not output" in p for p in problems)
    assert any("unknown source instance 'pump'" in p for p in problems)
    assert any("mech.x is output, not input" in p for p in problems)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_cost_counters(algorithm):
    n = 50
    result, _ = run(bridge_like(), algorithm, 0.01, n * 0.01)
    # Per exchange: one get per slave with connected outputs (mech: x, v;
    # hyd: F), one set per slave with connected inputs. Plus the initial one after
    # initialization mode (the one inside it is loops.initial_exchange's, variable by variable).
    assert result.counters == {"n_steps": n, "n_do_step_calls": 2 * n,
                               "n_get": 2 * (n + 1), "n_set": 2 * (n + 1)}
    assert result.n_steps == n


def test_gauss_seidel_steps_each_slave_once_per_step_in_order():
    slaves = bridge_like()
    run(slaves, "gauss-seidel", 0.25, 1.0)
    for slave in slaves.values():
        assert [c[1] for c in slave.calls if c[0] == "do_step"] == [0.0, 0.25, 0.5, 0.75]


# -- time -------------------------------------------------------------------------

def test_ten_steps_of_a_tenth_end_exactly_at_one():
    result, memory = run(bridge_like(), "jacobi", 0.1, 1.0)
    assert result.n_steps == 10 and result.t_end == 1.0
    assert memory.times == [k / 10 for k in range(11)]
    assert sum([0.1] * 10) != 1.0  # what accumulating floats would have given


def test_a_step_that_does_not_divide_the_interval_ends_exactly_at_stop():
    slaves = bridge_like()
    result, memory = run(slaves, "gauss-seidel", 0.3, 1.0)
    assert result.n_steps == 4 and result.t_end == 1.0 and memory.times[-1] == 1.0
    steps = [c[1:] for c in slaves["mech"].calls if c[0] == "do_step"]
    assert steps == [(0.0, 0.3), (0.3, 0.3), (0.6, 0.3), (0.9, 0.1)]


def test_lifecycle_order_and_slaves_freed():
    slaves = bridge_like()
    run(slaves, "jacobi", 0.5, 1.0, parameters={})
    calls = slaves["mech"].calls
    assert calls[:5] == ["setup", ("set", "x[0]", X0), ("set", "x[1]", V0), "enter", "exit"]
    assert calls[-2:] == ["terminate", "free"]


# -- events -----------------------------------------------------------------------

def integrator(name="i"):
    """y = x, x' = u: with u stepped to 1 at t_e, y(t) = t - t_e exactly."""
    return LinearSlave(name, A=[[0.0]], B=[[1.0]], C=[[1.0]], D=[[0.0]], inputs=["u"], outputs=["y"])


@pytest.mark.parametrize("t_event, t_effect", [(0.3, 0.3), (0.25, 0.3), (0.0, 0.0)])
def test_event_applies_at_the_first_communication_point_at_or_after_its_time(t_event, t_effect):
    slaves = {"i": integrator()}
    result, memory = run(slaves, "jacobi", 0.1, 1.0, connections=[], columns=[("i", "y")],
                         start_values={}, events=[Event(t_event, "i", "u", 1.0)])
    assert result.status == "completed"
    y = [row[0] for row in memory.rows]
    np.testing.assert_allclose(y, [max(0.0, t - t_effect) for t in memory.times], atol=1e-12)
    calls = slaves["i"].calls
    first_step_after = calls.index(("do_step", t_effect, pytest.approx(0.1)))
    assert calls[first_step_after - 1] == ("set", "u", 1.0)


class Pulse(Manipulator):
    """Sets i.u to 1 before the step from `on` [ns] and back to 0 before the step from `off`."""

    def __init__(self, slave, on, off):
        self.slave, self.on, self.off, self.seen = slave, on, off, []

    def step_commencing(self, tick):
        self.seen.append(tick)
        if tick in (self.on, self.off):
            self.slave.set("u", 1.0 if tick == self.on else 0.0)

    def next_tick(self, tick):
        return next((n for n in (self.on, self.off) if n > tick), None)


def test_manipulators_act_before_every_step_and_observers_see_every_point_once():
    slaves = {"i": integrator()}
    pulse = Pulse(slaves["i"], 200_000_000, 500_000_000)
    result, memory = run(slaves, "jacobi", 0.1, 1.0, connections=[], columns=[("i", "y")], start_values={},
                         manipulators=[pulse])
    assert result.status == "completed"
    assert pulse.seen == [n * 100_000_000 for n in range(10)]  # before each step, never at the stop
    assert memory.times == pytest.approx([n / 10 for n in range(11)]) and len(set(memory.times)) == 11
    y = [row[0] for row in memory.rows]
    np.testing.assert_allclose(y, [min(max(t - 0.2, 0.0), 0.3) for t in memory.times], atol=1e-12)


def test_an_error_controlled_step_is_cut_to_land_where_a_manipulator_acts():
    from bridgelift.master.stepcontrol import StepControl

    slaves = {"i": integrator()}
    pulse = Pulse(slaves["i"], 123_456_789, 654_321_000)
    result, memory = run(slaves, "jacobi", 0.1, 1.0, connections=[], columns=[("i", "y")], start_values={},
                         manipulators=[pulse], step_control=StepControl(1e-3, indicator="connections"))
    assert result.status == "completed", result.reason
    assert 0.123456789 in memory.times and 0.654321 in memory.times
    assert set(pulse.seen) == {round(t * 1e9) for t in memory.times[:-1]}


def test_a_signal_ends_the_run_before_the_next_step_at_the_last_point_every_observer_saw():
    class Received(Observer):  # the signal arrives while the point t = 0.3 s is observed
        def __init__(self, interrupts):
            self.interrupts = interrupts

        def on_step(self, t):
            if t >= 0.3:
                self.interrupts.received = 2

    interrupts = Interrupts()
    slaves = {"i": integrator()}
    result, memory = run(slaves, "jacobi", 0.1, 1.0, connections=[], columns=[("i", "y")], start_values={},
                         observers=[Received(interrupts)], manipulators=[StopOnSignal(interrupts)])
    assert result.status == "failed" and result.reason == "interrupted by the user after t=0.3 s"
    assert result.t_end == memory.times[-1] == pytest.approx(0.3)
    assert sum(1 for c in slaves["i"].calls if c[0] == "do_step") == 3


def test_bad_events_are_refused():
    slaves = bridge_like()
    with pytest.raises(ConfigurationError) as info:
        Execution(slaves, CONNECTIONS, grid=TimeGrid.from_seconds(0.0, 0.1, 1.0),
                  events=[Event(0.5, "mech", "F", 1.0), Event(0.95, "hyd", "x[0]", 1.0),
                          Event(0.5, "mech", "Fn", 1.0)])
    problems = info.value.problems
    assert any("connected" in p for p in problems)
    assert any("only inputs and tunable parameters" in p for p in problems)
    assert any("close matches: F" in p for p in problems)
    with pytest.raises(ConfigurationError, match="after the last step"):
        Execution({"i": integrator()}, [], grid=TimeGrid.from_seconds(0.0, 0.1, 1.0),
                  events=[Event(0.95, "i", "u", 1.0)])


# -- failures -----------------------------------------------------------------------

def test_nan_fails_the_run_naming_instance_variable_and_time(tmp_path):
    slaves = bridge_like(mech_cls=NanAfter, mech_kw={"t_nan": 0.5})
    csv_path = tmp_path / "out.csv"
    recorder = CsvRecorder(csv_path, RECORDED)
    result, memory = run(slaves, "gauss-seidel", 0.1, 1.0, observers=[recorder])
    assert result.status == "failed"
    assert "mech.x is nan at t=0.5 s" in result.reason
    assert result.t_end == pytest.approx(0.4) and memory.result is result
    with open(csv_path) as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time", "mech.x", "mech.v", "hyd.x[0]"]
    assert [float(r[0]) for r in rows[1:]] == memory.times == [k / 10 for k in range(5)]
    assert [[float(v) for v in r[1:]] for r in rows[1:]] == memory.rows  # repr round-trips
    assert all(c[-1] == "free" for c in (s.calls for s in slaves.values()))


def test_fmu_error_fails_the_run_naming_instance_call_and_time():
    slaves = bridge_like(hyd_cls=RaiseAt, hyd_kw={"t_fail": 0.3})
    result, memory = run(slaves, "jacobi", 0.1, 1.0)
    assert result.status == "failed"
    assert result.reason == "hyd: fmi2DoStep returned fmi2Error at t=0.3 s"
    assert result.t_end == pytest.approx(0.3) and memory.times[-1] == result.t_end
    assert slaves["hyd"].calls[-1] == "free" and memory.result is result


def test_ctrl_c_fails_the_run_and_cleans_up():
    interrupt = lambda slave, t: KeyboardInterrupt()
    slaves = bridge_like(mech_cls=RaiseAt, mech_kw={"t_fail": 0.2, "error": interrupt})
    result, memory = run(slaves, "jacobi", 0.1, 1.0)
    assert result.status == "failed" and "interrupted" in result.reason
    assert slaves["mech"].calls[-1] == "free" and memory.result is result


def test_a_bug_is_raised_after_cleaning_up():
    bug = lambda slave, t: ZeroDivisionError("oops")
    slaves = bridge_like(mech_cls=RaiseAt, mech_kw={"t_fail": 0.2, "error": bug})
    memory = Memory(RECORDED)
    with pytest.raises(ZeroDivisionError):
        Execution(slaves, CONNECTIONS, grid=TimeGrid.from_seconds(0.0, 0.1, 1.0), observers=[memory]).run()
    assert memory.result.status == "failed" and "ZeroDivisionError" in memory.result.reason
    assert slaves["mech"].calls[-1] == "free"


def test_setup_errors_are_reported_before_running():
    slaves = bridge_like()
    with pytest.raises(ConfigurationError) as info:
        Execution(slaves, CONNECTIONS, "newton", grid=TimeGrid.from_seconds(0.0, 0.1, 1.0))
    assert "algorithm: expected one of jacobi, gauss-seidel, iterative-jacobi, iterative-gauss-seidel, got 'newton'" in str(info.value)
    with pytest.raises(ConfigurationError) as info:
        Execution(slaves, CONNECTIONS, grid=TimeGrid.from_seconds(0.0, 0.1, 1.0),
                  parameters={"mech": {"x[0]": 1.0}}, start_values={"mech": {"y": 1.0}},
                  observers=[Memory([("mech", "xx"), ("pump", "q")])])
    problems = info.value.problems
    assert any("mech.x[0] is local, not a parameter" in p for p in problems)
    assert any("mech has no variable 'y'" in p for p in problems)
    assert any("mech has no variable 'xx'" in p for p in problems)
    assert any("unknown instance 'pump'" in p for p in problems)


# -- results --------------------------------------------------------------------

def test_summary_has_the_result_and_the_extra_fields(tmp_path):
    result, _ = run(bridge_like(), "gauss-seidel", 0.1, 1.0)
    path = tmp_path / "summary.json"
    write_summary(path, result, {"scenario": tmp_path / "s.toml", "parameters": {"k3": 1e6}})
    data = json.loads(path.read_text())
    assert data["status"] == "completed" and data["reason"] is None
    assert data["algorithm"] == "gauss-seidel" and data["step"] == 0.1 and data["steps"] == 10
    assert data["wall_time"] > 0 and data["counters"]["n_do_step_calls"] == 20
    assert data["scenario"] == str(tmp_path / "s.toml") and data["parameters"] == {"k3": 1e6}
    with pytest.raises(ValueError, match="overwrite"):
        write_summary(path, result, {"status": "fine"})


def test_progress_is_called_at_the_end():
    calls = []
    result, _ = run(bridge_like(), "jacobi", 0.1, 1.0, progress=lambda *a: calls.append(a))
    assert calls[-1] == (1.0, 0.0, 1.0)


# -- overhead -------------------------------------------------------------------

def master_overhead_us(algorithm: str, n_steps: int = 20000) -> float:
    """Wall time per communication step [us] of two echo slaves, connected both ways."""
    slaves = {"a": EchoSlave("a", 2), "b": EchoSlave("b", 2)}
    connections = [Connection("a", f"y{i}", "b", f"u{i}") for i in range(2)]
    connections += [Connection("b", f"y{i}", "a", f"u{i}") for i in range(2)]
    execution = Execution(slaves, connections, algorithm, grid=TimeGrid.from_seconds(0.0, 1e-3, n_steps * 1e-3))
    t0 = time.perf_counter()
    result = execution.run()
    assert result.status == "completed"
    return (time.perf_counter() - t0) / n_steps * 1e6


def test_master_overhead_is_small():
    # Generous bound for a shared machine; the report quotes measured values.
    assert master_overhead_us("gauss-seidel", 5000) < 100


# -- one real FMU, built in a fraction of a second with pythonfmu ---------------------

GAIN_FMU_SOURCE = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real, Integer, Boolean, String


class Gain(Fmi2Slave):
    """y = k u after each step; fails from t = fail_at on."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.y, self.k, self.fail_at = 0.0, 0.0, 2.0, 1e9
        self.n, self.flag, self.label = 3, True, "abc"
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        for name in ("k", "fail_at"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))
        tunable = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable)
        self.register_variable(Integer("n", **tunable))
        self.register_variable(Boolean("flag", **tunable))
        self.register_variable(String("label", **tunable))

    def do_step(self, t, dt):
        if t >= self.fail_at:
            raise RuntimeError("failing on purpose")
        self.y = self.k * self.u
        return True
'''


@pytest.fixture(scope="module")
def gain_fmu(tmp_path_factory):
    builder = pytest.importorskip("pythonfmu.builder")
    folder = tmp_path_factory.mktemp("gain")
    script = folder / "Gain.py"
    script.write_text(GAIN_FMU_SOURCE)
    return builder.FmuBuilder.build_FMU(script, dest=folder, canGetAndSetFMUstate=True)


def test_fmu_slave_on_a_real_fmu(gain_fmu):
    from bridgelift.master import FmuSlave
    with FmuSlave(gain_fmu, "gain") as slave:
        assert (slave.inputs, slave.outputs) == (["u"], ["y"])
        assert slave.parameters == ["k", "fail_at", "n", "flag", "label"]
        assert slave.feedthrough == {"y": {"u"}}  # no `dependencies`: all inputs (FMI 2.0)
        assert slave.can_get_set_state and not slave.can_interpolate_inputs
        assert slave.variables["k"].start == 2.0 and slave.variables["flag"].start is True
        slave.setup(0.0, 1.0)
        for name, value in (("k", 3.0), ("n", 5), ("flag", False), ("label", "xyz")):
            slave.set(name, value)
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        assert [slave.get(n) for n in ("k", "n", "flag", "label")] == [3.0, 5, False, "xyz"]
        u, y = slave.real_refs(["u"]), slave.real_refs(["y"])
        slave.set_reals(u, [2.0])
        slave.do_step(0.0, 0.1)
        assert slave.get_reals(y) == [6.0]
        state = slave.get_state()
        slave.set_reals(u, [5.0])
        slave.do_step(0.1, 0.1)
        slave.set_state(state)
        assert slave.get_reals(y) == [6.0]
        slave.free_state(state)
        with pytest.raises(KeyError, match="gain has no variable 'kk'; close matches: k"):
            slave.get("kk")
        with pytest.raises(TypeError, match="gain.n is Integer"):
            slave.real_refs(["n"])
        slave.set("fail_at", 0.5)
        with pytest.raises(FmuError) as info:
            slave.do_step(0.7, 0.1)
        error = info.value
        assert (error.instance, error.call, error.time) == ("gain", "fmi2DoStep", 0.7)
        assert str(error).startswith("gain: fmi2DoStep returned fmi2") and "at t=0.7 s" in str(error)
        assert error.log  # pythonfmu reports the Python exception through the logger
        slave.terminate()  # not allowed after an error: skipped
    slave.free()  # idempotent


def test_execution_of_real_fmus_reports_their_failure(gain_fmu, tmp_path):
    from bridgelift.master import FmuSlave
    slaves = {"a": FmuSlave(gain_fmu, "a"), "b": FmuSlave(gain_fmu, "b")}
    recorder = CsvRecorder(tmp_path / "gain.csv", [("a", "y"), ("b", "y")])
    result = Execution(slaves, [Connection("a", "y", "b", "u")], "gauss-seidel",
                       grid=TimeGrid.from_seconds(0.0, 0.1, 1.0), parameters={"b": {"fail_at": 0.5}},
                       start_values={"a": {"u": 1.0}}, observers=[recorder]).run()
    assert result.status == "failed" and result.t_end == 0.5
    assert result.reason.startswith("b: fmi2DoStep returned fmi2") and "at t=0.5 s" in result.reason
    rows = list(csv.reader(open(tmp_path / "gain.csv")))
    assert rows[-1] == ["0.5", "2.0", "4.0"] and len(rows) == 7


def test_fmu_slave_refuses_what_it_cannot_run(gain_fmu, tmp_path):
    import re
    import zipfile
    from bridgelift.master import FmuSlave
    md = zipfile.ZipFile(gain_fmu).read("modelDescription.xml").decode()
    cases = {"me.fmu": (re.sub(r"<CoSimulation [^>]*/>", '<ModelExchange modelIdentifier="Gain"/>', md),
                        "does not support CoSimulation"),
             "v1.fmu": (md.replace('fmiVersion="2.0"', 'fmiVersion="1.0"'),
                        "cannot run here: modelDescription.xml says fmiVersion")}
    for name, (text, message) in cases.items():
        with zipfile.ZipFile(gain_fmu) as src, zipfile.ZipFile(tmp_path / name, "w") as z:
            z.writestr("modelDescription.xml", text)
            for item in src.infolist():  # its binary: an ME-only FMU is runnable, but not by FmuSlave
                if item.filename != "modelDescription.xml":
                    z.writestr(item, src.read(item.filename))
        with pytest.raises(ValueError, match=message) as info:
            FmuSlave(tmp_path / name, "x")
        assert name in str(info.value)


def test_observers_need_only_the_three_methods():
    class Snapshot:  # no `columns`, not an Observer subclass: reads what it wants itself
        def on_start(self, execution):
            self.start = execution.slaves["mech"].get("x[0]")
            self.steps = 0

        def on_step(self, t):
            self.steps += 1

        def on_end(self, result):
            self.status = result.status

    snapshot = Snapshot()
    run(bridge_like(), "jacobi", 0.1, 1.0, observers=[snapshot])
    assert (snapshot.start, snapshot.steps, snapshot.status) == (X0, 10, "completed")


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_explicit_order_against_feedthrough_keeps_outputs_consistent(algorithm):
    # hyd first: its input v (from mech) is then "late" but feeds through to F.
    columns = [("hyd", "F"), ("hyd", "x[0]"), ("mech", "v")]
    result, memory = run(bridge_like(), algorithm, 0.01, 0.5, columns=columns, order=["hyd", "mech"])
    assert result.status == "completed"
    for F, p, v in memory.rows:
        assert F == pytest.approx(p - C_ * v, abs=1e-15)


class LoggingLinear(LinearSlave):
    """A LinearSlave that logs its batched sets among its life-cycle calls."""

    def set_reals(self, handle, values):
        self.calls.append(("set_reals", tuple(handle)))
        super().set_reals(handle, values)


def test_initial_exchange_happens_inside_initialization_mode():
    slaves = bridge_like(hyd_cls=LoggingLinear)
    run(slaves, "jacobi", 0.1, 0.1)
    calls = slaves["hyd"].calls
    enter, leave = calls.index("enter"), calls.index("exit")
    sets = [i for i, c in enumerate(calls) if isinstance(c, tuple) and c[0] == "set_reals"]
    # Each input once inside initialization mode, from its source's value; then again after it.
    assert sorted(calls[i][1] for i in sets if enter < i < leave) == [("v",), ("x",)], calls
    assert enter < sets[0] < leave < sets[-1], calls
