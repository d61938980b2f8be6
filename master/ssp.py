"""SSP 1.0 archives: `export_ssp` writes a scenario as one, `load_ssp` reads one (ours or
another tool's) into the same `Scenario` that `scenario.load` returns.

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

`load_ssp` checks the .ssd as rigorously as `scenario.load` checks TOML: every problem is
collected, each naming SystemStructure.ssd, the line, the element and what was expected, and
a `ScenarioError` lists them all. Where SSP would silently ignore something bridgelift cannot
honour (a parameter name that matches no variable, a unit conversion, a transformation on a
connection, a nested system), this is an error rather than a surprise. The cross-cutting
checks (algebraic loops, parameters the built-in models share, events, the time grid) are
those of `scenario.load` itself, run on the equivalent scenario.

An archive is unpacked into the per-user cache, `$XDG_CACHE_HOME/bridgelift/ssp/<sha256 of the
archive>` (else ~/.cache/...): the FMU files must outlive `load_ssp` for as long as the
Scenario is used, a run's summary.json names them, and an unchanged archive is unpacked once.
It is unpacked into a temporary folder first and moved there only when it loaded, so neither
a broken archive nor a concurrent load leaves half a folder behind. Delete the folder at will.

XML is read and written with lxml, which FMPy depends on (its SSP reader uses it): unlike the
standard library it reports line numbers and validates against the SSP schemas FMPy ships.
"""
from __future__ import annotations

import hashlib
import math
import os
import shutil
import tempfile
import zipfile
from functools import lru_cache
from pathlib import Path
from urllib.parse import quote, unquote, urlparse

import fmpy
from lxml import etree

from .. import __version__
from .registry import ALGORITHMS, EXTRAPOLATION_ORDERS
from .scenario import Scenario, ScenarioError, check, did_you_mean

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
_FIXED_ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # the same scenario gives a byte-identical archive
_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
_KIND_OF = {"input": "input", "output": "output", "parameter": "parameter",
            "calculatedParameter": "calculatedParameter"}  # FMI 2.0 causality -> SSP connector kind


def _q(ns, tag):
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
        doc = etree.fromstring(data, _parser())
    except etree.XMLSyntaxError as err:
        return [f"not well-formed XML: {err}"]
    schema = _schema()
    if schema.validate(doc):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


def _parser():
    # No entity expansion and no network: an .ssp may come from anywhere.
    return etree.XMLParser(resolve_entities=False, no_network=True, remove_comments=True)


# --------------------------------------------------------------------------- export

def _format(var_type, value) -> str:
    if var_type == "Boolean":
        return "true" if value else "false"
    if var_type == "Real":
        return repr(float(value))  # shortest text that reads back to the same double
    return str(value)


def _resource_names(sc) -> dict:
    """Resolved .fmu path -> name inside the archive (resources/<file>), unique."""
    names, taken = {}, set()
    for inst in sc.instances.values():
        key = Path(inst.fmu).resolve()
        if key in names:
            continue
        stem, n = key.stem, 1
        name = f"resources/{key.name}"
        while name in taken:
            n += 1
            name = f"resources/{stem}_{n}{key.suffix}"
        names[key] = name
        taken.add(name)
    return names


def _typed_element(parent, ns, var, *, value=None):
    """<ns:Real unit=.../> (or Integer, Boolean, String) for model variable `var`, or None.

    A value of an Enumeration variable is written as its integer (<ssv:Integer>), which needs
    no enumeration definitions; an Enumeration connector is written without a type, which
    SSP allows.
    """
    from .fmi3 import ssp_value_type

    kind = ssp_value_type(var.type) if value is not None else var.type
    if kind not in ("Real", "Integer", "Boolean", "String"):
        return None
    if kind == "Integer" and value is not None and not -2 ** 31 <= value < 2 ** 31:
        raise ValueError(f"{var.name} = {value}: an SSP 1.0 Integer has 32 bits; this "
                         f"{var.type} value cannot travel in an .ssp")
    attrs = {} if value is None else {"value": _format(kind, value)}
    el = etree.SubElement(parent, _q(ns, kind), attrs)
    unit = var.unit or (var.declaredType.unit if var.declaredType is not None else None)
    if var.type == "Real" and unit:
        el.set("unit", unit)
    return el


