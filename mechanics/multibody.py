"""Equations of motion (17)-(20) written as M(x) x_ddot = h(x, x_dot) + Q.

Generalized coordinates x = (q, y, phi, psi) [m, m, rad, rad], eq. (1).
`p` maps Table 1 names to SI values (see `PARAMETERS`).
The generalized force of the cylinder is Q_psi = F_n dS/dpsi (virtual work with
delta A = F_n delta S), not F_n r with r of eq. (6): eqs. (6) and (14) describe
different cylinders, see docs/model.md.
"""
from math import cos, sin

from ..hydraulics import cylinder

#: Parameters of the multibody side (cylinder geometry included).
PARAMETERS = ("e", "f", "n1", "n2", "n3", "n4", "b1", "b2", "b3", "k1", "k2", "k3",
              "alpha1", "alpha2", "alpha3", "m1", "m2", "m_s", "J2", "J_s", "g")
COORDINATES = ("q", "y", "phi", "psi")


def mass_matrix(x, p):
    """Mass matrix M(phi, psi) of eqs. (17)-(20) [kg, kg.m, kg.m^2], as a 4x4 nested list."""
    _, _, phi, psi = x
    ms, n1, n4, a1, a3 = p["m_s"], p["n1"], p["n4"], p["alpha1"], p["alpha3"]
    c1 = cos(phi + a1)
    c4 = cos(phi + psi + a3)
    c14 = cos(psi + a3 - a1)
    M23 = ms * (n1 * c1 + n4 * c4)
    M24 = ms * n4 * c4
    M34 = ms * (n4 * n4 + n1 * n4 * c14)
    return [
        [p["m1"], 0.0, 0.0, 0.0],
        [0.0, p["m2"] + ms, M23, M24],
        [0.0, M23, p["J2"] + ms * (n1 * n1 + n4 * n4 + 2.0 * n1 * n4 * c14), M34],
        [0.0, M24, M34, p["J_s"] + ms * n4 * n4],
    ]


def internal_forces(x, v, p):
    """h(x, x_dot): every term of eqs. (17)-(20) but inertia and the cylinder, moved to the right-hand side [N, N.m]."""
    q, y, phi, psi = x
    qd, yd, phid, psid = v
    e, f, ms, g = p["e"], p["f"], p["m_s"], p["g"]
    n1, n4, a1, a3 = p["n1"], p["n4"], p["alpha1"], p["alpha3"]
    b1, b2, b3, k1, k2, k3 = p["b1"], p["b2"], p["b3"], p["k1"], p["k2"], p["k3"]
    s1, c1 = sin(phi + a1), cos(phi + a1)
    s4, c4 = sin(phi + psi + a3), cos(phi + psi + a3)
    s14 = sin(psi + a3 - a1)
    h_q = -((b1 + b2) * qd - b2 * yd + b2 * f * phid
            + (k1 + k2) * q - k2 * y + k2 * f * phi + p["m1"] * g)
    h_y = -(-ms * (n1 * s1 + n4 * s4) * phid * phid
            - ms * n4 * s4 * (2.0 * phid + psid) * psid
            - b2 * qd + (b2 + b3) * yd + (b3 * e - b2 * f) * phid
            - k2 * q + (k2 + k3) * y + (k3 * e - k2 * f) * phi
            + (p["m2"] + ms) * g)
    h_phi = -((b3 * e - b2 * f) * yd + b2 * f * qd + (b2 * f * f + b3 * e * e) * phid
              - ms * n1 * n4 * s14 * (2.0 * phid + psid) * psid
              + k2 * f * q + (k3 * e - k2 * f) * y + (k2 * f * f + k3 * e * e) * phi
              + ms * g * (n1 * c1 + n4 * c4))
    h_psi = -(ms * n1 * n4 * s14 * phid * phid + ms * g * n4 * c4)
    return [h_q, h_y, h_phi, h_psi]


def Q_psi(F_n, psi, p):
    """Generalized force of the cylinder on psi, Q_psi = F_n dS/dpsi [N.m]; F_n [N]."""
    return F_n * cylinder.dS_dpsi(psi, p)


def accelerations(x, v, F_n, p):
    """Generalized accelerations (q_ddot, y_ddot, phi_ddot, psi_ddot) [m/s^2, rad/s^2] under cylinder force F_n [N]."""
    h = internal_forces(x, v, p)
    h[3] += Q_psi(F_n, x[3], p)
    return solve(mass_matrix(x, p), h)


def solve(A, b):
    """Solution of A z = b for a small dense system (Gaussian elimination, partial pivoting).

    numpy is not available inside the FMUs, and a 4x4 solve does not need it.
    """
    n = len(b)
    A = [row[:] + [b[i]] for i, row in enumerate(A)]
    for k in range(n):
        piv = max(range(k, n), key=lambda i: abs(A[i][k]))
        if A[piv][k] == 0.0:
            raise ZeroDivisionError("singular mass matrix")
        A[k], A[piv] = A[piv], A[k]
        for i in range(k + 1, n):
            m = A[i][k] / A[k][k]
            if m:
                for j in range(k, n + 1):
                    A[i][j] -= m * A[k][j]
    z = [0.0] * n
    for i in range(n - 1, -1, -1):
        z[i] = (A[i][n] - sum(A[i][j] * z[j] for j in range(i + 1, n))) / A[i][i]
    return z
