"""Small C test FMUs built at test time: gcc against FMPy's FMI headers, zipped as an .fmu."""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import pytest

#: FMPy's copies of the FMI 2.0 and 3.0 headers (fmi2Functions.h, fmi3Functions.h, ...).
HEADERS = Path(fmpy.__file__).parent / "c-code"


def build(name: str, source: Path, model_description: str, out: Path, includes=()) -> Path:
    """out/<name>.fmu: `source` (a C file) compiled into binaries/<platform>/<name>.so (FMI 2.0's
    or, when `model_description`, the XML text, says fmiVersion="3.0", FMI 3.0's platform name),
    with the description and the source under sources/. Fails the test without gcc."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail(f"gcc is needed to build the {name} test FMU")
    library = out / f"{name}.so"
    flags = [f"-I{d}" for d in (HEADERS, *includes)]
    subprocess.run([gcc, "-shared", "-fPIC", "-O1", *flags, str(source), "-o", str(library), "-lm"],
                   check=True, capture_output=True)
    fmu = out / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", model_description)
        platform = fmpy.platform_tuple if 'fmiVersion="3.0"' in model_description else fmpy.platform
        zf.write(library, f"binaries/{platform}/{name}.so")
        zf.write(source, f"sources/{source.name}")
    return fmu
