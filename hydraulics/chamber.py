"""Piston-chamber pressure and cylinder force, eqs. (11), (12)/(21).

`p` maps Table 1 names to SI values: E_o, V01, A1, A2, p2, f_v, x0, Q1, psi_0 and the
cylinder geometry of `cylinder.GEOMETRY`.
"""
from . import cylinder

#: Parameters of the hydraulic side (geometry included).
PARAMETERS = ("E_o", "V01", "A1", "A2", "p2", "f_v", "x0", "Q1") + cylinder.GEOMETRY


def F_n(p1, psi, psi_dot, p):
    """Cylinder pushing force F_n = p1 A1 - p2 A2 - f_v x_cy_dot [N], eq. (11); p1 [Pa]."""
    return p1 * p["A1"] - p["p2"] * p["A2"] - p["f_v"] * cylinder.S_dot(psi, psi_dot, p)


def p1_dot(p1, psi, psi_dot, p, Q1=None):
    """Rate of the piston-chamber pressure dp1/dt [Pa/s], eq. (12).

    Q1 [m^3/s] overrides p["Q1"] (for flow profiles). p1 does not enter eq. (12);
    it is an argument so that all pressure models share one signature.
    """
    Q1 = p["Q1"] if Q1 is None else Q1
    V = p["V01"] + p["A1"] * cylinder.x_cy(psi, p)
    return p["E_o"] / V * (Q1 - p["A1"] * cylinder.S_dot(psi, psi_dot, p))
