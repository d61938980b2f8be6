"""Reading an .fmu file: the one reading of its model description that the scenario check and
instantiation share (`read_checked`), and whether the file can run here, checked before anything
is written: a readable archive, an FMI 2.0 or 3.0 description, safe member names, an interface
the master runs (`interface`) and a binary for this platform (whether the master supports what
the description declares is scenario_check.fmi_problem's to say).

The description is read leniently (fmpy's validate=False): exporters often write cosmetic
defects, such as units without <UnitDefinitions>, that FMI tools run anyway. What fmpy's strict
validation finds is a warning (`validation_problems`, `validation_warning`), not a refusal.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree

import fmpy
from fmpy.model_description import ValidationError
from fmpy.validation import validate_model_description

from .slave import declared_unit


class FmuFileError(ValueError):
    """An .fmu file that cannot run here; the message says what is wrong with the file."""


#: The fmiVersion attributes the master reads.
VERSIONS = ("2.0", "3.0")


def _binary(version: str, model_identifier: str) -> str:
    # FMI 2.0 names platforms linux64, win64 ...; FMI 3.0 by tuples such as x86_64-linux.
    platform = fmpy.platform if version == "2.0" else fmpy.platform_tuple
    return f"binaries/{platform}/{model_identifier}{fmpy.sharedLibraryExtension}"


#: Problems of the strict validation that its warning quotes; the others are counted.
WARNING_PROBLEMS = 3


def interface(md):
    """The interface (fmpy's element of model description `md`) the master runs the FMU through by
    default: co-simulation, else Model Exchange (master/groups.py integrates it), or None when the
    FMU declares neither; the one place that says which are usable."""
    return md.coSimulation or md.modelExchange


def read_checked(path, chosen=None):
    """The fmpy model description of the FMU at `path`, read leniently (no strict validation), after
    checking it can run on this platform; the scenario check and instantiation both read it so.

    Raises FmuFileError saying what is wrong with the file (not an archive, no or a broken
    modelDescription.xml, not FMI 2.0 or 3.0, member names with backslashes, no binary for this
    platform of the interface it runs through: `chosen`, "co-simulation" or "model-exchange",
    else `interface(md)`; the two may name different binaries).
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            if "modelDescription.xml" not in names:
                raise FmuFileError("no modelDescription.xml at the root of the archive; expected an FMU")
            root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    except zipfile.BadZipFile as err:
        raise FmuFileError(f"not an FMU archive ({err}); expected a ZIP file") from None
    except ElementTree.ParseError as err:
        raise FmuFileError(f"modelDescription.xml is not well-formed XML: {err}") from None
    version = root.get("fmiVersion")
    if root.tag != "fmiModelDescription":
        raise FmuFileError(f"modelDescription.xml has root element <{root.tag}>; expected <fmiModelDescription>")
    if version is None:
        raise FmuFileError("modelDescription.xml has no fmiVersion attribute; expected fmiVersion=\"2.0\"")
    if version not in VERSIONS:
        raise FmuFileError(f"modelDescription.xml says fmiVersion=\"{version[:20]}\"; expected FMI 2.0 or 3.0 "
                           f"co-simulation")
    backslashed = [n for n in names if "\\" in n]
    if backslashed:
        raise FmuFileError(f"{len(backslashed)} archive member name(s) contain backslashes (such as "
                           f"{backslashed[0][:60]!r}); FMI requires '/' as the separator")
    try:
        md = fmpy.read_model_description(str(path), validate=False)
    except Exception as err:  # fmpy raises many kinds for a broken description
        raise FmuFileError(f"modelDescription.xml cannot be read: {type(err).__name__}: {err}") from None
    element = {"co-simulation": md.coSimulation, "model-exchange": md.modelExchange}.get(chosen, interface(md))
    if element is None:
        return md  # scenario_check.fmi_problem says what is missing
    binary = _binary(version, element.modelIdentifier)
    if binary not in names:
        platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        raise FmuFileError(f"no binary for this platform ({binary}); it has binaries for "
                           f"{', '.join(platforms) or 'no platform'}")
    return md


def validation_problems(path) -> list[str]:
    """What fmpy's strict validation finds in the modelDescription.xml of the FMU at `path`: the XML
    schema, then FMI's rules (units, start values, causality and variability, ModelStructure); []
    when it finds nothing. Call it after `read_checked` has read the file."""
    try:
        fmpy.read_model_description(str(path), validate=True, validate_model_structure=True)
    except ValidationError as err:
        return list(err.problems)
    except KeyError:
        # fmpy 0.3.32 looks up the display units of an undefined unit and raises KeyError; the
        # undefined unit is a problem of its own, so validate again without those display units.
        md = fmpy.read_model_description(str(path), validate=False)
        defined = {u.name for u in md.unitDefinitions}
        for v in md.modelVariables:
            if declared_unit(v) not in defined:
                v.displayUnit = None
                for alias in v.aliases:
                    alias.displayUnit = None
        return validate_model_description(md, validate_model_structure=True)
    except Exception as err:  # fmpy raises many kinds; the lenient reading has read the file
        return [f"{type(err).__name__}: {err}"]
    return []


def validation_warning(fmu, problems: list[str]) -> str | None:
    """One warning for the `problems` that strict validation found in FMU file `fmu` (a Path):
    the first few and how many there are; None when there are none."""
    if not problems:
        return None
    quoted = "; ".join(p.splitlines()[0][:160].rstrip(".") for p in problems[:WARNING_PROBLEMS])
    more = f"; and {len(problems) - WARNING_PROBLEMS} more" if len(problems) > WARNING_PROBLEMS else ""
    return (f"{fmu.name}: read without strict validation: its modelDescription.xml has "
            f"{len(problems)} problem(s) (fmpy validate {fmu.name} lists them all): {quoted}{more}")


#: FMI 2.0 type -> the get/set functions it goes through: value references are unique per group.
_FMI2_GROUPS = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean",
                "String": "String"}


def shared_value_references(md) -> dict[str, list[str]]:
    """Variable name -> the other variables of model description `md` (read by `read_checked`,
    before `fmi3.as_master_types`) that the same get/set call with the same value reference
    reaches: FMI 2.0 aliases, or (FMI 3.0, where value references are unique but for <Alias>)
    duplicates."""
    fmi2 = str(md.fmiVersion) == "2.0"
    by_reference: dict[tuple, list[str]] = {}
    for v in md.modelVariables:
        if not fmi2 and v.alias is not None:
            continue  # an FMI 3.0 <Alias>: the same variable under another name
        key = (_FMI2_GROUPS.get(v.type) if fmi2 else None, v.valueReference)
        by_reference.setdefault(key, []).append(v.name)
    return {name: [n for n in names if n != name]
            for names in by_reference.values() if len(names) > 1 for name in names}
