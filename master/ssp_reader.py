"""The SSP reader: `load_ssp` reads an SSP 1.0 archive or .ssd into a checked `Scenario`.

The .ssd is checked section by section, one class each (`_Components`, `_Bindings`,
`_Connections`, `_Experiment`, sharing one `_Document` that words the problems with the
file, line and element), into the data a TOML scenario would hold; `scenario_check.check`
then makes the checks that span sections, its problems reworded in the .ssd's terms.
master/ssp.py describes the format and the cache the archives are unpacked into.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import zipfile
from pathlib import Path
from urllib.parse import unquote, urlparse

from lxml import etree

from . import rules
from .rules import did_you_mean
from .scenario import Scenario, ScenarioError
from .fmucheck import FmuFileError, read_checked
from .scenario_check import check, fmi_problem
from .fmi3 import ssp_value_type
from .ssp import (BL, BL_ANNOTATION, FMU_MIME, KIND_OF, OSP, OSP_ANNOTATION, PARAMETER_SET_MIME, SSC, SSD,
                  SSD_FILE, SSV, TYPES, cache_dir, parse_value, parser, q, unit_of)


def load_ssp(path, *, catalogue=None, step=None, algorithm=None, stop=None) -> Scenario:
    """Read and check an SSP archive (.ssp) or a bare SystemStructure description (.ssd).

    Returns the Scenario that `loader.load` would return for the same system, so that
    `runner.run_scenario` runs it unchanged; command-line overrides (step [s], algorithm,
    stop [s]) win over the file. `catalogue` (a master.catalogue.Catalogue) makes the checks
    of its models (their parameters, the inputs they need driven). Raises ScenarioError
    listing every problem, each naming the .ssd, its line and element.
    """
    path = Path(path)
    if path.suffix.lower() == ".ssd":
        return _Reader(path, path, path.parent, catalogue).scenario(step, algorithm, stop)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(path, ["file not found"]) from None
    except OSError as err:
        raise ScenarioError(path, [f"cannot be read: {err.strerror or err}"]) from None
    final = cache_dir() / hashlib.sha256(data).hexdigest()[:32]
    if (final / SSD_FILE).is_file():
        return _Reader(path, final / SSD_FILE, final, catalogue).scenario(step, algorithm, stop)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".unpacking-", dir=final.parent))
    try:
        _unpack(path, tmp)
        sc = _Reader(path, tmp / SSD_FILE, tmp, catalogue).scenario(step, algorithm, stop)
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


def same_unit(unit, var):
    """True unless `unit` and model variable `var`'s unit are both given and differ."""
    return unit is None or unit_of(var) is None or unit == unit_of(var)


class _Document:
    """One .ssd being read: where it is, the components found so far, and every problem."""

    def __init__(self, path, ssd_path, base_dir):
        self.path, self.ssd_path, self.base_dir = Path(path), Path(ssd_path), Path(base_dir)
        self.problems = []
        self.fmus = {}          # component name -> {"fmu", "parameters", "start"}
        self.components = {}    # name -> (element, variables or None, checked connectors, declared connector names)

    def where(self, el, of=None) -> str:
        """'<file> line <n>: <element name=...>' (of component `of`) for a message."""
        tag = etree.QName(el).localname
        prefix = f"{el.prefix}:" if el.prefix else ""
        name = el.get("name")
        text = f"{self.ssd_path.name} line {el.sourceline}: <{prefix}{tag}{f' name={name!r}' if name else ''}>"
        return text + (f" of component {of!r}" if of else "")

    def problem(self, el, message, of=None):
        """Record `message` about element `el`."""
        self.problems.append(f"{self.where(el, of)}: {message}")


