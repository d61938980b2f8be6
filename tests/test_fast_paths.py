"""The FMUs' fast paths against the plain physics functions and the textbook integrator step.

`multibody.bind`, `cylinder.bind`, `chamber.held_rates` and `rk.dopri_step` exist for speed
only: they must compute what `accelerations`, `Q_psi`, `S`, `dS_dpsi`, `pressure_rate`,
`force` and the Dormand-Prince tableau compute, to rounding.
"""
import math
import random

import pytest

from bridgelift import parameters
from bridgelift.fmus import rk
from bridgelift.hydraulics import chamber, counterbalance, cylinder, models, relief_valve
from bridgelift.mechanics import multibody

P = parameters.values()
P_LIFT = {**P, "k3": 1e6, "Q1": 4.6e-4, "b3": 2e4}


def random_state(rng):
    """A Mechanics state (q, y, phi, psi, rates, W_psi) over the whole range the lift visits and beyond."""
    return ([rng.uniform(-0.1, 0.1), rng.uniform(-0.3, 0.1), rng.uniform(-0.1, 0.1),
             rng.uniform(0.5, 2.8)] + [rng.uniform(-1.0, 1.0) for _ in range(4)]
            + [rng.uniform(-1e6, 1e6)])


@pytest.mark.parametrize("p", [P, P_LIFT], ids=["table1", "lift"])
def test_mechanics_rates_are_the_plain_equations(p):
    rng = random.Random(9)
    held = multibody.bind(p)
    for _ in range(500):
        s = random_state(rng)
        F_n = rng.uniform(-1e6, 1e6)
        x, v = s[:4], s[4:8]
        plain = v + multibody.accelerations(x, v, F_n, p) + [multibody.Q_psi(F_n, x[3], p) * v[3]]
        fast = held(F_n)(0.0, s)
        assert len(fast) == 9
        for a, b, scale in zip(fast, plain, [1.0] * 4 + [100.0] * 4 + [1e6]):
            # Terms of eqs. (17)-(20) cancel: rounding is relative to their size, not the result's.
            assert a == pytest.approx(b, rel=1e-11, abs=1e-12 * scale)


def test_cylinder_geometry_is_the_plain_one_exactly():
    geometry = cylinder.bind(P)
    for k in range(200):
        psi = 0.3 + 2.7 * k / 200
        assert geometry(psi) == (cylinder.S(psi, P), cylinder.dS_dpsi(psi, P))


@pytest.mark.parametrize("model", sorted(models.MODELS))
def test_chamber_rates_are_the_plain_equations_exactly(model):
    p = {**P_LIFT, **{name: value for name, (value, _, _) in relief_valve.DEFAULTS.items()},
         **{name: value for name, (value, _, _) in counterbalance.DEFAULTS.items()},
         "Q1_table": "0 0; 2 5e-4; 18 5e-4; 20 0", "t_ramp_up": 0.0, "t_hold": 0.0,
         "t_ramp_down": 0.0}
    inflow = models.MODELS[model].inflow
    for psi, psi_dot in ((2.5, -0.01), (1.6, -0.08), (0.95, 0.02)):
        V = chamber.volume(psi, p)
        S_dot = cylinder.S_dot(psi, psi_dot, p)
        rates = chamber.held_rates(V, S_dot, inflow, p)
        for t, p1 in ((0.5, 1e7), (1.0, 4.6e7), (19.5, -2e6)):
            assert rates(t, [p1, 123.0]) == [
                chamber.pressure_rate(V, S_dot, inflow(t, p1, p), p),
                chamber.force(p1, S_dot, p) * S_dot]
            assert rates(t, [p1, 0.0])[0] == models.MODELS[model].p1_dot(t, p1, psi, psi_dot, p)


