"""An FMI 3.0 co-simulation FMU that returns early from fmi3DoStep without ever advancing ends
the run with a message (master/fmi3.py's EarlyReturnStalled) instead of looping for ever.

The FMU is C written here: the few functions the test needs, and every other fmi3 function
that FMPy's FMU3Slave binds as a stub returning fmi3Error (names taken from FMPy itself).
"""
from __future__ import annotations

import inspect
from pathlib import Path

import fmpy.fmi3

from bridgelift.master import Execution
from bridgelift.master.fmi3 import STALLED_RETURNS, Fmu3Slave
from bridgelift.master.timegrid import TimeGrid

import c_fmus

IMPLEMENTED = r"""
#include <stdlib.h>
#include <stdbool.h>
typedef struct { double time, y; } Instance;
static Instance the;
void *fmi3InstantiateCoSimulation(const char *n, const char *t, const char *r, bool v, bool l, bool e,
                                  bool early, const void *refs, size_t nrefs, void *env, void *log,
                                  void *intermediate) { the.time = 0; the.y = 1; return &the; }
void fmi3FreeInstance(void *c) {}
int fmi3EnterInitializationMode(void *c, bool tolDefined, double tol, double start, bool stopDefined,
                                double stop) { the.time = start; return 0; }
int fmi3ExitInitializationMode(void *c) { return 0; }
int fmi3Terminate(void *c) { return 0; }
int fmi3SetDebugLogging(void *c, bool on, size_t n, const char *const cats[]) { return 0; }
const char *fmi3GetVersion(void) { return "3.0"; }
int fmi3GetFloat64(void *c, const unsigned *vr, size_t n, double *v, size_t nv) {
    for (size_t i = 0; i < n; i++) v[i] = the.y; return 0; }
int fmi3SetFloat64(void *c, const unsigned *vr, size_t n, const double *v, size_t nv) { return 0; }
/* Always "returned early at an event", never getting past where the step began. */
int fmi3DoStep(void *c, double t, double h, bool noSetPrior, bool *eventNeeded, bool *terminate,
               bool *early, double *lastSuccessfulTime) {
    *eventNeeded = false; *terminate = false; *early = true; *lastSuccessfulTime = t; return 0; }
"""

MODEL_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Stuck" instantiationToken="{stuck}">
  <CoSimulation modelIdentifier="Stuck" canHandleVariableCommunicationStepSize="true"
                mightReturnEarlyFromDoStep="true" canGetAndSetFMUState="false"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="y" valueReference="1" causality="output" variability="continuous"/>
  </ModelVariables>
  <ModelStructure><Output valueReference="1"/></ModelStructure>
</fmiModelDescription>
"""


def build_stuck(folder: Path) -> Path:
    """Stuck.fmu in `folder`, compiled with gcc."""
    done = {line.split("(")[0].split()[-1].lstrip("*") for line in IMPLEMENTED.splitlines()
            if line.startswith(("void", "int", "const char")) and "fmi3" in line}
    bound = sorted(n for n, _ in inspect.getmembers(fmpy.fmi3.FMU3Slave) if n.startswith("fmi3"))
    stubs = "".join(f"int {n}(void) {{ return 3; }}\n" for n in bound if n not in done)
    source = folder / "stuck.c"
    source.write_text(IMPLEMENTED + stubs)
    return c_fmus.build("Stuck", source, MODEL_DESCRIPTION, folder)


def test_an_fmu_that_returns_early_without_advancing_fails_the_run_with_the_reason(tmp_path):
    slaves = {"s": Fmu3Slave(build_stuck(tmp_path), "s")}
    result = Execution(slaves, [], "jacobi", grid=TimeGrid.from_seconds(0.0, 0.1, 1.0)).run()
    assert result.status == "failed" and result.t_end == 0.0
    assert result.reason.startswith(f"s: fmi3DoStep returned early {STALLED_RETURNS} times at t=0 s "
                                    "without advancing"), result.reason

