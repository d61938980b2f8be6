"""The linear two-mass oscillator of the C FMUs Oscillator1 and Oscillator2 (fmus/c/), solved
exactly: z(t) = expm(A t) z0 for the coupled pair, and each FMU alone with constant inputs.

Mass 1 (m1) hangs on c1, d1 to the ground, mass 2 (m2) on c2, d2; c12, d12 couple them:
    F = c12 (x2 - x1) + d12 (v2 - v1)                       [N]
    x1' = v1,  v1' = (-c1 x1 - d1 v1 + F) / m1
    x2' = v2,  v2' = (-c2 x2 - d2 v2 - F) / m2
Not embedded in the FMUs (numpy, scipy): it is the tests' and the docs' exact answer.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm

__all__ = ["DEFAULTS", "PARAMETERS", "parameter_problems", "system_matrix", "analytic", "alone"]

#: Parameter defaults of both FMUs [kg, N/m, N s/m, m, m/s], as in their model descriptions.
DEFAULTS = {"m1": 1.0, "c1": 10.0, "d1": 0.1, "x1_0": 0.1, "v1_0": 0.0,
            "m2": 1.0, "c2": 10.0, "d2": 0.1, "c12": 100.0, "d12": 1.0, "x2_0": 0.0, "v2_0": 0.0}


#: Each FMU's parameters.
PARAMETERS = {"Oscillator1": ("m1", "c1", "d1", "x1_0", "v1_0"),
              "Oscillator2": ("m2", "c2", "d2", "c12", "d12", "x2_0", "v2_0")}


def parameter_problems(model: str, values) -> list[str]:
    """Why FMU `model` cannot run with parameter `values` [SI]: a mass not > 0 kg, a stiffness or
    damping < 0, a value not finite; one message per parameter, starting with its name."""
    problems = []
    for name in PARAMETERS.get(model, ()):
        if name not in values:
            continue
        x = values[name]
        if not np.isfinite(x):
            problems.append(f"{name}: {x!r}; expected a finite number")
        elif name.startswith("m") and x <= 0:
            problems.append(f"{name}: {x!r} kg; expected a mass > 0 kg")
        elif name[0] in "cd" and x < 0:
            unit = "N/m" if name[0] == "c" else "N s/m"
            problems.append(f"{name}: {x!r} {unit}; expected a {'stiffness' if name[0] == 'c' else 'damping'} >= 0")
    return problems


def _parameters(parameters) -> dict:
    unknown = set(parameters) - set(DEFAULTS)
    if unknown:
        raise KeyError(f"unknown oscillator parameter(s) {', '.join(sorted(unknown))}; "
                       f"known: {', '.join(DEFAULTS)}")
    return {**DEFAULTS, **parameters}


def system_matrix(**parameters) -> np.ndarray:
    """A [1/s, 1/s^2] of the coupled pair z' = A z, z = (x1, v1, x2, v2)."""
    p = _parameters(parameters)
    m1, c1, d1, m2, c2, d2, c12, d12 = (p[k] for k in ("m1", "c1", "d1", "m2", "c2", "d2", "c12", "d12"))
    return np.array([[0.0, 1.0, 0.0, 0.0],
                     [-(c1 + c12) / m1, -(d1 + d12) / m1, c12 / m1, d12 / m1],
                     [0.0, 0.0, 0.0, 1.0],
                     [c12 / m2, d12 / m2, -(c2 + c12) / m2, -(d2 + d12) / m2]])


def _affine(t, A, b, z0) -> np.ndarray:
    """z(t) [rows: times] of z' = A z + b, z(0) = z0, through the exponential of the
    augmented matrix [[A, b], [0, 0]]."""
    n = len(z0)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A, b
    t = np.atleast_1d(np.asarray(t, dtype=float))
    return (expm(t[:, None, None] * M) @ np.append(z0, 1.0))[:, :n]


def analytic(t, **parameters) -> dict:
    """x1, v1, x2, v2 [m, m/s] and F [N] of the coupled pair at times t [s] (from t = 0), for
    parameters (DEFAULTS' names) other than the defaults."""
    p = _parameters(parameters)
    z = _affine(t, system_matrix(**p), np.zeros(4), [p["x1_0"], p["v1_0"], p["x2_0"], p["v2_0"]])
    x1, v1, x2, v2 = z.T
    return {"x1": x1, "v1": v1, "x2": x2, "v2": v2,
            "F": p["c12"] * (x2 - x1) + p["d12"] * (v2 - v1)}


def alone(model: str, t, inputs: dict, **parameters) -> dict:
    """The outputs of one FMU on its own, `model` "Oscillator1" (inputs F [N]) or "Oscillator2"
    (inputs x1 [m], v1 [m/s]), its inputs held at the constants `inputs` (missing: 0), at
    times t [s] from 0."""
    p = _parameters(parameters)
    if model == "Oscillator1":
        known = ("F",)
        m, c, d, z0 = p["m1"], p["c1"], p["d1"], [p["x1_0"], p["v1_0"]]
        force = inputs.get("F", 0.0)
        A = [[0.0, 1.0], [-c / m, -d / m]]
    elif model == "Oscillator2":
        known = ("x1", "v1")
        m, z0 = p["m2"], [p["x2_0"], p["v2_0"]]
        x1, v1 = inputs.get("x1", 0.0), inputs.get("v1", 0.0)
        # v2' = (-c2 x2 - d2 v2 - c12 (x2 - x1) - d12 (v2 - v1)) / m2
        A = [[0.0, 1.0], [-(p["c2"] + p["c12"]) / m, -(p["d2"] + p["d12"]) / m]]
        force = p["c12"] * x1 + p["d12"] * v1
    else:
        raise KeyError(f"unknown oscillator FMU {model!r}; expected Oscillator1 or Oscillator2")
    if set(inputs) - set(known):
        raise KeyError(f"{model} has inputs {', '.join(known)}; got {', '.join(sorted(inputs))}")
    x, v = _affine(t, np.array(A), np.array([0.0, force / m]), np.array(z0, dtype=float)).T
    if model == "Oscillator1":
        return {"x1": x, "v1": v}
    return {"x2": x, "v2": v, "F": p["c12"] * (x - x1) + p["d12"] * (v - v1)}
