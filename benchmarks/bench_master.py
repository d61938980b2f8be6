#!/usr/bin/env python3
"""Wall-clock speed of the bridgelift master against libcosim on the default scenario.

Everything compared is measured in this one process, in one run: the machine this was
written on is shared and noisy, so only ratios of figures taken side by side mean much.
Every case runs `--repeat` times, the cases interleaved and their order rotated from one
repeat to the next; a case's figure is its best (least) wall time, the median is printed
next to it.

Cases (all on the same two FMUs, built once into a temporary folder):

- `ours jacobi`, `ours gauss-seidel`: `bridgelift.master.Execution` on the default
  scenario (its parameters, connections and its default recording: every output of both
  instances), the values kept in memory by an observer.
- `libcosim ts`: libcosim (through libcosimpy) with the same step, parameters and
  connections, and a time-series observer on the same recorded variables (also in
  memory).
- `libcosim lv`: the same with a last-value observer, which makes libcosim read every
  variable of every instance (parameters and locals included) after every step.
- `libcosim ts 1cpu`: `libcosim ts` with the process confined to one CPU. libcosim's
  fixed-step algorithm steps the FMUs in a pool of hardware_concurrency - 1 worker threads
  and waits for them after every step; this case shows what that hand-over between CPUs
  costs (Linux only).
- `floor`: no master and no FMI at all: the FMUs' Python classes called directly
  (do_step, get_real, set_real), making exactly our Jacobi's calls. What any master must
  at least spend on these FMUs; everything above it is master and FMI-boundary overhead.
- `floor+fmi`: the same calls through FMI (FmuSlave's ctypes hot path into pythonfmu's
  binary) without our master: the difference to `ours jacobi` is our master's own cost.

- `bare gs`: the floor of issue 17, Gauss-Seidel in raw ctypes FMI calls (fmi2SetReal,
  fmi2DoStep, fmi2GetReal) with preallocated buffers, every recorded output read straight into
  a preallocated numpy array; timed from loading the FMUs to freeing them.
- `simulate`, `simulate csv`: `bridgelift.simulate` of the scenario, the whole call, without
  and with `out=` (results.csv and summary.json written). Printed: simulate over bare gs
  (target 1.15x) with a check that both kept the same values bit for bit, and what
  results.csv adds per step (target 7 µs).

Sanity check: psi at the stop time from our Jacobi and from libcosim, and from our master
running Jacobi in libcosim's exchange order (`JacobiLibcosimOrder`), which explains the
difference.

The wall time of a run is initialization to stop time: for our master `Execution.run()`
(initialization, stepping, recording, terminate, free), for libcosim `simulate_until`
(setup, initialization iterations, stepping, recording). Loading and instantiating the
FMUs is excluded on both sides.

Run: python benchmarks/bench_master.py [--stop T] [--step H] [--repeat N] [--json FILE]
[--profile]. Without libcosimpy it says so and measures our master only (exit code 0).
"""
from __future__ import annotations

import argparse
import cProfile
import datetime
import gc
import importlib
import json
import math
import os
import platform
import pstats
import shutil
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from bridgelift.fmus import build
from bridgelift.catalogue import BUILTIN
from bridgelift.master import fmucheck, loader
from bridgelift.master.timegrid import TimeGrid
from bridgelift.master.algorithms import Connection, JacobiLibcosimOrder, dependency_order
from bridgelift.master.execution import Execution
from bridgelift.master.results import CsvRecorder, Observer
from bridgelift.master.fmi2 import FmuSlave

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "tmm3m_lift.toml"
NS_PER_S = 1_000_000_000
CHECKED = ("mechanics", "psi")
"""The variable whose end value the sanity check compares between the masters."""
WARMUP_STOP = 0.05
"""Simulated time [s] of the untimed warm-up run of every case (one-off imports, caches)."""
TARGET_RATIO = 3.5
"""libcosim's wall time over ours that issue 9 asks for (it was 2 before)."""
FLOOR_TARGET_US = 25.0
"""FMU Python work per step [µs], Mechanics and Hydraulics together, that issue 9 asks for."""


class BenchmarkError(RuntimeError):
    """A case that did not run to its stop time: its figures would mean nothing."""


@dataclass
class Sample:
    """One timed run of one case: wall and process CPU time [s], steps, and what it computed."""

    wall: float
    cpu: float
    n_steps: int
    checked: list[float]  # CHECKED at communication points 1..n_steps
    extra: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- our master

class MemoryRecorder(Observer):
    """Keeps `columns` at every communication point in memory, as libcosim's time-series observer does."""

    def __init__(self, columns):
        self.columns = list(columns)
        self.rows: list[list[float]] = []
        self._read = None

    def on_start(self, execution) -> None:
        """Get a reader for the columns and keep the initial point."""
        self._read = execution.reader(self.columns)
        self.rows.append(self._read())

    def on_step(self, t: float) -> None:
        """Keep the values of communication point `t` [s]."""
        self.rows.append(self._read())


def run_ours(sc, algorithm, csv: Path | None = None) -> Sample:
    """Run scenario `sc` with our master and `algorithm` (a name or CouplingAlgorithm subclass).

    With `csv`, the values are written to that file by `run`'s own recorder (CsvRecorder)
    instead of being kept in memory; the sample's `checked` is then read back from it.
    """
    slaves = {}
    try:
        for name, inst in sc.instances.items():
            slaves[name] = FmuSlave(inst.fmu, name)
        recorder = MemoryRecorder(sc.record) if csv is None else CsvRecorder(csv, sc.record)
        execution = Execution(
            slaves, [Connection(*c) for c in sc.connections], algorithm=algorithm,
            grid=TimeGrid.from_seconds(sc.start, sc.step, sc.stop), order=sc.order,
            parameters={n: i.parameters for n, i in sc.instances.items()},
            start_values={n: i.start for n, i in sc.instances.items()},
            observers=[recorder])
    except BaseException:
        for slave in slaves.values():
            slave.free()
        raise
    gc.collect()
    cpu0, wall0 = time.process_time(), time.perf_counter()
    result = execution.run()  # frees the slaves, also when it fails
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    if not result.ok:
        raise BenchmarkError(f"our master ({result.algorithm}) failed: {result.reason}")
    k = sc.record.index(CHECKED)
    if csv is None:
        rows = recorder.rows[1:]
    else:
        with open(csv) as f:
            rows = [[float(v) for v in line.split(",")[1:]] for line in f.readlines()[2:]]
    return Sample(wall, cpu, result.n_steps, [row[k] for row in rows], {"counters": result.counters})


# --------------------------------------------------------------------------- the floor

