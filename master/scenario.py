"""The scenario as the master runs it: `Scenario`, its `Instance`s, and `ScenarioError`.

A Scenario is what the readers return once every check passed: `loader.load` (TOML files,
docs/scenarios.md) and `ssp_reader.load_ssp` (SSP 1.0). It carries its communication points
as one `grid` (timegrid.TimeGrid), built when the Scenario is made and rebuilt with it by
`variant` when start, step or stop change.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from .algorithms import Connection
from .registry import ALGORITHMS
from .iterative import IterativeCoupling
from .stepcontrol import StepControl
from . import rules
from .rules import cut
from .timegrid import TimeGrid

#: Longest problem line [characters]: a safety net for whatever a message echoes.
PROBLEM_LENGTH = 500

ITERATION_KEYS = ("iteration_tolerance", "max_iterations", "acceleration")
"""[simulation] settings of the iterative algorithms (master/iterative.py); others ignore them."""
STEP_CONTROL_KEYS = ("tolerance", "step_min", "step_max", "error_indicator", "power_bond", "check_every")
"""[simulation] settings of the error-controlled step (master/stepcontrol.py)."""


class ScenarioError(Exception):
    """A scenario file that cannot be run; `problems` lists every reason, each naming the key."""

    def __init__(self, path, problems):
        self.path = Path(path)
        self.problems = [cut(str(p), PROBLEM_LENGTH) for p in problems]
        lines = "\n".join(f"  - {p}" for p in self.problems)
        n = len(self.problems)
        super().__init__(f"{self.path}: {n} problem{'s' if n != 1 else ''}:\n{lines}")


@dataclass
class Instance:
    """One FMU instance of a scenario: its name, .fmu file, model description and values to set."""

    name: str
    fmu: Path
    model_description: object
    parameters: dict = field(default_factory=dict)
    start: dict = field(default_factory=dict)
    interface: str | None = None
    """"model-exchange" or "co-simulation" as the file says; None: co-simulation if the FMU offers it."""
    solver: str | None = None
    """An ME instance's solver (master/integrators.py SOLVERS; None: cvode)."""
    rtol: float | None = None
    """An ME instance's relative tolerance [1] (None: integrators.DEFAULT_RTOL)."""

    @property
    def model_exchange(self) -> bool:
        """True if the master integrates this instance through Model Exchange (master/groups.py)."""
        if self.interface is not None:
            return self.interface == "model-exchange"
        return self.model_description.coSimulation is None

    @cached_property
    def variables(self):
        """Model variables by name."""
        return {v.name: v for v in self.model_description.modelVariables}

    @property
    def fixed_step(self) -> bool:
        """True if the FMU cannot change its communication step (canHandleVariableCommunicationStepSize false)."""
        if self.model_exchange:
            return False  # the master integrates it, at any step
        return not self.model_description.coSimulation.canHandleVariableCommunicationStepSize


@dataclass
class GroupSpec:
    """A strongly coupled group of ME instances ([[groups]]): integrated as one ODE (master/groups.py)."""

    name: str
    instances: list
    solver: str | None = None
    """master/integrators.py SOLVERS; None: cvode."""
    rtol: float | None = None
    """Relative tolerance [1]; None: integrators.DEFAULT_RTOL."""
    lone: bool = False
    """A lone ME instance (a group of one under its own name, its variables unprefixed)."""


@dataclass
class Scenario:
    """A validated scenario: instances, connections, settings [s], recorded variables and events."""

    path: Path
    description: str
    instances: dict
    connections: list  # of (src_instance, src_variable, dst_instance, dst_variable)
    algorithm: str
    step: float
    start: float
    stop: float
    order: list | None
    record: list  # of (instance, variable)
    events: list  # of (time, instance, variable, value)
    extrapolation: int = 0  # global input-extrapolation order
    extrapolation_given: bool = True  # by the user (file, command line, API, a connection): see run_extrapolation
    connection_extrapolation: dict = field(default_factory=dict)  # connection tuple -> own order
    iteration_tolerance: float | None = None  # the iterative algorithms' settings (None: their default)
    max_iterations: int | None = None
    acceleration: str | None = None
    substeps: dict = field(default_factory=dict)  # instance -> sub-steps per communication step
    connection_nominal: dict = field(default_factory=dict)  # connection tuple -> indicator scale
    tolerance: float | None = None  # error-controlled step when set (master/stepcontrol.py)
    step_min: float | None = None
    step_max: float | None = None
    error_indicator: str = "doubling"
    power_bond: tuple | None = None  # ((instance, work output), (instance, work output))
    check_every: int = 1  # step doubling on every n-th step only
    warnings: list = field(default_factory=list)  # what the check noticed but allows (an unconnected input)
    catalogue: object = None  # the master.catalogue.Catalogue it was loaded with (variant checks with it)
    groups: list = field(default_factory=list)  # of GroupSpec: strongly coupled ME instances
    grid: TimeGrid = field(init=False, repr=False, compare=False)
    """The communication points from start to stop, in 1 ns ticks."""

    def __post_init__(self):
        self.grid = TimeGrid.from_seconds(self.start, self.step, self.stop)

    def fixed_step_instances(self) -> list[str]:
        """Names of the instances that cannot change their communication step."""
        return [n for n, i in self.instances.items() if i.fixed_step]

    def master_connections(self) -> list:
        """The connections as the master's `Connection`s, each with its own extrapolation order, as
        the file names them (`slaves.master_connections`: as the slaves of a run with groups name them)."""
        return [Connection(*c, self.connection_extrapolation.get(c), self.connection_nominal.get(c))
                for c in self.connections]

    def run_extrapolation(self) -> tuple[int, str | None]:
        """The global extrapolation order the run uses and, when the rule chose it, why
        (rules.run_extrapolation: 2 with a tolerance and no order given)."""
        return rules.run_extrapolation(self.extrapolation, self.extrapolation_given, self.tolerance)

    def step_control(self):
        """The run's stepcontrol.StepControl, or None for a fixed step."""
        if self.tolerance is None:
            return None
        return StepControl(self.tolerance, self.step_min, self.step_max, self.error_indicator,
                           self.power_bond, self.check_every)

    def algorithm_options(self) -> dict:
        """Keyword arguments of the algorithm: `substeps`, and the iteration settings that are set
        (every algorithm solves algebraic loops to the tolerance; acceleration is the iterative ones')."""
        options = {"substeps": dict(self.substeps)} if self.substeps else {}
        keys = ITERATION_KEYS if issubclass(ALGORITHMS[self.algorithm], IterativeCoupling) else \
            ("iteration_tolerance", "max_iterations")
        options.update({k: getattr(self, k) for k in keys if getattr(self, k) is not None})
        return options