class _Components:
    """<ssd:Elements>: each component's FMU, its connectors checked against the FMU's variables."""

    def __init__(self, doc, bindings):
        self.doc, self.bindings = doc, bindings

    def elements(self, system):
        """Check every child of <ssd:Elements>: components of FMUs only."""
        elements = system.find(q(SSD, "Elements"))
        children = [] if elements is None else [c for c in elements if isinstance(c.tag, str)]
        if not children:
            self.doc.problem(system, "no <ssd:Elements> with <ssd:Component>s; expected at least one FMU component")
        for el in children:
            if el.tag == q(SSD, "Component"):
                self.component(el)
            else:
                self.doc.problem(el, f"<{etree.QName(el).localname}> elements are not supported; expected "
                                 f"<ssd:Component>s of FMUs only (no nested systems or signal dictionaries)")

    def component(self, el):
        """Check one <ssd:Component> into doc.components and doc.fmus, with its parameter bindings."""
        name = el.get("name") or ""
        if not name or "." in name:
            self.doc.problem(el, "a component needs a non-empty name without '.', since variables are named "
                             "'<component>.<variable>'")
            return
        if name in self.doc.components:
            self.doc.problem(el, f"a second component named {name!r}; names must be unique")
            return
        self.doc.components[name] = (el, None, {}, set())
        kind = el.get("type", FMU_MIME)
        if kind != FMU_MIME:
            self.doc.problem(el, f"type {kind!r} is not supported; expected {FMU_MIME} (an FMU)")
            return
        if el.get("implementation", "any") == "ModelExchange":
            self.doc.problem(el, "implementation 'ModelExchange' is not supported; expected CoSimulation or any")
            return
        fmu = self.source(el, el.get("source"))
        if fmu is None:
            return
        try:
            md = read_checked(fmu)  # as the scenario check and instantiation read it
        except (FmuFileError, OSError) as err:
            self.doc.problem(el, f"source {el.get('source')!r} cannot run here: {err}")
            return
        # FMI 3.0 variables come back as the FMI 2.0 types of SSP 1.0 connectors (Real <-> Float64).
        if (problem := fmi_problem(md)) is not None:
            self.doc.problem(el, f"source {el.get('source')!r} {problem}")
            return
        variables = {v.name: v for v in md.modelVariables}
        connectors = self.connectors(el, name, variables)
        declared = {c.get("name") for c in el.iterfind(f"{q(SSD, 'Connectors')}/{q(SSD, 'Connector')}")}
        self.doc.components[name] = (el, variables, connectors, declared)
        self.doc.fmus[name] = {"fmu": str(fmu), "parameters": {}, "start": {}}
        for binding in el.iterfind(f"{q(SSD, 'ParameterBindings')}/{q(SSD, 'ParameterBinding')}"):
            for p_el, p_name, p_type, value in self.bindings.binding(binding, name):
                self.bindings.assign(p_el, name, p_name, p_type, value)

    def source(self, el, source):
        """The file a component's `source` URI names (relative to the .ssd), or None after a problem."""
        if not source:
            self.doc.problem(el, "no 'source' attribute; expected the FMU's path, e.g. resources/Model.fmu")
            return None
        uri = urlparse(source)
        if uri.scheme == "file":
            fmu = Path(unquote(uri.path))
        elif uri.scheme or uri.netloc:
            self.doc.problem(el, f"source {source!r}: only files are supported (a path relative to "
                             f"{self.doc.ssd_path.name}, or file:); expected e.g. resources/Model.fmu")
            return None
        elif uri.fragment:
            self.doc.problem(el, f"source {source!r}: a fragment ('#...') is not supported")
            return None
        else:
            fmu = self.doc.base_dir / unquote(uri.path)
        if not fmu.is_file():
            inside = "the archive" if self.doc.base_dir != self.doc.path.parent else str(self.doc.base_dir)
            self.doc.problem(el, f"source {source!r}: no such file in {inside}")
            return None
        return fmu

    def connectors(self, comp, comp_name, variables):
        """name -> connector element, each checked against the FMU's variable of that name."""
        found = {}
        for c in comp.iterfind(f"{q(SSD, 'Connectors')}/{q(SSD, 'Connector')}"):
            name, kind = c.get("name"), c.get("kind")
            var = variables.get(name)
            if var is None:
                self.doc.problem(c, f"the FMU has no variable {name!r}{did_you_mean(name or '', variables)}", comp_name)
                continue
            expected = KIND_OF.get(var.causality)
            if expected is None:
                self.doc.problem(c, f"{name!r} has causality {var.causality!r}, which no connector kind "
                                    f"matches; expected an input, output or parameter", comp_name)
                continue
            if kind != expected:
                self.doc.problem(c, f"kind {kind!r}, but {name!r} has causality {var.causality!r}; "
                                    f"expected kind {expected!r}", comp_name)
                continue
            typed = [t for t in c if isinstance(t.tag, str) and t.tag in {q(SSC, x) for x in TYPES}]
            if typed and etree.QName(typed[0]).localname != var.type:
                self.doc.problem(c, f"type {etree.QName(typed[0]).localname}, but {name!r} is {var.type} in the FMU",
                                 comp_name)
                continue
            if typed and var.type == "Real" and not same_unit(typed[0].get("unit"), var):
                self.doc.problem(c, f"unit {typed[0].get('unit')!r}, but {name!r} is in {unit_of(var)!r}; "
                                    f"unit conversion is not supported", comp_name)
                continue
            found[name] = c
        return found