def _ssd(sc, resources) -> etree._Element:
    name = sc.path.stem
    root = etree.Element(_q(SSD, "SystemStructureDescription"), nsmap=NSMAP,
                         version="1.0", name=name, generationTool=f"bridgelift {__version__}")
    system = etree.SubElement(root, _q(SSD, "System"), name=name)
    if sc.description:
        system.set("description", sc.description)
    elements = etree.SubElement(system, _q(SSD, "Elements"))
    units, used = {}, set()
    for inst in sc.instances.values():
        md = inst.model_description
        for u in md.unitDefinitions:
            units.setdefault(u.name, u)
        comp = etree.SubElement(elements, _q(SSD, "Component"), name=inst.name, type=FMU_MIME,
                                source=quote(resources[Path(inst.fmu).resolve()]),
                                implementation="CoSimulation")
        connectors = etree.SubElement(comp, _q(SSD, "Connectors"))
        for kind in ("input", "output"):
            for var in md.modelVariables:
                if var.causality == kind:
                    c = etree.SubElement(connectors, _q(SSD, "Connector"), name=var.name, kind=kind)
                    used.add(_typed_element(c, SSC, var))
        values = {**inst.parameters, **inst.start}
        if values:
            bindings = etree.SubElement(comp, _q(SSD, "ParameterBindings"))
            binding = etree.SubElement(bindings, _q(SSD, "ParameterBinding"))
            pv = etree.SubElement(binding, _q(SSD, "ParameterValues"))
            ps = etree.SubElement(pv, _q(SSV, "ParameterSet"), version="1.0", name=name)
            params = etree.SubElement(ps, _q(SSV, "Parameters"))
            for var_name, value in values.items():
                p = etree.SubElement(params, _q(SSV, "Parameter"), name=var_name)
                used.add(_typed_element(p, SSV, inst.variables[var_name], value=value))
    if sc.connections:
        conns = etree.SubElement(system, _q(SSD, "Connections"))
        for si, sv, di, dv in sc.connections:
            etree.SubElement(conns, _q(SSD, "Connection"), startElement=si, startConnector=sv,
                             endElement=di, endConnector=dv)
    # Every unit a connector or a value names, defined as the FMUs define it.
    used = {el.get("unit") for el in used if el is not None and el.get("unit")}
    if used & set(units):
        units_el = etree.SubElement(root, _q(SSD, "Units"))
        for u in (u for name, u in units.items() if name in used):
            u_el = etree.SubElement(units_el, _q(SSC, "Unit"), name=u.name)
            base = etree.SubElement(u_el, _q(SSC, "BaseUnit"))
            if u.baseUnit is not None:
                for attr in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
                    if getattr(u.baseUnit, attr):
                        base.set(attr, str(getattr(u.baseUnit, attr)))
                if u.baseUnit.factor != 1.0:
                    base.set("factor", repr(float(u.baseUnit.factor)))
                if u.baseUnit.offset != 0.0:
                    base.set("offset", repr(float(u.baseUnit.offset)))
    experiment = etree.SubElement(root, _q(SSD, "DefaultExperiment"),
                                  startTime=repr(sc.start), stopTime=repr(sc.stop))
    annotations = etree.SubElement(experiment, _q(SSD, "Annotations"))
    osp = etree.SubElement(annotations, _q(SSC, "Annotation"), type=OSP_ANNOTATION)
    algorithm = etree.SubElement(osp, _q(OSP, "Algorithm"))
    etree.SubElement(algorithm, _q(OSP, "FixedStepAlgorithm"), baseStepSize=repr(sc.step))
    ours = etree.SubElement(annotations, _q(SSC, "Annotation"), type=BL_ANNOTATION)
    master = etree.SubElement(ours, _q(BL, "Master"), algorithm=sc.algorithm, step=repr(sc.step))
    if sc.extrapolation:
        master.set("extrapolation", str(sc.extrapolation))
    for (si, sv, di, dv), k in sc.connection_extrapolation.items():
        etree.SubElement(master, _q(BL, "Extrapolation"), {"from": f"{si}.{sv}", "to": f"{di}.{dv}",
                                                           "order": str(k)})
    if sc.order is not None:
        order = etree.SubElement(master, _q(BL, "Order"))
        for n in sc.order:
            etree.SubElement(order, _q(BL, "Instance"), name=n)
    record = etree.SubElement(master, _q(BL, "Record"))
    for inst_name, var_name in sc.record:
        etree.SubElement(record, _q(BL, "Variable"), name=f"{inst_name}.{var_name}")
    if sc.events:
        events = etree.SubElement(master, _q(BL, "Events"))
        for t, inst_name, var_name, value in sc.events:
            var = sc.instances[inst_name].variables[var_name]
            etree.SubElement(events, _q(BL, "Event"), time=repr(float(t)),
                             variable=f"{inst_name}.{var_name}", value=_format(var.type, value))
    return root


