#!/usr/bin/env python3
"""What `bridgelift run` costs beyond its simulation loop: start-up, FMU loading, writing, figures.

Runs `bridgelift run scenarios/tmm3m_lift.toml --stop 0.001` (one step of 1 ms: the loop
costs next to nothing) as a fresh process, with figures and with `--no-plots`, the two
interleaved, `--repeat` times each, and prints per variant the whole command's wall time
and CPU time (user + system of the child, from the operating system), the loop's own wall
time (`wall_time` of summary.json: `Execution.run()`, initialization included) and the
difference, which is what the target of issue 9 bounds: at most 0.5 s with figures.

Then, in one process each, where that time goes: the imports of `bridgelift run` (the
CLI, the runner and the master), matplotlib's import, and drawing the five figures.

The FMUs are built into the cache before the first timed run (a build is not start-up).
The machine this runs on is shared: take medians, and the CPU time, which other processes
move less than the wall time (on an idle machine the two are close: one process, one
thread); the verdict is printed for both, the loop's wall time taken off either.

Run: python benchmarks/bench_startup.py [--repeat N] [--json FILE]
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "tmm3m_lift.toml"
TARGET_S = 0.5
"""Wall time [s] that `bridgelift run --stop 0.001` may spend beyond its loop, figures included."""
VARIANTS = {"figures": [], "no plots": ["--no-plots"]}
COMMAND = [sys.executable, "-m", "bridgelift.cli", "run", str(SCENARIO), "--stop", "0.001"]

#: Parts measured in a fresh interpreter each: name -> Python code whose run time is printed.
PARTS = {
    "imports of `bridgelift run`": "import bridgelift.cli, bridgelift.master.runner",
    "matplotlib (Figure, Agg canvas)": "from matplotlib.figure import Figure\n"
                                        "from matplotlib.backends.backend_agg import FigureCanvasAgg",
    "five figures, imports included": "from bridgelift import plots\n"
                                      "plots.plot_results({csv!r}, {out!r}, title='tmm3m_lift')",
}


def run_command(extra: list[str], out: Path) -> dict:
    """One run of the command: wall and CPU time [s] of the whole process, the loop's wall time [s]."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(COMMAND + ["--out", str(out)] + extra, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(COMMAND + extra)} exited with {proc.returncode}:\n{proc.stderr}")
    loop = json.loads((out / "summary.json").read_text())["wall_time"]
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "loop_s": loop, "beyond_loop_s": wall - loop}


def time_part(code: str) -> float:
    """Wall time [s] of running `code` in a fresh interpreter, its start-up excluded."""
    timed = f"import time\nt0 = time.perf_counter()\n{code}\nprint(time.perf_counter() - t0)"
    proc = subprocess.run([sys.executable, "-c", timed], capture_output=True, text=True, check=True)
    return float(proc.stdout.split()[-1])


def main(argv=None) -> int:
    """Measure and print; 0 when every run completed."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per variant (default 5)")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    print(f"bridgelift run start-up and finish, {datetime.date.today()}, {platform.node()}, "
          f"{os.cpu_count()} CPUs, Python {platform.python_version()}")
    print(f"command: bridgelift run {SCENARIO.relative_to(REPO)} --stop 0.001 [--no-plots]")
    runs: dict[str, list[dict]] = {name: [] for name in VARIANTS}
    with tempfile.TemporaryDirectory(prefix="bridgelift_startup_") as tmp:
        out = Path(tmp) / "out"
        run_command(["--no-plots"], out)  # builds the FMUs into the cache if they are not there
        for _ in range(args.repeat):
            for name, extra in VARIANTS.items():
                runs[name].append(run_command(extra, out))
        parts = {name: time_part(code.format(csv=str(out / "results.csv"), out=tmp))
                 for name, code in PARTS.items()}

    report = {"date": str(datetime.date.today()), "host": platform.node(), "cpus": os.cpu_count(),
              "python": platform.python_version(), "repeat": args.repeat, "target_s": TARGET_S,
              "variants": {}, "parts_s": {k: round(v, 3) for k, v in parts.items()}}
    print(f"\n{'variant':<10} {'wall [s]':>9} {'cpu [s]':>8} {'loop [s]':>9} {'beyond loop [s]':>16}   "
          f"(medians of {args.repeat}; min .. max of beyond loop)")
    for name, samples in runs.items():
        med = {k: statistics.median(s[k] for s in samples) for k in samples[0]}
        beyond = [s["beyond_loop_s"] for s in samples]
        report["variants"][name] = {k: round(v, 4) for k, v in med.items()} | {
            "beyond_loop_min_s": round(min(beyond), 4), "beyond_loop_max_s": round(max(beyond), 4)}
        verdict = "meets" if med["beyond_loop_s"] <= TARGET_S else "ABOVE"
        cpu_verdict = "meets" if med["cpu_s"] - med["loop_s"] <= TARGET_S else "ABOVE"
        print(f"{name:<10} {med['wall_s']:>9.3f} {med['cpu_s']:>8.3f} {med['loop_s']:>9.4f} "
              f"{med['beyond_loop_s']:>16.3f}   ({min(beyond):.3f} .. {max(beyond):.3f}) "
              f"wall {verdict}, CPU {cpu_verdict} the target of {TARGET_S:g} s")
    print("\nWhere it goes (one fresh interpreter each, its own start-up excluded):")
    for name, seconds in parts.items():
        print(f"  {seconds:6.3f} s  {name}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
        print(f"\nfigures written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
