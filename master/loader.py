"""The TOML reader: `load` reads a scenario file into a checked `Scenario`.

A TOML file names the FMUs, their parameters, connections, master settings, what to record
and timed events (docs/scenarios.md); `scenario_check.check` validates it. A TOML file with
the key `ssp` points to an SSP archive instead, and a path ending in .ssp or .ssd is one:
both are read by `ssp_reader.load_ssp`, with the settings SSP has no place for applied here.
"""
from __future__ import annotations

import tomllib
from pathlib import Path

from . import rules
from .rules import shown, shown_path
from .scenario import ITERATION_KEYS, Scenario, ScenarioError
from .scenario_check import check, step_control_problems, unknown_keys
from .ssp_reader import load_ssp

#: Files that are SSP 1.0 systems rather than TOML scenarios (master/ssp_reader.py reads them).
SSP_SUFFIXES = (".ssp", ".ssd")
#: The settings `load` takes, which win over the file's.
SETTINGS = ("step", "algorithm", "stop", "extrapolation", *ITERATION_KEYS,
            "tolerance", "step_min", "step_max", "check_every")
_SSP_STEP_CONTROL_KEYS = ("tolerance", "step_min", "step_max", "check_every")
_SSP_KEYS = {"description", "ssp", "simulation", "sweep"}


def load(path, fmu_dir=None, *, catalogue=None, **settings) -> Scenario:
    """Read and validate a scenario: a TOML file, or an SSP archive (.ssp) or bare .ssd by suffix.

    `catalogue` (a master.catalogue.Catalogue) lets the file name built-in models, built into
    `fmu_dir`; without one every FMU is a file. `settings` (step [s], algorithm, stop [s],
    extrapolation, the iteration settings, tolerance, step_min and step_max [s] and
    check_every; None: the file's) win over the file. Raises ScenarioError listing every
    problem found.
    """
    unknown = sorted(set(settings) - set(SETTINGS))
    if unknown:
        raise TypeError(f"load() got unknown settings {unknown}; known: {', '.join(SETTINGS)}")
    path = Path(path)
    overrides = {k: settings.get(k) for k in SETTINGS}
    if path.suffix.lower() in SSP_SUFFIXES:
        return _with_step_control(path, _ssp(path, path, overrides, overrides, catalogue), overrides)
    data = _read_toml(path)
    if "ssp" in data:
        sim = data.get("simulation")
        return _with_step_control(path, _pointed_ssp(path, data, overrides, catalogue), overrides,
                                  sim if isinstance(sim, dict) else {})
    return check(path, data, overrides=overrides, fmu_dir=fmu_dir, catalogue=catalogue)


def _read_toml(path):
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(path, ["file not found"]) from None
    except OSError as err:
        raise ScenarioError(path, [f"cannot be read: {err.strerror or err}"]) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ScenarioError(path, [f"not valid TOML: {err}"]) from None
    except RecursionError:
        raise ScenarioError(path, ["arrays or tables nested too deeply to read; a scenario needs "
                                   "at most a few levels"]) from None


def _where(overrides, keys):
    """key -> its name where its value came from: the command line (--key) or [simulation]."""
    return {k: "--" + k.replace("_", "-") if overrides.get(k) is not None else f"[simulation] {k}" for k in keys}


def _with_step_control(path, sc, overrides, sim=None):
    """Scenario `sc` of an SSP with the error-control settings of the command line (which win)
    or of the pointing TOML file's [simulation] table `sim`, checked."""
    for key in _SSP_STEP_CONTROL_KEYS:
        value = overrides.get(key) if overrides.get(key) is not None else (sim or {}).get(key)
        if value is not None:
            setattr(sc, key, value)
    problems = step_control_problems(sc, _where(overrides, _SSP_STEP_CONTROL_KEYS))
    if problems:
        raise ScenarioError(path, problems)
    return sc


def _pointed_ssp(path, data, overrides, catalogue):
    """A TOML file that points to an SSP archive (key `ssp`); its [simulation] settings win over the SSP's."""
    problems = []
    unknown_keys("top level (with 'ssp')", data, _SSP_KEYS, problems)
    sim = data.get("simulation", {})
    if not isinstance(sim, dict):
        problems.append("[simulation]: expected a table of master settings")
        sim = {}
    unknown_keys("[simulation] (with 'ssp')", sim, {"algorithm", "step", "stop", "extrapolation",
                                                    *ITERATION_KEYS, *_SSP_STEP_CONTROL_KEYS}, problems)
    ssp_path = None
    if not isinstance(data["ssp"], str):
        problems.append(f"ssp: expected the path of an .ssp archive, got {shown(data['ssp'])}")
    else:
        ssp_path = Path(data["ssp"]) if Path(data["ssp"]).is_absolute() else path.parent / data["ssp"]
        try:
            if not ssp_path.is_file():
                problems.append(f"ssp: file not found: {shown_path(ssp_path)} (expected an .ssp archive, "
                                f"relative to this file)")
        except OSError as err:
            problems.append(f"ssp: {shown_path(ssp_path)}: {err.strerror or err}")
    # Checked here, where they are written: the SSP reader would report them as its overrides.
    for found in rules.settings(dict(sim), {k: f"[simulation] {k}" for k in sim}).values():
        problems += found
    if problems:
        raise ScenarioError(path, problems)
    settings = {k: overrides.get(k) if overrides.get(k) is not None else sim.get(k)
                for k in ("algorithm", "step", "stop", "extrapolation", *ITERATION_KEYS)}
    sc = _ssp(path, ssp_path, settings, overrides, catalogue)
    if "description" in data:
        sc.description = data["description"]
    return sc


def _ssp(path, ssp_path, settings, overrides, catalogue):
    """load_ssp of ssp_path with settings; the extrapolation order and the iteration settings,
    which SSP has no place for, come only from `settings` (reported as `path`'s)."""
    keys = ("extrapolation", *ITERATION_KEYS)
    found = rules.settings({k: settings.get(k) for k in keys}, _where(overrides, keys))
    if found:
        raise ScenarioError(path, [p for problems in found.values() for p in problems])
    sc = load_ssp(ssp_path, catalogue=catalogue, step=settings["step"], algorithm=settings["algorithm"],
                  stop=settings["stop"])
    for k in keys:
        if settings.get(k) is not None:
            setattr(sc, k, settings[k])
    if settings.get("extrapolation") is not None:
        sc.extrapolation_given = True
    return sc
