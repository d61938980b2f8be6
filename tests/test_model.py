"""The physics functions against the paper: eqs. (17)-(20) derived from T, Pi, Phi of eqs. (2)-(4)."""
import math
import random

import pytest
import sympy as sp

from bridgelift import parameters
from bridgelift.hydraulics import chamber, cylinder
from bridgelift.mechanics import multibody

P = parameters.values()
# The headline reading (scenarios/tmm3m_lift.toml) exercises the same code paths with other numbers.
P_LIFT = {**P, "k3": 1e6, "Q1": 4.6e-4, "b3": 2e4}


def _lagrangian_residual():
    """Symbolic d/dt(dT/dv) - dT/dx + dPi/dx + dPhi/dv, with T's printed 1/2 n1 cos(...) read as 2 n1 cos(...)."""
    t = sp.symbols("t")
    names = multibody.PARAMETERS
    s = {n: sp.Symbol(n) for n in names}
    q, y, phi, psi = (sp.Function(c)(t) for c in multibody.COORDINATES)
    X = [q, y, phi, psi]
    V = [sp.diff(c, t) for c in X]
    qd, yd, phid, psid = V
    m1, m2, ms, J2, Js = s["m1"], s["m2"], s["m_s"], s["J2"], s["J_s"]
    n1, n4, a1, a3 = s["n1"], s["n4"], s["alpha1"], s["alpha3"]
    e, f, g = s["e"], s["f"], s["g"]
    T = (m1 * qd**2 / 2 + m2 * yd**2 / 2 + J2 * phid**2 / 2 + Js * psid**2 / 2
         + ms / 2 * (n1**2 * phid**2 + yd**2 + n4**2 * (phid + psid)**2
                     + 2 * n1 * n4 * sp.cos(psi + a3 - a1) * (phid + psid) * phid
                     + 2 * n1 * sp.cos(phi + a1) * phid * yd
                     + 2 * n4 * sp.cos(phi + psi + a3) * (phid + psid) * yd))
    H1, H2 = sp.symbols("H1 H2")  # constant heights drop out of the equations
    Pi = (m1 * g * (q + H1) + m2 * g * (y + H2)
          + ms * g * (y + H2 + n1 * sp.sin(phi + a1) + n4 * sp.sin(phi + psi + a3))
          + s["k2"] * (y - q - f * phi)**2 / 2 + s["k1"] * q**2 / 2 + s["k3"] * (y + e * phi)**2 / 2)
    Phi = (s["b2"] * (yd - qd - f * phid)**2 / 2 + s["b1"] * qd**2 / 2
           + s["b3"] * (yd + e * phid)**2 / 2)
    res = [sp.diff(sp.diff(T, v), t) - sp.diff(T, x) + sp.diff(Pi, x) + sp.diff(Phi, v)
           for x, v in zip(X, V)]
    # Replace derivatives by plain symbols (accelerations first).
    xs = sp.symbols("x0:4")
    vs = sp.symbols("v0:4")
    acc = sp.symbols("a0:4")
    sub = {}
    for c, xi, vi, ai in zip(X, xs, vs, acc):
        sub[sp.diff(c, t, 2)] = ai
    res = [r.subs(sub) for r in res]
    sub = {sp.diff(c, t): vi for c, vi in zip(X, vs)}
    res = [r.subs(sub) for r in res]
    sub = {c: xi for c, xi in zip(X, xs)}
    res = [r.subs(sub) for r in res]
    return sp.lambdify([xs, vs, acc] + [s[n] for n in names], res, "math")


def test_equations_of_motion_follow_from_the_lagrangian():
    residual = _lagrangian_residual()
    rng = random.Random(1)
    for _ in range(20):
        x = [rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(-0.1, 0.1), rng.uniform(0.8, 2.6)]
        v = [rng.uniform(-1, 1) for _ in range(4)]
        a = [rng.uniform(-5, 5) for _ in range(4)]
        M = multibody.mass_matrix(x, P_LIFT)
        h = multibody.internal_forces(x, v, P_LIFT)
        code = [sum(M[i][j] * a[j] for j in range(4)) - h[i] for i in range(4)]
        paper = residual(x, v, a, *[P_LIFT[n] for n in multibody.PARAMETERS])
        for c, r in zip(code, paper):
            assert c == pytest.approx(r, rel=1e-11, abs=1e-6)


