"""The HydraulicsVariableFlow FMU: the Hydraulics FMU with the pump flow Q1 following a profile in time.

Same inputs, outputs and parameters as `Hydraulics`, plus the profile's: `Q1_table` (String,
"t0 Q0; t1 Q1; ...") or the ramp-hold-ramp shortcut `t_ramp_up`, `t_hold`, `t_ramp_down`
with Q1 as its peak (`bridgelift.hydraulics.flow`). A thin shell; travels inside the FMU.
"""

from .hydraulics_slave import Hydraulics


class HydraulicsVariableFlow(Hydraulics):
    """FMI 2.0 co-simulation slave: the Hydraulics FMU with Q1(t) [m^3/s] from a table or ramp-hold-ramp shape.

    The profile is a known function of time, so it is evaluated at every stage time of the
    internal integrator, not held over the communication step like the inputs: only the
    coupling error through psi and psi_dot remains. A malformed table or shortcut fails
    fmi2ExitInitializationMode with a message naming the parameter.
    """

    description = ("TMM-3M heavy mechanized bridge: lifting cylinder and piston-chamber pressure, "
                   "eqs. (11)-(15), (21), with the pump flow Q1(t) following a profile")
    PARAMETER_DESCRIPTIONS = {
        "Q1": "peak pump flow of the ramp-hold-ramp shortcut (unused when Q1_table is given)",
    }

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = "HydraulicsVariableFlow"
        self.add_string_parameter(
            "Q1_table", "",
            "pump flow table 'time flow; time flow; ...' [s, m3/s], linear in between, end values "
            "held; when not empty it wins over Q1 and the ramp-hold-ramp shortcut")
        self.add_parameter("t_ramp_up", 0.0, "s", "shortcut: time for Q1 to rise from 0 at t = 0 "
                           "(0: full flow from the start)")
        self.add_parameter("t_hold", 0.0, "s", "shortcut: time Q1 is held after the ramp up "
                           "(0: to the end of the run)")
        self.add_parameter("t_ramp_down", 0.0, "s", "shortcut: time for Q1 to fall to 0 after "
                           "the hold (0: stops at once)")