def export_ssp(sc: Scenario, path) -> Path:
    """Write scenario `sc` as an SSP 1.0 archive at `path` (must end in .ssp); returns the path.

    The archive holds SystemStructure.ssd (checked against the SSP schemas before anything is
    written) and every FMU the scenario uses under resources/. Written under a temporary name
    and moved into place, so a reader never sees half an archive.
    """
    path = Path(path)
    if path.suffix.lower() != ".ssp":
        raise ValueError(f"{path}: an SSP archive's name must end in .ssp")
    resources = _resource_names(sc)
    xml = (b'<?xml version="1.0" encoding="UTF-8"?>\n'
           + etree.tostring(_ssd(sc, resources), encoding="UTF-8", pretty_print=True))
    problems = validate_ssd(xml)
    if problems:  # a bug here, not in the scenario
        raise RuntimeError(f"the SystemStructure.ssd written for {sc.path} is not valid SSP 1.0: "
                           + "; ".join(problems))
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        with zipfile.ZipFile(partial, "w") as zf:
            info = zipfile.ZipInfo(SSD_FILE, _FIXED_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, xml)
            for fmu, name in resources.items():
                info = zipfile.ZipInfo(name, _FIXED_ZIP_TIME)
                info.compress_type = zipfile.ZIP_STORED  # an .fmu is compressed already
                zf.writestr(info, fmu.read_bytes())
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return path


# --------------------------------------------------------------------------- load