def coupling_order(sc) -> list[str]:
    """The instance order our master steps and exchanges in (explicit, else from the output dependencies)."""
    if sc.order is not None:
        return list(sc.order)
    slaves = {name: FmuSlave(inst.fmu, name) for name, inst in sc.instances.items()}
    try:
        return dependency_order(slaves, [Connection(*c) for c in sc.connections])
    finally:
        for slave in slaves.values():
            slave.free()


class _PythonDriver:
    """The FMUs' Python classes called directly, as pythonfmu's binary calls them: no FMI."""

    def __init__(self, sc):
        self.slaves, self.refs = {}, {}
        for name, inst in sc.instances.items():
            if inst.fmu.stem not in build.BUILTIN:
                raise BenchmarkError(f"floor: {inst.fmu.name} is not a built-in FMU")
            module, cls = build.BUILTIN[inst.fmu.stem]
            self.slaves[name] = getattr(importlib.import_module(f"bridgelift.fmus.{module}"),
                                        cls)(instance_name=name)
            self.refs[name] = {v.name: v.value_reference for v in self.slaves[name].vars.values()}

    def handle(self, name, variables):
        """What get/set take for `variables` of instance `name`: their value references."""
        return [self.refs[name][v] for v in variables]

    def initialize(self, sc):
        """Setup, parameters and start values, initialization mode in and out."""
        for name, slave in self.slaves.items():
            slave.setup_experiment(sc.start, sc.stop, None)
            inst = sc.instances[name]
            for var, value in {**inst.parameters, **inst.start}.items():
                slave.set_real([self.refs[name][var]], [float(value)])
            slave.enter_initialization_mode()
            slave.exit_initialization_mode()

    def get(self, name, handle):
        """Values of the outputs behind `handle`."""
        return self.slaves[name].get_real(handle)

    def set(self, name, handle, values):
        """Set the inputs behind `handle`."""
        self.slaves[name].set_real(handle, values)

    def do_step(self, name, t, h):
        """One communication step of instance `name`."""
        if not self.slaves[name].do_step(t, h):
            raise BenchmarkError(f"floor: {name}.do_step failed at t={t} s")

    def calls(self, name):
        """(get, set, do_step) of instance `name` as the loop calls them: here the FMU class's
        own methods, so that the floor holds no dispatch of this driver (do_step returns
        False on failure)."""
        slave = self.slaves[name]
        return slave.get_real, slave.set_real, slave.do_step

    def close(self):
        """Terminate every instance."""
        for slave in self.slaves.values():
            slave.terminate()


class _SplitDriver(_PythonDriver):
    """_PythonDriver that records every call by instance (to replay one FMU alone) and counts
    the rhs evaluations and closed-form steps of each FMU's integrator."""

    def __init__(self, sc):
        super().__init__(sc)
        self.log = {name: [] for name in self.slaves}  # ("set"|"get"|"step", args)
        self.rhs_calls = {name: 0 for name in self.slaves}
        self.exact_steps = {name: 0 for name in self.slaves}
        for name, slave in self.slaves.items():
            slave.step_rhs = self._counting(name, slave.step_rhs)
            slave.step_solution = self._counting_exact(name, slave.step_solution)

    def _counting(self, name, step_rhs):
        def counted_step_rhs():
            f = step_rhs()

            def counted(t, y):
                self.rhs_calls[name] += 1
                return f(t, y)
            return counted
        return counted_step_rhs

    def _counting_exact(self, name, step_solution):
        def counted_step_solution(current_time, step_size):
            solution = step_solution(current_time, step_size)
            self.exact_steps[name] += solution is not None
            return solution
        return counted_step_solution

    def get(self, name, handle):
        """As _PythonDriver.get, recorded."""
        self.log[name].append(("get", (handle,)))
        return super().get(name, handle)

    def set(self, name, handle, values):
        """As _PythonDriver.set, recorded."""
        self.log[name].append(("set", (handle, list(values))))
        super().set(name, handle, values)

    def do_step(self, name, t, h):
        """As _PythonDriver.do_step, recorded."""
        self.log[name].append(("step", (t, h)))
        super().do_step(name, t, h)

    def calls(self, name):
        """(get, set, do_step) of instance `name`, recorded."""
        return (lambda handle: self.get(name, handle), lambda handle, v: self.set(name, handle, v),
                lambda t, h: self.do_step(name, t, h))

    def close(self):
        """Keep the integrators' step counts, then terminate."""
        self.steps = {name: (s._n_accepted, s._n_rejected) for name, s in self.slaves.items()}
        super().close()


def _replay(sc, name, calls, with_gets) -> float:
    """Process CPU time [s] of one FMU (a fresh _PythonDriver instance) making `calls` alone:
    its do_step and set calls, and its get calls if `with_gets`. The inputs are those the
    coupled run set, so the FMU computes what it computed there."""
    driver = _PythonDriver(sc)
    slave = driver.slaves[name]
    plan = [(kind, args) for kind, args in calls if with_gets or kind != "get"]
    setup = sc.instances[name]
    try:
        slave.setup_experiment(sc.start, sc.stop, None)
        for var, value in {**setup.parameters, **setup.start}.items():
            slave.set_real([driver.refs[name][var]], [float(value)])
        slave.enter_initialization_mode()
        slave.exit_initialization_mode()
        do_step, get_real, set_real = slave.do_step, slave.get_real, slave.set_real
        gc.collect()
        cpu0 = time.process_time()
        for kind, args in plan:
            if kind == "step":
                do_step(*args)
            elif kind == "get":
                get_real(*args)
            else:
                set_real(*args)
        return time.process_time() - cpu0
    finally:
        driver.close()


def floor_split(sc, order, repeat=3) -> dict:
    """Per instance: CPU µs/step of its do_step and set calls and of its get calls, each FMU
    replaying alone what it did in a floor run (best of `repeat`); and from that run, rhs
    evaluations, internal steps and closed-form steps (`step_solution`) per communication step."""
    recorder = _SplitDriver(sc)
    n = run_floor(sc, order, lambda _: recorder).n_steps
    split = {}
    for name in order:
        calls = recorder.log[name]
        steps_sets = min(_replay(sc, name, calls, False) for _ in range(repeat))
        everything = min(_replay(sc, name, calls, True) for _ in range(repeat))
        split[name] = {"do_step_set_us": round(1e6 * steps_sets / n, 2),
                       "get_us": round(1e6 * max(everything - steps_sets, 0.0) / n, 2),
                       "rhs_per_step": round(recorder.rhs_calls[name] / n, 3),
                       "exact_per_step": round(recorder.exact_steps[name] / n, 3),
                       "accepted_per_step": round(recorder.steps[name][0] / n, 3),
                       "rejected_per_step": round(recorder.steps[name][1] / n, 3)}
    return split


