"""The bridge's built-in models (fmus/) as a `master.catalogue.Catalogue`: `BUILTIN`.

Pass it to the scenario readers (`loader.load(path, catalogue=BUILTIN)`) so that a scenario
may name `Mechanics`, `Hydraulics`, ... instead of .fmu files, built on first use. It also
knows the two-mass oscillator's C FMUs `Oscillator1` and `Oscillator2` (fmus/cbuild.py), an
example that is not the bridge.
"""
from __future__ import annotations

from pathlib import Path

from bridgelift.fmus import build, cbuild, oscillator
from bridgelift.fmus.checks import check_parameters

#: Parameters every built-in FMU has for its own integrator: each instance may set its own.
SOLVER_PARAMETERS = frozenset({"rtol", "atol"})


class BuiltinModels:
    """The models of fmus.build (pythonfmu) and fmus.cbuild (C), built into a cache folder,
    checked by fmus.checks and fmus.oscillator."""

    names = tuple(build.BUILTIN) + cbuild.C_FMUS

    def fmu(self, name: str, fmu_dir: Path | None = None, fmi_version: int | None = None) -> Path:
        """The model's .fmu in `fmu_dir` (default: the user cache folder), built when stale."""
        if name in cbuild.C_FMUS:
            if fmi_version not in (None, 2):
                raise cbuild.BuildError(f"{name} is an FMI 2.0 FMU only; fmi_version {fmi_version} "
                                        f"is not built for it")
            return cbuild.ensure_built(name, self.folder(fmu_dir))
        return build.ensure_built(name, self.folder(fmu_dir), fmi_version or 2)

    def folder(self, fmu_dir: Path | None = None) -> Path:
        """`fmu_dir`, else the user cache folder of built FMUs."""
        return Path(fmu_dir) if fmu_dir is not None else build.default_cache_dir()

    def knows(self, model_name: str) -> bool:
        """True for the model names of fmus.build and fmus.cbuild."""
        return model_name in self.names

    def parameter_problems(self, model_name: str, values) -> list[str]:
        """The values [SI] the model would refuse when initialization ends (a bad Q1_table, a
        mass of zero, a negative tolerance ...): the FMUs' own check."""
        if model_name in cbuild.C_FMUS:
            return oscillator.parameter_problems(model_name, values)
        try:
            check_parameters(model_name, dict(values))
        except KeyError:
            return []  # another FMU of the same model name, without our parameters
        except ValueError as err:
            return [str(p) for p in getattr(err, "problems", [str(err)])]
        return []

    def needs_inputs_driven(self, model_name: str) -> bool:
        """The bridge's models need every input driven, as the monolithic reference drives them;
        an oscillator alone holds its inputs' start values (0) meaningfully."""
        return model_name in build.BUILTIN

    def shared_parameters(self, model_a: str, model_b: str, common: set[str]) -> set[str]:
        """Connected bridge models share their geometry and initial angle: every common
        parameter but the integrators' own tolerances. The oscillators share none."""
        if not (model_a in build.BUILTIN and model_b in build.BUILTIN):
            return set()
        return set(common) - SOLVER_PARAMETERS


#: The bridge's catalogue, for `catalogue=` of the scenario readers.
BUILTIN = BuiltinModels()
