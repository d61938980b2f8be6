"""The SSP writer: `export_ssp` writes a scenario as an SSP 1.0 archive (master/ssp.py has the format).

The .ssd is checked against the SSP schemas before anything is written, and the archive is
byte-identical for the same scenario, so that it can be compared and cached.
"""
from __future__ import annotations

import os
import zipfile
from pathlib import Path
from urllib.parse import quote

from lxml import etree

from .scenario import Scenario
from .fmi3 import ssp_value_type
from .ssp import (BL, BL_ANNOTATION, FMU_MIME, NSMAP, OSP, OSP_ANNOTATION, SSC, SSD, SSD_FILE, SSV, q, unit_of,
                  validate_ssd)

_FIXED_ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # the same scenario gives a byte-identical archive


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
    kind = ssp_value_type(var.type) if value is not None else var.type
    if kind not in ("Real", "Integer", "Boolean", "String"):
        return None
    if kind == "Integer" and value is not None and not -2 ** 31 <= value < 2 ** 31:
        raise ValueError(f"{var.name} = {value}: an SSP 1.0 Integer has 32 bits; this "
                         f"{var.type} value cannot travel in an .ssp")
    attrs = {} if value is None else {"value": _format(kind, value)}
    el = etree.SubElement(parent, q(ns, kind), attrs)
    unit = unit_of(var)
    if var.type == "Real" and unit:
        el.set("unit", unit)
    return el


def _ssd(sc, resources, generation_tool) -> etree._Element:
    name = sc.path.stem
    root = etree.Element(q(SSD, "SystemStructureDescription"), nsmap=NSMAP, version="1.0", name=name)
    if generation_tool:
        root.set("generationTool", generation_tool)
    system = etree.SubElement(root, q(SSD, "System"), name=name)
    if sc.description:
        system.set("description", sc.description)
    elements = etree.SubElement(system, q(SSD, "Elements"))
    units, used = {}, set()
    for inst in sc.instances.values():
        md = inst.model_description
        for u in md.unitDefinitions:
            units.setdefault(u.name, u)
        comp = etree.SubElement(elements, q(SSD, "Component"), name=inst.name, type=FMU_MIME,
                                source=quote(resources[Path(inst.fmu).resolve()]),
                                implementation="CoSimulation")
        connectors = etree.SubElement(comp, q(SSD, "Connectors"))
        for kind in ("input", "output"):
            for var in md.modelVariables:
                if var.causality == kind:
                    c = etree.SubElement(connectors, q(SSD, "Connector"), name=var.name, kind=kind)
                    used.add(_typed_element(c, SSC, var))
        values = {**inst.parameters, **inst.start}
        if values:
            bindings = etree.SubElement(comp, q(SSD, "ParameterBindings"))
            binding = etree.SubElement(bindings, q(SSD, "ParameterBinding"))
            pv = etree.SubElement(binding, q(SSD, "ParameterValues"))
            ps = etree.SubElement(pv, q(SSV, "ParameterSet"), version="1.0", name=name)
            params = etree.SubElement(ps, q(SSV, "Parameters"))
            for var_name, value in values.items():
                p = etree.SubElement(params, q(SSV, "Parameter"), name=var_name)
                used.add(_typed_element(p, SSV, inst.variables[var_name], value=value))
    if sc.connections:
        conns = etree.SubElement(system, q(SSD, "Connections"))
        for si, sv, di, dv in sc.connections:
            etree.SubElement(conns, q(SSD, "Connection"), startElement=si, startConnector=sv,
                             endElement=di, endConnector=dv)
    # Every unit a connector or a value names, defined as the FMUs define it.
    used = {el.get("unit") for el in used if el is not None and el.get("unit")}
    if used & set(units):
        units_el = etree.SubElement(root, q(SSD, "Units"))
        for u in (u for name, u in units.items() if name in used):
            u_el = etree.SubElement(units_el, q(SSC, "Unit"), name=u.name)
            base = etree.SubElement(u_el, q(SSC, "BaseUnit"))
            if u.baseUnit is not None:
                for attr in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
                    if getattr(u.baseUnit, attr):
                        base.set(attr, str(getattr(u.baseUnit, attr)))
                if u.baseUnit.factor != 1.0:
                    base.set("factor", repr(float(u.baseUnit.factor)))
                if u.baseUnit.offset != 0.0:
                    base.set("offset", repr(float(u.baseUnit.offset)))
    experiment = etree.SubElement(root, q(SSD, "DefaultExperiment"),
                                  startTime=repr(sc.start), stopTime=repr(sc.stop))
    annotations = etree.SubElement(experiment, q(SSD, "Annotations"))
    osp = etree.SubElement(annotations, q(SSC, "Annotation"), type=OSP_ANNOTATION)
    algorithm = etree.SubElement(osp, q(OSP, "Algorithm"))
    etree.SubElement(algorithm, q(OSP, "FixedStepAlgorithm"), baseStepSize=repr(sc.step))
    ours = etree.SubElement(annotations, q(SSC, "Annotation"), type=BL_ANNOTATION)
    master = etree.SubElement(ours, q(BL, "Master"), algorithm=sc.algorithm, step=repr(sc.step))
    if sc.extrapolation:
        master.set("extrapolation", str(sc.extrapolation))
    for (si, sv, di, dv), k in sc.connection_extrapolation.items():
        etree.SubElement(master, q(BL, "Extrapolation"), {"from": f"{si}.{sv}", "to": f"{di}.{dv}",
                                                           "order": str(k)})
    if sc.order is not None:
        order = etree.SubElement(master, q(BL, "Order"))
        for n in sc.order:
            etree.SubElement(order, q(BL, "Instance"), name=n)
    record = etree.SubElement(master, q(BL, "Record"))
    for inst_name, var_name in sc.record:
        etree.SubElement(record, q(BL, "Variable"), name=f"{inst_name}.{var_name}")
    if sc.events:
        events = etree.SubElement(master, q(BL, "Events"))
        for t, inst_name, var_name, value in sc.events:
            var = sc.instances[inst_name].variables[var_name]
            etree.SubElement(events, q(BL, "Event"), time=repr(float(t)),
                             variable=f"{inst_name}.{var_name}", value=_format(var.type, value))
    return root


