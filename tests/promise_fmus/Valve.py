"""Valve: u = G cmd(t) + k t sin(omega t) + z, z' = -b z + c x (bridgelift test FMU).

Built at test time by tests/test_error_promise.py (pythonfmu). The command cmd is 1 on
[t_on, t_off), else 0: it steps inside the FMU, and the master is not told when; k [1/s]
adds a sinusoid whose amplitude grows on purpose. z is integrated exactly over a step with
the input x held; u is the value at the step's end.
"""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Valve(Fmi2Slave):
    """A valve command that steps at times only the FMU knows, a growing sinusoid and a lag z of x [1]."""

    author = "bridgelift developers"
    description = "u = G cmd(t) + z, z' = -b z + c x"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.b, self.c, self.G, self.t_on, self.t_off = 0.5, -1.0, 3.0, 2.0, 6.0
        self.k, self.omega = 0.0, 2.0
        self.x, self.z, self.u, self.t = 0.0, 0.0, 0.0, 0.0
        for name in ("b", "c", "G", "t_on", "t_off", "k", "omega"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed))
        self.register_variable(Real("x", causality=Fmi2Causality.input))
        self.register_variable(Real("u", causality=Fmi2Causality.output))
        # Locals, so that pythonfmu's FMU state (every registered variable) holds them.
        self.register_variable(Real("z", causality=Fmi2Causality.local))
        self.register_variable(Real("t", causality=Fmi2Causality.local))

    def command(self, t):
        """What u holds besides z at time t [s]: G on [t_on, t_off), plus the growing sinusoid."""
        return (self.G if self.t_on <= t < self.t_off else 0.0) + self.k * t * math.sin(self.omega * t)

    def to_xml(self, model_options=dict()):
        """The model description, with no output depending directly on an input."""
        root = super().to_xml(model_options)
        for unknown in root.iter("Unknown"):
            unknown.set("dependencies", "")
        return root

    def exit_initialization_mode(self):
        self.u = self.command(self.t) + self.z

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.t = start_time

    def do_step(self, current_time, step_size):
        decay = math.exp(-self.b * step_size)
        self.z = self.z * decay + self.c * self.x / self.b * (1.0 - decay)
        self.t = current_time + step_size
        self.u = self.command(self.t) + self.z
        return True