class _Bindings:
    """<ssd:ParameterBindings>: values of parameters and start values, inline or in .ssv files."""

    def __init__(self, doc):
        self.doc = doc

    def binding(self, binding, of):
        """(element, name, SSP type, value) of each parameter of one <ssd:ParameterBinding>."""
        kind = binding.get("type", PARAMETER_SET_MIME)
        if kind != PARAMETER_SET_MIME:
            self.doc.problem(binding, f"type {kind!r} is not supported; expected {PARAMETER_SET_MIME}", of)
            return
        if binding.find(q(SSD, "ParameterMapping")) is not None:
            self.doc.problem(binding, "<ssd:ParameterMapping> is not supported; name the variables directly", of)
            return
        prefix = binding.get("prefix", "")
        source = binding.get("source")
        if source is not None:
            if binding.get("sourceBase", "SSD") != "SSD":
                self.doc.problem(binding, "sourceBase 'component' is not supported; expected a source "
                                      f"relative to {self.doc.ssd_path.name}", of)
                return
            ssv = self.doc.base_dir / unquote(source)
            try:
                parameter_set = etree.parse(str(ssv), parser()).getroot()
            except OSError:
                self.doc.problem(binding, f"source {source!r}: no such file", of)
                return
            except etree.XMLSyntaxError as err:
                self.doc.problem(binding, f"source {source!r}: not well-formed XML: {err}", of)
                return
            file = ssv.name
        else:
            parameter_set = binding.find(f"{q(SSD, 'ParameterValues')}/{q(SSV, 'ParameterSet')}")
            file = self.doc.ssd_path.name
            if parameter_set is None:
                self.doc.problem(binding, "neither a 'source' (.ssv file) nor inline "
                                      "<ssd:ParameterValues><ssv:ParameterSet>; expected one", of)
                return
        if parameter_set.tag != q(SSV, "ParameterSet"):
            self.doc.problem(binding, f"{file} line {parameter_set.sourceline}: <{parameter_set.tag}>; "
                                  f"expected <ssv:ParameterSet> in namespace {SSV}", of)
            return
        for p in parameter_set.iterfind(f"{q(SSV, 'Parameters')}/{q(SSV, 'Parameter')}"):
            where = f"{file} line {p.sourceline}: <ssv:Parameter name={p.get('name')!r}>"
            typed = [t for t in p if isinstance(t.tag, str) and etree.QName(t).namespace == SSV
                     and etree.QName(t).localname in TYPES]
            if not p.get("name") or not typed:
                self.doc.problems.append(f"{where}: expected a name and one of "
                                         f"<ssv:Real|Integer|Boolean|String value=...>")
                continue
            t = etree.QName(typed[0]).localname
            if t in ("Enumeration", "Binary"):
                self.doc.problems.append(f"{where}: <ssv:{t}> values are not supported")
                continue
            try:
                value = parse_value(t, typed[0].get("value", ""))
            except ValueError as err:
                self.doc.problems.append(f"{where}: value {typed[0].get('value')!r} is not a valid {t} ({err})")
                continue
            yield (typed[0], where), prefix + p.get("name"), t, (value, typed[0].get("unit"))

    def assign(self, where_el, comp_name, var_name, ssp_type, value_unit):
        """Put a bound value into the component's parameters or start values, after checking it."""
        el, where = where_el
        value, unit = value_unit
        variables = self.doc.components[comp_name][1]
        var = variables.get(var_name)
        on = f"component {comp_name!r}"
        if var is None:
            self.doc.problems.append(f"{where}: {on} has no variable {var_name!r}"
                                     f"{did_you_mean(var_name, variables)} (SSP would ignore it; bridgelift "
                                     f"refuses a value that would silently not be used)")
            return
        if var.variability == "constant" or not (var.causality in ("parameter", "input")
                                                 or var.initial in ("exact", "approx")):
            self.doc.problems.append(f"{where}: {var_name!r} of {on} is a {var.variability} {var.causality}"
                                     f"{'' if var.initial is None else ' with initial ' + repr(var.initial)}; "
                                     f"expected a parameter, an input or a variable with an exact/approx start value")
            return
        if ssp_type != ssp_value_type(var.type):
            self.doc.problems.append(f"{where}: <ssv:{ssp_type}> for {var_name!r} of {on}, which is {var.type}")
            return
        if ssp_type == "Real" and not same_unit(unit, var):
            self.doc.problems.append(f"{where}: unit {unit!r}, but {var_name!r} of {on} is in {unit_of(var)!r}; "
                                     f"unit conversion is not supported")
            return
        table = "parameters" if var.causality == "parameter" else "start"
        self.doc.fmus[comp_name][table][var_name] = value

    def system_bindings(self, system):
        """Parameter bindings of the system: names '<component>.<variable>'; they take precedence."""
        for binding in system.iterfind(f"{q(SSD, 'ParameterBindings')}/{q(SSD, 'ParameterBinding')}"):
            for where_el, name, t, value in self.binding(binding, None):
                comp, _, var = name.partition(".")
                if comp not in self.doc.components or not var:
                    self.doc.problems.append(f"{where_el[1]}: a system-level parameter must be named "
                                             f"'<component>.<variable>'; no component {comp!r} "
                                             f"(components: {', '.join(self.doc.components) or 'none'})")
                elif comp in self.doc.fmus:
                    self.assign(where_el, comp, var, t, value)


