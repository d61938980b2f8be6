"""Whether an .fmu file can run here, checked before anything is written: a readable archive,
an FMI 2.0 or 3.0 description, safe member names and a binary for this platform (whether the
master supports what the description declares is scenario_check.fmi_problem's to say)."""
from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree

import fmpy


class FmuFileError(ValueError):
    """An .fmu file that cannot run here; the message says what is wrong with the file."""


#: The fmiVersion attributes the master reads.
VERSIONS = ("2.0", "3.0")


def _binary(version: str, model_identifier: str) -> str:
    # FMI 2.0 names platforms linux64, win64 ...; FMI 3.0 by tuples such as x86_64-linux.
    platform = fmpy.platform if version == "2.0" else fmpy.platform_tuple
    return f"binaries/{platform}/{model_identifier}{fmpy.sharedLibraryExtension}"


def read_checked(path):
    """The fmpy model description of the FMU at `path`, after checking it can run on this platform.

    Raises FmuFileError saying what is wrong with the file (not an archive, no or a broken
    modelDescription.xml, not FMI 2.0 or 3.0, member names with backslashes, no co-simulation
    binary for this platform).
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
    if md.coSimulation is None:
        return md  # scenario_check.fmi_problem says what is missing
    binary = _binary(version, md.coSimulation.modelIdentifier)
    if binary not in names:
        platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        raise FmuFileError(f"no binary for this platform ({binary}); it has binaries for "
                           f"{', '.join(platforms) or 'no platform'}")
    return md
