"""Small PythonFMU 0.7 FMUs with direct feedthrough, built at test time, for the loop and
initialization tests; `declare` writes the output dependencies PythonFMU leaves out."""
from __future__ import annotations

import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path

SOURCES = {
    "Affine": '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real


class Affine(Fmi2Slave):
    """y = a u + b + c t, computed on every read (direct feedthrough from u)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.a, self.b, self.c, self.t = 0.0, 1.0, 0.0, 0.0, 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    getter=lambda: self.a * self.u + self.b + self.c * self.t))
        for name in ("a", "b", "c"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def do_step(self, t, dt):
        self.t = t + dt
        return True
''',
    "Cubic": '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Real


class Cubic(Fmi2Slave):
    """y1 = u1 - 0.5 y2^3, computed on every read."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u1, self.y2 = 0.0, 0.0
        self.register_variable(Real("u1", causality=Fmi2Causality.input))
        self.register_variable(Real("y2", causality=Fmi2Causality.input))
        self.register_variable(Real("y1", causality=Fmi2Causality.output,
                                    getter=lambda: self.u1 - 0.5 * self.y2 ** 3))

    def do_step(self, t, dt):
        return True
''',
    "Square": '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real


class Square(Fmi2Slave):
    """y = u^2 + c0 + c1 t: u = y has a real solution only while c0 + c1 t <= 1/4."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.c0, self.c1, self.t = 0.0, 0.0, 0.0, 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    getter=lambda: self.u ** 2 + self.c0 + self.c1 * self.t))
        for name in ("c0", "c1"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def do_step(self, t, dt):
        self.t = t + dt
        return True
''',
    "Lag": '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real


class Lag(Fmi2Slave):
    """x' = (u - x) / tau, y = x; x starts at u, so y depends on u in initialization mode only."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.x, self.tau, self.initialized = 0.0, 0.0, 1.0, False
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    getter=lambda: self.x if self.initialized else self.u))
        self.register_variable(Real("tau", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))

    def exit_initialization_mode(self):
        self.x, self.initialized = self.u, True

    def do_step(self, t, dt):
        self.x += (self.u - self.x) * dt / self.tau
        return True
''',
}


def build(name: str, folder: Path) -> Path:
    """Build FMU `name` of SOURCES into `folder` (pythonfmu, as fmus/build.py does); its path."""
    from pythonfmu.builder import FmuBuilder

    script = folder / f"{name}.py"
    script.write_text(SOURCES[name])
    return Path(FmuBuilder.build_FMU(script, dest=folder, canGetAndSetFMUstate=True))


def declare(fmu: Path, out: Path, outputs: dict[str, list[str]],
            initial: dict[str, list[str]] | None = None) -> Path:
    """A copy of `fmu` at `out` whose ModelStructure declares `outputs` (output -> inputs it depends
    on) and, if given, InitialUnknowns `initial` (the same, in initialization mode)."""
    with zipfile.ZipFile(fmu) as z:
        entries = {i.filename: z.read(i) for i in z.infolist()}
    root = ET.fromstring(entries["modelDescription.xml"])
    index = {v.get("name"): str(k) for k, v in enumerate(root.find("ModelVariables"), start=1)}
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    for tag, declared in (("Outputs", outputs), ("InitialUnknowns", initial)):
        if declared:
            node = ET.SubElement(structure, tag)
            for name, deps in declared.items():
                ET.SubElement(node, "Unknown", index=index[name], dependencies=" ".join(index[d] for d in deps))
    entries["modelDescription.xml"] = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in entries.items():
            z.writestr(name, data)
    return out