class _Connections:
    """<ssd:Connections>: output to input, with no unit conversion or transformation."""

    def __init__(self, doc):
        self.doc = doc

    def connections(self, system):
        """{"from", "to"} of each checked <ssd:Connection>, as [[connections]] holds them."""
        result = []
        for c in system.iterfind(f"{q(SSD, 'Connections')}/{q(SSD, 'Connection')}"):
            ends = []
            for end, kind in (("start", "output"), ("end", "input")):
                comp, conn = c.get(f"{end}Element"), c.get(f"{end}Connector")
                if comp is None:
                    self.doc.problem(c, f"no {end}Element: connections to the system's own connectors are "
                                        f"not supported; expected {end}Element naming a component")
                    break
                if comp not in self.doc.components:
                    self.doc.problem(c, f"{end}Element {comp!r}: no such component; components: "
                                        f"{', '.join(self.doc.components) or 'none'}")
                    break
                _, variables, connectors, declared = self.doc.components[comp]
                if variables is None:
                    break  # the component was reported already
                if conn not in connectors:
                    if conn not in declared:  # else its <ssd:Connector> was reported already
                        self.doc.problem(c, f"{end}Connector {conn!r}: component {comp!r} declares no such "
                                            f"connector{did_you_mean(conn or '', connectors)}")
                    break
                if variables[conn].causality != kind:
                    self.doc.problem(c, f"{end}Connector {comp}.{conn} is {variables[conn].causality!r}; "
                                        f"expected an {kind} (data flows from startConnector to endConnector)")
                    break
                ends.append((comp, conn, variables[conn]))
            if len(ends) < 2:
                continue
            transformations = [t for t in c if isinstance(t.tag, str) and etree.QName(t).namespace in (SSC, SSD)
                               and etree.QName(t).localname.endswith("Transformation")]
            if transformations and not _identity(transformations[0]):
                self.doc.problem(c, f"<{etree.QName(transformations[0]).localname}> is not supported; "
                                    f"expected a plain connection")
                continue
            (sc_, sv, svar), (dc, dv, dvar) = ends
            if unit_of(svar) and unit_of(dvar) and unit_of(svar) != unit_of(dvar) \
                    and c.get("suppressUnitConversion", "false") not in ("true", "1"):
                self.doc.problem(c, f"{sc_}.{sv} is in {unit_of(svar)!r} but {dc}.{dv} in {unit_of(dvar)!r}; "
                                    f"unit conversion is not supported")
                continue
            result.append({"from": f"{sc_}.{sv}", "to": f"{dc}.{dv}"})
        return result


