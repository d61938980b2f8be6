"""Table 1 of the paper and its initial conditions, with SI units, and the FMUs' working defaults.

`TABLE1` and `ALL` are the paper's values, printed typos included. `DEFAULTS`, the values
the FMUs declare as their start values, read three of them with their lost exponents
(`READINGS`), as `scenarios/tmm3m_lift.toml` does, so that a tool running the FMUs as
they are gets the lift the paper describes (docs/model.md says why each reading).
"""
from math import isfinite
from typing import Dict, NamedTuple


class Parameter(NamedTuple):
    """One model parameter: its name in the paper, value [SI], unit and meaning."""

    name: str
    value: float
    unit: str
    description: str


def _table(*rows):
    return {r[0]: Parameter(*r) for r in rows}


#: Table 1 verbatim (ASCII names), plus standard gravity, which the paper uses but does not list.
TABLE1: Dict[str, Parameter] = _table(
    ("e", 2.24, "m", "distance from G2 to the rear outriggers"),
    ("f", 5.62, "m", "distance from G2 to the front axle"),
    ("n1", 5.36, "m", "EG2: hinge E to chassis centre of mass G2"),
    ("n2", 3.83, "m", "CG2: cylinder base C to chassis centre of mass G2"),
    ("n3", 0.51, "m", "ED: hinge E to cylinder rod end D"),
    ("n4", 2.8, "m", "EGs: hinge E to bridge-block centre of mass Gs"),
    ("n5", 1.56, "m", "EC: hinge E to cylinder base C (eq. 6 only)"),
    ("b1", 500.0, "N.s/m", "front tyre damping"),
    ("b2", 24000.0, "N.s/m", "front suspension damping"),
    ("b3", 200.0, "N.s/m", "rear outrigger damping"),
    ("k1", 800000.0, "N/m", "front tyre stiffness"),
    ("k2", 295000.0, "N/m", "front suspension stiffness"),
    ("k3", 107.0, "N/m", "rear outrigger stiffness (as printed; a lost exponent, see docs/model.md)"),
    ("alpha1", 0.052, "rad", "angle EG2L"),
    ("alpha2", 0.054, "rad", "angle CG2L"),
    ("alpha3", 0.3053, "rad", "angle DEGs"),
    ("alpha4", 0.1483, "rad", "angle CEG2 (eq. 6 only)"),
    ("m1", 910.0, "kg", "unsprung front-axle mass"),
    ("m2", 8390.0, "kg", "sprung chassis mass"),
    ("m_s", 7800.0, "kg", "bridge-span block mass"),
    ("J2", 39252.0, "kg.m2", "chassis pitch moment of inertia about G2"),
    ("J_s", 24558.0, "kg.m2", "bridge-span block moment of inertia"),
    ("E_o", 1.69e9, "Pa", "bulk modulus of the oil"),
    ("V01", 0.00064, "m3", "dead volume of the piston chamber"),
    ("A1", 0.0128, "m2", "piston area"),
    ("A2", 0.007, "m2", "annulus (rod-side) area"),
    ("p2", 3.0e6, "Pa", "rod-chamber pressure (constant)"),
    ("f_v", 240000.0, "N.s/m", "viscous friction coefficient of the piston"),
    ("x0", 0.15, "m", "initial piston distance from the cylinder tail"),
    ("Q1", 1.33e-5, "m3/s", "oil flow into the piston chamber"),
    ("g", 9.81, "m/s2", "gravitational acceleration"),
)

#: Initial conditions of the paper (Section 2.2.6); all initial rates are zero.
INITIAL: Dict[str, Parameter] = _table(
    ("q_0", 0.0, "m", "initial front-axle displacement"),
    ("y_0", 0.0, "m", "initial chassis displacement"),
    ("phi_0", 0.0, "rad", "initial chassis pitch"),
    ("psi_0", 2.512, "rad", "initial bridge-block angle (144 deg)"),
    ("p1_0", 12.5e6, "Pa", "initial piston-chamber pressure"),
)

ALL: Dict[str, Parameter] = {**TABLE1, **INITIAL}

#: The values of Table 1 read with a lost exponent (those of scenarios/tmm3m_lift.toml).
READINGS: Dict[str, Parameter] = _table(
    ("b3", 2.0e4, "N.s/m", "rear outrigger damping (Table 1 prints 200, see docs/model.md)"),
    ("k3", 1.0e6, "N/m", "rear outrigger stiffness (Table 1 prints 107, see docs/model.md)"),
    ("Q1", 4.6e-4, "m3/s", "oil flow into the piston chamber (Table 1 prints 1.33e-5, see docs/model.md)"),
)

#: The FMUs' defaults: Table 1 and the initial conditions with READINGS, the working lift.
DEFAULTS: Dict[str, Parameter] = {**ALL, **READINGS}


def values(names=None) -> Dict[str, float]:
    """Default values [SI] of the named parameters (all of Table 1 and the initial conditions when None)."""
    names = ALL if names is None else names
    return {n: ALL[n].value for n in names}


def defaults(names=None) -> Dict[str, float]:
    """The FMUs' default values [SI] of the named parameters (all of DEFAULTS when None)."""
    names = DEFAULTS if names is None else names
    return {n: DEFAULTS[n].value for n in names}


class ParameterErrors(ValueError):
    """Parameter values a model cannot use: `problems` has one message per parameter, each
    starting with its name."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


def check_limits(p, positive=(), non_negative=(), finite=(), units=None) -> None:
    """Raise ParameterErrors naming every parameter of `p` [SI] outside what the model can use:
    the `positive` ones must be finite and > 0, the `non_negative` ones finite and >= 0, the
    `finite` ones finite (a mass of zero divides by zero, a negative stiffness pushes).
    `units` (name -> unit) names the units of parameters that are not in `ALL`."""
    problems = []
    for names, test, expected in ((positive, lambda x: x > 0.0, "a finite value > 0"),
                                  (non_negative, lambda x: x >= 0.0, "a finite value >= 0"),
                                  (finite, lambda x: True, "a finite value")):
        for name in names:
            value = p[name]
            if not (isfinite(value) and test(value)):
                unit = (units or {}).get(name) or (ALL[name].unit if name in ALL else "1")
                problems.append(f"{name}: expected {expected} [{unit}], got {value!r}")
    if problems:
        raise ParameterErrors(problems)
