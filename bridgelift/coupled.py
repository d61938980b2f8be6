"""The coupled equations of the bridge, eqs. (17)-(21), as one ODE system solved by scipy at tight
tolerance: the solver of the monolithic reference (`bridgelift.monolithic` poses a scenario on it).

It calls the same `mechanics` and `hydraulics` functions as the FMUs, so its difference
from a co-simulation of the same parameters is coupling error and nothing else.
Not embedded in the FMUs (it needs numpy and scipy).
"""
import warnings

import numpy as np

from bridgelift.hydraulics import chamber, models
from bridgelift.mechanics import multibody

#: State vector of the coupled system, in SI units [m, m, rad, rad, m/s, m/s, rad/s, rad/s, Pa, J]:
#: the last, W, is the work of the cylinder, which both FMUs integrate on their side.
STATES = ("q", "y", "phi", "psi", "q_dot", "y_dot", "phi_dot", "psi_dot", "p1", "W")
#: The state vector of a model whose rod-chamber pressure p2 [Pa] is a state (`Model.p2_dot`).
STATES_P2 = STATES + ("p2",)


def states(model):
    """The names of the coupled state vector for hydraulic model `model` (STATES or STATES_P2)."""
    return STATES if models.MODELS[model].p2_dot is None else STATES_P2


#: Hydraulic FMU model name -> its chamber-pressure law dp1/dt(t, p1, psi, psi_dot, p) [Pa/s],
#: from `hydraulics.models`. Every hydraulic model shares the force law F_n of eq. (11).
PRESSURE_RATES = {name: model.p1_dot for name, model in models.MODELS.items()}


def rhs(t, s, p, p1_dot=chamber.p1_rate, held=None, p2_dot=None, F_n=chamber.F_n):
    """Time derivative of the coupled state s (see STATES) at t [s] for parameters p [SI].

    `p1_dot(t, p1, psi, psi_dot, p)` is the chamber-pressure law (default: eq. 12). `held`
    is `multibody.bind(p)`, the Mechanics FMU's own code for eqs. (17)-(20) (bound here when
    not given; pass it to bind once per solve). `p2_dot(t, p1, p2, psi, psi_dot, p)`, if
    given, is the rod-chamber law: s is then STATES_P2, and eq. (11) reads p2 = s[10].
    `F_n(p1, psi, psi_dot, p, p2)` is the model's cylinder force (`Model.F_n`; default eq. 11).
    """
    held = multibody.bind(p) if held is None else held
    s = [float(v) for v in s]  # Python floats: numpy's scalars are slow in scalar arithmetic
    psi, psi_dot, p1 = s[3], s[7], s[8]
    p2 = None if p2_dot is None else s[10]
    # The Mechanics state is s[0:8] and W_psi, which its rate does not read (s[8] stands in).
    mechanics = held(F_n(p1, psi, psi_dot, p, p2))(t, s[:9])
    rates = [*mechanics[:8], p1_dot(t, p1, psi, psi_dot, p), mechanics[8]]
    if p2_dot is not None:
        rates.append(p2_dot(t, p1, p2, psi, psi_dot, p))
    return rates


def _solve_ivp():
    # scipy.integrate.solve_ivp, imported at the first solve rather than with this module:
    # the import takes about 0.4 s, which a co-simulation run (`bridgelift.simulate` imports
    # this module through bridgelift.monolithic) never needs. Kept as the module's `solve_ivp`.
    if "solve_ivp" not in globals():
        from scipy.integrate import solve_ivp

        globals()["solve_ivp"] = solve_ivp
    return globals()["solve_ivp"]


def __getattr__(name):
    """`coupled.solve_ivp` is scipy's, imported when first asked for (see `_solve_ivp`)."""
    if name == "solve_ivp":
        return _solve_ivp()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class ReferenceFailure(RuntimeError):
    """The integrator stopped before the end; `partial` holds the states up to `t_end` [s]."""

    def __init__(self, message, partial, t_end):
        super().__init__(message)
        self.partial, self.t_end = partial, t_end


