"""The models an application builds in, as the scenario readers see them: a `Catalogue`.

The master knows FMU files only. An application that ships its own models (the bridge's
`bridgelift.catalogue.BUILTIN`) passes a catalogue to `loader.load` and `ssp_reader.load_ssp`:
a scenario may then name a model instead of a file, and the checks that only the models'
authors can make (parameter limits, inputs that must be driven, parameters that connected
models share) are made when the scenario is loaded, not when the run starts.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol


class Catalogue(Protocol):
    """Built-in models by name: where their FMUs are, and what their parameters must be."""

    names: Sequence[str]
    """The model names a scenario's `fmu` key may give instead of a path."""

    def fmu(self, name: str, fmu_dir: Path | None = None, fmi_version: int | None = None) -> Path:
        """The .fmu of model `name` as FMI `fmi_version` (2 or 3; None: the catalogue's
        default), built into `fmu_dir` (None: the catalogue's own folder) when missing or stale.
        Raises OSError when it cannot be built or stored there."""

    def folder(self, fmu_dir: Path | None = None) -> Path:
        """The folder `fmu` builds into for `fmu_dir` (for a message when it cannot)."""

    def knows(self, model_name: str) -> bool:
        """True if `model_name` (a model description's modelName) is one of the catalogue's models."""

    def parameter_problems(self, model_name: str, values: Mapping[str, object]) -> list[str]:
        """Why model `model_name` cannot run with parameter `values` [SI] (every parameter, the
        defaults included), one message per parameter, each starting with its name; [] if it can."""

    def needs_inputs_driven(self, model_name: str) -> bool:
        """True if every input of `model_name` must be connected or set: the model has no
        meaningful value to hold an input at."""

    def shared_parameters(self, model_a: str, model_b: str, common: set[str]) -> set[str]:
        """Of the parameter names `common` to models `model_a` and `model_b`, those that two
        connected instances must set to the same value (they describe the same physical part)."""
