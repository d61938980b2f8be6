"""The Mechanics FMU: the plane 4-DOF chassis + bridge-block model, eqs. (17)-(20).

Input: the cylinder force F_n [N]. Outputs: the generalized coordinates and their rates, and
the work W_psi [J] the cylinder has done on the block (for the interface energy balance).
A thin shell over `bridgelift.mechanics.multibody`; travels inside the FMU.
"""
from ..mechanics import multibody
from .base import W_NOMINAL, FmuBase

_COORDINATES = {  # name: (unit, description)
    "q": ("m", "front-axle (unsprung mass m1) vertical displacement"),
    "y": ("m", "chassis centre of mass G2 vertical displacement"),
    "phi": ("rad", "chassis pitch angle"),
    "psi": ("rad", "bridge-block angle about hinge E (decreases while lifting)"),
}
_RATE_UNITS = {"m": "m/s", "rad": "rad/s"}


class Mechanics(FmuBase):
    """FMI 2.0 co-simulation slave of the multibody side: F_n [N] in, (q, y, phi, psi) [m, m, rad, rad] and rates out.

    States: q, y, phi, psi and their rates, started from the parameters q_0, y_0, phi_0,
    psi_0 with zero rates at the end of initialization. Dynamics:
    `multibody.accelerations(x, v, F_n, p)` with F_n held over each communication step
    (through its fast path `multibody.bind`).
    """

    description = ("TMM-3M heavy mechanized bridge: chassis and bridge-span block during the frame "
                   "lift, eqs. (17)-(20) (Q_psi = F_n dS/dpsi)")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = "Mechanics"
        self.state_names = tuple(_COORDINATES) + tuple(n + "_dot" for n in _COORDINATES) + ("W_psi",)
        # atol is relative to these: metres and radians of order 1, work of order 1 MJ (see FmuBase).
        self.state_nominal = (1.0,) * 8 + (W_NOMINAL,)

        self.add_input("F_n", 0.0, "N", "cylinder pushing force on the bridge block (from Hydraulics)")
        for i, (name, (unit, text)) in enumerate(_COORDINATES.items()):
            self.add_output(name, lambda i=i: self.states[i], unit, text,
                            initial_depends_on=(name + "_0",))
        for i, (name, (unit, text)) in enumerate(_COORDINATES.items()):
            self.add_output(name + "_dot", lambda i=i: self.states[4 + i], _RATE_UNITS[unit],
                            "rate of " + text)
        self.add_output("W_psi", lambda: self.states[8], "J",
                        "work done on the block by the cylinder, the integral of Q_psi psi_dot dt "
                        "(equals Hydraulics' W_n in the exact coupled solution)", nominal=W_NOMINAL)
        for name in multibody.PARAMETERS:
            self.add_parameter(name)
        for name in ("q_0", "y_0", "phi_0", "psi_0"):
            self.add_parameter(name)
        self.add_solver_parameters()
        self.reset_state()

    def initial_state(self):
        """(q, y, phi, psi) from the *_0 parameters [m, m, rad, rad], rates and W_psi zero."""
        p = self.params
        return [p["q_0"], p["y_0"], p["phi_0"], p["psi_0"], 0.0, 0.0, 0.0, 0.0, 0.0]

    def bind(self):
        """Bind the parameters into `multibody.bind`'s fast state rate."""
        self._held = multibody.bind(self.params)

    def step_rhs(self):
        """(x_dot, x_ddot, dW_psi/dt) [SI] of s = (x, x_dot, W_psi) with F_n held over the step."""
        return self._held(self.F_n)
