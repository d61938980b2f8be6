"""The HydraulicsReliefValve FMU: the Hydraulics FMU with a pressure-relief valve on the piston chamber.

Same inputs, outputs and parameters as `Hydraulics`, plus the valve's `p_set`, `K_v` and
`dp_open` (`bridgelift.hydraulics.relief_valve`). A thin shell; travels inside the FMU.
"""
from ..hydraulics import relief_valve
from .hydraulics_slave import Hydraulics


class HydraulicsReliefValve(Hydraulics):
    """FMI 2.0 co-simulation slave: the Hydraulics FMU with a relief valve returning oil to tank above p_set [Pa].

    The pump delivers Q1 [m^3/s]; the valve's flow Q_relief(p1) depends on the state p1, so it
    is evaluated at every stage of the internal integrator. Invalid valve parameters fail
    fmi2ExitInitializationMode with a message naming the parameter.
    """

    description = ("TMM-3M heavy mechanized bridge: lifting cylinder and piston-chamber pressure, "
                   "eqs. (11)-(15), (21), with a pressure-relief valve")
    PARAMETER_DESCRIPTIONS = {"Q1": "nominal pump flow into the piston chamber"}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = "HydraulicsReliefValve"
        for name in relief_valve.PARAMETERS:
            value, unit, description = relief_valve.DEFAULTS[name]
            self.add_parameter(name, value, unit, description)
