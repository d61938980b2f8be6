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
    (`hydraulics.models`, by modelName): solved in closed form over a step where that
    inflow is constant (`chamber.held_solution`: eq. 12's Q1, a flow profile's hold),
    integrated by the embedded Dormand-Prince method elsewhere. F_n and x_cy are computed from the current
    inputs on every read, so they follow fmi2SetReal(psi, psi_dot) without a step. The oil
    flow Q1 is tunable: a master may change it between steps.
    """

    description = ("TMM-3M heavy mechanized bridge: lifting cylinder and piston-chamber pressure, "
                   "eqs. (11)-(15), (21)")
    #: Parameter name -> description, where a subclass gives a parameter another meaning.
    PARAMETER_DESCRIPTIONS = {}
    #: The chamber parameters the FMU declares (a subclass with p2 as a state drops p2).
    CHAMBER_PARAMETERS = chamber.PARAMETERS
    #: What F_n depends on in initialization mode besides psi, psi_dot and the geometry.
    F_N_INITIAL = ("p1_0", "A1", "A2", "p2", "f_v")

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
            "F_n", self._F_n, "N",
            "cylinder pushing force F_n = p1 A1 - p2 A2 - f_v dS/dt, eq. (11)",
            depends_on=("psi", "psi_dot"),
            initial_depends_on=("psi", "psi_dot") + self.F_N_INITIAL + geometry)
        self.add_output("p1", lambda: self.states[0], "Pa", "piston-chamber pressure, eq. (12)",
                        initial_depends_on=("p1_0",), nominal=P1_NOMINAL)
        self.add_output(
            "x_cy", lambda: self._geometry(self.psi)[0] - self._S0 + self.params["x0"], "m",
            "piston position x_cy = S(psi) - S(psi_0) + x0, eq. (13)",
            depends_on=("psi",), initial_depends_on=("psi", "psi_0", "x0") + geometry)
        self.add_output("W_n", lambda: self.states[-1], "J",
                        "work done by the cylinder force on the piston, the integral of "
                        "F_n dS/dt dt (equals Mechanics' W_psi in the exact coupled solution)",
                        nominal=W_NOMINAL)
        for name in self.CHAMBER_PARAMETERS:
            self.add_parameter(name, tunable=(name == "Q1"),
                               description=self.PARAMETER_DESCRIPTIONS.get(name))
        self.add_parameter("psi_0", description="bridge-block angle at which x_cy = x0 "
                           "(initial angle, 144 deg)")
        self.add_parameter("p1_0")
        self.add_solver_parameters()
        # Bound by `bind`: the cylinder geometry, S(psi_0) [m] and the model's inflow law.
        self._bound_geometry = self._S0 = self._inflow = self._constant_inflow = None
        self._last_psi = self._last_geometry = None
        self.reset_state()

    def initial_state(self):
        """[p1_0 [Pa], W_n = 0 [J]]."""
        return [self.params["p1_0"], 0.0]

    def bind(self):
        """Bind the geometry (`cylinder.bind`), S(psi_0) and the model's inflow law."""
        self._bound_geometry = cylinder.bind(self.params)
        self._last_psi = self._last_geometry = None
        try:
            self._S0 = self._bound_geometry(self.params["psi_0"])[0]
        except (ValueError, ZeroDivisionError):
            # A geometry with no cylinder at psi_0: the parameter check says so at the end
            # of initialization; until then x_cy is NaN.
            self._S0 = float("nan")
        self._inflow = models.MODELS[self.modelName].inflow
        self._constant_inflow = models.MODELS[self.modelName].constant_inflow

    def _geometry(self, psi):
        # (S, dS/dpsi) at psi: F_n, x_cy and the step all ask at the same held psi.
        if psi != self._last_psi:
            self._last_psi, self._last_geometry = psi, self._bound_geometry(psi)
        return self._last_geometry

    def _F_n(self):
        """F_n [N] of eq. (11) from p1 and the current inputs psi, psi_dot."""
        return chamber.force(self.states[0], self._geometry(self.psi)[1] * self.psi_dot, self.params)

    def _held(self):
        # The chamber volume [m^3] and piston speed [m/s] of the held inputs.
        p = self.params
        S, dS_dpsi = self._geometry(self.psi)
        return p["V01"] + p["A1"] * (S - self._S0 + p["x0"]), dS_dpsi * self.psi_dot

    def step_rhs(self):
        """[dp1/dt [Pa/s], dW_n/dt = F_n dS/dt [W]] with psi, psi_dot held (eqs. 11, 12): the
        geometry of the held inputs is computed once per step, not at every stage."""
        V, S_dot = self._held()
        return chamber.held_rates(V, S_dot, self._inflow, self.params)

    def step_solution(self, current_time, step_size):
        """Where the model's inflow is constant over the step (eq. 12's Q1, a hold of a flow
        profile), the held step's closed-form solution `chamber.held_solution`; else None."""
        constant = self._constant_inflow
        Q = None if constant is None else constant(current_time, current_time + step_size, self.params)
        if Q is None:
            return None
        V, S_dot = self._held()
        return chamber.held_solution(V, S_dot, Q, self.params)
