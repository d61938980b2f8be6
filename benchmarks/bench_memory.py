"""How much memory a long `bridgelift run` and a long `bridgelift sweep` add as they go (issue 20).

    python benchmarks/bench_memory.py                 # both cases, the issue's sizes
    python benchmarks/bench_memory.py run --stop 200  # a run of the default scenario at 1 ms
    python benchmarks/bench_memory.py sweep --runs 2000 --workers 0

`run`: `bridgelift run scenarios/tmm3m_lift.toml --stop 200`, with `--no-plots` and with the
figures, each in a fresh process. The command's own progress callback (cli.Progress, replaced
by a subclass that also samples) reads the resident set size (RSS, /proc/self/statm) at the
first communication point at or after t = 10 s and again when the stepping is over; then the
peak RSS (/proc/self/status VmHWM, reset at t = 10 s through /proc/self/clear_refs) shows what
the figures add. Target: under 10 MB from t = 10 s to the end, with and without figures.

`sweep`: `bridgelift sweep scenarios/tmm3m_lift.toml --vary hydraulics.Q1=3e-4:6e-4:N --stop
0.005` in a fresh process, after a warm-up sweep of 3 runs (imports, the engine, the figures'
fonts), the client's RSS after the first 100 runs and after the last one (the sweep's progress
callback samples), then its peak through sweep.csv's sorting and through the figures.
`--workers 0` (the default) runs the runs serially in the client itself, so the figure also
holds whatever a run leaves behind in the process; `--workers 2` measures the client of a
local Dask cluster alone. Target: under 10 MB for 2000 runs.

matplotlib is imported before either is measured, and the run's figures are drawn once from a
two-row results.csv before the run: those 35 and 7 MB do not depend on the run's length.

Prints one line per case with the figures in MB; exits 1 if a target is missed.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "tmm3m_lift.toml"
TARGET_MB = 10.0
PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mb() -> float:
    """This process's resident set size now [MB]."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE / 2**20


def peak_mb() -> float:
    """This process's peak resident set size since the last reset [MB] (VmHWM)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("/proc/self/status has no VmHWM")


def reset_peak() -> None:
    """Start VmHWM again from the current RSS (Linux 4.0 and later)."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        pass  # the peak then counts from the process's start: an upper bound


