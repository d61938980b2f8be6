"""Build the C FMUs of fmus/c/ (the two-mass oscillator, FMI 2.0 Model Exchange and
Co-Simulation in one binary each) with gcc and FMPy's FMI headers.

Each FMU is fmus/c/<name>.c and the shared fmi2_common.c compiled into
binaries/linux64/<name>.so, its fmus/c/<name>.xml as modelDescription.xml and its sources in
sources/. The guid is a uuid5 of a SHA-256 over everything that goes into the FMU (sources,
model description, this builder and FMPy's headers): a cached FMU whose guid is the current
one is up to date.

Not embedded in the pythonfmu FMUs (fmus/build.py leaves it out): it runs only in the user's
Python.
"""
from __future__ import annotations

import hashlib
import logging
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree.ElementTree import fromstring

import fmpy

from .build import default_cache_dir

__all__ = ["C_FMUS", "SOURCE_DIR", "BuildError", "ensure_built", "build_fmu", "source_hash", "guid"]

log = logging.getLogger(__name__)

#: The C FMUs this module builds, each from fmus/c/<name>.c and <name>.xml.
C_FMUS = ("Oscillator1", "Oscillator2")

#: Folder of the C sources and model descriptions.
SOURCE_DIR = Path(__file__).parent / "c"
#: FMPy's copy of the FMI 2.0 headers (fmi2Functions.h, ...).
INCLUDE_DIR = Path(fmpy.__file__).parent / "c-code"

_SHARED_SOURCES = ("model.h", "fmi2_common.c")
_CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-shared", "-fPIC")
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_GUID_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_DNS, "cfmus.bridgelift")
_GUID_PLACEHOLDER = "@GUID@"


class BuildError(OSError):
    """A C FMU cannot be built here: no gcc, another platform, or the compiler failed."""


def _sources(name: str) -> list[Path]:
    return [SOURCE_DIR / f"{name}.c", *(SOURCE_DIR / s for s in _SHARED_SOURCES)]


def _compiler() -> str:
    if not (sys.platform.startswith("linux") and platform.machine() == "x86_64"):
        raise BuildError(f"the C FMUs {', '.join(C_FMUS)} are built for linux64 only; "
                         f"this is {sys.platform} {platform.machine()}")
    gcc = shutil.which("gcc")
    if gcc is None:
        raise BuildError(f"gcc not found on PATH: the C FMUs {', '.join(C_FMUS)} are compiled from "
                         f"{SOURCE_DIR} with gcc (Debian/Ubuntu: apt-get install gcc)")
    return gcc


def source_hash(name: str) -> str:
    """SHA-256 (hex) of the sources of FMU `name`: its C files and model description, FMPy's
    headers, this builder. Not the compiler's version: an FMU built once stays usable where
    gcc is missing."""
    digest = hashlib.sha256()
    files = [*_sources(name), SOURCE_DIR / f"{name}.xml", Path(__file__),
             *sorted(INCLUDE_DIR.glob("fmi2*.h"))]
    for path in files:
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    digest.update(" ".join(_CFLAGS).encode())
    return digest.hexdigest()


def guid(name: str) -> str:
    """The guid FMU `name` built from the current sources has."""
    return "{" + str(uuid.uuid5(_GUID_NAMESPACE, source_hash(name))) + "}"


def _check_name(name: str) -> None:
    if name not in C_FMUS:
        raise KeyError(f"unknown C FMU {name!r}; known: {', '.join(C_FMUS)}")


def build_fmu(name: str, out_dir) -> Path:
    """Compile C FMU `name` (one of C_FMUS) into out_dir/<name>.fmu and return that path.

    Written under a temporary name and moved into place, so a concurrent reader never sees
    half an FMU. Raises BuildError when gcc is missing or fails.
    """
    _check_name(name)
    gcc = _compiler()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    model_guid = guid(name)
    description = (SOURCE_DIR / f"{name}.xml").read_text(encoding="utf-8")
    if _GUID_PLACEHOLDER not in description:
        raise BuildError(f"{SOURCE_DIR / (name + '.xml')}: no guid=\"{_GUID_PLACEHOLDER}\" to fill in")
    with tempfile.TemporaryDirectory(prefix="bridgelift_cfmu_") as tmp:
        binary = Path(tmp) / f"{name}.so"
        command = [gcc, *_CFLAGS, f"-DMODEL_GUID=\"{model_guid}\"", f"-I{INCLUDE_DIR}", f"-I{SOURCE_DIR}",
                   *(str(p) for p in _sources(name) if p.suffix == ".c"), "-o", str(binary), "-lm"]
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode != 0:
            raise BuildError(f"gcc failed (exit {done.returncode}) building {name}.fmu from {SOURCE_DIR}:\n"
                             f"{done.stderr.strip()}")
        entries = {"modelDescription.xml": description.replace(_GUID_PLACEHOLDER, model_guid).encode("utf-8"),
                   f"binaries/linux64/{name}.so": binary.read_bytes()}
    entries.update({f"sources/{p.name}": p.read_bytes() for p in _sources(name)})
    target = out_dir / f"{name}.fmu"
    partial = out_dir / f".{name}.{os.getpid()}.partial.fmu"
    try:
        with zipfile.ZipFile(partial, "w") as zf:
            for entry in sorted(entries):
                info = zipfile.ZipInfo(entry, date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.create_system = 3
                info.external_attr = (0o755 if entry.startswith("binaries/") else 0o644) << 16
                zf.writestr(info, entries[entry])
        os.replace(partial, target)
    finally:
        partial.unlink(missing_ok=True)
    return target


def _guid_of(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as zf:
            return fromstring(zf.read("modelDescription.xml")).get("guid")
    except (OSError, KeyError, zipfile.BadZipFile, SyntaxError):
        return None


def ensure_built(name: str, directory=None) -> Path:
    """directory/<name>.fmu, compiled first when missing or built from other sources.

    directory defaults to default_cache_dir() (the pythonfmu FMUs' cache folder).
    """
    _check_name(name)
    directory = default_cache_dir() if directory is None else Path(directory)
    target = directory / f"{name}.fmu"
    if target.is_file() and _guid_of(target) == guid(name):
        return target
    log.info("building %s.fmu (C, FMI 2.0 ME + CS) into %s", name, directory)
    return build_fmu(name, directory)
