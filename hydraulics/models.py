"""The hydraulic models, by the model name of their FMU: one place for what the FMUs, the
monolithic reference and the scenario check each need of a model.

Every model is eq. (12) with its own net oil flow into the chamber and eq. (11)'s force; a
model with a rod-chamber state (`counterbalance`) adds the rate of p2, which eq. (11) then reads.
Standard library only: this code runs inside the FMUs.
"""
from typing import Callable, NamedTuple, Optional

from . import chamber, counterbalance, flow, relief_valve


class Model(NamedTuple):
    """A hydraulic model's laws: `inflow(t, p1, p)` [m^3/s], `p1_dot(t, p1, psi, psi_dot, p)` [Pa/s]
    (eq. 12 with that inflow) and `check(p)`, which raises ValueError naming a parameter the
    model cannot use (None: nothing to check). `constant_inflow(t0, t1, p)` is the inflow
    [m^3/s] when it is one constant over [t0, t1] [s], whatever p1, else None (None: never);
    such a step has a closed-form solution (`chamber.held_solution`).
    `p2_dot(t, p1, p2, psi, psi_dot, p)` [Pa/s] is the rate of the rod-chamber pressure when it
    is a state (None: p2 is the constant p["p2"] of eq. 11). `method` is the scipy solve_ivp
    method of the monolithic reference: DOP853, or a stiff one where the model's valves are.
    `F_n(p1, psi, psi_dot, p, p2)` [N] is the cylinder force (eq. 11, `chamber.F_n`, unless
    the model adds to it, as the end stops of `counterbalance` do)."""

    inflow: Callable
    p1_dot: Callable
    check: Optional[Callable]
    constant_inflow: Optional[Callable] = None
    p2_dot: Optional[Callable] = None
    method: str = "DOP853"
    F_n: Callable = chamber.F_n


#: FMU model name -> its Model. A new built-in hydraulic FMU registers here.
MODELS = {
    "Hydraulics": Model(chamber.inflow, chamber.p1_rate, chamber.check, chamber.constant_inflow),
    "HydraulicsVariableFlow": Model(flow.inflow, flow.p1_dot, flow.check, flow.constant_inflow),
    "HydraulicsReliefValve": Model(relief_valve.inflow, relief_valve.p1_dot, relief_valve.check),
    "HydraulicsCounterbalance": Model(counterbalance.inflow, counterbalance.p1_dot, counterbalance.check,
                                      p2_dot=counterbalance.p2_dot, method="Radau",
                                      F_n=counterbalance.F_n),
}
