"""Two-chamber cylinder with a counterbalance (load-holding) valve on the rod side.

The paper's eq. (12) integrates p1 and holds p2 constant. Here both chambers are states, each
with the oil's bulk modulus E_o:

    dp1/dt = E_o / V1 * (Q1 + Q_vap(p1) - A1 dS/dt)                   V1 = V01 + A1 x_cy
    dp2/dt = E_o / V2 * (A2 dS/dt - Q_cb(p1, p2) + Q_check(p2) + Q_vap(p2))
                                                                      V2 = V02 + A2 (stroke - x_cy)
    F_n = p1 A1 - p2 A2 - f_v dS/dt                                   eq. (11) with p2 a state

The pump's Q1 enters chamber 1. Chamber 2 returns its oil to tank (p_T) through the
counterbalance valve: a spring holds it shut up to the setting p_cb; the rod pressure p2 and
the pilot pressure p1, r_pilot times amplified, push it open, so the opening is driven by
x = p2 + r_pilot p1 - p_cb. It opens over the band dp_cb, its orifice passing
Q_cb = K_cb y(x) (p2 - p_T), with y rising from 0 (x <= 0) to 1 (x >= dp_cb) as two
parabolas: the relief valve's rounded law `relief_valve.opening` taken once up and once down,
so that y, and with it Q_cb, is continuously differentiable. While the block is lifted p1 is
high, the pilot holds the valve wide open and p2 stays near tank. Past upright the load
pulls: p1 falls, the valve closes until p2 holds the block, and it meters out the oil that the
pump's flow into chamber 1 displaces: the block is lowered at the pump's rate.

A check valve (integrated in the counterbalance valve) lets oil from tank into chamber 2
when p2 falls below p_T: Q_check = K_check opening(p_T - p2, dp_check).

Vapour floor, by an anti-cavitation flow: Q_vap(p) = K_vap opening(p_vap + dp_vap - p, dp_vap)
into each chamber. Below vapour pressure the oil boils and the vapour fills the volume that
oil no longer fills; the flow stands for that volume, so p cannot go below p_vap while the
demand (the volume rate the piston frees) is under K_vap dp_vap / 2 = 1e-2 m^3/s at the
defaults, eight times the piston's 1.3e-3 m^3/s at 0.1 m/s. Chosen over a smooth limit on the
pressure (an effective bulk modulus that falls to zero at p_vap) because it is exactly zero
above p_vap + dp_vap: eq. (12) is left untouched wherever the oil is liquid, so the paper's
model is the limit case, and the flow law is the relief valve's, whose steps the integrators
already handle. The flow is stiff while it acts (time constant V / (E_o K_vap), 13 us in the
full piston chamber): the adaptive Dormand-Prince of the FMU shortens its steps there and the
reference uses Radau, an implicit method that does not overshoot the floor.

The ends of the stroke: end stops at x_cy = 0 and x_cy = stroke (`end_stop`, a stiff, damped
one-sided spring-damper) add their force to F_n, so the piston stops there instead of running
on until a chamber volume reaches zero. A pump relief valve (`relief_valve.Q_relief` with its
p_set, K_v, dp_open) returns the pump's flow to tank above p_set, so that with the piston on a
stop and the pump running p1 levels off instead of growing by E_o Q1 / V1 (60 MPa/s):

    dp1/dt = E_o / V1 * (Q1 - Q_relief(p1) + Q_vap(p1) - A1 dS/dt)
    F_n = p1 A1 - p2 A2 - f_v dS/dt + F_stop(x_cy, dS/dt)

Pressures are absolute (p < 0 is below vacuum). Standard library only: runs inside the FMUs.
"""

from . import chamber, cylinder, end_stop
from .relief_valve import Q_relief, opening

#: Parameters of the rod chamber and its valves, in addition to chamber.PARAMETERS (whose
#: constant p2 this model does not use: p2 is a state, started from p2_0).
PARAMETERS = ("stroke", "V02", "p2_0", "p_cb", "r_pilot", "dp_cb", "K_cb", "p_T", "K_check",
              "dp_check", "p_vap", "K_vap", "dp_vap", "p_set", "K_v", "dp_open") + end_stop.PARAMETERS

