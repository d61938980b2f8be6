"""Stress the load / run / free / unload cycle of the built-in PythonFMU FMUs and count aborts.

Issue 20 saw "corrupted double-linked list" (glibc's heap check, then SIGABRT) about four times
in a day of runs, when a PythonFMU FMU's library was unloaded or a process exited. This script
repeats those moments:

- cycles: one child process per FMI version loads, runs 0.01 s, terminates and frees each
  built-in FMU `--cycles` times (the library is loaded and unloaded each time);
- processes: `--processes` child processes that each load Mechanics and Hydraulics (FMI 2.0
  and 3.0 alternately), run 0.01 s and exit; every second one exits without freeing, as a
  process stopped by a failure (pytest -x) does.

Each child is a separate process so that an abort is counted, not fatal to the count. The abort
itself is rare (none in the 202 children of a default run on 2026-12-18: it needs the freed
block to be reused or listed by glibc at that moment), so `--valgrind N`
also runs N "exit without freeing" children under valgrind and counts its reports of memory
read or written after being freed and of errors inside an FMU's library: the defect behind the
abort (see master/fmi.py's release_pythonfmu_state) shows there every time. Prints one line
per part and the totals; exits 1 if any child ended abnormally or valgrind reported one.

    python benchmarks/stress_unload.py [--cycles 300] [--processes 200] [--jobs 2] [--valgrind 1]
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # this checkout's bridgelift, not whichever is installed
STOP, STEP = 0.01, 1e-3
#: What a child's stderr says when glibc's heap checks abort it.
HEAP_MESSAGES = ("corrupted", "double free", "free(): invalid", "malloc(): ", "munmap_chunk")


def build(directory: Path, versions) -> dict[tuple[str, int], Path]:
    """The built-in FMUs, built once into `directory`: (name, FMI version) -> path."""
    from bridgelift.fmus.build import BUILTIN, ensure_built

    return {(name, v): ensure_built(name, directory, v) for v in versions for name in BUILTIN}


def run_once(path: Path, free: bool = True):
    """Load the FMU at `path`, run it STOP s in steps of STEP s, terminate and (if `free`) free it."""
    from bridgelift.master.slaves import open_slave

    slave = open_slave(path, path.stem)
    slave.setup(0.0, STOP)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    t = 0.0
    for _ in range(round(STOP / STEP)):
        slave.do_step(t, STEP)
        t += STEP
    slave.terminate()
    if free:
        slave.free()
    return slave


def child_cycles(paths: list[Path], cycles: int) -> None:
    """`cycles` load/run/free cycles of each FMU of `paths`, in this process."""
    for _ in range(cycles):
        for path in paths:
            run_once(path)


def child_exit(paths: list[Path], free: bool) -> list:
    """Load and run each FMU of `paths` once, free them only if `free`; returns the instances
    (the child then exits with those not freed still loaded)."""
    return [run_once(path, free=free) for path in paths]


def spawn(args: list[str], timeout: float) -> tuple[int, str]:
    """Run this script as a child with `args`: (return code, the tail of its stderr)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    try:
        done = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True,
                              timeout=timeout, env=env, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return -999, "timed out"
    return done.returncode, done.stderr[-2000:]


def valgrind_reports(paths: list[str]) -> int:
    """valgrind's reports, for one child that loads and runs `paths` and exits without freeing,
    of a freed block used, or of an invalid access whose first frame is in an FMU's library."""
    env = dict(os.environ, PYTHONMALLOC="malloc",
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    done = subprocess.run(["valgrind", "--num-callers=8", sys.executable, __file__, "--child",
                           "exit", "leave", *paths], capture_output=True, text=True, env=env, cwd=ROOT)
    # Each report is a block of "==PID== " lines ended by an empty one.
    text = re.sub(r"^==\d+== ?", "", done.stderr, flags=re.M)
    count = 0
    for block in text.split("\n\n"):
        lines = block.strip().splitlines()
        if len(lines) > 1 and lines[0].startswith("Invalid") and (
                "free'd" in block or "bridgelift-fmu-" in lines[1]):
            count += 1
    return count


def classify(code: int, stderr: str) -> str:
    """'ok', 'heap abort' (SIGABRT, or glibc's heap message), 'crash' (another signal) or 'failed'."""
    if code == 0 and not any(m in stderr for m in HEAP_MESSAGES):
        return "ok"
    if code == -signal.SIGABRT or any(m in stderr for m in HEAP_MESSAGES):
        return "heap abort"
    return "crash" if code < 0 else "failed"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=300, help="load/run/free cycles of each FMU")
    parser.add_argument("--processes", type=int, default=200, help="short-lived processes")
    parser.add_argument("--jobs", type=int, default=2, help="child processes at once")
    parser.add_argument("--fmi", default="2,3", help="FMI versions, comma-separated")
    parser.add_argument("--valgrind", type=int, default=0,
                        help="children run under valgrind (each takes minutes)")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        kind, *rest = args.child
        paths = [Path(p) for p in rest[1:]]
        if kind == "cycles":
            child_cycles(paths, int(rest[0]))
        else:
            child_exit(paths, free=rest[0] == "free")
        return 0

    versions = [int(v) for v in args.fmi.split(",")]
    with tempfile.TemporaryDirectory(prefix="bridgelift-stress-") as tmp:
        fmus = build(Path(tmp), versions)
        counts: dict[str, dict[str, int]] = {}
        failures = []

        def tally(part: str, code: int, stderr: str) -> None:
            kind = classify(code, stderr)
            counts.setdefault(part, {}).setdefault(kind, 0)
            counts[part][kind] += 1
            if kind != "ok" and len(failures) < 5:
                failures.append(f"{part}: exit {code}: {stderr.strip().splitlines()[-1:]}")

        t0 = time.perf_counter()
        for v in versions:
            paths = [str(p) for (n, fv), p in fmus.items() if fv == v]
            code, err = spawn(["--child", "cycles", str(args.cycles), *paths],
                              timeout=60 + 2.0 * args.cycles * len(paths))
            tally(f"cycles FMI {v}.0", code, err)
            print(f"{args.cycles} cycles x {len(paths)} FMUs, FMI {v}.0, one process: "
                  f"{classify(code, err)} (exit {code}) [{time.perf_counter() - t0:.0f} s]", flush=True)

        def one(i: int) -> None:
            v = versions[i % len(versions)]
            free = "free" if (i // len(versions)) % 2 == 0 else "leave"
            paths = [str(fmus[("Mechanics", v)]), str(fmus[("Hydraulics", v)])]
            code, err = spawn(["--child", "exit", free, *paths], timeout=120)
            tally(f"processes ({free})", code, err)

        with ThreadPoolExecutor(args.jobs) as pool:
            list(pool.map(one, range(args.processes)))
        for _ in range(args.valgrind):
            n = valgrind_reports([str(p) for (name, _), p in fmus.items()
                                  if name in ("Mechanics", "Hydraulics")])
            counts.setdefault("valgrind (leave)", {}).setdefault("ok" if n == 0 else "use after free", 0)
            counts["valgrind (leave)"]["ok" if n == 0 else "use after free"] += 1
            if n:
                failures.append(f"valgrind: {n} reports of a freed block used or an error in an FMU library")
        for part, kinds in counts.items():
            print(f"{part}: " + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())))
        for line in failures:
            print("  " + line)
        bad = sum(n for kinds in counts.values() for k, n in kinds.items() if k != "ok")
        total = sum(n for kinds in counts.values() for n in kinds.values())
        print(f"abnormal ends: {bad} of {total} child processes "
              f"({time.perf_counter() - t0:.0f} s)")
        return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