def cache_dir() -> Path:
    """Where archives are unpacked: $XDG_CACHE_HOME/bridgelift/ssp, else ~/.cache/bridgelift/ssp."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "bridgelift" / "ssp"


def load_ssp(path, *, step=None, algorithm=None, stop=None) -> Scenario:
    """Read and check an SSP archive (.ssp) or a bare SystemStructure description (.ssd).

    Returns the Scenario that `scenario.load` would return for the same system, so that
    `runner.run_scenario` runs it unchanged; command-line overrides (step [s], algorithm,
    stop [s]) win over the file. Raises ScenarioError listing every problem, each naming the
    .ssd, its line and element.
    """
    path = Path(path)
    if path.suffix.lower() == ".ssd":
        return _Reader(path, path, path.parent).scenario(step, algorithm, stop)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(path, ["file not found"]) from None
    except OSError as err:
        raise ScenarioError(path, [f"cannot be read: {err.strerror or err}"]) from None
    final = cache_dir() / hashlib.sha256(data).hexdigest()[:32]
    if (final / SSD_FILE).is_file():
        return _Reader(path, final / SSD_FILE, final).scenario(step, algorithm, stop)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".unpacking-", dir=final.parent))
    try:
        _unpack(path, tmp)
        sc = _Reader(path, tmp / SSD_FILE, tmp).scenario(step, algorithm, stop)
        try:
            os.rename(tmp, final)
        except OSError:  # another process unpacked the same archive meanwhile
            if not (final / SSD_FILE).is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    # The Scenario must name the files that stay (a file: source outside the archive stays as it is).
    for inst in sc.instances.values():
        if Path(inst.fmu).is_relative_to(tmp):
            inst.fmu = final / Path(inst.fmu).relative_to(tmp)
    return sc


def _unpack(path, folder):
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            if SSD_FILE not in names:
                others = [n for n in names if n.lower().endswith(".ssd")]
                raise ScenarioError(path, [
                    f"no {SSD_FILE} at the root of the archive"
                    + (f" (it has {', '.join(others)}; SSP 1.0 requires {SSD_FILE})" if others else
                       f"; expected an SSP archive: a ZIP file with {SSD_FILE} at its root")])
            zf.extractall(folder)  # zipfile drops absolute paths and '..' from member names
    except zipfile.BadZipFile as err:
        raise ScenarioError(path, [f"not an SSP archive ({err}); expected a ZIP file with "
                                   f"{SSD_FILE} at its root"]) from None


def _parse_value(var_type, text):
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


class _Reader:
    """Checks one SystemStructure.ssd and builds the equivalent scenario data, collecting every problem."""

    def __init__(self, path, ssd_path, base_dir):
        self.path, self.ssd_path, self.base_dir = Path(path), Path(ssd_path), Path(base_dir)
        self.problems = []
        self.fmus = {}          # component name -> {"fmu", "parameters", "start"}
        self.components = {}    # name -> (element, variables or None, checked connectors, declared connector names)
        self.data = {}
        self.extrapolations = {}  # (from, to) -> (element, order) of <bl:Extrapolation>

    # -- reporting -----------------------------------------------------------

    def where(self, el, of=None) -> str:
        tag = etree.QName(el).localname
        prefix = f"{el.prefix}:" if el.prefix else ""
        name = el.get("name")
        text = f"{self.ssd_path.name} line {el.sourceline}: <{prefix}{tag}{f' name={name!r}' if name else ''}>"
        return text + (f" of component {of!r}" if of else "")

    def problem(self, el, message, of=None):
        self.problems.append(f"{self.where(el, of)}: {message}")

    # -- top level -------------------------------------------------------------

    def scenario(self, step, algorithm, stop) -> Scenario:
        root = self.root()
        system = root.find(_q(SSD, "System"))
        if system is None:
            raise ScenarioError(self.path, [f"{self.where(root)}: no <ssd:System>; expected one"])
        for el in system.iterfind(f"{_q(SSD, 'Connectors')}/{_q(SSD, 'Connector')}"):
            self.problem(el, "connectors of the system itself are not supported; connect components directly")
        self.elements(system)
        self.system_bindings(system)
        connections = self.connections(system)
        settings = self.experiment(root, {"step": step, "algorithm": algorithm, "stop": stop})
        for c in connections:
            if (c["from"], c["to"]) in self.extrapolations:
                c["extrapolation"] = self.extrapolations.pop((c["from"], c["to"]))[1]
        for (src, dst), (el, _) in self.extrapolations.items():
            self.problem(el, f"<bl:Extrapolation from={src!r} to={dst!r}>: no such connection")
        if self.problems:
            raise ScenarioError(self.path, self.problems)
        description = system.get("description") or root.get("description") or ""
        data = {"description": description, "simulation": settings, "fmus": self.fmus,
                "connections": connections, **self.data}
        try:
            return check(self.path, data, overrides={"step": step, "algorithm": algorithm, "stop": stop})
        except ScenarioError as err:
            raise ScenarioError(self.path, [f"{self.ssd_path.name}: {_in_ssp_terms(p)}"
                                            for p in err.problems]) from None

    def root(self):
        try:
            tree = etree.parse(str(self.ssd_path), _parser())
        except OSError:
            raise ScenarioError(self.path, [f"{self.ssd_path.name}: file not found"]) from None
        except etree.XMLSyntaxError as err:
            raise ScenarioError(self.path, [f"{self.ssd_path.name}: not well-formed XML: {err}"]) from None
        root = tree.getroot()
        if root.tag != _q(SSD, "SystemStructureDescription"):
            q = etree.QName(root)
            raise ScenarioError(self.path, [
                f"{self.ssd_path.name} line {root.sourceline}: root element is <{q.localname}> in namespace "
                f"{q.namespace or '(none)'}; expected <SystemStructureDescription> in namespace {SSD} (SSP 1.0)"])
        return root

    # -- components --------------------------------------------------------------

    def elements(self, system):
        elements = system.find(_q(SSD, "Elements"))
        children = [] if elements is None else [c for c in elements if isinstance(c.tag, str)]
        if not children:
            self.problem(system, "no <ssd:Elements> with <ssd:Component>s; expected at least one FMU component")
        for el in children:
            if el.tag == _q(SSD, "Component"):
                self.component(el)
            else:
                self.problem(el, f"<{etree.QName(el).localname}> elements are not supported; expected "
                                 f"<ssd:Component>s of FMUs only (no nested systems or signal dictionaries)")

    def component(self, el):
        name = el.get("name") or ""
        if not name or "." in name:
            self.problem(el, "a component needs a non-empty name without '.', since variables are named "
                             "'<component>.<variable>'")
            return
        if name in self.components:
            self.problem(el, f"a second component named {name!r}; names must be unique")
            return
        self.components[name] = (el, None, {}, set())
        kind = el.get("type", FMU_MIME)
        if kind != FMU_MIME:
            self.problem(el, f"type {kind!r} is not supported; expected {FMU_MIME} (an FMU)")
            return
        if el.get("implementation", "any") == "ModelExchange":
            self.problem(el, "implementation 'ModelExchange' is not supported; expected CoSimulation or any")
            return
        fmu = self.source(el, el.get("source"))
        if fmu is None:
            return
        try:
            md = fmpy.read_model_description(str(fmu), validate=False)
        except Exception as err:  # fmpy raises many kinds for broken archives
            self.problem(el, f"source {el.get('source')!r} is not a readable FMU: {err}")
            return
        from .scenario import fmi_problem

        # FMI 3.0 variables come back as the FMI 2.0 types of SSP 1.0 connectors (Real <-> Float64).
        if (problem := fmi_problem(md)) is not None:
            self.problem(el, f"source {el.get('source')!r} {problem}")
            return
        variables = {v.name: v for v in md.modelVariables}
        connectors = self.connectors(el, name, variables)
        declared = {c.get("name") for c in el.iterfind(f"{_q(SSD, 'Connectors')}/{_q(SSD, 'Connector')}")}
        self.components[name] = (el, variables, connectors, declared)
        self.fmus[name] = {"fmu": str(fmu), "parameters": {}, "start": {}}
        for binding in el.iterfind(f"{_q(SSD, 'ParameterBindings')}/{_q(SSD, 'ParameterBinding')}"):
            for p_el, p_name, p_type, value in self.binding(binding, name):
                self.assign(p_el, name, p_name, p_type, value)

    def source(self, el, source):
        """The file a component's `source` URI names (relative to the .ssd), or None after a problem."""
        if not source:
            self.problem(el, "no 'source' attribute; expected the FMU's path, e.g. resources/Model.fmu")
            return None
        uri = urlparse(source)
        if uri.scheme == "file":
            fmu = Path(unquote(uri.path))
        elif uri.scheme or uri.netloc:
            self.problem(el, f"source {source!r}: only files are supported (a path relative to "
                             f"{self.ssd_path.name}, or file:); expected e.g. resources/Model.fmu")
            return None
        elif uri.fragment:
            self.problem(el, f"source {source!r}: a fragment ('#...') is not supported")
            return None
        else:
            fmu = self.base_dir / unquote(uri.path)
        if not fmu.is_file():
            inside = "the archive" if self.base_dir != self.path.parent else str(self.base_dir)
            self.problem(el, f"source {source!r}: no such file in {inside}")
            return None
        return fmu

    def connectors(self, comp, comp_name, variables):
        """name -> connector element, each checked against the FMU's variable of that name."""
        found = {}
        for c in comp.iterfind(f"{_q(SSD, 'Connectors')}/{_q(SSD, 'Connector')}"):
            name, kind = c.get("name"), c.get("kind")
            var = variables.get(name)
            if var is None:
                self.problem(c, f"the FMU has no variable {name!r}{did_you_mean(name or '', variables)}", comp_name)
                continue
            expected = _KIND_OF.get(var.causality)
            if expected is None:
                self.problem(c, f"{name!r} has causality {var.causality!r}, which no connector kind "
                                f"matches; expected an input, output or parameter", comp_name)
                continue
            if kind != expected:
                self.problem(c, f"kind {kind!r}, but {name!r} has causality {var.causality!r}; "
                                f"expected kind {expected!r}", comp_name)
                continue
            typed = [t for t in c if isinstance(t.tag, str) and t.tag in {_q(SSC, x) for x in _TYPES}]
            if typed and etree.QName(typed[0]).localname != var.type:
                self.problem(c, f"type {etree.QName(typed[0]).localname}, but {name!r} is {var.type} in the FMU",
                             comp_name)
                continue
            if typed and var.type == "Real" and not self.same_unit(typed[0].get("unit"), var):
                self.problem(c, f"unit {typed[0].get('unit')!r}, but {name!r} is in {_unit(var)!r}; "
                                f"unit conversion is not supported", comp_name)
                continue
            found[name] = c
        return found

    @staticmethod
    def same_unit(unit, var):
        return unit is None or _unit(var) is None or unit == _unit(var)

    # -- parameter values ----------------------------------------------------------

    def binding(self, binding, of):
        """(element, name, SSP type, value) of each parameter of one <ssd:ParameterBinding>."""
        kind = binding.get("type", PARAMETER_SET_MIME)
        if kind != PARAMETER_SET_MIME:
            self.problem(binding, f"type {kind!r} is not supported; expected {PARAMETER_SET_MIME}", of)
            return
        if binding.find(_q(SSD, "ParameterMapping")) is not None:
            self.problem(binding, "<ssd:ParameterMapping> is not supported; name the variables directly", of)
            return
        prefix = binding.get("prefix", "")
        source = binding.get("source")
        if source is not None:
            if binding.get("sourceBase", "SSD") != "SSD":
                self.problem(binding, "sourceBase 'component' is not supported; expected a source "
                                      f"relative to {self.ssd_path.name}", of)
                return
            ssv = self.base_dir / unquote(source)
            try:
                parameter_set = etree.parse(str(ssv), _parser()).getroot()
            except OSError:
                self.problem(binding, f"source {source!r}: no such file", of)
                return
            except etree.XMLSyntaxError as err:
                self.problem(binding, f"source {source!r}: not well-formed XML: {err}", of)
                return
            file = ssv.name
        else:
            parameter_set = binding.find(f"{_q(SSD, 'ParameterValues')}/{_q(SSV, 'ParameterSet')}")
            file = self.ssd_path.name
            if parameter_set is None:
                self.problem(binding, "neither a 'source' (.ssv file) nor inline "
                                      "<ssd:ParameterValues><ssv:ParameterSet>; expected one", of)
                return
        if parameter_set.tag != _q(SSV, "ParameterSet"):
            self.problem(binding, f"{file} line {parameter_set.sourceline}: <{parameter_set.tag}>; "
                                  f"expected <ssv:ParameterSet> in namespace {SSV}", of)
            return
        for p in parameter_set.iterfind(f"{_q(SSV, 'Parameters')}/{_q(SSV, 'Parameter')}"):
            where = f"{file} line {p.sourceline}: <ssv:Parameter name={p.get('name')!r}>"
            typed = [t for t in p if isinstance(t.tag, str) and etree.QName(t).namespace == SSV
                     and etree.QName(t).localname in _TYPES]
            if not p.get("name") or not typed:
                self.problems.append(f"{where}: expected a name and one of "
                                     f"<ssv:Real|Integer|Boolean|String value=...>")
                continue
            t = etree.QName(typed[0]).localname
            if t in ("Enumeration", "Binary"):
                self.problems.append(f"{where}: <ssv:{t}> values are not supported")
                continue
            try:
                value = _parse_value(t, typed[0].get("value", ""))
            except ValueError as err:
                self.problems.append(f"{where}: value {typed[0].get('value')!r} is not a valid {t} ({err})")
                continue
            yield (typed[0], where), prefix + p.get("name"), t, (value, typed[0].get("unit"))

    def assign(self, where_el, comp_name, var_name, ssp_type, value_unit):
        """Put a bound value into the component's parameters or start values, after checking it."""
        el, where = where_el
        value, unit = value_unit
        variables = self.components[comp_name][1]
        var = variables.get(var_name)
        on = f"component {comp_name!r}"
        if var is None:
            self.problems.append(f"{where}: {on} has no variable {var_name!r}"
                                 f"{did_you_mean(var_name, variables)} (SSP would ignore it; bridgelift "
                                 f"refuses a value that would silently not be used)")
            return
        if var.variability == "constant" or not (var.causality in ("parameter", "input")
                                                 or var.initial in ("exact", "approx")):
            self.problems.append(f"{where}: {var_name!r} of {on} is a {var.variability} {var.causality}"
                                 f"{'' if var.initial is None else ' with initial ' + repr(var.initial)}; "
                                 f"expected a parameter, an input or a variable with an exact/approx start value")
            return
        from .fmi3 import ssp_value_type

        if ssp_type != ssp_value_type(var.type):
            self.problems.append(f"{where}: <ssv:{ssp_type}> for {var_name!r} of {on}, which is {var.type}")
            return
        if ssp_type == "Real" and not self.same_unit(unit, var):
            self.problems.append(f"{where}: unit {unit!r}, but {var_name!r} of {on} is in {_unit(var)!r}; "
                                 f"unit conversion is not supported")
            return
        table = "parameters" if var.causality == "parameter" else "start"
        self.fmus[comp_name][table][var_name] = value

    def system_bindings(self, system):
        """Parameter bindings of the system: names '<component>.<variable>'; they take precedence."""
        for binding in system.iterfind(f"{_q(SSD, 'ParameterBindings')}/{_q(SSD, 'ParameterBinding')}"):
            for where_el, name, t, value in self.binding(binding, None):
                comp, _, var = name.partition(".")
                if comp not in self.components or not var:
                    self.problems.append(f"{where_el[1]}: a system-level parameter must be named "
                                         f"'<component>.<variable>'; no component {comp!r} "
                                         f"(components: {', '.join(self.components) or 'none'})")
                elif comp in self.fmus:
                    self.assign(where_el, comp, var, t, value)

    # -- connections -------------------------------------------------------------

    def connections(self, system):
        result = []
        for c in system.iterfind(f"{_q(SSD, 'Connections')}/{_q(SSD, 'Connection')}"):
            ends = []
            for end, kind in (("start", "output"), ("end", "input")):
                comp, conn = c.get(f"{end}Element"), c.get(f"{end}Connector")
                if comp is None:
                    self.problem(c, f"no {end}Element: connections to the system's own connectors are "
                                    f"not supported; expected {end}Element naming a component")
                    break
                if comp not in self.components:
                    self.problem(c, f"{end}Element {comp!r}: no such component; components: "
                                    f"{', '.join(self.components) or 'none'}")
                    break
                _, variables, connectors, declared = self.components[comp]
                if variables is None:
                    break  # the component was reported already
                if conn not in connectors:
                    if conn not in declared:  # else its <ssd:Connector> was reported already
                        self.problem(c, f"{end}Connector {conn!r}: component {comp!r} declares no such "
                                        f"connector{did_you_mean(conn or '', connectors)}")
                    break
                if variables[conn].causality != kind:
                    self.problem(c, f"{end}Connector {comp}.{conn} is {variables[conn].causality!r}; "
                                    f"expected an {kind} (data flows from startConnector to endConnector)")
                    break
                ends.append((comp, conn, variables[conn]))
            if len(ends) < 2:
                continue
            transformations = [t for t in c if isinstance(t.tag, str) and etree.QName(t).namespace in (SSC, SSD)
                               and etree.QName(t).localname.endswith("Transformation")]
            if transformations and not _identity(transformations[0]):
                self.problem(c, f"<{etree.QName(transformations[0]).localname}> is not supported; "
                                f"expected a plain connection")
                continue
            (sc_, sv, svar), (dc, dv, dvar) = ends
            if _unit(svar) and _unit(dvar) and _unit(svar) != _unit(dvar) \
                    and c.get("suppressUnitConversion", "false") not in ("true", "1"):
                self.problem(c, f"{sc_}.{sv} is in {_unit(svar)!r} but {dc}.{dv} in {_unit(dvar)!r}; "
                                f"unit conversion is not supported")
                continue
            result.append({"from": f"{sc_}.{sv}", "to": f"{dc}.{dv}"})
        return result

    # -- master settings -------------------------------------------------------

    def experiment(self, root, overrides):
        """[simulation] settings from <ssd:DefaultExperiment> and its annotations; fills self.data."""
        settings = {}
        ex = root.find(_q(SSD, "DefaultExperiment"))
        steps = {}
        if ex is not None:
            for key, attr in (("start", "startTime"), ("stop", "stopTime")):
                if ex.get(attr) is not None:
                    try:
                        settings[key] = _parse_value("Real", ex.get(attr))
                    except ValueError:
                        self.problem(ex, f"{attr} {ex.get(attr)!r}: expected a number of seconds")
            for a in ex.iterfind(f"{_q(SSD, 'Annotations')}/{_q(SSC, 'Annotation')}"):
                if a.get("type") == OSP_ANNOTATION:
                    for fs in a.iterfind(f"{_q(OSP, 'Algorithm')}/{_q(OSP, 'FixedStepAlgorithm')}"):
                        steps["<osp:FixedStepAlgorithm baseStepSize>"] = (fs, fs.get("baseStepSize"))
                elif a.get("type") == BL_ANNOTATION:
                    self.master(a, settings, steps)
        for label, (el, text) in list(steps.items()):
            attr = label.split()[-1].rstrip(">")
            try:
                steps[label] = _parse_value("Real", text if text is not None else "")
            except ValueError:
                self.problem(el, f"{attr} {text!r}: expected a number of seconds" if text is not None
                             else f"no {attr} attribute; expected the communication step in seconds")
                del steps[label]
        if len(set(steps.values())) > 1:
            self.problems.append(f"{self.ssd_path.name}: the communication step differs between "
                                 + " and ".join(f"{k} = {v!r}" for k, v in steps.items())
                                 + "; expected one value")
            settings["step"] = None  # reported: not "missing" too
        elif steps:
            settings["step"] = next(iter(steps.values()))
        where = ex if ex is not None else root
        if overrides["step"] is None and "step" not in settings and not steps:
            self.problem(where, "no communication step; SSP 1.0 has no standard place for one: give --step, "
                                "or annotate <ssd:DefaultExperiment> with <osp:FixedStepAlgorithm baseStepSize> "
                                f"(type {OSP_ANNOTATION!r}) as libcosim reads it")
        if overrides["stop"] is None and "stop" not in settings:
            self.problem(where, "no stop time; expected <ssd:DefaultExperiment stopTime=...> or --stop")
        return settings

    def order(self, el, attribute):
        """The extrapolation order in attribute `attribute` of `el`, or 0 after reporting a bad one."""
        text = el.get(attribute)
        if text not in [str(k) for k in EXTRAPOLATION_ORDERS]:
            self.problem(el, f"{attribute} {text!r}: expected an extrapolation order "
                             f"{', '.join(map(str, EXTRAPOLATION_ORDERS))}")
            return 0
        return int(text)

    def master(self, annotation, settings, steps):
        """Our own annotation: algorithm, step, order, record, events."""
        m = annotation.find(_q(BL, "Master"))
        if m is None:
            self.problem(annotation, "expected a <bl:Master> element in namespace " + BL)
            return
        if m.get("algorithm") is not None:
            settings["algorithm"] = m.get("algorithm")
            if m.get("algorithm") not in ALGORITHMS:
                self.problem(m, f"algorithm {m.get('algorithm')!r}: expected one of {', '.join(ALGORITHMS)}")
        if m.get("step") is not None:
            steps["<bl:Master step>"] = (m, m.get("step"))
        if m.get("extrapolation") is not None:
            settings["extrapolation"] = self.order(m, "extrapolation")
        for x in m.iterfind(_q(BL, "Extrapolation")):
            self.extrapolations[(x.get("from"), x.get("to"))] = (x, self.order(x, "order"))
        order = m.find(_q(BL, "Order"))
        if order is not None:
            settings["order"] = [i.get("name") for i in order.iterfind(_q(BL, "Instance"))]
        record = m.find(_q(BL, "Record"))
        if record is not None:
            self.data["record"] = {"variables": [v.get("name") for v in record.iterfind(_q(BL, "Variable"))]}
        events = []
        for ev in m.iterfind(f"{_q(BL, 'Events')}/{_q(BL, 'Event')}"):
            entry = {"variable": ev.get("variable"), "value": ev.get("value")}
            try:
                entry["time"] = _parse_value("Real", ev.get("time") or "")
            except ValueError:
                self.problem(ev, f"time {ev.get('time')!r}: expected a number of seconds")
                continue
            inst, _, var_name = (ev.get("variable") or "").partition(".")
            var = (self.components[inst][1] or {}).get(var_name) if inst in self.components else None
            if var is not None and entry["value"] is not None:
                try:
                    entry["value"] = _parse_value("Integer" if var.type == "Enumeration" else var.type,
                                                  entry["value"])
                except ValueError as err:
                    self.problem(ev, f"value {entry['value']!r} is not a valid {var.type} ({err})")
                    continue
            if entry["value"] is None:
                del entry["value"]
            events.append(entry)
        if events:
            self.data["events"] = events