class _Experiment:
    """<ssd:DefaultExperiment> and its annotations: times, step, and our own master settings."""

    def __init__(self, doc):
        self.doc = doc
        self.data = {}  # record and events, as a TOML scenario holds them
        self.extrapolations = {}  # (from, to) -> (element, order) of <bl:Extrapolation>

    def experiment(self, root, overrides):
        """[simulation] settings from <ssd:DefaultExperiment> and its annotations; fills self.data."""
        settings = {}
        ex = root.find(q(SSD, "DefaultExperiment"))
        steps = {}
        if ex is not None:
            for key, attr in (("start", "startTime"), ("stop", "stopTime")):
                if ex.get(attr) is not None:
                    try:
                        settings[key] = parse_value("Real", ex.get(attr))
                    except ValueError:
                        self.doc.problem(ex, f"{attr} {ex.get(attr)!r}: expected a number of seconds")
            for a in ex.iterfind(f"{q(SSD, 'Annotations')}/{q(SSC, 'Annotation')}"):
                if a.get("type") == OSP_ANNOTATION:
                    for fs in a.iterfind(f"{q(OSP, 'Algorithm')}/{q(OSP, 'FixedStepAlgorithm')}"):
                        steps["<osp:FixedStepAlgorithm baseStepSize>"] = (fs, fs.get("baseStepSize"))
                elif a.get("type") == BL_ANNOTATION:
                    self.master(a, settings, steps)
        for label, (el, text) in list(steps.items()):
            attr = label.split()[-1].rstrip(">")
            try:
                steps[label] = parse_value("Real", text if text is not None else "")
            except ValueError:
                self.doc.problem(el, f"{attr} {text!r}: expected a number of seconds" if text is not None
                                 else f"no {attr} attribute; expected the communication step in seconds")
                del steps[label]
        if len(set(steps.values())) > 1:
            self.doc.problems.append(f"{self.doc.ssd_path.name}: the communication step differs between "
                                     + " and ".join(f"{k} = {v!r}" for k, v in steps.items())
                                     + "; expected one value")
            settings["step"] = None  # reported: not "missing" too
        elif steps:
            settings["step"] = next(iter(steps.values()))
        where = ex if ex is not None else root
        if overrides["step"] is None and "step" not in settings and not steps:
            self.doc.problem(where, "no communication step; SSP 1.0 has no standard place for one: give --step, "
                                "or annotate <ssd:DefaultExperiment> with <osp:FixedStepAlgorithm baseStepSize> "
                                f"(type {OSP_ANNOTATION!r}) as libcosim reads it")
        if overrides["stop"] is None and "stop" not in settings:
            self.doc.problem(where, "no stop time; expected <ssd:DefaultExperiment stopTime=...> or --stop")
        return settings

    def order(self, el, attribute):
        """The extrapolation order in attribute `attribute` of `el`, or 0 after reporting a bad one."""
        text = el.get(attribute)
        try:
            order = int(text)
        except (TypeError, ValueError):
            order = text
        if (problems := rules.extrapolation(order, f"{attribute} {text!r}")):
            self.doc.problem(el, problems[0])
            return 0
        return order

    def master(self, annotation, settings, steps):
        """Our own annotation: algorithm, step, order, record, events."""
        m = annotation.find(q(BL, "Master"))
        if m is None:
            self.doc.problem(annotation, "expected a <bl:Master> element in namespace " + BL)
            return
        if m.get("algorithm") is not None:
            settings["algorithm"] = m.get("algorithm")
            for problem in rules.algorithm(m.get("algorithm"), f"algorithm {m.get('algorithm')!r}"):
                self.doc.problem(m, problem)
        if m.get("step") is not None:
            steps["<bl:Master step>"] = (m, m.get("step"))
        if m.get("extrapolation") is not None:
            settings["extrapolation"] = self.order(m, "extrapolation")
        for x in m.iterfind(q(BL, "Extrapolation")):
            self.extrapolations[(x.get("from"), x.get("to"))] = (x, self.order(x, "order"))
        order = m.find(q(BL, "Order"))
        if order is not None:
            settings["order"] = [i.get("name") for i in order.iterfind(q(BL, "Instance"))]
        record = m.find(q(BL, "Record"))
        if record is not None:
            self.data["record"] = {"variables": [v.get("name") for v in record.iterfind(q(BL, "Variable"))]}
        events = []
        for ev in m.iterfind(f"{q(BL, 'Events')}/{q(BL, 'Event')}"):
            entry = {"variable": ev.get("variable"), "value": ev.get("value")}
            try:
                entry["time"] = parse_value("Real", ev.get("time") or "")
            except ValueError:
                self.doc.problem(ev, f"time {ev.get('time')!r}: expected a number of seconds")
                continue
            inst, _, var_name = (ev.get("variable") or "").partition(".")
            var = (self.doc.components[inst][1] or {}).get(var_name) if inst in self.doc.components else None
            if var is not None and entry["value"] is not None:
                try:
                    entry["value"] = parse_value("Integer" if var.type == "Enumeration" else var.type,
                                                  entry["value"])
                except ValueError as err:
                    self.doc.problem(ev, f"value {entry['value']!r} is not a valid {var.type} ({err})")
                    continue
            if entry["value"] is None:
                del entry["value"]
            events.append(entry)
        if events:
            self.data["events"] = events


