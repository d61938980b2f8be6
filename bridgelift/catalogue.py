"""The bridge's built-in models (fmus/) as a `master.catalogue.Catalogue`: `BUILTIN`.

Pass it to the scenario readers (`loader.load(path, catalogue=BUILTIN)`) so that a scenario
may name `Mechanics`, `Hydraulics`, ... instead of .fmu files, built on first use.
"""
from __future__ import annotations

from pathlib import Path

from bridgelift.fmus import build
from bridgelift.fmus.checks import check_parameters

#: Parameters every built-in FMU has for its own integrator: each instance may set its own.
SOLVER_PARAMETERS = frozenset({"rtol", "atol"})


class BuiltinModels:
    """The models of fmus.build, built into a cache folder, checked by fmus.checks."""

    names = tuple(build.BUILTIN)

    def fmu(self, name: str, fmu_dir: Path | None = None, fmi_version: int | None = None) -> Path:
        """The model's .fmu in `fmu_dir` (default: the user cache folder), built when stale."""
        return build.ensure_built(name, self.folder(fmu_dir), fmi_version or 2)

    def folder(self, fmu_dir: Path | None = None) -> Path:
        """`fmu_dir`, else the user cache folder of built FMUs."""
        return Path(fmu_dir) if fmu_dir is not None else build.default_cache_dir()

    def knows(self, model_name: str) -> bool:
        """True for the model names of fmus.build."""
        return model_name in build.BUILTIN

    def parameter_problems(self, model_name: str, values) -> list[str]:
        """The values [SI] the model would refuse when initialization ends (a bad Q1_table, a
        mass of zero, a negative tolerance ...): the FMUs' own check."""
        try:
            check_parameters(model_name, dict(values))
        except KeyError:
            return []  # another FMU of the same model name, without our parameters
        except ValueError as err:
            return [str(p) for p in getattr(err, "problems", [str(err)])]
        return []

    def needs_inputs_driven(self, model_name: str) -> bool:
        """The built-in models need every input driven, as the monolithic reference drives them."""
        return self.knows(model_name)

    def shared_parameters(self, model_a: str, model_b: str, common: set[str]) -> set[str]:
        """Connected built-in models share their geometry and initial angle: every common
        parameter but the integrators' own tolerances."""
        if not (self.knows(model_a) and self.knows(model_b)):
            return set()
        return set(common) - SOLVER_PARAMETERS


#: The bridge's catalogue, for `catalogue=` of the scenario readers.
BUILTIN = BuiltinModels()
