#!/usr/bin/env python3
"""Where a run's time per step goes: cProfile of `bridgelift.simulate` on a scenario, per step.

Profiles one run of `bridgelift.simulate(SCENARIO, algorithm=...)` (default: the default
scenario, Gauss-Seidel, 1 ms, 20 s, every output kept in memory) of the tree this script
sits in (its root goes first on sys.path) and prints, for the functions of the project
(master/, bridgelift/, and the FMUs' Python code, which runs in this process), their calls
per step and their own time (tottime) and total time (cumtime) per step in µs of CPU time
(the machine may be shared: waiting for a CPU is not counted). cProfile's overhead inflates
every figure (most for small functions); compare figures taken by this script, not with
wall times. `--time N` also runs it N times without the profiler and prints the best wall
and CPU time per step of Execution.run. `--off N` measures in situ instead: N rounds, each
running the whole run and, interleaved, the run with one piece switched off (`_pieces`: the
fixed-step coupling-error indicator, the monitors, the in-memory recorder), and prints each
piece's cost as the difference of the best CPU times per step (results then differ: only the
time counts).

Run: python benchmarks/profile_loop.py [SCENARIO] [--algorithm A] [--stop T] [--top N] [--time N]
[--repeat N] [--off N]
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "tmm3m_lift.toml"))
    parser.add_argument("--algorithm", default="gauss-seidel")
    parser.add_argument("--stop", type=float, help="stop time [s] (default: the scenario's)")
    parser.add_argument("--top", type=int, default=30, help="how many functions to list (default 30)")
    parser.add_argument("--time", type=int, default=0, metavar="N", help="also time N runs without the profiler")
    parser.add_argument("--repeat", type=int, default=1, metavar="N",
                        help="profile N runs and take each function's least time (default 1)")
    parser.add_argument("--off", type=int, default=0, metavar="N",
                        help="measure the pieces by switching each off, N rounds (no profile)")
    args = parser.parse_args(argv)

    import bridgelift
    from bridgelift.master.execution import Execution

    cpu = []  # CPU time [s] of each Execution.run: on a shared machine wall time waits for a CPU
    plain_run = Execution.run

    def timed_run(execution):
        t0 = time.thread_time()
        try:
            return plain_run(execution)
        finally:
            cpu.append(time.thread_time() - t0)

    Execution.run = timed_run

    def run():
        return bridgelift.simulate(args.scenario, algorithm=args.algorithm, stop=args.stop)

    run()  # builds or finds the FMUs, warms the caches
    if args.off:
        return switched_off(run, cpu, args.off)
    best = best_cpu = None
    for _ in range(args.time):
        r = run()
        per = r.run_result.wall_time / r.run_result.n_steps * 1e6
        best = per if best is None else min(best, per)
        per_cpu = cpu[-1] / r.run_result.n_steps * 1e6
        best_cpu = per_cpu if best_cpu is None else min(best_cpu, per_cpu)
    least = {}  # function -> (calls, least tottime, least cumtime) over the profiled runs
    walls = []
    for _ in range(max(args.repeat, 1)):
        # Timed in CPU time of this thread, so that waiting for a CPU counts for nothing.
        profiler = cProfile.Profile(time.thread_time)
        profiler.enable()
        result = run()
        profiler.disable()
        walls.append(cpu[-1])
        for key, (cc, nc, tt, ct, _) in pstats.Stats(profiler).stats.items():
            old = least.get(key)
            least[key] = (nc, tt, ct) if old is None else (nc, min(old[1], tt), min(old[2], ct))
    n = result.run_result.n_steps
    rows = []
    for (path, line, name), (nc, tt, ct) in least.items():
        where = Path(path)
        ours = str(ROOT) in path or "bridgelift" in path
        if not ours and name not in ("fmi2DoStep", "fmi2GetReal", "fmi2SetReal"):
            continue
        label = f"{where.parent.name}/{where.name}:{line} {name}" if ours else name
        rows.append((tt / n * 1e6, ct / n * 1e6, nc / n, label))
    rows.sort(reverse=True)
    print(f"{args.scenario}, {args.algorithm}: {n} steps, run under cProfile in "
          f"{min(walls):.2f} s of CPU ({min(walls) / n * 1e6:.1f} µs/step; least of {len(walls)})")
    if best is not None:
        print(f"without the profiler, best of {args.time}: {best:.1f} µs/step wall, {best_cpu:.1f} µs/step CPU "
              f"(Execution.run)")
    print(f"{'own µs/step':>12} {'total µs/step':>14} {'calls/step':>10}  function")
    for tt, ct, calls, label in rows[:args.top]:
        print(f"{tt:12.2f} {ct:14.2f} {calls:10.2f}  {label}")
    return 0


def _pieces() -> dict:
    """The pieces `--off` switches off: name -> [(class, attribute, stand-in)] that switch it off."""
    from bridgelift.master.indicators import ConnectionDefect
    from bridgelift.master.monitors import DivergenceMonitor
    from bridgelift.master.results import ArrayRecorder
    from bridgelift.monitors import RegionMonitor

    return {
        "indicator": [(ConnectionDefect, "advance", lambda self, t, h, t_end: 0.0)],
        "monitors": [(DivergenceMonitor, "on_block", lambda self, times, rows: None),
                     (RegionMonitor, "on_block", lambda self, times, rows: None)],
        "recorder": [(ArrayRecorder, "_store_floats", lambda self, t: None)],
    }


def switched_off(run, cpu: list, rounds: int) -> int:
    """Print the CPU µs/step of the whole run and without each piece (best of `rounds`, interleaved)."""
    pieces = _pieces()
    best: dict[str, float] = {}
    for _ in range(rounds):
        for name in [None, *pieces]:
            saved = [(cls, attr, cls.__dict__[attr]) for cls, attr, _ in pieces.get(name, [])]
            for cls, attr, stand_in in pieces.get(name, []):
                setattr(cls, attr, stand_in)
            try:
                n = run().run_result.n_steps
            finally:
                for cls, attr, original in saved:
                    setattr(cls, attr, original)
            per = cpu[-1] / n * 1e6
            key = name or "whole run"
            best[key] = min(best.get(key, per), per)
    whole = best["whole run"]
    print(f"in situ, best of {rounds} interleaved, CPU µs/step of Execution.run: whole run {whole:.1f}")
    for name in pieces:
        print(f"  without {name:10} {best[name]:6.1f}  (the {name} cost {whole - best[name]:+.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
