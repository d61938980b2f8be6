"""The coupling algorithms by name, and the input-extrapolation orders: one static list.

Add an algorithm by writing its class (a `algorithms.CouplingAlgorithm` subclass with a
`name`) and listing it here; nothing registers itself on import.
"""

from __future__ import annotations

from .algorithms import EXTRAPOLATION_ORDERS, CouplingAlgorithm, GaussSeidel, Jacobi
from .iterative import IterativeGaussSeidel, IterativeJacobi

ALGORITHMS: dict[str, type[CouplingAlgorithm]] = {
    cls.name: cls for cls in (Jacobi, GaussSeidel, IterativeJacobi, IterativeGaussSeidel)}
"""Coupling algorithms by name: jacobi, gauss-seidel, iterative-jacobi, iterative-gauss-seidel."""

__all__ = ["ALGORITHMS", "EXTRAPOLATION_ORDERS"]
