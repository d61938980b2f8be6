"""The Hydraulics FMU: the lifting cylinder's piston chamber, eqs. (11)-(15), (21).

Inputs: the block angle psi [rad] and its rate psi_dot [rad/s]. Outputs: the cylinder force
F_n [N], the chamber pressure p1 [Pa], the piston position x_cy [m] and the work W_n [J] the
cylinder force has done (for the interface energy balance). A thin shell over
`bridgelift.hydraulics.chamber` and `cylinder`; travels inside the FMU.
"""
from .. import parameters
from ..hydraulics import chamber, cylinder, models
from .base import W_NOMINAL, FmuBase

#: Nominal chamber pressure [Pa]: atol is relative to it (atol 1e-10 -> 1e-3 Pa).
P1_NOMINAL = 1e7


class Hydraulics(FmuBase):
    """FMI 2.0 co-simulation slave of the hydraulic side: psi [rad], psi_dot [rad/s] in; F_n [N], p1 [Pa], x_cy [m] out.

    States: p1, started from the parameter p1_0, and W_n from 0. Dynamics: eq. (12) with psi
    and psi_dot held over each communication step and the net inflow of the model
    (`hydraulics.models`, by modelName). F_n and x_cy are computed from the current
    inputs on every read, so they follow fmi2SetReal(psi, psi_dot) without a step. The oil
    flow Q1 is tunable: a master may change it between steps.
    """

    description = ("TMM-3M heavy mechanized bridge: lifting cylinder and piston-chamber pressure, "
                   "eqs. (11)-(15), (21)")
    #: Parameter name -> description, where a subclass gives a parameter another meaning.
    PARAMETER_DESCRIPTIONS = {}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = "Hydraulics"
        self.state_names = ("p1", "W_n")
        self.state_nominal = (P1_NOMINAL, W_NOMINAL)
        geometry = cylinder.GEOMETRY

        self.add_input("psi", parameters.ALL["psi_0"].value, "rad",
                       "bridge-block angle about hinge E (from Mechanics)")
        self.add_input("psi_dot", 0.0, "rad/s", "rate of the bridge-block angle (from Mechanics)")
        self.add_output(
            "F_n", lambda: chamber.F_n(self.states[0], self.psi, self.psi_dot, self.params), "N",
            "cylinder pushing force F_n = p1 A1 - p2 A2 - f_v dS/dt, eq. (11)",
            depends_on=("psi", "psi_dot"),
            initial_depends_on=("psi", "psi_dot", "p1_0", "A1", "A2", "p2", "f_v") + geometry)
        self.add_output("p1", lambda: self.states[0], "Pa", "piston-chamber pressure, eq. (12)",
                        initial_depends_on=("p1_0",), nominal=P1_NOMINAL)
        self.add_output(
            "x_cy", lambda: cylinder.x_cy(self.psi, self.params), "m",
            "piston position x_cy = S(psi) - S(psi_0) + x0, eq. (13)",
            depends_on=("psi",), initial_depends_on=("psi", "psi_0", "x0") + geometry)
        self.add_output("W_n", lambda: self.states[1], "J",
                        "work done by the cylinder force on the piston, the integral of "
                        "F_n dS/dt dt (equals Mechanics' W_psi in the exact coupled solution)",
                        nominal=W_NOMINAL)
        for name in chamber.PARAMETERS:
            self.add_parameter(name, tunable=(name == "Q1"),
                               description=self.PARAMETER_DESCRIPTIONS.get(name))
        self.add_parameter("psi_0", description="bridge-block angle at which x_cy = x0 "
                           "(initial angle, 144 deg)")
        self.add_parameter("p1_0")
        self.add_solver_parameters()
        # The current step's chamber volume [m^3], piston speed [m/s] and inflow law.
        self._V = self._S_dot = self._inflow = None
        self.reset_state()

    def initial_state(self):
        """[p1_0 [Pa], W_n = 0 [J]]."""
        return [self.params["p1_0"], 0.0]

    def do_step(self, current_time, step_size):
        """As FmuBase.do_step; the geometry of the held psi, psi_dot is computed once per step."""
        p = self.params
        self._inflow = models.MODELS[self.modelName].inflow
        self._V = chamber.volume(self.psi, p)
        self._S_dot = cylinder.S_dot(self.psi, self.psi_dot, p)
        return super().do_step(current_time, step_size)

    def rhs(self, t, s):
        """[dp1/dt [Pa/s], dW_n/dt = F_n dS/dt [W]] with psi, psi_dot held (eqs. 11, 12)."""
        p, p1, S_dot = self.params, s[0], self._S_dot
        return [chamber.pressure_rate(self._V, S_dot, self._inflow(t, p1, p), p),
                chamber.force(p1, S_dot, p) * S_dot]