def textbook_step(f, t, y, hs):
    """One Dormand-Prince 5(4) step from the Butcher tableau as a table: (y_new, error estimate)."""
    A = [[], [rk.A21], [rk.A31, rk.A32], [rk.A41, rk.A42, rk.A43],
         [rk.A51, rk.A52, rk.A53, rk.A54], [rk.A61, rk.A62, rk.A63, rk.A64, rk.A65]]
    C = [0.0, rk.C2, rk.C3, rk.C4, rk.C5, 1.0]
    B = [rk.B1, 0.0, rk.B3, rk.B4, rk.B5, rk.B6]
    E = [rk.E1, 0.0, rk.E3, rk.E4, rk.E5, rk.E6, rk.E7]
    k = []
    for row, c in zip(A, C):
        k.append(f(t + c * hs, [yi + hs * sum(a * kj[i] for a, kj in zip(row, k))
                                for i, yi in enumerate(y)]))
    y_new = [yi + hs * sum(b * kj[i] for b, kj in zip(B, k)) for i, yi in enumerate(y)]
    k.append(f(t + hs, y_new))
    return y_new, [hs * sum(e * kj[i] for e, kj in zip(E, k)) for i in range(len(y))], k[-1]


@pytest.mark.parametrize("n", [1, 2, 3, 9])
def test_generated_step_is_the_textbook_step(n):
    def f(t, y):  # non-linear, coupled, time-dependent
        return [math.sin(t + y[i - 1]) - 0.3 * y[i] * y[i] for i in range(len(y))]

    rng = random.Random(n)
    y = [rng.uniform(-1.0, 1.0) for _ in range(n)]
    atol = [1e-6 * (i + 1) for i in range(n)]
    t, hs, rtol = 0.7, 0.05, 1e-5
    y_new, k7, err_norm = rk.dopri_step(n)(f, t, y, f(t, y), hs, t + hs, rtol, atol)
    ref, err, ref_k7 = textbook_step(f, t, y, hs)
    assert y_new == pytest.approx(ref, rel=1e-14, abs=1e-15)
    assert k7 == pytest.approx(ref_k7, rel=1e-13, abs=1e-14)
    scale = [a + rtol * max(abs(u), abs(v)) for a, u, v in zip(atol, y, ref)]
    expected = math.sqrt(sum((e / s) ** 2 for e, s in zip(err, scale)) / n)
    assert err_norm == pytest.approx(expected, rel=1e-9)


def test_held_solution_is_what_the_integrator_computes():
    # Eq. (12) with Q1 and the inputs held: p1 linear, W_n quadratic in time, which the
    # Dormand-Prince method integrates exactly: the closed form agrees to rounding.
    p = P_LIFT
    for psi, psi_dot, p1 in ((2.5, -0.01, 1e7), (1.6, -0.08, 4.6e7), (0.95, 0.02, -2e6)):
        V, S_dot = chamber.volume(psi, p), cylinder.S_dot(psi, psi_dot, p)
        rates = chamber.held_rates(V, S_dot, chamber.inflow, p)
        exact = chamber.held_solution(V, S_dot, p["Q1"], p)
        for H in (1e-4, 1e-3, 4e-3):
            y, _, _, _ = rk.integrate(rates, 0.0, [p1, 5.0e4], H, None, 1e-8, [1e-3, 1e-4])
            assert exact([p1, 5.0e4], H) == pytest.approx(y, rel=1e-13, abs=1e-9)


@pytest.mark.parametrize("t0, t1, expected", [
    (0.0, 1.0, None), (1.9, 2.1, None),            # on the ramp up, across its end
    (2.0, 2.5, 5e-4), (3.0, 18.0, 5e-4),           # the hold, up to its end
    (17.9, 18.1, None), (19.0, 19.5, None),        # across the start of the ramp down, on it
    (20.0, 25.0, 0.0), (-1.0, 0.0, 0.0),           # after the last point, before the first
])
def test_a_profile_is_constant_only_over_its_holds(t0, t1, expected):
    from bridgelift.hydraulics import flow

    points = flow.parse_table("0 0; 2 5e-4; 18 5e-4; 20 0")
    assert flow.constant_over(points, t0, t1) == expected
    if expected is not None:
        assert flow.evaluate(points, 0.5 * (t0 + t1)) == expected


def test_a_step_in_the_table_is_not_constant_across_it():
    from bridgelift.hydraulics import flow

    points = flow.parse_table("0 1e-4; 5 1e-4; 5 3e-4")  # 1e-4 up to 5 s, 3e-4 from 5 s on
    assert flow.constant_over(points, 4.0, 5.0) == 1e-4
    assert flow.constant_over(points, 4.5, 5.5) is None
    assert flow.constant_over(points, 5.0, 6.0) == 3e-4
