"""Opening the slaves of FMUs and of scenarios: the class each FMU's FMI version and interface need.

`open_slave` opens one FMU: `fmi2.FmuSlave` or `fmi3.Fmu3Slave` for co-simulation, a
`groups.Group` of one for an FMU that offers Model Exchange only. For a scenario, `openers`,
`master_connections` and `slave_order` give what the Execution needs when some instances run
through Model Exchange: lone ME instances as groups of one under their own names, each
`[[groups]]` entry as one `groups.Group` with a `groups.MemberView` per member.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from .algorithms import Connection
from .fmi import read_model_description
from .fmi2 import FmuSlave
from .fmi3 import Fmu3Slave, fmi_version
from .groups import Group, MemberView
from .me import open_model
from .scenario import GroupSpec


def open_slave(path: str | Path, instance_name: str):
    """An `fmi2.FmuSlave` (FMI 2.0) or `fmi3.Fmu3Slave` (FMI 3.0) for the FMU at `path`, by its
    fmiVersion; for an FMU with Model Exchange only, a `groups.Group` of one named `instance_name`."""
    md = read_model_description(path)  # read once, for the choice and the slave
    if md.coSimulation is None and md.modelExchange is not None:
        return Group(instance_name, {instance_name: open_model(path, instance_name, md)}, prefixed=False)
    cls = Fmu3Slave if fmi_version(md) == 3 else FmuSlave
    return cls(path, instance_name, model_description=md)


def _layout(sc) -> list[GroupSpec]:
    """Every group of `sc`: its [[groups]], then each other ME instance as a group of one (its name)."""
    groups = list(getattr(sc, "groups", ()))
    grouped = {n for g in groups for n in g.instances}
    for name, inst in sc.instances.items():
        if name not in grouped and inst.model_exchange:
            groups.append(GroupSpec(name, [name], inst.solver, inst.rtol, lone=True))
    return groups


def _member_of(layout) -> dict:
    return {n: g for g in layout for n in g.instances}


def openers(sc) -> list[tuple[str, Callable[[], dict]]]:
    """(name, open) per slave of `sc` to open: `open()` returns the slaves it made by their names
    (a co-simulation FMU; a group and its member views)."""
    layout = _layout(sc)
    member_of = _member_of(layout)
    result = [(name, lambda name=name, inst=inst: {name: open_slave(inst.fmu, name)})
              for name, inst in sc.instances.items() if name not in member_of]
    for g in layout:
        result.append((g.name, lambda g=g: _open_group(sc, g)))  # a lone instance's group has its name
    return result


def _open_group(sc, spec: GroupSpec) -> dict:
    models = {}
    try:
        for n in spec.instances:
            models[n] = open_model(sc.instances[n].fmu, n)
        members = set(spec.instances)
        internal = [c for c in sc.connections if c[0] in members and c[2] in members]
        group = Group(spec.name, models, internal, spec.solver, spec.rtol, prefixed=not spec.lone)
    except BaseException:
        for m in models.values():
            m.free()
        raise
    if spec.lone:
        return {spec.name: group}
    return {spec.name: group, **{n: MemberView(group, n) for n in spec.instances}}


def master_connections(sc) -> list[Connection]:
    """The connections the master exchanges: those inside a group left out (the group resolves
    them), an end in a named group named `<instance>.<variable>` on the group."""
    member_of = _member_of(_layout(sc))

    def end(inst, var):
        g = member_of.get(inst)
        return (inst, var) if g is None or g.lone else (g.name, f"{inst}.{var}")

    result = []
    for c in sc.master_connections():
        gs, gd = member_of.get(c.src_instance), member_of.get(c.dst_instance)
        if gs is not None and gs is gd:
            continue
        result.append(Connection(*end(c.src_instance, c.src_variable), *end(c.dst_instance, c.dst_variable),
                                 c.extrapolation, c.nominal))
    return result


def slave_order(sc) -> list[str] | None:
    """The scenario's explicit stepping order with each named group in its first member's place
    and the member views last; None when the scenario gives none."""
    if sc.order is None:
        return None
    member_of = _member_of(_layout(sc))
    order, views = [], []
    for name in sc.order:
        g = member_of.get(name)
        key = name if g is None or g.lone else g.name
        if key not in order:
            order.append(key)
        if g is not None and not g.lone:
            views.append(name)
    return order + views