def print_floor_split(split: dict, floor: dict) -> None:
    """The floor by FMU: where the FMUs' Python time goes and how many rhs evaluations it buys."""
    total = sum(f["do_step_set_us"] + f["get_us"] for f in split.values())
    print(f"\nFloor by FMU (CPU, each FMU replaying its calls of a floor run alone, best of 3: "
          f"{total:.1f} µs/step together; the floor's {floor['cpu_us_per_step']:.1f} CPU µs/step "
          f"add the harness's own loop):")
    for name, f in split.items():
        exact = f", {f['exact_per_step']:.2f} of them closed-form" if f["exact_per_step"] else ""
        print(f"  {name:<12} do_step+set {f['do_step_set_us']:5.1f} µs/step, get {f['get_us']:4.1f} "
              f"µs/step; {f['rhs_per_step']:.2f} rhs evaluations/step ({f['accepted_per_step']:.2f} "
              f"accepted{exact}, {f['rejected_per_step']:.2f} rejected internal steps/step)")


class _FmiDriver:
    """FmuSlave's hot path (ctypes into the FMUs' binaries) without our master around it."""

    def __init__(self, sc):
        self.slaves = {}
        try:
            for name, inst in sc.instances.items():
                self.slaves[name] = FmuSlave(inst.fmu, name)
        except BaseException:
            self.close()
            raise

    def handle(self, name, variables):
        """A RealRefs batch for `variables` of instance `name`."""
        return self.slaves[name].real_refs(variables)

    def initialize(self, sc):
        """Setup, parameters and start values, initialization mode in and out."""
        for name, slave in self.slaves.items():
            slave.setup(sc.start, sc.stop)
            inst = sc.instances[name]
            for var, value in {**inst.parameters, **inst.start}.items():
                slave.set(var, value)
            slave.enter_initialization_mode()
            slave.exit_initialization_mode()

    def get(self, name, handle):
        """Values of the outputs behind `handle` (one fmi2GetReal)."""
        return self.slaves[name].get_reals(handle)

    def set(self, name, handle, values):
        """Set the inputs behind `handle` (one fmi2SetReal)."""
        self.slaves[name].set_reals(handle, values)

    def do_step(self, name, t, h):
        """One fmi2DoStep of instance `name`."""
        self.slaves[name].do_step(t, h)

    def calls(self, name):
        """(get, set, do_step) of instance `name`: FmuSlave's own methods (they raise on failure)."""
        slave = self.slaves[name]
        return slave.get_reals, slave.set_reals, slave.do_step

    def close(self):
        """Terminate and free every instance."""
        for slave in self.slaves.values():
            slave.terminate()
            slave.free()