def test_mass_matrix_is_symmetric_positive_definite():
    M = multibody.mass_matrix([0.0, 0.0, 0.01, 2.512], P)
    for i in range(4):
        for j in range(4):
            assert M[i][j] == M[j][i]
    # Cholesky succeeds only for a positive-definite matrix.
    L = [[0.0] * 4 for _ in range(4)]
    for i in range(4):
        for j in range(i + 1):
            s = M[i][j] - sum(L[i][k] * L[j][k] for k in range(j))
            L[i][j] = math.sqrt(s) if i == j else s / L[j][j]


def test_accelerations_solve_the_mass_matrix_system():
    x, v, F_n = [0.01, -0.02, 0.005, 2.0], [0.1, -0.2, 0.03, -0.05], 4.0e5
    a = multibody.accelerations(x, v, F_n, P_LIFT)
    M = multibody.mass_matrix(x, P_LIFT)
    h = multibody.internal_forces(x, v, P_LIFT)
    h[3] += F_n * cylinder.dS_dpsi(x[3], P_LIFT)
    for i in range(4):
        assert sum(M[i][j] * a[j] for j in range(4)) == pytest.approx(h[i], rel=1e-12)


def test_cylinder_geometry_matches_the_findings():
    # S from 1.176 m at 144 deg to 1.897 m at 53 deg (model-findings.md).
    assert cylinder.S(2.512, P) == pytest.approx(1.176, abs=1e-3)
    assert cylinder.S(math.radians(53), P) == pytest.approx(1.897, abs=1e-3)
    # Eq. (6)'s lever arm and eq. (14)'s dS/dpsi disagree: 0.313 m against 0.416 m.
    assert cylinder.lever_arm_eq6(2.512, P) == pytest.approx(0.313, abs=1e-3)
    assert cylinder.dS_dpsi(2.512, P) == pytest.approx(-0.416, abs=1e-3)
    # dS/dpsi < 0 over the whole lift: the extending cylinder lowers psi.
    for deg in range(53, 145):
        assert cylinder.dS_dpsi(math.radians(deg), P) < 0


def test_dS_dpsi_is_the_derivative_of_S():
    for psi in (0.9, 1.5, 2.512):
        h = 1e-6
        fd = (cylinder.S(psi + h, P) - cylinder.S(psi - h, P)) / (2 * h)
        assert cylinder.dS_dpsi(psi, P) == pytest.approx(fd, rel=1e-8)


def test_interface_power_balances():
    # Power delivered by the cylinder, F_n dS/dt, equals Q_psi psi_dot (virtual work).
    psi, psi_dot, p1 = 2.3, -0.08, 3.0e7
    F_n = chamber.F_n(p1, psi, psi_dot, P)
    assert F_n * cylinder.S_dot(psi, psi_dot, P) == pytest.approx(
        multibody.Q_psi(F_n, psi, P) * psi_dot, rel=1e-14)


def test_chamber_equations_11_and_12():
    psi, psi_dot, p1 = 2.4, -0.05, 2.0e7
    S_dot = cylinder.S_dot(psi, psi_dot, P)
    assert chamber.F_n(p1, psi, psi_dot, P) == pytest.approx(
        p1 * P["A1"] - P["p2"] * P["A2"] - P["f_v"] * S_dot, rel=1e-14)
    V = P["V01"] + P["A1"] * (cylinder.S(psi, P) - cylinder.S(P["psi_0"], P) + P["x0"])
    # Eq. (21) is eq. (12) multiplied out.
    assert V * chamber.p1_dot(p1, psi, psi_dot, P) + P["E_o"] * P["A1"] * S_dot == pytest.approx(
        P["E_o"] * P["Q1"], rel=1e-12)
    assert chamber.p1_dot(p1, psi, psi_dot, P, Q1=0.0) == pytest.approx(
        -P["E_o"] / V * P["A1"] * S_dot, rel=1e-14)
    assert cylinder.x_cy(P["psi_0"], P) == P["x0"]