def _unit(var):
    return var.unit or (var.declaredType.unit if var.declaredType is not None else None)


def _identity(t) -> bool:
    return (etree.QName(t).localname == "LinearTransformation"
            and float(t.get("factor", 1.0)) == 1.0 and float(t.get("offset", 0.0)) == 0.0)


_SSP_TERMS = (
    ("[simulation] order", "<bl:Master><bl:Order>"),
    ("[simulation] step", "the communication step"),
    ("[simulation] stop", "<ssd:DefaultExperiment stopTime>"),
    ("[simulation] start", "<ssd:DefaultExperiment startTime>"),
    ("[simulation] algorithm", "<bl:Master algorithm>"),
    ("[simulation] extrapolation", "<bl:Master extrapolation>"),
    ("[[connections]]", "<ssd:Connections>"),
    ("[record] variables", "<bl:Master><bl:Record>"),
    ("[[events]]", "<bl:Master><bl:Events> event"),
)


def _in_ssp_terms(problem: str) -> str:
    """A problem `scenario.load` words in TOML keys, reworded with the .ssd's elements."""
    for toml, ssd in _SSP_TERMS:
        problem = problem.replace(toml, ssd)
    if problem.startswith("[fmus."):
        key, _, rest = problem.partition("] ")
        comp, _, table = key[len("[fmus."):].partition(".")
        problem = f"<ssd:Component name={comp!r}> {table or ''} {rest}".replace("  ", " ")
    return problem
