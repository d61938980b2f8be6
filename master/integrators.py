"""The ODE solvers of Model Exchange groups (groups.Group): FMPy's bundled CVode and scipy's solve_ivp.

Both offer what FMPy's ME loop (fmpy.simulation.simulateME) uses of its solver:
`step(t, t_next) -> (state event, roots found, time reached [s])`, which integrates until
`t_next` or the first root of the event indicators, and `reset(t)` after the states jumped.
The system they integrate (a groups.Group) has `nx`, `nz`, and the calls `set_time(t)`,
`get_x(address)`, `set_x(address)`, `get_dx(address)`, `get_z(address)`, `get_nominals(address)`
on C addresses of doubles, the form CVode hands out.
"""

from __future__ import annotations

import ctypes

import numpy as np
from fmpy.sundials import CVodeSolver

from .rules import SOLVERS

__all__ = ["SOLVERS", "DEFAULT_SOLVER", "DEFAULT_RTOL", "SolverFailure", "cvode", "ScipySolver", "solver"]
DEFAULT_SOLVER = "cvode"
DEFAULT_RTOL = 1e-6
"""Relative tolerance [1] of an ME instance or group that sets none."""


class SolverFailure(Exception):
    """The solver gave up; the message is its own."""


def _address(pointer) -> int:
    # A C address of the doubles CVode hands out (addressof: a seventh of ctypes.cast's cost).
    return ctypes.addressof(pointer.contents)


class _NoInput:
    """fmpy's CVodeSolver applies an input object in its root function; the system does that itself."""

    @staticmethod
    def apply(t):
        pass


class _CVode(CVodeSolver):
    """fmpy's CVodeSolver over a system, with callback errors kept and reported, not swallowed.

    An exception raised inside a ctypes callback would only be printed; here it is kept in
    `failure`, the callback returns -1 (CVode's unrecoverable failure) and `step` raises it.
    """

    failure: BaseException | None = None

    def f(self, t, y, ydot, user_data):
        try:
            return super().f(t, y, ydot, user_data)
        except Exception as e:  # raised again by step
            self.failure = e
            return -1

    def g(self, t, y, gout, user_data):
        try:
            return super().g(t, y, gout, user_data)
        except Exception as e:  # raised again by step
            self.failure = e
            return -1

    def step(self, t, t_next):
        try:
            result = super().step(t, t_next)
        except (RuntimeError, TypeError) as e:  # TypeError: fmpy formats a missing error_info
            if self.failure is not None:
                raise self.failure
            raise SolverFailure(str(e)) from None
        if self.failure is not None:
            raise self.failure
        return result


def cvode(system, start: float, rtol: float, max_step: float) -> CVodeSolver:
    """FMPy's CVode (BDF, dense Newton) on `system` from `start` [s], as simulate_fmu configures it."""
    return _CVode(nx=system.nx, nz=system.nz,
                  get_x=lambda p, n: system.get_x(_address(p)),
                  set_x=lambda p, n: system.set_x(_address(p)),
                  get_dx=lambda p, n: system.get_dx(_address(p)),
                  get_z=lambda p, n: system.get_z(_address(p)),
                  get_nominals=lambda p, n: system.get_nominals(_address(p)),
                  set_time=system.set_time, input=_NoInput(), startTime=start,
                  maxStep=max_step, relativeTolerance=rtol)


class ScipySolver:
    """scipy.integrate.solve_ivp with `method` on `system`, event indicators as terminal events.

    Each `step` is one solve_ivp call from the current states, so there is nothing to reset.
    """

    def __init__(self, system, method: str, rtol: float, max_step: float):
        # Lazy: scipy.integrate is slow to import and only this solver needs it.
        from scipy.integrate import solve_ivp
        self.solve_ivp, self.system, self.method, self.rtol = solve_ivp, system, method, rtol
        self.max_step = max_step
        self._z_at = None
        self.events = [self._indicator(i) for i in range(system.nz)]

    def _indicator(self, i):
        def z(t, x):
            return self._z(t, x)[i]
        z.terminal = True
        return z

    def _z(self, t, x):
        key = (t, x.tobytes())
        if self._z_at is None or self._z_at[0] != key:
            self._load(t, x)
            z = np.empty(self.system.nz)
            self.system.get_z(z.ctypes.data)
            self._z_at = (key, z)
        return self._z_at[1]

    def _load(self, t, x):
        self.system.set_time(t)
        if self.system.nx:
            x = np.ascontiguousarray(x, dtype=float)
            self.system.set_x(x.ctypes.data)

    def _f(self, t, x):
        self._load(t, x)
        dx = np.zeros(max(self.system.nx, 1))
        if self.system.nx:
            self.system.get_dx(dx.ctypes.data)
        return dx

    def states(self) -> np.ndarray:
        """The system's continuous states (one dummy 0 when it has none: solve_ivp needs one)."""
        x = np.zeros(max(self.system.nx, 1))
        if self.system.nx:
            self.system.get_x(x.ctypes.data)
        return x

    def step(self, t, t_next):
        """Integrate from t to t_next [s] or the first root of an event indicator."""
        # The indicators remembered at (t, x) are stale once inputs or discrete states changed
        # between steps (an event iteration keeps t and x): the cache serves one solve_ivp call.
        self._z_at = None
        x = self.states()
        nominals = np.ones_like(x)
        if self.system.nx:
            self.system.get_nominals(nominals.ctypes.data)
        z0 = self._z(t, x).copy() if self.events else None
        sol = self.solve_ivp(self._f, (t, t_next), x, method=self.method, rtol=self.rtol,
                             atol=self.rtol * np.abs(nominals), max_step=self.max_step,
                             events=self.events or None, dense_output=bool(self.events))
        if sol.status < 0:
            raise SolverFailure(f"solve_ivp ({self.method}): {sol.message}")
        if sol.status == 1:
            hits = [(te[0], i) for i, te in enumerate(sol.t_events) if len(te)]
            time, first = min(hits)
            roots = np.zeros(self.system.nz, dtype=np.int32)
            for te, i in hits:
                roots[i] = te == time
            time, y = self._past_root(sol.sol, time, t_next, first, z0[first])
            self._load(time, y)
            return True, roots, time
        self._load(sol.t[-1], sol.y[:, -1])
        return False, None, sol.t[-1]

    def _past_root(self, dense, time, t_next, i, before):
        """(time, states) just past the root of indicator i at `time` [s], where its sign is no
        longer `before`'s: solve_ivp locates the root on either side, and the FMU handles the
        event only once the indicator has changed sign (CVode returns the far side itself)."""
        t, delta = time, 1e-15 * max(1.0, abs(time))
        for _ in range(40):
            y = dense(t)
            if np.sign(self._z(t, y)[i]) != np.sign(before) or t >= t_next:
                break
            t, delta = min(time + delta, t_next), delta * 4
        return t, y

    def reset(self, time):
        """Nothing to reset: each step starts afresh."""


def solver(name: str, system, start: float, rtol: float, max_step: float):
    """The solver `name` (SOLVERS) on `system` from `start` [s] at relative tolerance `rtol`."""
    if name == "cvode":
        return cvode(system, start, rtol, max_step)
    return ScipySolver(system, name, rtol, max_step)
