"""Piston-chamber pressure and cylinder force, eqs. (11), (12)/(21).

`p` maps Table 1 names to SI values: E_o, V01, A1, A2, p2, f_v, x0, Q1, psi_0 and the
cylinder geometry of `cylinder.GEOMETRY`.
"""
from .. import parameters as _parameters
from . import cylinder

#: Parameters of the hydraulic side (geometry included).
PARAMETERS = ("E_o", "V01", "A1", "A2", "p2", "f_v", "x0", "Q1") + cylinder.GEOMETRY


def force(p1, S_dot, p, p2=None):
    """Cylinder pushing force p1 A1 - p2 A2 - f_v S_dot [N], eq. (11), from p1 [Pa] and the piston
    speed S_dot [m/s]; p2 [Pa] is the constant p["p2"] unless given (a rod-chamber state)."""
    return p1 * p["A1"] - (p["p2"] if p2 is None else p2) * p["A2"] - p["f_v"] * S_dot


def volume(psi, p):
    """Piston-chamber volume V01 + A1 x_cy [m^3] at block angle psi [rad]."""
    return p["V01"] + p["A1"] * cylinder.x_cy(psi, p)


def pressure_rate(V, S_dot, Q, p):
    """dp1/dt = E_o / V (Q - A1 S_dot) [Pa/s], eq. (12), from the chamber volume V [m^3], the piston
    speed S_dot [m/s] and the net oil flow into the chamber Q [m^3/s]."""
    return p["E_o"] / V * (Q - p["A1"] * S_dot)


def F_n(p1, psi, psi_dot, p, p2=None):
    """Cylinder pushing force F_n = p1 A1 - p2 A2 - f_v x_cy_dot [N], eq. (11); p1 [Pa], p2 [Pa]
    as in `force`."""
    return force(p1, cylinder.S_dot(psi, psi_dot, p), p, p2)


def inflow(t, p1, p):
    """Net oil flow into the chamber [m^3/s] at t [s], p1 [Pa]: the pump's constant Q1 (eq. 12)."""
    return p["Q1"]


def constant_inflow(t0, t1, p):
    """The pump's Q1 [m^3/s]: eq. (12)'s inflow is constant over every interval [t0, t1] [s]."""
    return p["Q1"]


def p1_rate(t, p1, psi, psi_dot, p):
    """dp1/dt [Pa/s], eq. (12), in the signature every hydraulic model's law shares (see `models`)."""
    return p1_dot(p1, psi, psi_dot, p)


def p1_dot(p1, psi, psi_dot, p, Q1=None):
    """Rate of the piston-chamber pressure dp1/dt [Pa/s], eq. (12).

    Q1 [m^3/s] overrides p["Q1"] (for flow profiles). p1 does not enter eq. (12);
    it is an argument so that all pressure models share one signature.
    """
    return pressure_rate(volume(psi, p), cylinder.S_dot(psi, psi_dot, p), p["Q1"] if Q1 is None else Q1, p)


def held_rates(V, S_dot, inflow, p):
    """The chamber state's rate as one fast function, for the chamber volume V [m^3] and the
    piston speed S_dot [m/s] held (the inputs of one communication step).

    Returns rates(t, s): for s = (p1 [Pa], W_n [J]) at t [s], [dp1/dt [Pa/s], F_n S_dot [W]]:
    `pressure_rate` with the net inflow `inflow(t, p1, p)` [m^3/s] of the model, and `force`,
    with the parameters looked up once, here.
    """
    E_V, A1, A1_S_dot = p["E_o"] / V, p["A1"], p["A1"] * S_dot
    p2A2, fvS = p["p2"] * p["A2"], p["f_v"] * S_dot

    def rates(t, s):
        p1 = s[0]
        return [E_V * (inflow(t, p1, p) - A1_S_dot), (p1 * A1 - p2A2 - fvS) * S_dot]

    return rates


def held_solution(V, S_dot, Q, p):
    """The exact solution of `held_rates` for a constant inflow Q [m^3/s] (eq. 12's Q1), V [m^3]
    and S_dot [m/s] held: solution(s, H) -> [p1, W_n] H [s] after s = (p1 [Pa], W_n [J]).

    With the inputs held, dp1/dt is the constant c = E_o/V (Q - A1 S_dot), so p1 grows
    linearly and W_n, the integral of (p1 A1 - p2 A2 - f_v S_dot) S_dot, quadratically:
    what an integrator would compute, without one.
    """
    c = p["E_o"] / V * (Q - p["A1"] * S_dot)
    A1, p2A2, fvS = p["A1"], p["p2"] * p["A2"], p["f_v"] * S_dot

    def solution(s, H):
        p1 = s[0]
        return [p1 + c * H, s[1] + ((p1 * A1 - p2A2 - fvS) * H + 0.5 * A1 * c * H * H) * S_dot]

    return solution


def check(p):
    """Raise ValueError naming the first parameter the chamber model cannot use: E_o, V01 and A1
    must be > 0, A2 and f_v >= 0, every other parameter finite [SI]."""
    positive, non_negative = ("E_o", "V01", "A1"), ("A2", "f_v")
    _parameters.check_limits(p, positive, non_negative,
                             [n for n in PARAMETERS if n not in positive + non_negative])