def solve(p, t_eval, rtol=1e-10, atol=1e-10, model="Hydraulics", changes=(), stats=None):
    """States (dict name -> array over t_eval [s]) from the paper's initial conditions in p.

    `model` names the hydraulic law in PRESSURE_RATES. `changes` are (time [s], name, value)
    parameter changes (tunable ones, such as Q1), applied from their time on: the
    integration restarts there, so that the step-size control never straddles the jump.
    The method is the model's (`Model.method`): DOP853 (8th order), or Radau (implicit, 5th
    order) for the stiff valves of HydraulicsCounterbalance, whose states are STATES_P2 with
    p2 started from p2_0. atol applies to every state but the pressures and W, whose absolute
    tolerances are scaled by 1e7 Pa and 1e6 J. `stats`, a dict, receives the number of rhs
    evaluations (`nfev`). Raises ReferenceFailure, with the states computed so far,
    if the integrator gives up.
    """
    solve_ivp = _solve_ivp()
    t_eval = np.asarray(t_eval, float)
    p = dict(p)
    p1_dot, p2_dot, method = PRESSURE_RATES[model], models.MODELS[model].p2_dot, models.MODELS[model].method
    names = states(model)
    s = np.array([p["q_0"], p["y_0"], p["phi_0"], p["psi_0"], 0.0, 0.0, 0.0, 0.0, p["p1_0"], 0.0]
                 + ([] if p2_dot is None else [p["p2_0"]]))
    atols = np.full(len(names), atol)
    atols[8] *= 1e7
    atols[9] *= 1e6
    atols[10:] *= 1e7
    t0, t_end = t_eval[0], t_eval[-1]
    changes = sorted(changes, key=lambda c: c[0])
    breaks = sorted({t for t, _, _ in changes if t0 < t < t_end})
    out = np.full((len(names), len(t_eval)), np.nan)
    nfev = 0
    for a, b in zip([t0, *breaks], [*breaks, t_end]):
        p.update({name: value for t, name, value in changes if t <= a})
        inside = (t_eval >= a) & (t_eval < b)
        # b is evaluated as well: the next interval starts from the state there.
        t_local = np.append(t_eval[inside], b)
        done = np.count_nonzero(t_eval < a)
        try:
            with warnings.catch_warnings():
                # Radau's finite-difference Jacobian grows the step factor of a column that no
                # rate depends on (W's) tenfold at each evaluation, without bound: on a long
                # run it overflows to inf, harmlessly (that column's derivatives are 0).
                warnings.filterwarnings("ignore", "overflow encountered in multiply", RuntimeWarning,
                                        r"scipy\.integrate\._ivp\.common")
                sol = solve_ivp(rhs, (a, b), s, method=method, rtol=rtol, atol=atols,
                                t_eval=t_local, args=(p, p1_dot, multibody.bind(p), p2_dot, models.MODELS[model].F_n))
        except (ArithmeticError, ValueError) as err:  # the equations themselves failed (NaN angle ...)
            reached = t_eval[done - 1] if done else t0
            raise ReferenceFailure(f"monolithic reference ({method}, rtol {rtol:g}): the equations failed "
                                   f"after t={reached:g} s: {type(err).__name__}: {err}",
                                   {k: v[:done] for k, v in zip(names, out)}, reached) from None
        nfev += sol.nfev
        if not sol.success:
            n = done + sol.y.shape[1]
            out[:, done:n] = sol.y
            reached = t_eval[n - 1] if n else t0
            raise ReferenceFailure(f"monolithic reference ({method}, rtol {rtol:g}) stopped after "
                                   f"t={reached:g} s: {sol.message}",
                                   {k: v[:n] for k, v in zip(names, out)}, reached)
        out[:, inside] = sol.y[:, :-1]
        s = sol.y[:, -1]
    out[:, t_eval == t_end] = s[:, None]
    if stats is not None:
        stats["nfev"] = nfev
    return dict(zip(names, out))
