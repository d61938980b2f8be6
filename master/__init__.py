"""A generic FMI 2.0 and 3.0 co-simulation master, one concept per module.

It imports nothing of the application on top of it (`bridgelift`, its models and FMUs):
built-in model names reach it through a catalogue the application passes in, and the
application adds its own observers (`runner`'s `monitors=`).

- `slave`: the `Slave` protocol (what the master uses of a slave), variables and errors;
  `fmi2`, `fmi3`: FMI 2.0 and 3.0 slaves (`FmuSlave`, `Fmu3Slave`), siblings over `fmi`;
  `slaves.open_slave` choosing by the FMU's version and interface; `me`: Model Exchange
  FMUs over the same classes; `groups`, `integrators`: one or more ME FMUs integrated as one
  ODE between communication points (CVode or solve_ivp), and the monolithic reference of an
  all-ME scenario; `extraction`, `fmucheck`: unpacking an FMU file, and reading (leniently,
  the one way) and checking it.
- `algorithms`: connections and coupling algorithms (`Jacobi`, `GaussSeidel`), with input
  extrapolation of order 0, 1 or 2; `iterative`, `acceleration`: the iterative ones; `registry`: all by name;
  `loops`: algebraic loops solved by Newton, and initialization mode's exchange.
- `events`: timed events applied between steps.
- `execution`: the loop from start to stop (`Execution`); `timegrid`: time in integer ns ticks;
  `stepcontrol`, `indicators`, `discontinuity`: the error-controlled step, its error estimates
  and the slope test for jumps inside FMUs; `rollback`: saved states.
- `results`: the `RunResult`, observers (`CsvRecorder`) and the summary file; `resultsfile`:
  reading a results.csv back; `compare`: the difference between two of them.
- `monitors`: `DivergenceMonitor`, an observer that warns of a coupling going unstable.
- `scenario`: the checked scenario (`Scenario`, with its time grid); `rules`: one function per
  setting's rule; `loader`, `scenario_check`: reading and checking TOML scenario files, with an
  application's built-in models through a `catalogue.Catalogue`; `variant`: a loaded scenario
  with other settings and parameter values; `runner`: running one into a folder.
- `ssp`, `ssp_writer`, `ssp_reader`: SSP 1.0 archives: `export_ssp` writes a scenario as one,
  `load_ssp` reads one (ours or another tool's) into the same `Scenario`.
- `container`: `export_fmu` writes a scenario as one FMI 2.0 co-simulation FMU (FMPy's container FMU).
- `engine`: many runs on Dask (local cluster, scheduler, or serial); `interrupts`: SIGINT and
  SIGTERM ending a run at a communication point; `outputs`: output folders.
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
