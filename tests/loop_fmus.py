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


# -- a C FMU that provides fmi2GetDirectionalDerivative ------------------------------------
# On the Reference FMUs' framework (fmi2Functions.c, cosimulation.c, model.h, BSD-2-Clause,
# read from the vendored tests/data/reference-fmus/fmi2/Feedthrough.fmu) and fmpy's headers.

REFERENCE_FRAMEWORK = Path(__file__).parent / "data" / "reference-fmus" / "fmi2" / "Feedthrough.fmu"

C_CUBIC_CONFIG = r'''
#ifndef config_h
#define config_h
#include <stddef.h>
#include <stdbool.h>
#include <inttypes.h>
#define MODEL_IDENTIFIER CCubic
#define INSTANTIATION_TOKEN "{8c4e810f-3df3-4a00-8276-176fa3c8fff0}"
#define CO_SIMULATION
#define GET_FLOAT64
#define SET_FLOAT64
#define GET_PARTIAL_DERIVATIVE
#define FIXED_SOLVER_STEP 0.1
#define DEFAULT_STOP_TIME 1
typedef enum { vr_time, vr_u1, vr_y2, vr_y1 } ValueReference;
typedef struct { double u1; double y2; } ModelData;
#endif
'''

C_CUBIC_MODEL = r'''
#include "config.h"
#include "model.h"

Status setStartValues(ModelInstance *comp) {
    M(u1) = 0.0;
    M(y2) = 0.0;
    return OK;
}

Status calculateValues(ModelInstance *comp) {
    UNUSED(comp);
    return OK;
}

Status getFloat64(ModelInstance* comp, ValueReference vr, double values[], size_t nValues, size_t* index) {
    ASSERT_NVALUES(1);
    switch (vr) {
        case vr_time: values[(*index)++] = comp->time; return OK;
        case vr_u1: values[(*index)++] = M(u1); return OK;
        case vr_y2: values[(*index)++] = M(y2); return OK;
        case vr_y1: values[(*index)++] = M(u1) - 0.5 * M(y2) * M(y2) * M(y2); return OK;
        default: logError(comp, "Get Float64 is not allowed for value reference %u.", vr); return Error;
    }
}

Status setFloat64(ModelInstance* comp, ValueReference vr, const double values[], size_t nValues, size_t* index) {
    ASSERT_NVALUES(1);
    switch (vr) {
        case vr_u1: M(u1) = values[(*index)++]; return OK;
        case vr_y2: M(y2) = values[(*index)++]; return OK;
        default: logError(comp, "Set Float64 is not allowed for value reference %u.", vr); return Error;
    }
}

Status getPartialDerivative(ModelInstance *comp, ValueReference unknown, ValueReference known, double *partialDerivative) {
    if (unknown != vr_y1) {
        logError(comp, "Unknown %u has no partial derivatives.", unknown);
        return Error;
    }
    *partialDerivative = known == vr_u1 ? 1.0 : known == vr_y2 ? -1.5 * M(y2) * M(y2) : 0.0;
    return OK;
}

Status eventUpdate(ModelInstance *comp) {
    UNUSED(comp);
    return OK;
}
'''

C_CUBIC_DESCRIPTION = '''<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="CCubic" guid="{8c4e810f-3df3-4a00-8276-176fa3c8fff0}"
  generationTool="bridgelift tests" variableNamingConvention="structured" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="CCubic" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="false" providesDirectionalDerivative="true"/>
  <ModelVariables>
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="u1" valueReference="1" causality="input"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y2" valueReference="2" causality="input"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y1" valueReference="3" causality="output"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="4" dependencies="2 3"/></Outputs>
    <InitialUnknowns><Unknown index="4" dependencies="2 3"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
'''


def build_c_cubic(folder: Path) -> Path:
    """CCubic.fmu (y1 = u1 - 0.5 y2^3 with its partial derivatives), compiled with gcc into `folder`."""
    import subprocess

    import fmpy

    src = folder / "ccubic"
    (src / "sources").mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(REFERENCE_FRAMEWORK) as z:
        for name in ("fmi2Functions.c", "cosimulation.c", "cosimulation.h", "model.h"):
            (src / "sources" / name).write_bytes(z.read(f"sources/{name}"))
    (src / "sources" / "config.h").write_text(C_CUBIC_CONFIG)
    (src / "sources" / "model.c").write_text(C_CUBIC_MODEL)
    (src / "sources" / "all.c").write_text('#define FMI_VERSION 2\n#include "fmi2Functions.c"\n'
                                           '#include "model.c"\n#include "cosimulation.c"\n')
    library = src / "CCubic.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O1", "-I", str(src / "sources"),
                    "-I", str(Path(fmpy.__file__).parent / "c-code"), "-o", str(library),
                    str(src / "sources" / "all.c"), "-lm"], check=True, capture_output=True)
    fmu = folder / "CCubic.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", C_CUBIC_DESCRIPTION)
        z.write(library, "binaries/linux64/CCubic.so")
    return fmu
