"""A general FMI 2.0 and 3.0 co-simulation master, one concept per module.

- `slave`: the `Slave` protocol (what the master uses of a slave), variables and errors;
  `fmi2`, `fmi3`: FMI 2.0 and 3.0 slaves (`FmuSlave`, `Fmu3Slave`), siblings over `fmi`;
  `slaves.open_slave` choosing by the FMU's version.
- `algorithms`: connections and coupling algorithms (`Jacobi`, `GaussSeidel`), with input
  extrapolation of order 0, 1 or 2; `iterative`: the iterative ones; `registry`: all by name.
- `events`: timed events applied between steps.
- `execution`: the loop from start to stop (`Execution`); `timegrid`: time in integer ns ticks;
  `stepcontrol`, `indicators`: the error-controlled step; `rollback`: saved states.
- `results`: the `RunResult`, observers (`CsvRecorder`) and the summary file.
- `monitors`: observers that warn: `DivergenceMonitor` (a coupling going unstable) and
  `RegionMonitor` (the bridge model outside its physics).
- `scenario`: loading and checking TOML scenario files; `runner`: running one into a folder;
  `plots`: the figures; `cli`: the `bridgelift` command.
- `monolithic`: a bridge scenario as one ODE system (`bridgelift reference`); `study`:
  coupling-error studies against it (`bridgelift study`); `fidelity`: docs/fidelity.md.
- `ssp`: SSP 1.0 archives: `export_ssp` writes a scenario as one, `load_ssp` reads one (ours
  or another tool's) into the same `Scenario`.
- `variant`: a loaded scenario with other settings and parameter values (`bridgelift.simulate`);
  `engine`: many runs on Dask (local cluster, scheduler, or serial); `sweep`, `metrics`,
  `sweep_plots`: `bridgelift sweep`.
"""

from .algorithms import Connection, CouplingAlgorithm, GaussSeidel, Jacobi
from .registry import ALGORITHMS
from .events import Event
from .execution import Execution
from .iterative import IterativeGaussSeidel, IterativeJacobi
from .results import CsvRecorder, Observer, RunResult, write_summary
from .slave import ConfigurationError, FmuError, UnknownVariableError, Variable
from .fmi2 import FmuSlave
from .fmi3 import Fmu3Slave
from .slaves import open_slave
from .timegrid import NonFiniteError, TimeGrid

__all__ = [
    "ALGORITHMS", "Connection", "CouplingAlgorithm", "GaussSeidel", "Jacobi",
    "IterativeGaussSeidel", "IterativeJacobi",
    "Event", "Execution", "NonFiniteError", "TimeGrid",
    "CsvRecorder", "Observer", "RunResult", "write_summary",
    "ConfigurationError", "FmuError", "FmuSlave", "UnknownVariableError", "Variable",
    "Fmu3Slave", "open_slave",
]
