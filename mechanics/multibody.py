"""Equations of motion (17)-(20) written as M(x) x_ddot = h(x, x_dot) + Q.

Generalized coordinates x = (q, y, phi, psi) [m, m, rad, rad], eq. (1).
`p` maps Table 1 names to SI values (see `PARAMETERS`).
The generalized force of the cylinder is Q_psi = F_n dS/dpsi (virtual work with
delta A = F_n delta S), not F_n r with r of eq. (6): eqs. (6) and (14) describe
different cylinders, see docs/model.md.
"""
from math import cos, pi, sin

from .. import parameters as _parameters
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
    M = mass_matrix(x, p)
    # q couples to the rest only through springs and dampers, not through M: M is
    # diag(m1, B) with B symmetric positive definite 3x3, solved by cofactors
    # (numpy is not available inside the FMUs, and this is the FMUs' hot path).
    (a, b, c), (_, d, e), (_, _, f) = (row[1:] for row in M[1:])
    r1, r2, r3 = h[1], h[2], h[3]
    A11, A12, A13 = d * f - e * e, c * e - b * f, b * e - c * d
    A22, A23, A33 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * A11 + b * A12 + c * A13
    return [h[0] / M[0][0],
            (A11 * r1 + A12 * r2 + A13 * r3) / det,
            (A12 * r1 + A22 * r2 + A23 * r3) / det,
            (A13 * r1 + A23 * r2 + A33 * r3) / det]


def psi_upright(phi, p):
    """Block angle psi [rad] at which its centre of mass is above hinge E, for chassis pitch phi [rad].

    There the gravity moment of eq. (20), -m_s g n4 cos(phi + psi + alpha3), changes sign:
    below it, gravity pulls the block on over, away from the cylinder.
    """
    return pi / 2 - p["alpha3"] - phi


def past_upright(phi, psi, p):
    """True when the block [rad] is past upright: its gravity moment, -m_s g n4 cos(phi + psi + alpha3),
    pulls psi on down (the way the cylinder lifts it), whichever turn the angles are on."""
    return cos(phi + psi + p["alpha3"]) > 0.0


def bind(p):
    """The Mechanics state's rate as one fast function of parameters p, bound once.

    Returns held(F_n), which gives rates(t, s) for the cylinder force F_n [N] held (over one
    communication step): for s = (q, y, phi, psi, q_dot, y_dot, phi_dot, psi_dot, W_psi)
    [m, m, rad, rad, m/s, m/s, rad/s, rad/s, J] (a sequence of 9 floats) at t [s], the
    list (x_dot, x_ddot, dW_psi/dt = Q_psi psi_dot) [SI]. The same equations as
    `accelerations` and `Q_psi`, with the parameters and their constant combinations
    looked up once, here, and each angle's sine and cosine computed once per call: the
    hot path of the Mechanics FMU and of the reference. Later changes to p are not seen;
    bind again.
    """
    m1, m2, ms, J2, J_s, g = p["m1"], p["m2"], p["m_s"], p["J2"], p["J_s"], p["g"]
    e, f, n1, n4, a1, a3 = p["e"], p["f"], p["n1"], p["n4"], p["alpha1"], p["alpha3"]
    b1, b2, b3, k1, k2, k3 = p["b1"], p["b2"], p["b3"], p["k1"], p["k2"], p["k3"]
    geometry = cylinder.bind(p)
    a3_a1 = a3 - a1
    # h of internal_forces, term by term: coefficients of the springs and dampers, gravity.
    b12, k12, b2f, k2f, m1g = b1 + b2, k1 + k2, b2 * f, k2 * f, m1 * g
    b23, k23, b3e_b2f, k3e_k2f, m2sg = b2 + b3, k2 + k3, b3 * e - b2 * f, k3 * e - k2 * f, (m2 + ms) * g
    b_phi, k_phi = b2 * f * f + b3 * e * e, k2 * f * f + k3 * e * e
    msn1, msn4, msn1n4 = ms * n1, ms * n4, ms * n1 * n4
    # The constant entries of the mass matrix.
    M22, M33_0, M34_0, M44 = m2 + ms, J2 + ms * (n1 * n1 + n4 * n4), ms * (n4 * n4), J_s + ms * n4 * n4
    two_msn1n4 = 2.0 * msn1n4

    def held(F_n):
        def rates(t, s):
            q, y, phi, psi, qd, yd, phid, psid, _ = s
            phi_a1, phi_psi_a3, psi_a3_a1 = phi + a1, phi + psi + a3, psi + a3_a1
            s1, c1 = sin(phi_a1), cos(phi_a1)
            s4, c4 = sin(phi_psi_a3), cos(phi_psi_a3)
            s14, c14 = sin(psi_a3_a1), cos(psi_a3_a1)
            # The block's entries of M (and its gravity moments, g times them).
            c = msn4 * c4
            b = msn1 * c1 + c
            d = M33_0 + two_msn1n4 * c14
            e_ = M34_0 + msn1n4 * c14
            w = (2.0 * phid + psid) * psid
            phid2 = phid * phid
            t14 = msn1n4 * s14
            h_q = -(b12 * qd - b2 * yd + b2f * phid + k12 * q - k2 * y + k2f * phi + m1g)
            h_y = -(-(msn1 * s1 + msn4 * s4) * phid2 - msn4 * s4 * w
                    - b2 * qd + b23 * yd + b3e_b2f * phid - k2 * q + k23 * y + k3e_k2f * phi + m2sg)
            h_phi = -(b3e_b2f * yd + b2f * qd + b_phi * phid - t14 * w
                      + k2f * q + k3e_k2f * y + k_phi * phi + g * b)
            Q = F_n * geometry(psi)[1]
            h_psi = Q - (t14 * phid2 + g * c)
            # M = diag(m1, B), B symmetric 3x3, solved by cofactors (see accelerations).
            A11, A12, A13 = d * M44 - e_ * e_, c * e_ - b * M44, b * e_ - c * d
            A22, A23, A33 = M22 * M44 - c * c, b * c - M22 * e_, M22 * d - b * b
            det = M22 * A11 + b * A12 + c * A13
            return [qd, yd, phid, psid, h_q / m1,
                    (A11 * h_y + A12 * h_phi + A13 * h_psi) / det,
                    (A12 * h_y + A22 * h_phi + A23 * h_psi) / det,
                    (A13 * h_y + A23 * h_phi + A33 * h_psi) / det,
                    Q * psid]

        return rates

    return held


def check(p):
    """Raise ValueError naming the first parameter the multibody model cannot use: masses,
    inertias and stiffnesses must be > 0, dampings >= 0, every other parameter finite [SI]."""
    positive = ("m1", "m2", "m_s", "J2", "J_s", "k1", "k2", "k3")
    non_negative = ("b1", "b2", "b3")
    _parameters.check_limits(p, positive, non_negative,
                             [n for n in PARAMETERS if n not in positive + non_negative])
