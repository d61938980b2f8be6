"""SSP 1.0 archives, what the reader and the writer share: the namespaces, the schema, values.

`ssp_writer.export_ssp` writes a scenario as an archive, `ssp_reader.load_ssp` reads one (ours
or another tool's) into the same `Scenario` that `loader.load` returns.

An .ssp is a ZIP archive with `SystemStructure.ssd` at its root; ours puts the FMUs under
`resources/`. The .ssd names the components (one per FMU instance, `source` = its .fmu), their
connectors (every input and output, with type and unit), the connections, and the scenario's
parameter and start values as inline `ssv:ParameterSet`s in `ParameterBindings`.

SSP 1.0 has no standard place for the communication step or the coupling algorithm. Both sit
in `<ssd:DefaultExperiment>` (which holds the standard `startTime` and `stopTime`), as
annotations:

- `com.opensimulationplatform`: `<osp:Algorithm><osp:FixedStepAlgorithm baseStepSize=H/>`,
  which libcosim reads (its fixed-step algorithm is the only one it has: libcosim runs every
  scenario as its Jacobi-type fixed-step scheme, whatever our algorithm says);
- `org.bridgelift.master`: `<bl:Master algorithm=... step=...>` with, when the scenario has
  them, `<bl:Order>`, `<bl:Record>` and `<bl:Events>`, so that `bridgelift run FILE.ssp` runs
  exactly what the scenario ran. Other tools ignore it (annotations are optional by design).

`load_ssp` checks the .ssd as rigorously as `loader.load` checks TOML: every problem is
collected, each naming SystemStructure.ssd, the line, the element and what was expected, and
a `ScenarioError` lists them all. Where SSP would silently ignore something bridgelift cannot
honour (a parameter name that matches no variable, a unit conversion, a transformation on a
connection, a nested system), this is an error rather than a surprise. The cross-cutting
checks (algebraic loops, parameters the built-in models share, events, the time grid) are
those of `scenario_check.check` itself, run on the equivalent scenario.

An archive is unpacked into the per-user cache, `$XDG_CACHE_HOME/bridgelift/ssp/<sha256 of the
archive>` (else ~/.cache/...): the FMU files must outlive `load_ssp` for as long as the
Scenario is used, a run's summary.json names them, and an unchanged archive is unpacked once.
It is unpacked into a temporary folder first and moved there only when it loaded, so neither
a broken archive nor a concurrent load leaves half a folder behind. Delete the folder at will.

XML is read and written with lxml, which FMPy depends on (its SSP reader uses it): unlike the
standard library it reports line numbers and validates against the SSP schemas FMPy ships.
"""
from __future__ import annotations

import math
import os
from functools import lru_cache
from pathlib import Path

import fmpy
from lxml import etree

SSD_FILE = "SystemStructure.ssd"
SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
BL = "urn:bridgelift:ssp:master:1"
"""Namespace of our annotation's content (a URN: it claims no web domain)."""
NSMAP = {"ssd": SSD, "ssc": SSC, "ssv": SSV, "osp": OSP, "bl": BL}
# libcosim's SSP parser matches element names with these literal prefixes (ssd:, ssc:, ssv:,
# osp:), not by namespace, so the exported file must use exactly them.
OSP_ANNOTATION = "com.opensimulationplatform"
BL_ANNOTATION = "org.bridgelift.master"
FMU_MIME = "application/x-fmu-sharedlibrary"
PARAMETER_SET_MIME = "application/x-ssp-parameter-set"
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
KIND_OF = {"input": "input", "output": "output", "parameter": "parameter",
           "calculatedParameter": "calculatedParameter"}  # FMI 2.0 causality -> SSP connector kind


def q(ns, tag):
    """The lxml name {ns}tag."""
    return f"{{{ns}}}{tag}"


# --------------------------------------------------------------------------- schema

def schema_dir() -> Path:
    """Folder of the SSP 1.0 XML schemas that FMPy ships."""
    return Path(fmpy.__file__).parent / "ssp" / "schema"


@lru_cache(maxsize=1)
def _schema():
    # SystemStructureDescription.xsd (XML Schema 1.0) admits any element, processed "lax",
    # inside <ssd:ParameterValues>: only with the ParameterValues schema loaded alongside it
    # is an inline <ssv:ParameterSet> validated too. Hence one schema importing both.
    d = schema_dir()
    for name in ("SystemStructureDescription.xsd", "SystemStructureParameterValues.xsd"):
        if not (d / name).is_file():
            raise FileNotFoundError(f"{d / name}: FMPy's SSP schema is missing; expected an FMPy that ships fmpy/ssp/schema (0.3.32 does)")
    wrapper = (f'<xs:schema xmlns:xs="http://www.w3.org/2001/XMLSchema">'
               f'<xs:import namespace="{SSD}" schemaLocation="{(d / "SystemStructureDescription.xsd").as_uri()}"/>'
               f'<xs:import namespace="{SSV}" schemaLocation="{(d / "SystemStructureParameterValues.xsd").as_uri()}"/>'
               f'</xs:schema>')
    return etree.XMLSchema(etree.fromstring(wrapper.encode()))


def validate_ssd(source) -> list[str]:
    """Problems of a SystemStructure.ssd (bytes, or a path) against the SSP 1.0 schemas; [] if valid."""
    data = Path(source).read_bytes() if isinstance(source, (str, Path)) else bytes(source)
    try:
        doc = etree.fromstring(data, parser())
    except etree.XMLSyntaxError as err:
        return [f"not well-formed XML: {err}"]
    schema = _schema()
    if schema.validate(doc):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


def parser():
    """The XML parser for .ssd and .ssv files."""
    # No entity expansion and no network: an .ssp may come from anywhere.
    return etree.XMLParser(resolve_entities=False, no_network=True, remove_comments=True)


def cache_dir() -> Path:
    """Where archives are unpacked: $XDG_CACHE_HOME/bridgelift/ssp, else ~/.cache/bridgelift/ssp."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "bridgelift" / "ssp"


def parse_value(var_type, text):
    """The Python value of `text` as XML writes a value of SSP type `var_type`; ValueError if it is not one."""
    if var_type == "Real":
        value = float(text)
        if not math.isfinite(value):
            raise ValueError("not a finite number")
        return value
    if var_type == "Integer":
        return int(text)
    if var_type == "Boolean":
        if text.strip() in ("true", "1"):
            return True
        if text.strip() in ("false", "0"):
            return False
        raise ValueError("expected true, false, 1 or 0")
    return text


def unit_of(var):
    """The unit of model variable `var`: its own, else its declared type's (None: none)."""
    return var.unit or (var.declaredType.unit if var.declaredType is not None else None)
