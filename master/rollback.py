"""Saving and restoring a whole co-simulation at a communication point.

A `Snapshot` holds every slave's FMU state (fmi2GetFMUstate, which includes the
inputs last set) and the coupling algorithm's own state (the outputs it has read
and their extrapolation history). Restoring it and stepping again from there
gives bit-identical results to never having left it, which is what rejected
steps (error control) and repeated steps (iterative coupling) need.
"""

from __future__ import annotations

from typing import Mapping


class CouplingNotConverged(Exception):
    """An iterative step from `t` over `h` [s] did not converge within its iterations."""

    def __init__(self, t: float, h: float, iterations: int, residual: float, detail: str = ""):
        self.time, self.step, self.iterations, self.residual = t, h, iterations, residual
        super().__init__(f"coupling iteration did not converge at t={t:.9g} s, step {h:.9g} s: "
                         f"normalized residual {residual:.3g} after {iterations} iterations"
                         + (f" ({detail})" if detail else ""))


def missing_state_support(slaves: Mapping) -> list[str]:
    """Names of the slaves that do not declare canGetAndSetFMUstate."""
    return [name for name, s in slaves.items() if not getattr(s, "can_get_set_state", False)]


def enable_rollback(slaves: Mapping) -> None:
    """Tell every slave's fmi2DoStep that an earlier state may be restored."""
    for s in slaves.values():
        s.rolls_back = True


class Snapshot:
    """Every slave's FMU state and the algorithm's state at one communication point.

    `restore()` may be called any number of times; `free()` releases the FMU
    states (call it once, when the snapshot is no longer needed).
    """

    __slots__ = ("slaves", "algorithm", "states", "checkpoint")

    def __init__(self, slaves: Mapping, algorithm):
        self.slaves, self.algorithm = slaves, algorithm
        self.states = {name: s.get_state() for name, s in slaves.items()}
        self.checkpoint = algorithm.checkpoint()

    def restore(self) -> None:
        """Put every slave and the algorithm back to this snapshot."""
        for name, s in self.slaves.items():
            s.set_state(self.states[name])
        self.algorithm.rollback(self.checkpoint)

    def free(self) -> None:
        """Release the FMU states."""
        for name, state in self.states.items():
            self.slaves[name].free_state(state)
        self.states = {}