def import_matplotlib() -> None:
    """Import what the figures use before measuring: about 35 MB, the same for a run of any length."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401


def draw_once() -> None:
    """Draw the run's figures of a two-row results.csv: the fonts, canvases and caches that the
    figures of a run of any length take (about 7 MB), paid before measuring."""
    from bridgelift import plots

    names = ["time", *(f"i.{v}" for _, panels in plots.FIGURES.values() for v, _, _ in panels)]
    with tempfile.TemporaryDirectory(prefix="bench-memory-") as tmp:
        path = Path(tmp) / "results.csv"
        path.write_text(",".join(names) + "\n" + "\n".join(",".join([str(t)] * len(names)) for t in (0.0, 1.0)) + "\n")
        plots.plot_results(path, tmp)


def child_run(stop, plots, after) -> dict:
    """One `bridgelift run` in this process; RSS at t = `after` [s], at the end of the stepping, peak."""
    from bridgelift import cli

    seen = {}

    class Sampling(cli.Progress):
        def __call__(self, t, start, stop_):
            if "at" not in seen and t >= after:
                seen.update(at=t, rss_at=rss_mb())
                reset_peak()
            super().__call__(t, start, stop_)

        def done(self):
            seen["rss_stepped"] = rss_mb()
            super().done()

    cli.Progress = Sampling
    if plots:
        import_matplotlib()
        draw_once()
    with tempfile.TemporaryDirectory(prefix="bench-memory-") as tmp:
        code = cli.main(["run", str(SCENARIO), "--stop", str(stop), "--out", tmp,
                         *([] if plots else ["--no-plots"])])
        rows = sum(1 for _ in open(Path(tmp) / "results.csv")) - 1
    seen.update(code=code, rows=rows, rss_end=rss_mb(), peak=peak_mb())
    return seen


def child_sweep(runs, workers, stop, first) -> dict:
    """`bridgelift sweep` of 3 runs (a warm-up: imports, engine, the figures' fonts), then of `runs`
    runs, in this process; the client's RSS after `first` runs, after the last, before the figures."""
    from bridgelift import cli, sweep_plots, sweeps

    seen = {}

    class Sampling(sweeps.Progress):
        def update(self, row):
            super().update(row)
            if self.done == first:
                seen["rss_first"] = rss_mb()
                reset_peak()
            if self.done == self.total:
                seen["rss_last"] = rss_mb()

    drawn = sweep_plots.plot_sweep

    def plot_sweep(*args, **kwargs):
        seen.update(rss_sorted=rss_mb(), peak_sorted=peak_mb())
        return drawn(*args, **kwargs)

    sweep_plots.plot_sweep = plot_sweep

    def sweep(n, tmp):
        return cli.main(["sweep", str(SCENARIO), "--vary", f"hydraulics.Q1=3e-4:6e-4:{n}", "--stop", str(stop),
                         "--workers", str(workers), "--out", tmp])

    with tempfile.TemporaryDirectory(prefix="bench-memory-") as tmp:
        sweep(3, tmp)
    sweeps.Progress = Sampling
    with tempfile.TemporaryDirectory(prefix="bench-memory-") as tmp:
        code = sweep(runs, tmp)
        rows = sum(1 for _ in open(Path(tmp) / "sweep.csv")) - 1
    seen.update(code=code, rows=rows, rss_end=rss_mb(), peak=peak_mb())
    return seen


def in_child(*args) -> dict:
    """Run this script's `--child` mode in a fresh process (its stdout: one JSON line)."""
    done = subprocess.run([sys.executable, __file__, "--child", *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": os.pathsep.join(
                              filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))})
    if done.returncode != 0 or not done.stdout.strip():
        sys.exit(f"the child {args} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("case", nargs="?", choices=("run", "sweep", "all"), default="all")
    parser.add_argument("--stop", type=float, default=200.0, help="the run's stop time [s] (default 200)")
    parser.add_argument("--after", type=float, default=10.0, help="the first sample's time [s] (default 10)")
    parser.add_argument("--runs", type=int, default=2000, help="the sweep's number of runs (default 2000)")
    parser.add_argument("--first", type=int, default=100, help="runs before the sweep's first sample (default 100)")
    parser.add_argument("--workers", type=int, default=0, help="the sweep's workers (default 0: serially)")
    parser.add_argument("--sweep-stop", type=float, default=0.005, help="each sweep run's stop time [s]")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        kind, *rest = args.child
        if kind == "run":
            seen = child_run(float(rest[0]), rest[1] == "plots", float(rest[2]))
        else:
            seen = child_sweep(int(rest[0]), int(rest[1]), float(rest[2]), int(rest[3]))
        print(json.dumps(seen))
        return 0
    missed = False
    if args.case in ("run", "all"):
        for plots in ("no-plots", "plots"):
            s = in_child("run", args.stop, plots, args.after)
            stepping = s["rss_stepped"] - s["rss_at"]
            overall = max(s["peak"], s["rss_end"]) - s["rss_at"]
            missed |= max(stepping, overall) >= TARGET_MB or s["code"] != 0
            print(f"run --stop {args.stop:g} ({plots}, {s['rows']} rows, exit {s['code']}): RSS {s['rss_at']:.1f} MB "
                  f"at t = {s['at']:.3f} s, {s['rss_stepped']:.1f} MB at the end of the stepping "
                  f"(+{stepping:.1f} MB), peak {s['peak']:.1f} MB and {s['rss_end']:.1f} MB after the figures "
                  f"(+{overall:.1f} MB; target < {TARGET_MB:g} MB)")
    if args.case in ("sweep", "all"):
        s = in_child("sweep", args.runs, args.workers, args.sweep_stop, args.first)
        growth = s["rss_last"] - s["rss_first"]
        sorted_ = max(s["peak_sorted"], s["rss_sorted"]) - s["rss_first"]
        overall = max(s["peak"], s["rss_end"]) - s["rss_first"]
        missed |= max(growth, sorted_, overall) >= TARGET_MB or s["code"] != 0
        print(f"sweep of {args.runs} runs (--workers {args.workers}, --stop {args.sweep_stop:g}, {s['rows']} rows, "
              f"exit {s['code']}): client RSS {s['rss_first']:.1f} MB after {args.first} runs, "
              f"{s['rss_last']:.1f} MB after the last (+{growth:.1f} MB), peak {s['peak_sorted']:.1f} MB through "
              f"sweep.csv's sorting (+{sorted_:.1f} MB), peak {s['peak']:.1f} MB and {s['rss_end']:.1f} MB after "
              f"the figures (+{overall:.1f} MB; target < {TARGET_MB:g} MB)")
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
