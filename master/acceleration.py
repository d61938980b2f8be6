"""Acceleration of coupling iterations: what the next iterate is, given the last one and its image.

An iterative coupling algorithm (master/iterative.py) solves the fixed point x = G(x) of one
communication step, where x are the interface values at the step's end that the slaves are
given and G(x) what they return after stepping with them. An acceleration turns (x_k, G(x_k))
into x_{k+1}; it works on scaled values (each divided by its scale, so that all are of order 1).
The contract, as in preCICE's `Acceleration`:

- `start_step()` when a communication step begins (its first iterate is the predictor);
- `next(x, g)` with the iterate `x` and `g = G(x)` (numpy arrays): the next iterate;
- `converged()` when the step is accepted (IQN-ILS keeps its columns for the next steps).

Registered by name in `ACCELERATIONS`.
"""
from __future__ import annotations

from collections import deque

import numpy as np

INITIAL_RELAXATION = 0.5
"""Under-relaxation of the very first iteration, before any secant information exists."""


class NoAcceleration:
    """Plain fixed-point iteration: x_{k+1} = G(x_k)."""

    name = "none"

    def start_step(self) -> None:
        """A new communication step begins."""

    def next(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        """The next iterate after x, whose image is g."""
        return g

    def converged(self) -> None:
        """The step was accepted."""


class Aitken(NoAcceleration):
    """Aitken's dynamic relaxation: x_{k+1} = x_k + omega_k r_k, r_k = G(x_k) - x_k, with
    omega_k = -omega_{k-1} r_{k-1}.(r_k - r_{k-1}) / |r_k - r_{k-1}|^2 (Kuttler and Wall 2008).

    The relaxation of a step's first iteration is the last one of the step before, which for
    a slowly changing coupling is already close to the best one.
    """

    name = "aitken"

    def __init__(self, initial_relaxation: float = INITIAL_RELAXATION):
        self.omega = initial_relaxation
        self._r: np.ndarray | None = None

    def start_step(self) -> None:
        self._r = None

    def next(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        r = g - x
        if self._r is not None:
            dr = r - self._r
            denominator = float(dr @ dr)
            if denominator > 0.0:
                self.omega = -self.omega * float(self._r @ dr) / denominator
        self._r = r
        return x + self.omega * r


class IQNILS(NoAcceleration):
    """Interface quasi-Newton with an inverse Jacobian from a least-squares fit (IQN-ILS).

    From the differences V of residuals r = G(x) - x and W of images G(x) between iterates,
    of this step and of the last `reused_steps` accepted steps, it takes
    x_{k+1} = G(x_k) + W alpha with alpha the least-squares solution of V alpha = -r_k
    (Degroote et al. 2009; preCICE's IQN-ILS). The values are scaled (module docstring), so
    that no unit dominates V. Columns are taken newest first, and one whose part orthogonal
    to those already taken (its R diagonal in a QR decomposition of V) is below `FILTER` of
    its own norm is nearly a combination of them: it is deleted, together with its column of
    W, also from the reused steps (the QR2 filter of Haelterman et al. 2016, as in preCICE).
    Relative to its own norm, so that the small differences of a step's last iterates are
    kept next to the large ones of earlier steps; columns below `NOISE` are rounding noise
    and deleted too. Without any column the iterate is under-relaxed by `initial_relaxation`.
    """

    name = "iqn-ils"
    FILTER = 1e-4
    """Least part of a column orthogonal to the newer ones, relative to its norm, kept [1]."""
    NOISE = 1e-13
    """Norm of a column of scaled values below which it is rounding noise [1]."""

    def __init__(self, reused_steps: int = 2, initial_relaxation: float = INITIAL_RELAXATION):
        self.initial_relaxation = initial_relaxation
        self.past: deque = deque(maxlen=reused_steps)
        self.V: list[np.ndarray] = []
        self.W: list[np.ndarray] = []
        self._r = self._g = None

    def start_step(self) -> None:
        self.V, self.W = [], []
        self._r = self._g = None

    def next(self, x: np.ndarray, g: np.ndarray) -> np.ndarray:
        r = g - x
        if self._r is not None:
            self.V.insert(0, r - self._r)
            self.W.insert(0, g - self._g)
        self._r, self._g = r, g
        self._filter()
        V = self.V + [v for vs, _ in self.past for v in vs]
        W = self.W + [w for _, ws in self.past for w in ws]
        if not V:
            return x + self.initial_relaxation * r
        alpha = np.linalg.lstsq(np.column_stack(V), -r, rcond=None)[0]
        return g + np.column_stack(W) @ alpha

    def _filter(self) -> None:
        """Delete, newest first, the columns the QR2 filter leaves out, from this step and the reused ones."""
        groups = [(self.V, self.W)] + list(self.past)
        kept = set(_independent([v for vs, _ in groups for v in vs], self.FILTER, self.NOISE))
        k = 0
        for vs, ws in groups:
            keep = [j for j in range(len(vs)) if k + j in kept]
            k += len(vs)
            vs[:] = [vs[j] for j in keep]
            ws[:] = [ws[j] for j in keep]
        self.past = deque((p for p in self.past if p[0]), maxlen=self.past.maxlen)

    def converged(self) -> None:
        if self.V:
            self.past.appendleft((self.V, self.W))


def _independent(columns: list[np.ndarray], tolerance: float, noise: float) -> list[int]:
    """Indices of the columns kept by modified Gram-Schmidt in their order: each of norm above
    `noise` whose part orthogonal to the kept ones is more than `tolerance` of its own norm."""
    basis, kept = [], []
    for i, c in enumerate(columns):
        norm = float(np.linalg.norm(c))
        if norm <= noise:
            continue
        v = c.copy()
        for q in basis:
            v -= (q @ v) * q
        rest = float(np.linalg.norm(v))
        if rest > tolerance * norm:
            basis.append(v / rest)
            kept.append(i)
    return kept


ACCELERATIONS = {"none": NoAcceleration, "aitken": Aitken, "iqn-ils": IQNILS}
