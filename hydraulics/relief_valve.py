"""Pressure-relief valve on the piston chamber: above the set pressure it returns oil to tank.

The pump delivers its nominal flow Q1; the valve takes Q_relief(p1) of it back, so eq. (12)
becomes

    dp1/dt = E_o / (V01 + A1 x_cy) * (Q1 - Q_relief(p1) - A1 dS/dt)

with the usual linear characteristic of a relief valve above its cracking pressure p_set,
Q_relief = K_v (p1 - p_set), rounded off over the first dp_open above p_set:

    Q_relief = 0                                  p1 <= p_set
             = K_v (p1 - p_set)^2 / (2 dp_open)   p_set < p1 < p_set + dp_open
             = K_v (p1 - p_set - dp_open / 2)     p1 >= p_set + dp_open

The rounding makes Q_relief continuously differentiable (it is what a poppet does while it
lifts off its seat). A plain kink at p_set would work too, but each crossing would cost the
adaptive integrators (the FMU's Dormand-Prince and the reference's DOP853) rejected steps
at the kink; dp_open = 0 gives that kinked law. Below p_set the valve is shut: no leakage.

The valve makes the chamber a first-order lag towards p_set with time constant
V / (E_o K_v) (1/300 s at the defaults), so p1 stays within about
(Q1 + A1 |dS/dt|) / K_v + dp_open / 2 above p_set while the valve is open.

Standard library only: this code runs inside the FMUs.
"""
from math import isfinite

from . import chamber

#: Parameters of the valve, in addition to chamber.PARAMETERS.
PARAMETERS = ("p_set", "K_v", "dp_open")

#: Defaults: (value [SI], unit, description). p_set = 45 MPa is 13 % above the 39.8 MPa
#: the lift needs at 144 deg (docs/model.md); K_v returns the whole default pump flow
#: Q1 = 4.6e-4 m^3/s at 1 MPa above p_set, the flat characteristic of a pilot-operated valve.
DEFAULTS = {
    "p_set": (45.0e6, "Pa", "cracking pressure of the relief valve"),
    "K_v": (4.6e-10, "m3/(s.Pa)", "flow gain of the open relief valve, "
            "Q_relief = K_v (p1 - p_set - dp_open/2)"),
    "dp_open": (0.1e6, "Pa", "pressure band above p_set over which the relief valve opens "
                "(continuously differentiable characteristic; 0: a kink at p_set)"),
}


def opening(d, w):
    """The valve's rounded linear characteristic [Pa]: 0 for d <= 0, d^2 / (2 w) over the band
    0 < d < w, d - w / 2 above it; d [Pa] is the pressure above cracking, w [Pa] the band
    (0: a kink). Continuously differentiable for w > 0; times a flow gain it is a flow."""
    if d <= 0.0:
        return 0.0
    if d < w:
        return d * d / (2.0 * w)
    return d - 0.5 * w


def Q_relief(p1, p):
    """Flow returned to tank by the relief valve [m^3/s] at chamber pressure p1 [Pa]; 0 at or below p_set."""
    return p["K_v"] * opening(p1 - p["p_set"], p["dp_open"])


def inflow(t, p1, p):
    """Net oil flow into the chamber [m^3/s]: the pump's Q1 less Q_relief(p1); p1 [Pa] (t [s] unused)."""
    return p["Q1"] - Q_relief(p1, p)


def p1_dot(t, p1, psi, psi_dot, p):
    """dp1/dt [Pa/s], eq. (12) with the pump flow Q1 less Q_relief(p1); p1 [Pa], psi [rad], psi_dot [rad/s].

    t [s] is unused (the pump flow is constant); it is there for the common signature.
    """
    return chamber.p1_dot(p1, psi, psi_dot, p, Q1=inflow(t, p1, p))


def check(p):
    """Raise ValueError naming the parameter unless the chamber's are usable (chamber.check), p_set [Pa]
    is finite and K_v, dp_open are >= 0."""
    chamber.check(p)
    if not isfinite(p["p_set"]):
        raise ValueError(f"p_set: expected a finite pressure [Pa], got {p['p_set']!r}")
    for name, unit in (("K_v", "m^3/(s Pa)"), ("dp_open", "Pa")):
        if not (isfinite(p[name]) and p[name] >= 0.0):
            raise ValueError(f"{name}: expected a finite value >= 0 [{unit}], got {p[name]!r}")