#: Defaults: (value [SI], unit, description); docs/model.md says why each value.
DEFAULTS = {
    "stroke": (0.95, "m", "stroke of the cylinder: piston position x_cy at full extension "
               "(the lift takes x_cy from x0 = 0.15 m to about 0.87 m)"),
    "V02": (4.0e-4, "m3", "dead volume of the rod chamber (with the line to the valve)"),
    "p2_0": (1.0e6, "Pa", "initial rod-chamber pressure"),
    "p_cb": (50.0e6, "Pa", "spring setting of the counterbalance valve: cracking pressure of "
             "p2 + r_pilot p1"),
    "r_pilot": (3.0, "1", "pilot ratio of the counterbalance valve (area ratio pilot / seat)"),
    "dp_cb": (4.0e6, "Pa", "pressure band over which the counterbalance valve goes from shut "
              "to wide open"),
    "K_cb": (1.0e-9, "m3/(s.Pa)", "flow gain of the wide-open counterbalance valve, "
             "Q_cb = K_cb (p2 - p_T)"),
    "p_T": (0.3e6, "Pa", "tank (return line) pressure, absolute"),
    "K_check": (1.0e-9, "m3/(s.Pa)", "flow gain of the check valve from tank into the rod chamber"),
    "dp_check": (0.05e6, "Pa", "pressure band below p_T over which the check valve opens"),
    "p_vap": (1.0e4, "Pa", "vapour-pressure floor of the oil, absolute"),
    "K_vap": (1.0e-6, "m3/(s.Pa)", "gain of the anti-cavitation flow below p_vap + dp_vap"),
    "dp_vap": (2.0e4, "Pa", "pressure band above p_vap over which the anti-cavitation flow sets in"),
    # Above the 89 MPa of the block's first drop onto the oil column (from the paper's p1_0),
    # so that the lift is the one without the valve; it bounds p1 once the piston rests on a
    # stop with the pump running. K_v and dp_open are HydraulicsReliefValve's.
    "p_set": (100.0e6, "Pa", "cracking pressure of the pump's relief valve on the piston chamber"),
    "K_v": (4.6e-10, "m3/(s.Pa)", "flow gain of the open relief valve, "
            "Q_relief = K_v (p1 - p_set - dp_open/2)"),
    "dp_open": (0.1e6, "Pa", "pressure band above p_set over which the relief valve opens"),
    **end_stop.DEFAULTS,
}


def y_cb(p1, p2, p):
    """Opening of the counterbalance valve [1], 0 (shut) to 1 (wide open), at p1, p2 [Pa]:
    driven by p2 + r_pilot p1 - p_cb over the band dp_cb, continuously differentiable."""
    w = 0.5 * p["dp_cb"]
    x = p2 + p["r_pilot"] * p1 - p["p_cb"]
    return (opening(x, w) - opening(x - w, w)) / w


def Q_cb(p1, p2, p):
    """Flow out of the rod chamber to tank through the counterbalance valve [m^3/s] at p1, p2 [Pa]."""
    return p["K_cb"] * y_cb(p1, p2, p) * (p2 - p["p_T"])


def Q_check(p2, p):
    """Flow from tank into the rod chamber through the check valve [m^3/s] at p2 [Pa]; 0 at or above p_T."""
    return p["K_check"] * opening(p["p_T"] - p2, p["dp_check"])


def Q_vap(pressure, p):
    """Anti-cavitation flow into a chamber [m^3/s] at its pressure [Pa]: 0 above p_vap + dp_vap;
    it holds the pressure above p_vap against a demand up to K_vap dp_vap / 2."""
    return p["K_vap"] * opening(p["p_vap"] + p["dp_vap"] - pressure, p["dp_vap"])


def V2(x_cy, p):
    """Rod-chamber volume V02 + A2 (stroke - x_cy) [m^3] at piston position x_cy [m]."""
    return p["V02"] + p["A2"] * (p["stroke"] - x_cy)


def inflow(t, p1, p):
    """Net oil flow into the piston chamber [m^3/s]: the pump's Q1 less what the relief valve
    returns, Q_relief(p1), plus the anti-cavitation flow Q_vap(p1); p1 [Pa] (t [s] unused)."""
    return p["Q1"] - Q_relief(p1, p) + Q_vap(p1, p)


def p1_dot(t, p1, psi, psi_dot, p):
    """dp1/dt [Pa/s]: eq. (12) with the net inflow `inflow`; p1 does not depend on p2."""
    return chamber.p1_dot(p1, psi, psi_dot, p, Q1=inflow(t, p1, p))


