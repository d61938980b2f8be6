"""Opening an FMU as the slave its FMI version needs."""

from __future__ import annotations

from pathlib import Path

from .fmi import FmiSlave, read_model_description
from .fmi2 import FmuSlave
from .fmi3 import Fmu3Slave, fmi_version


def open_slave(path: str | Path, instance_name: str) -> FmiSlave:
    """An `fmi2.FmuSlave` (FMI 2.0) or `fmi3.Fmu3Slave` (FMI 3.0) for the FMU at `path`, by its fmiVersion."""
    md = read_model_description(path)  # read once, for the choice and the slave
    cls = Fmu3Slave if fmi_version(md) == 3 else FmuSlave
    return cls(path, instance_name, model_description=md)
