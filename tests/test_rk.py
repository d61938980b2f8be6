"""The FMUs' embedded Dormand-Prince 5(4) integrator against exact solutions."""
import math

import pytest

from bridgelift.fmus.rk import StepSizeUnderflow, advance, integrate


def oscillator(t, y):
    """Harmonic oscillator x'' = -x as a first-order system."""
    return [y[1], -y[0]]


def exact_oscillator(t):
    return [math.cos(t), -math.sin(t)]


def growth(t, y):
    return [y[0]]


LOOSE = dict(rtol=1e3, atol=1e3)  # every step accepted: isolates the method from the controller


def test_local_error_is_sixth_order():
    # One accepted step of size h from y(0) = 1 of y' = y: a 5th-order method's local error
    # is C h^6, so halving h divides it by 2^6 = 64.
    errors = []
    for h in (0.2, 0.1, 0.05):
        y, _, n_acc, n_rej = integrate(growth, 0.0, [1.0], h, h, **LOOSE)
        assert (n_acc, n_rej) == (1, 0)
        errors.append(abs(y[0] - math.exp(h)))
    for coarse, fine in zip(errors, errors[1:]):
        assert 55 < coarse / fine < 70


def test_global_error_is_fifth_order():
    # N fixed steps over [0, 1] (one per call): global error C h^5, ratio 2^5 = 32.
    def run(n):
        y, h = [1.0, 0.0], 1.0 / n
        for k in range(n):
            y, _, n_acc, _ = integrate(oscillator, k * h, y, (k + 1) * h, h, **LOOSE)
            assert n_acc == 1
        return max(abs(a - b) for a, b in zip(y, exact_oscillator(1.0)))

    e10, e20, e40 = run(10), run(20), run(40)
    assert 28 < e10 / e20 < 36
    assert 29 < e20 / e40 < 35


@pytest.mark.parametrize("rtol", [1e-4, 1e-6, 1e-8, 1e-10])
def test_tolerance_is_respected(rtol):
    # Global error over two periods, with |y| ~ 1: a few times the tolerance at most
    # (measured: about 1.1 rtol), and it shrinks with the tolerance.
    t1 = 4 * math.pi
    y, _, n_acc, _ = integrate(oscillator, 0.0, [1.0, 0.0], t1, None, rtol, rtol * 1e-2)
    err = max(abs(a - b) for a, b in zip(y, exact_oscillator(t1)))
    assert err < 5 * rtol
    assert n_acc < 40 * (1e-4 / rtol) ** 0.2 + 10


def test_exponential_decay_exact_solution():
    y, _, _, _ = integrate(lambda t, y: [-2.0 * y[0]], 0.0, [3.0], 2.0, None, 1e-10, 1e-14)
    assert y[0] == pytest.approx(3.0 * math.exp(-4.0), rel=1e-8)


def test_lands_exactly_on_t1():
    # The last stage times must be t1 itself, not t + (t1 - t) with rounding.
    times = []

    def f(t, y):
        times.append(t)
        return [math.cos(t)]

    t0, t1 = 0.1, 0.7
    y, _, n_acc, _ = integrate(f, t0, [0.0], t1, 1e-3, 1e-10, 1e-12)
    assert max(times) == t1
    assert min(times) == t0
    assert n_acc > 1
    assert y[0] == pytest.approx(math.sin(t1) - math.sin(t0), abs=1e-9)


def test_one_accepted_step_per_call_when_internal_step_is_longer():
    # The co-simulation case: 1 ms communication steps on a slow system. The controller's
    # proposal survives the landing on t1, so each call costs exactly one step.
    y, h, dt = [1.0, 0.0], None, 1e-3
    counts = []
    for k in range(200):
        y, h, n_acc, n_rej = integrate(oscillator, k * dt, y, (k + 1) * dt, h, 1e-8, 1e-10)
        counts.append((n_acc, n_rej))
        assert h >= dt
    assert all(c == (1, 0) for c in counts[5:])
    assert max(abs(a - b) for a, b in zip(y, exact_oscillator(0.2))) < 1e-12


def test_step_grows_back_after_short_calls():
    # The returned proposal is not the shortened landing step.
    _, h_long, _, _ = integrate(oscillator, 0.0, [1.0, 0.0], 1.0, None, 1e-8, 1e-10)
    y, h, _, _ = integrate(oscillator, 1.0, [0.5, 0.5], 1.0 + 1e-6, h_long, 1e-8, 1e-10)
    assert h >= h_long


def test_initial_step_is_chosen_when_none():
    y, h, n_acc, _ = integrate(oscillator, 0.0, [1.0, 0.0], 1.0, None, 1e-6, 1e-9)
    assert 0 < h < 1.0 and n_acc > 3
    assert y == pytest.approx(exact_oscillator(1.0), abs=1e-5)


def test_per_state_atol():
    # Scale differences like p1 [Pa] against an angle [rad] are handled by one atol per state.
    f = lambda t, y: [1e7 * math.cos(t), math.cos(t)]
    y, _, _, _ = integrate(f, 0.0, [1e7, 0.0], 1.0, None, 1e-9, [1e-2, 1e-9])
    assert y[0] == pytest.approx(1e7 * (1 + math.sin(1.0)), rel=1e-8)
    assert y[1] == pytest.approx(math.sin(1.0), abs=1e-8)
    with pytest.raises(ValueError):
        integrate(f, 0.0, [0.0, 0.0], 1.0, None, 1e-6, [1e-6])


def test_zero_length_interval_returns_state_unchanged():
    y, h, n_acc, n_rej = integrate(oscillator, 1.0, [0.3, 0.4], 1.0, 0.01)
    assert (y, h, n_acc, n_rej) == ([0.3, 0.4], 0.01, 0, 0)
    with pytest.raises(ValueError):
        integrate(oscillator, 1.0, [0.3, 0.4], 0.5, 0.01)


def test_zero_error_problem_takes_one_step():
    # A constant rate (the hydraulics with held inputs) has no truncation error at all.
    y, h, n_acc, n_rej = integrate(lambda t, y: [8.78e6], 0.0, [12.5e6], 1e-3, 1e-3, 1e-8, 1e-3)
    assert (n_acc, n_rej) == (1, 0)
    assert y[0] == pytest.approx(12.5e6 + 8.78e3, rel=1e-15)


def test_finite_time_blow_up_raises_step_size_underflow():
    # y' = y^2, y(0) = 1 has y = 1/(1 - t): no step size can cross t = 1.
    with pytest.raises(StepSizeUnderflow, match="underflow"):
        integrate(lambda t, y: [y[0] * y[0]], 0.0, [1.0], 2.0, None, 1e-8, 1e-10)


def test_nan_rate_is_rejected_not_accepted():
    with pytest.raises(StepSizeUnderflow):
        integrate(lambda t, y: [math.nan], 0.0, [1.0], 1.0, 0.1, 1e-6, 1e-9)


def test_span_gives_the_same_step_from_differently_rounded_times():
    # 0.009 and 0.009000000000000001 (a master that adds up 1 ms steps) with the same 1 ms:
    # (t + h) - t rounds differently, the step asked for is the same.
    results = []
    for t0 in (0.009, 0.009000000000000001):
        y, _, n_acc, _ = advance(oscillator, t0, [1.0, 0.0], t0 + 1e-3, 1.0, 1e-8, [1e-10, 1e-10],
                                 span=1e-3)
        assert n_acc == 1
        results.append(y)
    assert results[0] == results[1]