def F_n(p1, psi, psi_dot, p, p2):
    """Cylinder pushing force [N]: eq. (11) with the rod pressure p2 [Pa], plus the end stops'
    force at the piston position and speed of psi [rad], psi_dot [rad/s]; p1 [Pa]."""
    S_dot = cylinder.S_dot(psi, psi_dot, p)
    return chamber.force(p1, S_dot, p, p2) + end_stop.force(cylinder.x_cy(psi, p), S_dot, p)


def rod_pressure_rate(V, S_dot, p1, p2, p):
    """dp2/dt [Pa/s] for the rod-chamber volume V [m^3], piston speed S_dot [m/s] and the
    pressures p1, p2 [Pa]: the piston pushes A2 S_dot out, the valves let Q_cb out and
    Q_check, Q_vap in."""
    return p["E_o"] / V * (p["A2"] * S_dot - Q_cb(p1, p2, p) + Q_check(p2, p) + Q_vap(p2, p))


def p2_dot(t, p1, p2, psi, psi_dot, p):
    """dp2/dt [Pa/s] at block angle psi [rad] and rate psi_dot [rad/s] (t [s] unused)."""
    return rod_pressure_rate(V2(cylinder.x_cy(psi, p), p), cylinder.S_dot(psi, psi_dot, p), p1, p2, p)


def held_rates(V1, V2_, S_dot, p):
    """The states' rates with the piston-chamber volume V1, the rod-chamber volume V2_ [m^3] and
    the piston speed S_dot [m/s] held (one communication step): rates(t, s) for
    s = (p1 [Pa], p2 [Pa], W_n [J]) -> [dp1/dt, dp2/dt [Pa/s], F_n S_dot [W]]; F_n includes
    the end stops' force at the piston position x_cy = (V1 - V01) / A1, held too."""
    F_stop = end_stop.force((V1 - p["V01"]) / p["A1"], S_dot, p)

    def rates(t, s):
        p1, p2 = s[0], s[1]
        return [chamber.pressure_rate(V1, S_dot, inflow(t, p1, p), p),
                rod_pressure_rate(V2_, S_dot, p1, p2, p),
                (chamber.force(p1, S_dot, p, p2) + F_stop) * S_dot]

    return rates


def check(p):
    """Raise ValueError (parameters.ParameterErrors) naming every parameter the model cannot use:
    the chamber's (chamber.check), and stroke, V02, dp_cb, K_cb, K_vap, dp_vap, dx_stop > 0;
    r_pilot, K_check, dp_check, K_v, dp_open, k_stop, c_stop >= 0; p_cb, p_T, p_vap, p2_0,
    p_set finite, with p_vap < p_T,
    p_vap <= p2_0 and a stroke longer than x0 [SI]."""
    from .. import parameters as _parameters

    problems = []
    try:
        chamber.check({"p2": 0.0, **p})  # p2 is a state here, not one of the parameters
    except ValueError as err:
        problems += getattr(err, "problems", [str(err)])
    try:
        _parameters.check_limits(p, ("stroke", "V02", "dp_cb", "K_cb", "K_vap", "dp_vap", "dx_stop"),
                                 ("r_pilot", "K_check", "dp_check", "K_v", "dp_open", "k_stop", "c_stop"),
                                 ("p_cb", "p_T", "p_vap", "p2_0", "p_set"),
                                 units={name: default[1] for name, default in DEFAULTS.items()})
    except ValueError as err:
        problems += err.problems
    if not problems:
        if not p["p_vap"] < p["p_T"]:
            problems.append(f"p_vap: expected a vapour pressure below the tank pressure p_T = "
                            f"{p['p_T']!r} Pa, got {p['p_vap']!r} Pa")
        if not p["p2_0"] >= p["p_vap"]:
            problems.append(f"p2_0: expected an initial rod pressure at or above p_vap = "
                            f"{p['p_vap']!r} Pa, got {p['p2_0']!r} Pa")
        if not p["stroke"] > p["x0"]:
            problems.append(f"stroke: expected a stroke longer than x0 = {p['x0']!r} m, got "
                            f"{p['stroke']!r} m")
    if problems:
        raise _parameters.ParameterErrors(problems)
