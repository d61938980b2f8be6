"""Pure-Python slaves implementing the master's `Slave` protocol (master/slave.py), for master tests.

`LinearSlave` is x' = A x + B u, y = C x + D u, advanced exactly over a step
under zero-order-hold input, so co-simulation results are closed-form linear
recursions. The others misbehave on purpose or cost nothing.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from bridgelift.master.slave import FmuError, UnknownVariableError, Variable


class ToySlave:
    """Variables by name, batched handles, life-cycle log; no dynamics.

    The methods are the `Slave` protocol's, without FMI underneath: a handle from
    `real_refs` or `value_refs` is the tuple of names and values live in the dict `values`.
    """

    can_get_set_state = True
    can_interpolate_inputs = False
    fixed_step = False
    rolls_back = False

    def __init__(self, name: str, variables: list[Variable],
                 feedthrough: dict[str, set[str]] | None = None):
        self.name, self.path, self.time = name, None, 0.0
        self.variables = {v.name: v for v in variables}
        by = lambda causality: [v.name for v in variables if v.causality == causality]
        self.inputs, self.outputs, self.parameters = by("input"), by("output"), by("parameter")
        self.feedthrough = feedthrough or {o: set() for o in self.outputs}
        self.values = {v.name: v.start for v in variables}
        self.calls: list[str] = []
        """Life-cycle calls and do_step(t, h) as ("do_step", t, h) tuples, in order."""

    def variable(self, name: str) -> Variable:
        try:
            return self.variables[name]
        except KeyError:
            raise UnknownVariableError(self.name, name, self.variables) from None

    def _update_outputs(self) -> None:
        """Recompute outputs from states and inputs (subclasses)."""

    def get(self, name: str):
        self.variable(name)
        self._update_outputs()
        return self.values[name]

    def set(self, name: str, value) -> None:
        self.variable(name)
        self.values[name] = value
        self.calls.append(("set", name, value))

    def real_refs(self, names):
        return tuple(self.variable(n).name for n in names)

    def get_reals(self, handle) -> list[float]:
        self._update_outputs()
        values = self.values
        return [values[n] for n in handle]

    def set_reals(self, handle, values) -> None:
        self.values.update(zip(handle, values))

    value_refs, get_values, set_values = real_refs, get_reals, set_reals

    def set_real_input_derivatives(self, handle, order, values) -> None:
        raise FmuError(self.name, "set_real_input_derivatives (cannot interpolate inputs)", self.time, 3)

    def setup(self, start_time, stop_time=None, tolerance=None):
        self.time = start_time
        self.calls.append("setup")

    def enter_initialization_mode(self):
        self.calls.append("enter")

    def exit_initialization_mode(self):
        self.calls.append("exit")

    def do_step(self, t: float, h: float) -> None:
        self.calls.append(("do_step", t, h))
        self._advance(t, h)
        self.time = t + h

    def _advance(self, t: float, h: float) -> None:
        """Advance states from t to t + h (subclasses)."""

    def get_state(self):
        return dict(self.values)

    def set_state(self, state) -> None:
        self.values = dict(state)

    def free_state(self, state) -> None:
        pass

    def terminate(self):
        self.calls.append("terminate")

    def free(self):
        self.calls.append("free")


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation over h under constant input: (e^{Ah}, int_0^h e^{As} ds B)."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * h)
    return E[:n, :n], E[:n, n:]


class LinearSlave(ToySlave):
    """x' = A x + B u, y = C x + D u; states are local variables x[0], x[1], ...

    The start value of each state can be set before initialization
    (`start_values`). Output i feeds through from input j when D[i, j] != 0.
    """

    def __init__(self, name: str, A, B, C, D, inputs: list[str], outputs: list[str],
                 x0=None):
        self.A, self.B, self.C, self.D = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, C, D))
        n = self.A.shape[0]
        self.states = [f"x[{i}]" for i in range(n)]
        x0 = np.zeros(n) if x0 is None else np.asarray(x0, float)
        variables = ([Variable(u, i, "Real", "input", start=0.0) for i, u in enumerate(inputs)]
                     + [Variable(y, 100 + i, "Real", "output", initial="calculated")
                        for i, y in enumerate(outputs)]
                     + [Variable(x, 200 + i, "Real", "local", initial="exact", start=float(x0[i]))
                        for i, x in enumerate(self.states)])
        feedthrough = {y: {u for j, u in enumerate(inputs) if self.D[i, j] != 0}
                       for i, y in enumerate(outputs)}
        super().__init__(name, variables, feedthrough)
        self._discrete: dict[float, tuple] = {}

    def _vector(self, names) -> np.ndarray:
        return np.array([self.values[n] for n in names], float)

    def _update_outputs(self) -> None:
        y = self.C @ self._vector(self.states) + self.D @ self._vector(self.inputs)
        self.values.update(zip(self.outputs, y.tolist()))

    def _advance(self, t: float, h: float) -> None:
        if h not in self._discrete:
            self._discrete[h] = zoh(self.A, self.B, h)
        Phi, Gamma = self._discrete[h]
        x = Phi @ self._vector(self.states) + Gamma @ self._vector(self.inputs)
        self.values.update(zip(self.states, x.tolist()))


class NanAfter(LinearSlave):
    """A LinearSlave whose first output is NaN from time `t_nan` [s] on."""

    def __init__(self, *args, t_nan: float, **kwargs):
        super().__init__(*args, **kwargs)
        self.t_nan = t_nan

    def _update_outputs(self) -> None:
        super()._update_outputs()
        if self.time >= self.t_nan:
            self.values[self.outputs[0]] = float("nan")


class RaiseAt(LinearSlave):
    """A LinearSlave whose do_step from time `t_fail` [s] on raises `error(self, t)`."""

    def __init__(self, *args, t_fail: float, error=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.t_fail = t_fail
        self.error = error or (lambda slave, t: FmuError(slave.name, "fmi2DoStep", t, 3))

    def do_step(self, t: float, h: float) -> None:
        if t >= self.t_fail - 1e-12:
            raise self.error(self, t)
        super().do_step(t, h)


class EchoSlave(ToySlave):
    """Outputs y0.. take the values of inputs u0.. at each step; costs next to nothing.

    Used to measure the master's own overhead per communication step.
    """

    def __init__(self, name: str, n: int = 1):
        self._pairs = [(f"y{i}", f"u{i}") for i in range(n)]
        super().__init__(name, [Variable(f"u{i}", i, "Real", "input", start=0.0) for i in range(n)]
                         + [Variable(f"y{i}", n + i, "Real", "output", start=0.0) for i in range(n)])

    def do_step(self, t: float, h: float) -> None:
        values = self.values
        for y, u in self._pairs:
            values[y] = values[u]


class Clock(ToySlave):
    """Output y = a + b t + c t^2 of its own time t [s]: a source whose every past point is exact."""

    def __init__(self, name: str, a=0.0, b=0.0, c=0.0):
        self.coefficients = (a, b, c)
        super().__init__(name, [Variable("y", 0, "Real", "output", start=a)])

    def _update_outputs(self) -> None:
        a, b, c = self.coefficients
        self.values["y"] = a + b * self.time + c * self.time ** 2


class InterpolatingIntegrator(LinearSlave):
    """x' = u, y = x, declaring canInterpolateInputs: over a step it integrates exactly
    u(t + s) = u + u' s + u'' s^2 / 2 from the value and the derivatives it was given."""

    can_interpolate_inputs = True

    def __init__(self, name: str):
        super().__init__(name, A=[[0.0]], B=[[1.0]], C=[[1.0]], D=[[0.0]], inputs=["u"], outputs=["y"])
        self.derivatives = {}
        self.received = []
        """(t, u, u', u'') at every do_step."""

    def set_real_input_derivatives(self, handle, order, values) -> None:
        self.derivatives[order] = list(values)

    def _advance(self, t: float, h: float) -> None:
        u, d1, d2 = self.values["u"], self.derivatives.get(1, [0.0])[0], self.derivatives.get(2, [0.0])[0]
        self.received.append((t, u, d1, d2))
        self.values["x[0]"] += u * h + d1 * h ** 2 / 2 + d2 * h ** 3 / 6
        self.derivatives.clear()  # as FMI 2.0 says: they hold for one step
