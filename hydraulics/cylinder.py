"""Kinematics of the lifting cylinder, eqs. (13)-(15), shared by both FMUs.

`p` is any mapping with the Table 1 names n1, n2, n3, alpha1, alpha2 [m, rad]
(and psi_0, x0 for the stroke x_cy).
"""
from math import cos, sin, sqrt

#: Parameters that fix the cylinder geometry.
GEOMETRY = ("n1", "n2", "n3", "alpha1", "alpha2")


def S(psi, p):
    """Total cylinder length S(psi) [m], eq. (14); psi [rad]."""
    n1, n2, n3, a1, a2 = p["n1"], p["n2"], p["n3"], p["alpha1"], p["alpha2"]
    return sqrt(n1 * n1 + n2 * n2 + n3 * n3 - 2.0 * n1 * n2 * cos(a2 - a1)
                + 2.0 * n1 * n3 * cos(psi - a1) - 2.0 * n2 * n3 * cos(psi - a2))


def dS_dpsi(psi, p):
    """Lever of the cylinder force, dS/dpsi [m/rad]; negative while lifting (eq. 15 without psi_dot)."""
    n1, n2, n3, a1, a2 = p["n1"], p["n2"], p["n3"], p["alpha1"], p["alpha2"]
    return (n2 * n3 * sin(psi - a2) - n1 * n3 * sin(psi - a1)) / S(psi, p)


def S_dot(psi, psi_dot, p):
    """Cylinder extension rate dS/dt = x_cy_dot [m/s], eq. (15); psi_dot [rad/s]."""
    return dS_dpsi(psi, p) * psi_dot


def x_cy(psi, p):
    """Piston position x_cy = S - S0 + x0 [m], eq. (13), with S0 = S(psi_0)."""
    return S(psi, p) - S(p["psi_0"], p) + p["x0"]


def lever_arm_eq6(psi, p):
    """Lever arm r [m] of eq. (6) as printed (uses n5, alpha4).

    Not used by the model: eq. (6) and eq. (14) describe different cylinders
    (docs/model.md), so the generalized force is F_n * dS/dpsi instead.
    """
    return p["n3"] * p["n5"] * sin(psi + p["alpha4"]) / S(psi, p)


def bind(p):
    """S and dS/dpsi as one fast function of psi, with the geometry of p bound once.

    Returns geometry(psi) -> (S [m], dS/dpsi [m/rad]) for psi [rad]: eq. (14) and the lever
    of eq. (15), the same values as `S` and `dS_dpsi` but with the constant part of S^2
    computed here, not at every call. Later changes to p are not seen; bind again.
    """
    n1, n2, n3, a1, a2 = p["n1"], p["n2"], p["n3"], p["alpha1"], p["alpha2"]
    S2_0 = n1 * n1 + n2 * n2 + n3 * n3 - 2.0 * n1 * n2 * cos(a2 - a1)
    two_n1n3, two_n2n3, n1n3, n2n3 = 2.0 * n1 * n3, 2.0 * n2 * n3, n1 * n3, n2 * n3

    def geometry(psi):
        u1, u2 = psi - a1, psi - a2
        S_ = sqrt(S2_0 + two_n1n3 * cos(u1) - two_n2n3 * cos(u2))
        return S_, (n2n3 * sin(u2) - n1n3 * sin(u1)) / S_

    return geometry
