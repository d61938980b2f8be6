"""The hydraulic models, by the model name of their FMU: one place for what the FMUs, the
monolithic reference and the scenario check each need of a model.

Every model is eq. (12) with its own net oil flow into the chamber and eq. (11)'s force.
Standard library only: this code runs inside the FMUs.
"""
from typing import Callable, NamedTuple, Optional

from . import chamber, flow, relief_valve


class Model(NamedTuple):
    """A hydraulic model's laws: `inflow(t, p1, p)` [m^3/s], `p1_dot(t, p1, psi, psi_dot, p)` [Pa/s]
    (eq. 12 with that inflow) and `check(p)`, which raises ValueError naming a parameter the
    model cannot use (None: nothing to check)."""

    inflow: Callable
    p1_dot: Callable
    check: Optional[Callable]


#: FMU model name -> its Model. A new built-in hydraulic FMU registers here.
MODELS = {
    "Hydraulics": Model(chamber.inflow, chamber.p1_rate, chamber.check),
    "HydraulicsVariableFlow": Model(flow.inflow, flow.p1_dot, flow.check),
    "HydraulicsReliefValve": Model(relief_valve.inflow, relief_valve.p1_dot, relief_valve.check),
}
