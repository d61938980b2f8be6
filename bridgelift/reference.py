"""Monolithic reference: eqs. (17)-(21) as one ODE system, solved by scipy at tight tolerance.

It calls the same `mechanics` and `hydraulics` functions as the FMUs, so its difference
from a co-simulation of the same parameters is coupling error and nothing else.
Not embedded in the FMUs (it needs numpy and scipy).
"""
import numpy as np
from scipy.integrate import solve_ivp

from .hydraulics import chamber
from .mechanics import multibody

#: State vector of the coupled system, in SI units [m, m, rad, rad, m/s, m/s, rad/s, rad/s, Pa].
STATES = ("q", "y", "phi", "psi", "q_dot", "y_dot", "phi_dot", "psi_dot", "p1")


def rhs(t, s, p):
    """Time derivative of the coupled state s (see STATES) for parameters p [SI]."""
    x, v, p1 = s[:4], s[4:8], s[8]
    F_n = chamber.F_n(p1, x[3], v[3], p)
    return [*v, *multibody.accelerations(x, v, F_n, p), chamber.p1_dot(p1, x[3], v[3], p)]


def solve(p, t_eval, rtol=1e-10, atol=1e-10):
    """States (dict name -> array over t_eval [s]) from the paper's initial conditions in p.

    DOP853 (8th order); atol applies to every state but p1, whose absolute
    tolerance is scaled by 1e7 Pa.
    """
    t_eval = np.asarray(t_eval, float)
    s0 = [p["q_0"], p["y_0"], p["phi_0"], p["psi_0"], 0.0, 0.0, 0.0, 0.0, p["p1_0"]]
    atol = np.full(len(STATES), atol)
    atol[-1] *= 1e7
    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), s0, method="DOP853", rtol=rtol, atol=atol,
                    t_eval=t_eval, args=(p,))
    if not sol.success:
        raise RuntimeError(f"monolithic reference failed at rtol {rtol}: {sol.message}")
    return dict(zip(STATES, sol.y))
