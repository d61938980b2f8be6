"""The parameter checks of the built-in models, by model name: one path for the FMUs (when
initialization ends) and the scenario check (before anything runs or is written).

Standard library only: this code runs inside the FMUs.
"""
from .. import parameters
from ..hydraulics import models
from ..mechanics import multibody

#: FMU model name -> check(p) raising ValueError naming a parameter the model cannot use.
CHECKS = {"Mechanics": multibody.check, **{name: m.check for name, m in models.MODELS.items()}}


def check_parameters(model_name, p):
    """Raise ValueError naming the first parameter of `p` [SI] that the built-in model
    `model_name` cannot use, its integrator's tolerances rtol and atol (> 0) included."""
    parameters.check_limits(p, positive=("rtol", "atol"))
    check = CHECKS.get(model_name)
    if check is not None:
        check(p)
