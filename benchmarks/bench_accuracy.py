#!/usr/bin/env python3
"""Accuracy per cost: co-simulation against the monolithic solve, in one process and one run.

For each scenario (the default and the two swapped-hydraulics ones) it measures, side by
side on this machine:

- the monolithic reference (`bridgelift reference`: scipy DOP853) at rtol 1e-10, whose
  wall time is the unit of every ratio, and at the largest of REFERENCE_RTOLS whose psi is
  within TARGET of it;
- fixed-step runs (FIXED), the error-controlled runs (ADAPTIVE) and, when they are
  registered in master/algorithms.ALGORITHMS, the iterative algorithms (ITERATIVE);

and prints, per run, the wall time, its ratio to the rtol 1e-10 reference, the max abs psi
error over the run against that reference (solved at the run's own communication points),
steps, rejected steps, coupling iterations and fmi2DoStep calls (with the wall time per call:
where the time goes); then, per scenario, the fastest run whose
error is at most TARGET (1e-4 rad), and issue 21's target: `--tolerance 1e-4 --extrapolation 2`
(the calibrated step doubling, master/indicators.CalibratedDoubling) against the fixed
Gauss-Seidel, extrapolation 2, 10 ms step of the same run, in wall and CPU time (the CPU time
of the process over `run_scenario`, FMU instantiation included: fairer on a shared machine),
with its max psi error in tolerances (the target: at most 1.5x, at most 2 tolerances).

A wall time is the summary's `wall_time` (`bridgelift run`: initialization, stepping,
recording results.csv; `bridgelift reference`: the solve and writing results.csv), the
best of `--repeat` runs. Loading the FMUs and the error comparison are not timed.

Run: python benchmarks/bench_accuracy.py [--stop T] [--repeat N] [--scenarios a.toml,..] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bridgelift import coupled, monolithic  # noqa: E402
from bridgelift.catalogue import BUILTIN  # noqa: E402
from bridgelift.master import indicators, loader, runner  # noqa: E402
from bridgelift.master.registry import ALGORITHMS  # noqa: E402
from bridgelift.master.resultsfile import read_results  # noqa: E402
from bridgelift.study import iterations  # noqa: E402

TARGET = 1e-4
"""Max abs psi error [rad] a configuration must reach."""
SCENARIOS = ("tmm3m_lift.toml", "tmm3m_lift_variable_flow.toml", "tmm3m_lift_relief_valve.toml")
REFERENCE_RTOLS = (1e-5, 1e-6, 1e-7, 1e-8)
TARGET_RUN = "--tolerance 1e-4 --extrapolation 2"
"""Issue 21's target run: the scenario's algorithm and first step, the default indicator."""
TARGET_FIXED = "fixed GS x2 10 ms"
"""The fixed step it is measured against."""
TARGET_RATIO, TARGET_TOLERANCES = 1.5, 2.0
#: (label, algorithm, extrapolation, step [s] or None (the file's), tolerance or None, error indicator
#: or None[, other loader.load settings: check_every, the iterative algorithms' acceleration ...;
#: `doubling_every`: CalibratedDoubling's check interval, 1 for step doubling on every step])
FIXED = [(f"fixed GS x2 {h * 1e3:g} ms", "gauss-seidel", 2, h, None, None) for h in (0.004, 0.006, 0.008, 0.010)] + [
    ("fixed GS x1 8 ms", "gauss-seidel", 1, 0.008, None, None),
    ("fixed Jacobi x2 4 ms", "jacobi", 2, 0.004, None, None),
]
ADAPTIVE = [(f"adaptive GS x2 tol {tol:g} doubling", "gauss-seidel", 2, 0.004, tol, "doubling")
            for tol in (1e-3, 2e-4, 1e-4)] + [
    (TARGET_RUN, None, 2, None, 1e-4, None),
    ("adaptive GS x2 tol 1e-4 doubling every step", "gauss-seidel", 2, 0.004, 1e-4, "doubling", {"doubling_every": 1}),
    ("adaptive GS x2 tol 2e-4 doubling every 8th", "gauss-seidel", 2, 0.004, 2e-4, "doubling", {"check_every": 8}),
    ("adaptive Jacobi x2 tol 1e-4 doubling", "jacobi", 2, 0.004, 1e-4, "doubling"),
    ("adaptive GS x2 tol 1e-5 connections", "gauss-seidel", 2, 0.004, 1e-5, "connections"),
]
#: The iterative algorithms, when ALGORITHMS has them, with the acceleration that suits each
#: (docs/scenarios.md: Aitken stalls under Jacobi) and iteration tolerance 1e-4.
ITERATIVE = {"iterative-gauss-seidel": "aitken", "iterative-jacobi": "iqn-ils"}


def iterative_configurations():
    """The iterative runs, for the iterative algorithms ALGORITHMS has (none on a branch without them)."""
    out = []
    for name, acceleration in ITERATIVE.items():
        if name in ALGORITHMS:
            options = {"acceleration": acceleration, "iteration_tolerance": 1e-4}
            out += [(f"fixed {name} x1 8 ms", name, 1, 0.008, None, None, options),
                    (f"adaptive {name} x1 tol 1e-4 doubling", name, 1, 0.004, 1e-4, "doubling", options)]
    return out


def _set_indicator(sc, indicator):
    if indicator is not None:
        sc.error_indicator = indicator
    return sc


def run_configuration(path, config, stop, work, repeat):
    """One configuration: best wall time [s], the last run's results and summary, the scenario and
    the best CPU time [s] of the process over run_scenario."""
    label, algorithm, order, step, tolerance, indicator, *options = config
    options = dict(options[0]) if options else {}
    every = options.pop("doubling_every", None)
    best, best_cpu, summary = None, None, None
    for k in range(repeat):
        sc = _set_indicator(loader.load(path, catalogue=BUILTIN, algorithm=algorithm, extrapolation=order, step=step,
                                              stop=stop, tolerance=tolerance, **options), indicator)
        out = work / f"{label.replace(' ', '_').replace('-', '')}_{k}"
        # No scenario key selects the check interval: the module's default, for this run only.
        saved = indicators.CHECK_EVERY
        indicators.CHECK_EVERY = every or saved
        try:
            cpu = time.process_time()
            runner.run_scenario(sc, out)
            cpu = time.process_time() - cpu
        finally:
            indicators.CHECK_EVERY = saved
        summary = json.loads((out / "summary.json").read_text())
        best = summary["wall_time"] if best is None else min(best, summary["wall_time"])
        best_cpu = cpu if best_cpu is None else min(best_cpu, cpu)
    return best, read_results(out / "results.csv"), summary, sc, best_cpu


def psi_error(sc, results, rtol=1e-10):
    """Max abs psi error [rad] of a run's results against the reference at the run's own times."""
    p = monolithic.problem(sc, times=results["time"])
    states = coupled.solve(p.parameters, p.t, rtol=rtol, model=p.model, changes=p.changes)
    return float(np.max(np.abs(results[f"{p.instances['mechanics']}.psi"] - states["psi"])))


def reference_runs(path, stop, work, repeat):
    """(wall time [s] at rtol 1e-10, [(rtol, wall [s], psi error vs 1e-10 [rad])])."""
    sc = loader.load(path, catalogue=BUILTIN, stop=stop)
    walls, psi = {}, {}
    for rtol in (1e-10, *REFERENCE_RTOLS):
        for k in range(repeat):
            out = work / f"reference_{rtol:g}_{k}"
            result = monolithic.run_reference(sc, out, rtol=rtol)
            walls[rtol] = min(walls.get(rtol, np.inf), result.wall_time)
        psi[rtol] = read_results(out / "results.csv")[f"{monolithic.problem(sc).instances['mechanics']}.psi"]
    return walls[1e-10], [(r, walls[r], float(np.max(np.abs(psi[r] - psi[1e-10])))) for r in REFERENCE_RTOLS]


def bench_scenario(name, stop, repeat, work, show):
    """Every configuration of one scenario; a dict of the figures."""
    path = ROOT / "scenarios" / name
    ref_wall, coarse = reference_runs(path, stop, work, repeat)
    show(f"\n## {name}" + (f" (stop {stop:g} s)" if stop else ""))
    show(f"reference rtol 1e-10: {ref_wall:.3f} s wall (1.00x)")
    ok = [c for c in coarse if c[2] <= TARGET]
    loose = max(ok, key=lambda c: c[0]) if ok else None
    for rtol, wall, err in coarse:
        show(f"reference rtol {rtol:g}: {wall:.3f} s ({wall / ref_wall:.2f}x), psi off rtol 1e-10 by {err:.2e} rad"
             + ("  <- largest rtol within target" if loose and rtol == loose[0] else ""))
    show("| configuration | wall [s] | ratio | max psi error [rad] | steps | rejected | step mean [s] | iterations "
         "| do_step calls | wall per do_step [us] |")
    show("|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for config in FIXED + ADAPTIVE + iterative_configurations():
        wall, results, summary, sc, cpu = run_configuration(path, config, stop, work, repeat)
        err = psi_error(sc, results) if summary["status"] == "completed" else float("nan")
        row = {"configuration": config[0], "wall_time": wall, "cpu_time": cpu, "ratio": wall / ref_wall, "max_psi": err,
               "status": summary["status"], "steps": summary.get("steps_accepted"),
               "rejected": summary.get("steps_rejected"), "step_mean": summary.get("step_mean"),
               "iterations": iterations(summary.get("counters") or {}), "counters": summary.get("counters")}
        rows.append(row)
        it = "-" if row["iterations"] is None else row["iterations"]
        calls = (row["counters"] or {}).get("n_do_step_calls") or 0
        show(f"| {config[0]} | {wall:.3f} | {row['ratio']:.2f}x | {err:.2e} | {row['steps']} | {row['rejected']} | "
             f"{row['step_mean']:.2e} | {it} | {calls} | {1e6 * wall / calls if calls else math.nan:.0f} |"
             + ("" if row["status"] == "completed" else f" {summary['reason']}"))
    within = [r for r in rows if r["max_psi"] <= TARGET]
    best = min(within, key=lambda r: r["wall_time"]) if within else None
    if best:
        show(f"fastest within {TARGET:g} rad: {best['configuration']}: {best['ratio']:.2f}x the rtol 1e-10 "
             f"reference ({best['wall_time']:.3f} s against {ref_wall:.3f} s), {best['max_psi']:.2e} rad")
    else:
        show(f"no configuration within {TARGET:g} rad")
    target = target_figures(rows)
    show(f"issue 21 target: {TARGET_RUN}: {target['wall_ratio']:.2f}x the wall time of {TARGET_FIXED} "
         f"({target['cpu_ratio']:.2f}x in CPU time, {target['calls_ratio']:.2f}x the do_step calls; target "
         f"{TARGET_RATIO:g}x), max psi error {target['tolerances']:.2f} tolerances (target {TARGET_TOLERANCES:g}): "
         + ("met" if target["met"] else "not met"))
    return {"scenario": name, "reference_wall_time": ref_wall,
            "reference_coarse": [{"rtol": r, "wall_time": w, "psi_error": e} for r, w, e in coarse],
            "runs": rows, "best": best, "target": target}


def target_figures(rows):
    """Issue 21's target from a scenario's rows: the ratios of TARGET_RUN to TARGET_FIXED, its error
    in tolerances (1e-4) and whether both are within TARGET_RATIO and TARGET_TOLERANCES (the wall ratio)."""
    by = {r["configuration"]: r for r in rows}
    run, fixed = by[TARGET_RUN], by[TARGET_FIXED]
    wall, cpu = run["wall_time"] / fixed["wall_time"], run["cpu_time"] / fixed["cpu_time"]
    tolerances = run["max_psi"] / 1e-4
    calls = run["counters"]["n_do_step_calls"] / fixed["counters"]["n_do_step_calls"]
    return {"wall_ratio": wall, "cpu_ratio": cpu, "calls_ratio": calls, "tolerances": tolerances,
            "met": wall <= TARGET_RATIO and tolerances <= TARGET_TOLERANCES}


def main(argv=None):
    """Run the benchmark; print the tables and the ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, help="stop time [s] (default: the scenarios' 20 s)")
    parser.add_argument("--repeat", type=int, default=1, help="runs per configuration, the best counts")
    parser.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma-separated files in scenarios/")
    parser.add_argument("--json", help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    print(f"bench_accuracy: {platform.node()}, Python {platform.python_version()}, target {TARGET:g} rad, "
          f"iterative algorithms: {', '.join(n for n in ITERATIVE if n in ALGORITHMS) or 'none registered'}")
    figures = []
    with tempfile.TemporaryDirectory(prefix="bench_accuracy_") as tmp:
        for name in args.scenarios.split(","):
            figures.append(bench_scenario(name, args.stop, args.repeat, Path(tmp), lambda line: print(line, flush=True)))
    print("\n## summary: fastest configuration within the target, wall time against the rtol 1e-10 reference")
    for f in figures:
        b, t = f["best"], f["target"]
        print(f"{f['scenario']}: " + (f"{b['ratio']:.2f}x ({b['configuration']}, {b['max_psi']:.2e} rad)" if b
                                      else "none within the target")
              + f"; {TARGET_RUN}: {t['wall_ratio']:.2f}x {TARGET_FIXED} ({t['cpu_ratio']:.2f}x CPU), "
                f"{t['tolerances']:.2f} tolerances")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
