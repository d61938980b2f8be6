"""The HydraulicsCounterbalance FMU: both cylinder chambers as states, a counterbalance valve
on the rod side, a check valve, a vapour-pressure floor, a pump relief valve and end stops at
both ends of the stroke (`bridgelift.hydraulics.counterbalance`, `end_stop`).

Same inputs and outputs as `Hydraulics`, plus the output p2; the parameters are Hydraulics'
without the constant p2, plus the rod chamber's, the valves' and the end stops'. A thin shell; travels
inside the FMU.
"""
from ..hydraulics import chamber, counterbalance, end_stop
from .hydraulics_slave import P1_NOMINAL, Hydraulics
from .base import W_NOMINAL


class HydraulicsCounterbalance(Hydraulics):
    """FMI 2.0 co-simulation slave: the lifting cylinder with both chamber pressures p1, p2 [Pa] as states.

    States p1 (from p1_0), p2 (from p2_0) and W_n; psi, psi_dot held over each communication
    step, integrated by the embedded Dormand-Prince method (the valve laws depend on the
    states, so there is no closed form). F_n includes the end stops' force, a function of the
    inputs (computed on every read, like eq. 11's). Invalid valve parameters fail
    fmi2ExitInitializationMode with a message naming the parameter.
    """

    description = ("TMM-3M heavy mechanized bridge: lifting cylinder with both chamber pressures, "
                   "a counterbalance valve on the rod side, a vapour-pressure floor, end stops and a relief valve")
    PARAMETER_DESCRIPTIONS = {"Q1": "pump flow into the piston chamber"}
    CHAMBER_PARAMETERS = tuple(n for n in chamber.PARAMETERS if n != "p2")
    F_N_INITIAL = ("p1_0", "p2_0", "A1", "A2", "f_v", "psi_0", "x0", "stroke") + end_stop.PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = "HydraulicsCounterbalance"
        self.state_names = ("p1", "p2", "W_n")
        self.state_nominal = (P1_NOMINAL, P1_NOMINAL, W_NOMINAL)
        self.add_output("p2", lambda: self.states[1], "Pa", "rod-chamber pressure (a state)",
                        initial_depends_on=("p2_0",), nominal=P1_NOMINAL)
        for name in counterbalance.PARAMETERS:
            value, unit, description = counterbalance.DEFAULTS[name]
            self.add_parameter(name, value, unit, description)
        self.reset_state()

    def initial_state(self):
        """[p1_0 [Pa], p2_0 [Pa], W_n = 0 [J]]."""
        # The base constructor resets the state before this class has declared p2_0.
        p2_0 = self.params.get("p2_0", counterbalance.DEFAULTS["p2_0"][0])
        return [self.params["p1_0"], p2_0, 0.0]

    def _F_n(self):
        """F_n [N] of eq. (11) from the states p1, p2 and the current inputs psi, psi_dot, plus
        the end stops' force (`counterbalance.F_n`)."""
        S, dS_dpsi = self._geometry(self.psi)
        S_dot, p = dS_dpsi * self.psi_dot, self.params
        return (chamber.force(self.states[0], S_dot, p, self.states[1])
                + end_stop.force(S - self._S0 + p["x0"], S_dot, p))

    def step_rhs(self):
        """[dp1/dt, dp2/dt [Pa/s], F_n dS/dt [W]] with psi, psi_dot held: both chamber volumes and
        the piston speed are computed once per step."""
        V1, S_dot = self._held()
        x_cy = (V1 - self.params["V01"]) / self.params["A1"]
        return counterbalance.held_rates(V1, counterbalance.V2(x_cy, self.params), S_dot, self.params)