def model_exchange_settings(sc: Scenario) -> list[str]:
    """The scenario's Model Exchange choices an SSP file cannot hold (read back, they would be
    gone without a word): its [[groups]], the instances' solver and rtol, and an interface
    other than the one the FMU runs through by default (scenario.Instance.model_exchange)."""
    lost = [f"[[groups]] {g.name!r}" for g in sc.groups]
    grouped = {m for g in sc.groups for m in g.instances}  # their interface comes from the group
    for name, inst in sc.instances.items():
        default_me = inst.model_description.coSimulation is None
        keys = [k for k in ("interface", "solver", "rtol") if getattr(inst, k) is not None
                and not (k == "interface" and (name in grouped or inst.model_exchange == default_me))]
        if keys:
            lost.append(f"[fmus.{name}] {', '.join(keys)}")
    return lost


def export_ssp(sc: Scenario, path, generation_tool=None) -> Path:
    """Write scenario `sc` as an SSP 1.0 archive at `path` (must end in .ssp); returns the path.

    `generation_tool` (such as "bridgelift 0.1.0") is written as the .ssd's generationTool.

    The archive holds SystemStructure.ssd (checked against the SSP schemas before anything is
    written) and every FMU the scenario uses under resources/. Written under a temporary name
    and moved into place, so a reader never sees half an archive.
    """
    path = Path(path)
    if path.suffix.lower() != ".ssp":
        raise ValueError(f"{path}: an SSP archive's name must end in .ssp")
    lost = model_exchange_settings(sc)
    if lost:
        raise ValueError("SSP 1.0 has no place for " + "; ".join(lost)
                         + "; run the TOML scenario, or remove them to export")
    resources = _resource_names(sc)
    xml = (b'<?xml version="1.0" encoding="UTF-8"?>\n'
           + etree.tostring(_ssd(sc, resources, generation_tool), encoding="UTF-8", pretty_print=True))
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