class _Reader:
    """Checks one SystemStructure.ssd and builds the equivalent scenario, collecting every problem."""

    def __init__(self, path, ssd_path, base_dir, catalogue):
        self.doc = _Document(path, ssd_path, base_dir)
        self.catalogue = catalogue

    def scenario(self, step, algorithm, stop) -> Scenario:
        """The checked Scenario, with the overrides step [s], algorithm and stop [s] (None: the file's)."""
        root = self.root()
        system = root.find(q(SSD, "System"))
        if system is None:
            raise ScenarioError(self.doc.path, [f"{self.doc.where(root)}: no <ssd:System>; expected one"])
        for el in system.iterfind(f"{q(SSD, 'Connectors')}/{q(SSD, 'Connector')}"):
            self.doc.problem(el, "connectors of the system itself are not supported; connect components directly")
        bindings = _Bindings(self.doc)
        _Components(self.doc, bindings).elements(system)
        bindings.system_bindings(system)
        connections = _Connections(self.doc).connections(system)
        experiment = _Experiment(self.doc)
        settings = experiment.experiment(root, {"step": step, "algorithm": algorithm, "stop": stop})
        for c in connections:
            if (c["from"], c["to"]) in experiment.extrapolations:
                c["extrapolation"] = experiment.extrapolations.pop((c["from"], c["to"]))[1]
        for (src, dst), (el, _) in experiment.extrapolations.items():
            self.doc.problem(el, f"<bl:Extrapolation from={src!r} to={dst!r}>: no such connection")
        if self.doc.problems:
            raise ScenarioError(self.doc.path, self.doc.problems)
        description = system.get("description") or root.get("description") or ""
        data = {"description": description, "simulation": settings, "fmus": self.doc.fmus,
                "connections": connections, **experiment.data}
        try:
            return check(self.doc.path, data, overrides={"step": step, "algorithm": algorithm, "stop": stop},
                         catalogue=self.catalogue)
        except ScenarioError as err:
            raise ScenarioError(self.doc.path, [f"{self.doc.ssd_path.name}: {_in_ssp_terms(p)}"
                                                for p in err.problems]) from None

    def root(self):
        """The .ssd's root element, checked to be an SSP 1.0 SystemStructureDescription."""
        try:
            tree = etree.parse(str(self.doc.ssd_path), parser())
        except OSError:
            raise ScenarioError(self.doc.path, [f"{self.doc.ssd_path.name}: file not found"]) from None
        except etree.XMLSyntaxError as err:
            raise ScenarioError(self.doc.path, [f"{self.doc.ssd_path.name}: not well-formed XML: {err}"]) from None
        root = tree.getroot()
        if root.tag != q(SSD, "SystemStructureDescription"):
            name = etree.QName(root)
            raise ScenarioError(self.doc.path, [
                f"{self.doc.ssd_path.name} line {root.sourceline}: root element is <{name.localname}> in namespace "
                f"{name.namespace or '(none)'}; expected <SystemStructureDescription> in namespace {SSD} (SSP 1.0)"])
        return root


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
    """A problem `scenario_check.check` words in TOML keys, reworded with the .ssd's elements."""
    for toml, ssd in _SSP_TERMS:
        problem = problem.replace(toml, ssd)
    if problem.startswith("[fmus."):
        key, _, rest = problem.partition("] ")
        comp, _, table = key[len("[fmus."):].partition(".")
        problem = f"<ssd:Component name={comp!r}> {table or ''} {rest}".replace("  ", " ")
    return problem
