"""Sweep throughput, serial against a local Dask cluster, and the client's peak memory, in one run.

    python benchmarks/bench_sweep.py [--runs 40] [--stop 2.0] [--workers N]
    python benchmarks/bench_sweep.py --memory [--runs 500] [--stop 0.01]

The first form runs the same grid of `--runs` values of hydraulics.Q1 serially in this
process (`--workers 0`) and on a LocalCluster (default: one worker per CPU) and prints runs
per minute of each, with and without the cluster's start-up, and their ratio. The second
runs one sweep of many very short runs on the local cluster and prints the client's resident
memory at every tenth of the runs and its peak (this process: the client and the
LocalCluster's scheduler, not the workers): bounded memory stays flat from tenth to tenth.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIFT = ROOT / "scenarios" / "tmm3m_lift.toml"


def _sweep(runs, stop, workers, out, stream=None):
    from bridgelift import sweeps

    t0 = time.perf_counter()
    rows = sweeps.sweep(LIFT, [f"hydraulics.Q1=3e-4:6e-4:{runs}"], metrics=["p1_peak", "psi_end"], workers=workers,
                       stop=stop, out=out, progress=lambda line: None, stream=stream or open(os.devnull, "w"))
    total = time.perf_counter() - t0
    assert all(r["status"] == "completed" for r in rows), [r["reason"] for r in rows]
    return rows, total, json.loads((Path(out) / "sweep.json").read_text())


class _MemoryAtProgress:
    """A stream for the sweep's progress lines (one per tenth of the runs) that notes the client's RSS at each."""

    def __init__(self):
        import psutil  # a dependency of distributed

        self.process = psutil.Process()
        self.samples = []  # (runs done, RSS [MB])

    def isatty(self):
        return False

    def write(self, line):
        if "runs done" in line:
            self.samples.append((int(line.split("/")[0]), self.process.memory_info().rss / 2**20))

    def flush(self):
        pass


def throughput(args):
    """Runs per minute, serial and on the local cluster."""
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, workers in (("serial", 0), ("local cluster", args.workers or os.cpu_count())):
            rows, total, info = _sweep(args.runs, args.stop, workers, Path(tmp) / label)
            results[label] = (60 * len(rows) / total, info["runs_per_minute"], info["engine"], total)
    print(f"{args.runs} runs of the default scenario, 0 to {args.stop:g} s at its step, {os.cpu_count()} CPUs")
    for label, (rate, running, engine, total) in results.items():
        print(f"  {label:14s} {rate:7.1f} runs/min over {total:.1f} s wall with start-up and shut-down, "
              f"{running:7.1f} runs/min once running ({engine})")
    print(f"  local cluster / serial: {results['local cluster'][0] / results['serial'][0]:.2f}x with start-up, "
          f"{results['local cluster'][1] / results['serial'][1]:.2f}x once running")


def memory(args):
    """The client's resident memory at every tenth of a sweep of many short runs, and its peak."""
    stream = _MemoryAtProgress()
    with tempfile.TemporaryDirectory() as tmp:
        rows, total, info = _sweep(args.runs, args.stop, args.workers, Path(tmp) / "memory", stream)
    print(f"{len(rows)} runs of 0 to {args.stop:g} s in {total:.1f} s ({60 * len(rows) / total:.0f} runs/min, "
          f"{info['engine']})")
    print("  client RSS after runs done: " + ", ".join(f"{done}: {mb:.0f} MB" for done, mb in stream.samples))
    print(f"  client peak RSS: {info['client_max_rss_mb']:.0f} MB")


def main(argv=None):
    """Parse the options and run the chosen measurement."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, help="number of runs (default 40; 500 with --memory)")
    parser.add_argument("--stop", type=float, help="stop time of each run [s] (default 2.0; 0.01 with --memory)")
    parser.add_argument("--workers", type=int, help="workers of the local cluster (default: the CPUs)")
    parser.add_argument("--memory", action="store_true", help="measure the client's peak memory instead")
    args = parser.parse_args(argv)
    if args.memory:
        args.runs, args.stop = args.runs or 500, args.stop or 0.01
        memory(args)
    else:
        args.runs, args.stop = args.runs or 40, args.stop or 2.0
        throughput(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
