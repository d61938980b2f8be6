"""Plant3: Plant as an FMI 3.0 co-simulation FMU that discards long steps (bridgelift test FMU).

Built at test time by tests/test_error_promise.py (pythonfmu3). x' = -a x + u, integrated
exactly over a step with u held; a step longer than `h_discard` [s] returns fmi3Discard
without terminateSimulation: the FMU asks for a smaller step. (pythonfmu's FMI 2.0 binary
reports every Discard as a terminate request, so this one is FMI 3.0.)
"""
import math

from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Status, Fmi3StepResult, Fmi3Variability, Float64


class Plant3(Fmi3Slave):
    """First-order lag driven by the input u [1]; output x [1]; discards steps above h_discard [s]."""

    author = "bridgelift developers"
    description = "x' = -a x + u, exact over a step with u held; discards long steps"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.a, self.x0, self.h_discard = 1.0, 0.0, 1e9
        self.u, self.x, self.time = 0.0, 0.0, 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        for name in ("a", "x0", "h_discard"):
            self.register_variable(Float64(name, causality=Fmi3Causality.parameter,
                                           variability=Fmi3Variability.fixed, start=getattr(self, name)))
        self.register_variable(Float64("u", causality=Fmi3Causality.input, start=0.0))
        self.register_variable(Float64("x", causality=Fmi3Causality.output))

    def exit_initialization_mode(self):
        self.x = self.x0

    def do_step(self, current_time, step_size):
        if step_size > self.h_discard:
            return Fmi3StepResult(status=Fmi3Status.discard)
        decay = math.exp(-self.a * step_size)
        self.x = self.x * decay + self.u / self.a * (1.0 - decay)
        self.time = current_time + step_size
        return Fmi3StepResult()