def run_floor(sc, order, driver_class) -> Sample:
    """A hand-written Jacobi loop making exactly our master's calls, through `driver_class`.

    Per step, like `Jacobi` plus the recording of `Execution`: every do_step; then in
    `order` one set of the inputs fed by instances already read and one get of the
    instance's connected outputs and its recorded variables; then the remaining inputs;
    then one get per instance without connected outputs of its recorded variables. With `_PythonDriver` this is the FMUs' own Python work, with
    `_FmiDriver` that plus the FMI boundary (ctypes, pythonfmu's binary).
    """
    driver = driver_class(sc)
    position = {name: i for i, name in enumerate(order)}
    connected = {name: [] for name in order}
    for src, var, _, _ in sc.connections:
        if var not in connected[src]:
            connected[src].append(var)
    for name in order:
        # As the master does (CouplingAlgorithm.read_along): the recorded variables of an
        # instance with connected outputs come in the same get as those.
        if connected[name]:
            connected[name] += [v for i, v in sc.record if i == name and v not in connected[name]]
    plan, late = [], []
    for name in order:
        incoming = [(dv, si, connected[si].index(sv))
                    for si, sv, di, dv in sc.connections if di == name]
        for group, keep in ((plan, lambda c: position[c[1]] < position[name]),
                            (late, lambda c: position[c[1]] >= position[name])):
            chosen = [c for c in incoming if keep(c)]
            group.append((name, driver.handle(name, [c[0] for c in chosen]) if chosen else None,
                          [(c[1], c[2]) for c in chosen],
                          driver.handle(name, connected[name])
                          if group is plan and connected[name] else None))
    others = []
    for name in order:
        variables = [v for i, v in sc.record if i == name and v not in connected[name]]
        if variables:
            others.append((name, driver.handle(name, variables), variables))
    values = {name: [] for name in order}
    calls = {name: driver.calls(name) for name in order}
    plan = [(name, in_handle, sources, out_handle, calls[name][0], calls[name][1])
            for name, in_handle, sources, out_handle in plan]
    late = [(name, in_handle, sources, calls[name][1]) for name, in_handle, sources, _ in late
            if in_handle is not None]
    others_named = others
    others = [(calls[name][0], handle) for name, handle, _ in others]
    steppers = [(name, calls[name][2]) for name in order]
    if CHECKED[1] in connected[CHECKED[0]]:
        i_checked = connected[CHECKED[0]].index(CHECKED[1])
        pick = lambda recorded: values[CHECKED[0]][i_checked]
    else:
        names = [(name, variables) for name, _, variables in others_named]
        k_checked = next(k for k, o in enumerate(names) if o[0] == CHECKED[0] and CHECKED[1] in o[1])
        i_checked = names[k_checked][1].index(CHECKED[1])
        pick = lambda recorded: recorded[k_checked][i_checked]

    def exchange():
        """Inputs consistent with outputs, in `order`, as `CouplingAlgorithm._exchange` does."""
        for name, in_handle, sources, out_handle, get, set_ in plan:
            if in_handle is not None:
                set_(in_handle, [values[s][i] for s, i in sources])
            values[name] = get(out_handle) if out_handle is not None else []
        for name, in_handle, sources, set_ in late:
            set_(in_handle, [values[s][i] for s, i in sources])

    start, stop, step = (round(x * NS_PER_S) for x in (sc.start, sc.stop, sc.step))
    n_steps = -((start - stop) // step)
    rows, tick = [], start
    gc.collect()
    cpu0, wall0 = time.process_time(), time.perf_counter()
    try:
        driver.initialize(sc)
        exchange()
        for n in range(n_steps):
            next_tick = min(start + (n + 1) * step, stop)
            t, h = tick / NS_PER_S, (next_tick - tick) / NS_PER_S
            for name, do_step in steppers:
                if do_step(t, h) is False:
                    raise BenchmarkError(f"floor: {name}.do_step failed at t={t} s")
            exchange()
            rows.append(pick([get(handle) for get, handle in others] if others else None))
            tick = next_tick
    finally:
        driver.close()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return Sample(wall, cpu, n_steps, rows)


# --------------------------------------------------------------------------- the bare loop

def run_bare(sc, order) -> Sample:
    """Gauss-Seidel on raw ctypes FMI 2.0 calls, no master: the floor `bridgelift.simulate` is measured against.

    From loading the FMUs to freeing them, as a `simulate` call: fmpy extracts and
    instantiates them, then the loop calls fmi2SetReal, fmi2DoStep and fmi2GetReal through
    ctypes function pointers with preallocated buffers. fmi2GetReal writes every recorded
    output straight into its place in a preallocated numpy array (time, then the scenario's
    `record`); the inputs are copied from there. Per step, in `order`: set the inputs whose
    sources have stepped, step, read; then set the inputs fed backwards. The sample's `extra`
    holds the array and its column names, to compare with `simulate` value for value.
    """
    import ctypes

    import fmpy
    import numpy as np
    from fmpy.fmi2 import FMU2Slave

    position = {name: k for k, name in enumerate(order)}
    columns = [(i, v) for name in order for i, v in sc.record if i == name]
    if len(columns) != len(sc.record):
        raise BenchmarkError("bare loop: every recorded variable must belong to an instance")
    column = {c: k + 1 for k, c in enumerate(columns)}
    start, stop, step = (round(x * NS_PER_S) for x in (sc.start, sc.stop, sc.step))
    n_steps = -((start - stop) // step)
    width = len(columns) + 1
    gc.collect()
    cpu0, wall0 = time.process_time(), time.perf_counter()
    data = np.empty((n_steps + 1, width))
    flat = memoryview(data).cast("B").cast("d")  # Python floats out of the array, fast
    fmus, folders = {}, []
    try:
        plan, late = [], []
        for name in order:
            inst = sc.instances[name]
            md = fmucheck.read_checked(inst.fmu)  # as the master reads it
            refs = {v.name: v for v in md.modelVariables}
            folders.append(tempfile.mkdtemp(prefix="bridgelift_bare_"))
            fmpy.extract(str(inst.fmu), unzipdir=folders[-1])
            fmu = fmus[name] = FMU2Slave(guid=md.guid, unzipDirectory=folders[-1],
                                         modelIdentifier=md.coSimulation.modelIdentifier,
                                         instanceName=name)
            fmu.instantiate()
            fmu.setupExperiment(startTime=sc.start, stopTime=sc.stop)
            for var, value in {**inst.parameters, **inst.start}.items():
                if refs[var].type != "Real":
                    raise BenchmarkError(f"bare loop: {name}.{var} is not Real")
                fmu.setReal([refs[var].valueReference], [float(value)])
            fmu.enterInitializationMode()
            dll, component = fmu.dll, ctypes.c_void_p(fmu.component)
            do_step, get, set_ = dll["fmi2DoStep"], dll["fmi2GetReal"], dll["fmi2SetReal"]
            do_step.argtypes = (ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
            get.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
            for f in (do_step, get, set_):
                f.restype = ctypes.c_int
            outputs = [v for i, v in columns if i == name]
            out_refs = (ctypes.c_uint * len(outputs))(*[refs[v].valueReference for v in outputs])
            # The outputs' place in row 0; row n is n * width doubles further on.
            out_at = data.ctypes.data + 8 * column[(name, outputs[0])] if outputs else None
            inputs = {"early": [], "late": []}
            for si, sv, di, dv in sc.connections:
                if di == name:
                    inputs["early" if position[si] < position[name] else "late"].append(
                        (refs[dv].valueReference, column[(si, sv)]))
            batches = {}
            for kind, chosen in inputs.items():
                batches[kind] = None if not chosen else (
                    (ctypes.c_uint * len(chosen))(*[r for r, _ in chosen]), len(chosen),
                    (ctypes.c_double * len(chosen))(), [k for _, k in chosen])
            plan.append((component, do_step, get, set_, out_refs, len(outputs), out_at, batches["early"]))
            if batches["late"] is not None:
                late.append((component, set_, batches["late"]))

        def set_inputs(component, set_, batch, row):
            refs, n, buffer, at = batch
            for q, k in enumerate(at):
                buffer[q] = flat[row + k]
            if set_(component, refs, n, buffer):
                raise BenchmarkError("bare loop: fmi2SetReal failed")

        def exchange(row):
            for component, _, get, set_, out_refs, n, out_at, early in plan:
                if early is not None:
                    set_inputs(component, set_, early, row)
                if out_at is not None and get(component, out_refs, n, out_at + 8 * row):
                    raise BenchmarkError("bare loop: fmi2GetReal failed")
            for component, set_, batch in late:
                set_inputs(component, set_, batch, row)

        data[0, 0] = sc.start
        exchange(0)
        for fmu in fmus.values():
            fmu.exitInitializationMode()
        exchange(0)
        tick = start
        for n in range(n_steps):
            next_tick = min(start + (n + 1) * step, stop)
            t, h = tick / NS_PER_S, (next_tick - tick) / NS_PER_S
            row = (n + 1) * width
            flat[row] = next_tick / NS_PER_S
            for component, do_step, get, set_, out_refs, k, out_at, early in plan:
                if early is not None:
                    refs, m, buffer, at = early
                    for q, j in enumerate(at):
                        buffer[q] = flat[row + j]
                    if set_(component, refs, m, buffer):
                        raise BenchmarkError(f"bare loop: fmi2SetReal failed at t={t} s")
                if do_step(component, t, h, 1):
                    raise BenchmarkError(f"bare loop: fmi2DoStep failed at t={t} s")
                if out_at is not None and get(component, out_refs, k, out_at + 8 * row):
                    raise BenchmarkError(f"bare loop: fmi2GetReal failed at t={t} s")
            for component, set_, (refs, m, buffer, at) in late:
                for q, j in enumerate(at):
                    buffer[q] = flat[row + j]
                if set_(component, refs, m, buffer):
                    raise BenchmarkError(f"bare loop: fmi2SetReal failed at t={t} s")
            tick = next_tick
        for fmu in fmus.values():
            fmu.terminate()
    finally:
        for fmu in fmus.values():
            fmu.freeInstance()
            fmu.freeLibrary()
        for folder in folders:
            shutil.rmtree(folder, ignore_errors=True)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    k = column[CHECKED]
    return Sample(wall, cpu, n_steps, data[1:, k].tolist(),
                  {"data": data, "names": ["time"] + [f"{i}.{v}" for i, v in columns]})


def run_simulate(sc, out: Path | None = None) -> Sample:
    """`bridgelift.simulate(sc, out=out)`, the whole call timed; `extra` holds its data."""
    import bridgelift

    gc.collect()
    cpu0, wall0 = time.process_time(), time.perf_counter()
    result = bridgelift.simulate(sc, out=out)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    if not result.ok:
        raise BenchmarkError(f"bridgelift.simulate failed: {result.reason}")
    return Sample(wall, cpu, result.summary["steps"], result.data[".".join(CHECKED)][1:].tolist(),
                  {"data": result.data})


def same_results(bare: Sample, simulated: Sample) -> bool:
    """True if `simulate` kept exactly the bare loop's values: the same columns, every value bit for bit."""
    data, names = bare.extra["data"], bare.extra["names"]
    other = simulated.extra["data"]
    return (set(names) == set(other.dtype.names) and len(other) == len(data)
            and all(data[:, k].tobytes() == other[name].tobytes() for k, name in enumerate(names)))


# --------------------------------------------------------------------------- libcosim

def probe_libcosim() -> tuple[dict | None, str | None]:
    """libcosim's version if libcosimpy and its native library load, else (None, why not)."""
    try:
        import ctypes

        from libcosimpy import CosimLogging
        from libcosimpy._internal import libcosimc

        class Version(ctypes.Structure):
            """libcosimc's `cosim_version`."""

            _fields_ = [("major", ctypes.c_int), ("minor", ctypes.c_int), ("patch", ctypes.c_int)]

        lib = libcosimc()
        info = {}
        for key, function in (("libcosim", "cosim_libcosim_version"),
                              ("libcosimc", "cosim_libcosimc_version")):
            f = lib[function]
            f.restype, f.argtypes = Version, []
            v = f()
            info[key] = f"{v.major}.{v.minor}.{v.patch}"
        try:
            from importlib.metadata import version
            info["libcosimpy"] = version("libcosimpy")
        except Exception:  # only informative
            info["libcosimpy"] = "?"
        # libcosim logs every FMI call at debug level to stderr by default.
        CosimLogging.log_output_level(CosimLogging.CosimLogLevel.WARNING)
        return info, None
    except ImportError as e:
        return None, f"libcosimpy is not importable ({e})"
    except (OSError, AttributeError) as e:
        return None, f"libcosimpy is installed but its native library libcosimc does not load ({e})"


def _thread_usage() -> dict[int, tuple[float, float, int]]:
    """(user CPU [s], system CPU [s], voluntary context switches) so far of each thread, by native id.

    Linux /proc only; {} elsewhere.
    """
    ticks = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    result = {}
    try:
        entries = os.listdir("/proc/self/task")
    except OSError:
        return result
    for tid in entries:
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                # The command name may contain spaces: fields are counted after its ')'.
                fields = f.read().rsplit(")", 1)[1].split()
            with open(f"/proc/self/task/{tid}/status") as f:
                switches = int(f.read().split("\nvoluntary_ctxt_switches:")[1].split()[0])
        except (OSError, IndexError, ValueError):
            continue
        result[int(tid)] = (int(fields[11]) / ticks, int(fields[12]) / ticks, switches)
    return result


def _usage_of(before, after, tids, n_steps) -> dict:
    """User and system CPU [s] and voluntary context switches per step of threads `tids` between two snapshots."""
    user = sys_ = switches = 0.0
    for tid in tids:
        if tid in after:
            b = before.get(tid, (0.0, 0.0, 0))
            user += after[tid][0] - b[0]
            sys_ += after[tid][1] - b[1]
            switches += after[tid][2] - b[2]
    return {"user_s": round(user, 2), "system_s": round(sys_, 2),
            "voluntary_switches_per_step": round(switches / max(n_steps, 1), 2)}


def run_libcosim(sc, observer_kind: str, one_cpu: bool = False) -> Sample:
    """Run `sc` in libcosim's default execution (fixed-step algorithm), observer 'ts' or 'lv'.

    'ts': a time-series observer on the scenario's recorded variables; 'lv': a last-value
    observer, which exposes and reads every variable of every instance. `one_cpu` confines
    the process to one CPU while the execution exists (Linux only): its worker threads
    inherit that from the thread that creates them.
    """
    allowed = None
    if one_cpu:
        allowed = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(allowed)})
    try:
        return _run_libcosim(sc, observer_kind)
    finally:
        if allowed is not None:
            os.sched_setaffinity(0, allowed)


def _run_libcosim(sc, observer_kind: str) -> Sample:
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    def check(ok, what):
        """BenchmarkError with libcosim's last error message unless `ok`."""
        if not ok:
            raise BenchmarkError(f"libcosim: {what} failed: {get_last_error_message()}")

    step_ns, stop_ns = round(sc.step * NS_PER_S), round(sc.stop * NS_PER_S)
    if round(sc.start * NS_PER_S) != 0:
        raise BenchmarkError("libcosimpy's from_step_size starts at t = 0; the scenario does not")
    if sc.events:
        raise BenchmarkError("scenario events have no libcosim counterpart in this benchmark")
    threads_before = set(_thread_usage())
    execution = CosimExecution.from_step_size(step_ns)
    # The fixed-step algorithm spawns its worker threads when it is constructed.
    workers = set(_thread_usage()) - threads_before
    local_slaves, index, variables = [], {}, {}
    for name, inst in sc.instances.items():
        local_slaves.append(CosimLocalSlave(str(inst.fmu), name))
        index[name] = execution.add_local_slave(local_slaves[-1])
        check(index[name] >= 0, f"adding {inst.fmu.name} as {name}")
        variables[name] = {v.name.decode(): (v.reference, CosimVariableType(v.type))
                           for v in execution.slave_variables(index[name])}
    setters = {CosimVariableType.REAL: execution.real_initial_value,
               CosimVariableType.INTEGER: execution.integer_initial_value,
               CosimVariableType.BOOLEAN: execution.boolean_initial_value,
               CosimVariableType.STRING: execution.string_initial_value}
    for name, inst in sc.instances.items():
        for var, value in {**inst.parameters, **inst.start}.items():
            ref, kind = variables[name][var]
            check(setters[kind](index[name], ref, value), f"initial value {name}.{var} = {value!r}")
    for si, sv, di, dv in sc.connections:
        rc = execution.connect_real_variables(index[si], variables[si][sv][0],
                                              index[di], variables[di][dv][0])
        check(rc == 0, f"connecting {si}.{sv} -> {di}.{dv}")
    n_expected = -(-stop_ns // step_ns)
    if observer_kind == "ts":
        observer = CosimObserver.create_time_series(buffer_size=n_expected + 1)
    else:
        observer = CosimObserver.create_last_value()
    check(execution.add_observer(observer), "adding the observer")
    if observer_kind == "ts":
        for inst, var in sc.record:
            ref, kind = variables[inst][var]
            check(observer.start_time_series(index[inst], ref, kind), f"observing {inst}.{var}")
    gc.collect()
    main = threading.get_native_id()
    usage_before = _thread_usage()
    cpu0, wall0 = time.process_time(), time.perf_counter()
    ok = execution.simulate_until(stop_ns)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    usage_after = _thread_usage()
    check(ok, "simulate_until")
    status = execution.status()
    n_steps = round(status.current_time / step_ns)
    i_psi, r_psi = index[CHECKED[0]], variables[CHECKED[0]][CHECKED[1]][0]
    if observer_kind == "ts":
        # From step 1: libcosimpy trims as many samples as it finds step numbers equal to 0,
        # so a read that starts at step 0 silently loses the last sample.
        _, steps, checked = observer.time_series_real_samples(i_psi, r_psi, from_step=1,
                                                              sample_count=n_steps)
        if list(steps) != list(range(1, n_steps + 1)):
            raise BenchmarkError(f"libcosim time series: steps {steps[:3]}...{steps[-3:]}, "
                                 f"expected 1..{n_steps}")
    else:
        checked = [observer.last_real_values(i_psi, [r_psi])[0]]
    others = set(usage_after) - workers - {main}
    extra = {"worker_threads": len(workers),
             "workers": _usage_of(usage_before, usage_after, workers, n_steps),
             "main_thread": _usage_of(usage_before, usage_after, {main}, n_steps),
             "other_threads": _usage_of(usage_before, usage_after, others, n_steps)}
    del observer, execution, local_slaves  # frees the instances before the next case runs
    gc.collect()
    return Sample(wall, cpu, n_steps, checked, extra)


# --------------------------------------------------------------------------- reporting

CASES = {
    "ours jacobi": "our master, Jacobi",
    "ours gauss-seidel": "our master, Gauss-Seidel",
    "ours gs csv": "our master, Gauss-Seidel, writing results.csv as `bridgelift run` does",
    "libcosim ts": "libcosim fixed-step, time-series observer on the same variables",
    "libcosim lv": "libcosim fixed-step, last-value observer (reads every variable)",
    "libcosim ts 1cpu": "libcosim ts with the process confined to one CPU while it runs",
    "floor": "FMU Python classes called directly, our master's calls: no master, no FMI",
    "floor+fmi": "the same calls through FMI (FmuSlave's ctypes hot path), no master",
    "bare gs": "Gauss-Seidel in raw ctypes FMI calls, preallocated buffers, outputs into a numpy "
               "array: from loading the FMUs to freeing them",
    "simulate": "bridgelift.simulate of the scenario (Gauss-Seidel), the whole call, nothing written",
    "simulate csv": "bridgelift.simulate with out=: results.csv and summary.json written too",
}
SIMULATE_TARGET = 1.15
"""`bridgelift.simulate` over the bare loop that issue 17 asks for (1.41 before it)."""
CSV_TARGET_US = 7.0
"""What writing results.csv may add to a `simulate` call [µs/step] (issue 17; 13.9 before it)."""


def figures(samples: list[Sample]) -> dict:
    """Best and median wall time [s], steps per second and µs per step (from the best) of one case."""
    walls = [s.wall for s in samples]
    best = min(walls)
    n = samples[0].n_steps
    return {"steps": n, "wall_s": [round(w, 4) for w in walls], "best_s": round(best, 4),
            "median_s": round(statistics.median(walls), 4),
            "cpu_s_best_run": round(samples[walls.index(best)].cpu, 4),
            "steps_per_s": round(n / best, 1), "us_per_step": round(best / n * 1e6, 2),
            "us_per_step_median": round(statistics.median(walls) / n * 1e6, 2),
            "cpu_us_per_step": round(min(s.cpu for s in samples) / n * 1e6, 2)}


def print_table(results: dict) -> None:
    """One line per case: best and median wall time, steps, steps/s, µs/step, CPU time."""
    print(f"\n{'case':<19} {'best [s]':>9} {'median [s]':>10} {'steps':>7} {'steps/s':>9} "
          f"{'µs/step':>9} {'median µs/step':>14} {'cpu [s]':>8} {'cpu µs/step':>11}")
    for name, f in results.items():
        print(f"{name:<19} {f['best_s']:>9.3f} {f['median_s']:>10.3f} {f['steps']:>7d} "
              f"{f['steps_per_s']:>9.0f} {f['us_per_step']:>9.1f} {f['us_per_step_median']:>14.1f} "
              f"{f['cpu_s_best_run']:>8.3f} {f['cpu_us_per_step']:>11.1f}")
    print("  (cpu: process CPU time of the best run; cpu µs/step: of the least-CPU run. On a busy "
          "machine the wall times include waiting for a CPU, and the CPU time is the fairer figure "
          "of a single-threaded case; libcosim's includes its worker thread.)")
    for name in results:
        print(f"  {name:<17} {CASES[name]}")


def profile_ours(sc, top: int = 12) -> dict:
    """One Jacobi run of our master under cProfile; own time by where the code lives.

    cProfile slows small Python functions most, i.e. the FMUs' model code; the shares are
    indicative, the floor case is the unbiased figure for the FMUs' own cost.
    """
    profiler = cProfile.Profile()
    profiler.enable()
    sample = run_ours(sc, "jacobi")
    profiler.disable()
    stats = pstats.Stats(profiler)
    master_dir = str(Path(importlib.import_module("bridgelift.master").__file__).parent)
    categories: dict[str, float] = {}
    rows = []
    for (filename, line, function), (_, calls, own, _, _) in stats.stats.items():
        if "bridgelift_fmu_" in filename:
            category = "FMU model code (embedded bridgelift copy: rk, rhs, physics)"
        elif "pythonfmu" in filename:
            category = "pythonfmu Python side (Fmi2Slave dispatch, getters/setters)"
        elif filename.startswith(master_dir):
            category = "our master (bridgelift.master)"
        elif filename == "~":
            category = "builtins and C calls (ctypes FMI calls included)"
        else:
            category = "other Python (benchmark, stdlib)"
        categories[category] = categories.get(category, 0.0) + own
        rows.append((own, calls, f"{Path(filename).name}:{line}({function})"))
    total = sum(categories.values())
    print(f"\nProfile of one 'ours jacobi' run under cProfile ({sample.wall:.2f} s wall with the "
          f"profiler, {total:.2f} s own time in total):")
    for category, own in sorted(categories.items(), key=lambda kv: -kv[1]):
        print(f"  {own:7.2f} s  {100 * own / total:5.1f} %  {category}")
    print(f"  top {top} functions by own time:")
    for own, calls, where in sorted(rows, reverse=True)[:top]:
        print(f"  {own:7.2f} s  {calls:>9d} calls  {where}")
    return {k: round(v, 3) for k, v in categories.items()}


def main(argv=None) -> int:
    """Run the benchmark; 0 when every case ran (also without libcosimpy), 1 when a case failed."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stop", type=float, default=20.0, help="stop time [s] (default 20)")
    parser.add_argument("--step", type=float, default=1e-3, help="communication step [s] (default 1e-3)")
    parser.add_argument("--repeat", type=int, default=1, help="timed runs per case (default 1)")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    parser.add_argument("--profile", action="store_true",
                        help="also profile one Jacobi run of our master with cProfile")
    parser.add_argument("--cases", help="comma-separated cases to run (default: all); "
                        "'floor' is always run, the other figures are relative to it")
    args = parser.parse_args(argv)
    if args.repeat < 1 or not args.stop > 0 or not args.step > 0:
        parser.error("--repeat must be >= 1, --stop and --step > 0")

    libcosim, why_not = probe_libcosim()
    print(f"bridgelift master vs libcosim, {datetime.date.today()}, {platform.node()}, "
          f"{os.cpu_count()} CPUs, Python {platform.python_version()}")
    if libcosim is None:
        print(f"\n*** libcosim cases SKIPPED: {why_not}.\n*** Install it with "
              f"`pip install -e \".[bench]\"`; our master is measured alone.\n")
    else:
        print("libcosim " + ", ".join(f"{k} {v}" for k, v in libcosim.items()))

    with tempfile.TemporaryDirectory(prefix="bridgelift_bench_") as tmp:
        t0 = time.perf_counter()
        fmus = build.build_all(tmp)
        print(f"FMUs built in {time.perf_counter() - t0:.1f} s: {', '.join(p.name for p in fmus.values())}")
        load = lambda stop: loader.load(SCENARIO, tmp, catalogue=BUILTIN, step=args.step, stop=stop)
        sc, warm = load(args.stop), load(min(args.stop, WARMUP_STOP))
        order = coupling_order(sc)
        print(f"scenario {SCENARIO.relative_to(REPO)}: step {sc.step:g} s, {sc.start:g} .. {sc.stop:g} s")
        for name, inst in sc.instances.items():
            print(f"  {name}: {inst.fmu.name}, parameters {inst.parameters}, start {inst.start}")
        print("  connections: " + ", ".join(f"{a}.{b} -> {c}.{d}" for a, b, c, d in sc.connections))
        print(f"  recorded (the scenario's default, on our side and by libcosim's time-series "
              f"observer): {len(sc.record)} variables: " + ", ".join(f"{i}.{v}" for i, v in sc.record))
        print(f"  coupling order: {' -> '.join(order)}")

        runners = {
            "ours jacobi": lambda s: run_ours(s, "jacobi"),
            "ours gauss-seidel": lambda s: run_ours(s, "gauss-seidel"),
            "ours gs csv": lambda s: run_ours(s, "gauss-seidel", Path(tmp) / "results.csv"),
            "libcosim ts": lambda s: run_libcosim(s, "ts"),
            "libcosim lv": lambda s: run_libcosim(s, "lv"),
            "libcosim ts 1cpu": lambda s: run_libcosim(s, "ts", one_cpu=True),
            "floor": lambda s: run_floor(s, order, _PythonDriver),
            "floor+fmi": lambda s: run_floor(s, order, _FmiDriver),
            "bare gs": lambda s: run_bare(s, order),
            "simulate": lambda s: run_simulate(s),
            "simulate csv": lambda s: run_simulate(s, Path(tmp) / "simulate"),
        }
        if args.cases:
            wanted = {c.strip() for c in args.cases.split(",")} | {"floor"}
            unknown = wanted - set(runners)
            if unknown:
                parser.error(f"--cases: unknown {', '.join(sorted(unknown))}; known: {', '.join(runners)}")
            runners = {k: v for k, v in runners.items() if k in wanted}
        if libcosim is None:
            runners = {k: v for k, v in runners.items() if not k.startswith("libcosim")}
        elif not hasattr(os, "sched_setaffinity"):
            runners.pop("libcosim ts 1cpu", None)
        names = list(runners)
        samples: dict[str, list[Sample]] = {name: [] for name in names}
        try:
            for name in names:
                runners[name](warm)
            for r in range(args.repeat):
                rotated = names[r % len(names):] + names[:r % len(names)]
                for name in rotated:
                    print(f"  repeat {r + 1}/{args.repeat}: {name} ...", end="", flush=True)
                    samples[name].append(runners[name](sc))
                    print(f" {samples[name][-1].wall:.3f} s", flush=True)
            split = floor_split(sc, order) if "floor" in runners else None
            reference = (run_ours(sc, JacobiLibcosimOrder)
                         if libcosim is not None and "libcosim ts" in runners else None)
            profile = profile_ours(sc) if args.profile else None
        except BenchmarkError as e:
            print(f"\nbenchmark failed: {e}", file=sys.stderr)
            return 1

    results = {name: figures(s) for name, s in samples.items()}
    print_table(results)
    report = {"date": str(datetime.date.today()), "host": platform.node(), "cpus": os.cpu_count(),
              "python": platform.python_version(), "libcosim": libcosim,
              "libcosim_skipped": why_not,
              "settings": {"scenario": str(SCENARIO.relative_to(REPO)), "step": sc.step,
                           "start": sc.start, "stop": sc.stop, "repeat": args.repeat,
                           "recorded": [f"{i}.{v}" for i, v in sc.record]},
              "cases": results, "descriptions": CASES}
    floor = results["floor"]["us_per_step"]
    print_floor_split(split, results["floor"])
    floor_cpu = results["floor"]["cpu_us_per_step"]
    alone = sum(f["do_step_set_us"] + f["get_us"] for f in split.values())
    report["fmus_alone_cpu_us_per_step"] = round(alone, 2)
    verdict = lambda us: "meets" if us <= FLOOR_TARGET_US else "ABOVE"
    print(f"  target {FLOOR_TARGET_US:g} µs/step: floor {floor:.1f} wall ({verdict(floor)}), "
          f"{floor_cpu:.1f} CPU ({verdict(floor_cpu)}); the FMUs alone {alone:.1f} CPU "
          f"({verdict(alone)})")
    report["floor_split"] = split
    print(f"\nOverhead above the floor ({floor:.1f} µs/step of FMU Python work):")
    for name, f in results.items():
        if name != "floor":
            print(f"  {name:<19} {f['us_per_step'] - floor:+8.1f} µs/step "
                  f"({f['us_per_step'] / floor:.2f}x the floor)")

    if {"ours gs csv", "ours gauss-seidel"} <= set(results):
        csv_us = results["ours gs csv"]["us_per_step"] - results["ours gauss-seidel"]["us_per_step"]
        share = csv_us / results["ours gs csv"]["us_per_step"]
        report["csv_us_per_step"] = round(csv_us, 2)
        print(f"\nWriting results.csv ({len(sc.record) + 1} columns): {csv_us:+.1f} µs/step, "
              f"{100 * share:.0f} % of a Gauss-Seidel run that writes it")
    if {"bare gs", "simulate"} <= set(results):
        ratio = results["simulate"]["best_s"] / results["bare gs"]["best_s"]
        median = results["simulate"]["median_s"] / results["bare gs"]["median_s"]
        same = same_results(samples["bare gs"][0], samples["simulate"][0])
        cpu = results["simulate"]["cpu_us_per_step"] / results["bare gs"]["cpu_us_per_step"]
        report["simulate_over_bare"] = {"best": round(ratio, 3), "median": round(median, 3),
                                        "cpu": round(cpu, 3), "identical": same}
        print(f"\nbridgelift.simulate / bare ctypes loop (Gauss-Seidel, best of {args.repeat}; median in "
              f"brackets): {ratio:.3f}x ({median:.3f}x), target <= {SIMULATE_TARGET:g}x: "
              f"{'meets' if ratio <= SIMULATE_TARGET else 'ABOVE'}; in CPU time {cpu:.3f}x; every value "
              f"bit-identical: {'yes' if same else 'NO'}")
    if {"simulate", "simulate csv"} <= set(results):
        csv_us = results["simulate csv"]["us_per_step"] - results["simulate"]["us_per_step"]
        csv_cpu = results["simulate csv"]["cpu_us_per_step"] - results["simulate"]["cpu_us_per_step"]
        report["simulate_csv_us_per_step"] = {"wall": round(csv_us, 2), "cpu": round(csv_cpu, 2)}
        print(f"results.csv written by bridgelift.simulate: {csv_us:+.1f} µs/step (best against best), "
              f"target <= {CSV_TARGET_US:g}: {'meets' if csv_us <= CSV_TARGET_US else 'ABOVE'}; in CPU "
              f"time {csv_cpu:+.1f} µs/step")
    full_set = {"ours jacobi", "ours gauss-seidel", "libcosim ts", "libcosim lv"} <= set(results)
    if libcosim is not None and full_set:
        ratios = {}
        print(f"\nlibcosim wall time / our wall time (best of {args.repeat}; median in brackets; "
              f"target >= {TARGET_RATIO:g}x):")
        for lc in (k for k in results if k.startswith("libcosim")):
            for ours in ("ours jacobi", "ours gauss-seidel"):
                best = results[lc]["best_s"] / results[ours]["best_s"]
                median = results[lc]["median_s"] / results[ours]["median_s"]
                ratios[f"{lc} / {ours}"] = {"best": round(best, 3), "median": round(median, 3)}
                if lc.endswith("1cpu"):
                    verdict = "(not libcosim as shipped: no target)"
                else:
                    verdict = ("meets" if best >= TARGET_RATIO else "BELOW") + " the target"
                print(f"  {lc + ' / ' + ours:<37} {best:5.2f}x  ({median:.2f}x)  {verdict}")
        report["ratios"] = ratios

        lc = samples["libcosim ts"][0]
        threads = lc.extra
        print(f"\nlibcosim threads: its fixed-step algorithm started {threads['worker_threads']} "
              f"worker thread(s). During simulate_until ({lc.n_steps} steps):")
        for key, label in (("workers", "worker thread(s)"), ("main_thread", "main (Python) thread"),
                           ("other_threads", "other threads")):
            u = threads[key]
            print(f"  {label:<21} user {u['user_s']:5.2f} s, system {u['system_s']:5.2f} s "
                  f"({1e6 * u['system_s'] / lc.n_steps:5.1f} µs/step), "
                  f"{u['voluntary_switches_per_step']:.2f} voluntary context switches/step")
        one = samples.get("libcosim ts 1cpu")
        if one:
            u, m = one[0].extra["workers"], one[0].extra["main_thread"]
            print(f"  on one CPU: system time worker {1e6 * u['system_s'] / one[0].n_steps:.1f} "
                  f"µs/step, main {1e6 * m['system_s'] / one[0].n_steps:.1f} µs/step")
        report["libcosim_threads"] = threads

        ours_j = samples["ours jacobi"][0].checked
        ours_gs = samples["ours gauss-seidel"][0].checked
        lc_lv = samples["libcosim lv"][0].checked[-1]
        same_grid = len(ours_j) == len(lc.checked)
        sanity = {"psi_end_ours_jacobi": ours_j[-1], "psi_end_ours_gauss_seidel": ours_gs[-1],
                  "psi_end_libcosim_ts": lc.checked[-1], "psi_end_libcosim_lv": lc_lv,
                  "psi_end_ours_jacobi_libcosim_order": reference.checked[-1],
                  "same_number_of_steps": same_grid}
        d_end = ours_j[-1] - lc.checked[-1]
        d_ref = reference.checked[-1] - lc.checked[-1]
        sanity["diff_end_ours_jacobi_minus_libcosim_rad"] = d_end
        sanity["diff_end_libcosim_order_minus_libcosim_rad"] = d_ref
        print(f"\nSanity check, {'.'.join(CHECKED)} at t = {sc.stop:g} s [rad]:")
        print(f"  ours jacobi        {ours_j[-1]:.12f}")
        print(f"  ours gauss-seidel  {ours_gs[-1]:.12f}")
        print(f"  libcosim           {lc.checked[-1]:.12f}  (last-value run: {lc_lv:.12f})")
        print(f"  ours jacobi - libcosim = {d_end:+.3e} rad ({math.degrees(d_end):+.3e} deg)")
        print(f"  ours jacobi in libcosim's exchange order (outputs read before inputs are set) "
              f"- libcosim = {d_ref:+.3e} rad")
        if same_grid:
            max_j = max(abs(a - b) for a, b in zip(ours_j, lc.checked))
            max_ref = max(abs(a - b) for a, b in zip(reference.checked, lc.checked))
            sanity["max_abs_diff_ours_jacobi_rad"] = max_j
            sanity["max_abs_diff_libcosim_order_rad"] = max_ref
            print(f"  over all {len(ours_j)} points: max |ours jacobi - libcosim| = {max_j:.3e} rad, "
                  f"max |libcosim order - libcosim| = {max_ref:.3e} rad")
        else:
            print(f"  step counts differ: ours {len(ours_j)}, libcosim {len(lc.checked)}")
        report["sanity"] = sanity
    for name in [n for n in ("floor", "floor+fmi") if n in samples and "ours jacobi" in samples]:
        # The floors must do our Jacobi's work, no less: same calls, so the same numbers.
        same = samples[name][0].checked == samples["ours jacobi"][0].checked
        report.setdefault("floor_identical_to_ours_jacobi", {})[name] = same
        print(f"{name}: {'.'.join(CHECKED)} bit-identical to ours jacobi at every point: "
              f"{'yes' if same else 'NO'}")
    if profile is not None:
        report["profile_own_time_s"] = profile

    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
        print(f"\nfigures written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
