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
    """Raise ValueError (parameters.ParameterErrors, one message per parameter) naming the
    parameters of `p` [SI] that the built-in model `model_name` cannot use, its integrator's
    tolerances rtol and atol (> 0) included."""
    problems = []
    for check in (lambda q: parameters.check_limits(q, positive=("rtol", "atol")), CHECKS.get(model_name)):
        try:
            if check is not None:
                check(p)
        except ValueError as err:
            problems += getattr(err, "problems", [str(err)])
    if problems:
        raise parameters.ParameterErrors(problems)
