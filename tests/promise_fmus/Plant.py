"""Plant: x' = -a x + u, integrated exactly over each step with u held (bridgelift test FMU).

Built at test time by tests/test_error_promise.py (pythonfmu). A step longer than
`h_discard` [s] returns fmi2Discard (not a terminate request): the FMU asks for a
smaller step.
"""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Plant(Fmi2Slave):
    """First-order lag driven by the input u [1]; output x [1]."""

    author = "bridgelift developers"
    description = "x' = -a x + u, exact over a step with u held"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.a, self.x0, self.h_discard = 1.0, 0.0, 1e9
        self.u, self.x = 0.0, 0.0
        for name in ("a", "x0", "h_discard"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("x", causality=Fmi2Causality.output))

    def to_xml(self, model_options=dict()):
        """The model description, with no output depending directly on an input."""
        root = super().to_xml(model_options)
        for unknown in root.iter("Unknown"):
            unknown.set("dependencies", "")
        return root

    def exit_initialization_mode(self):
        self.x = self.x0

    def do_step(self, current_time, step_size):
        if step_size > self.h_discard:
            return False  # fmi2Discard: too long a step for this FMU
        decay = math.exp(-self.a * step_size)
        self.x = self.x * decay + self.u / self.a * (1.0 - decay)
        return True
