"""The difference between two results.csv files (a co-simulation and a reference solution
of the same system, or any two runs), per variable; the `compare` command's work.

Both files have a `time` column (increasing) and one column `<instance>.<variable>` per
recorded variable. Over the time both cover, the comparison is on the run's times, or on the
reference's when the reference has fewer of them there (a coarser step or --record-interval):
the finer file is interpolated linearly onto the coarser one's times, so that the interpolation
of a coarse file does not show up as error. When both have the same times nothing is
interpolated. `grid` (printed, and in compare.json) says which times were used.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from .resultsfile import read_results

#: Panels of the difference figure: at most this many variables, in the file's order.
MAX_PANELS = 12


class CompareError(Exception):
    """Two result folders that cannot be compared; the message names the folder and why."""


def _results(folder, what):
    path = Path(folder) / "results.csv"
    if not Path(folder).is_dir():
        raise CompareError(f"{what} {folder}: not a folder; expected the output folder of a run "
                           f"(with results.csv)")
    if not path.is_file():
        raise CompareError(f"{what} {folder}: no results.csv in it; expected the output folder of a run")
    try:
        _check_time(path)
        columns = read_results(path)
    except (ValueError, OSError, UnicodeDecodeError) as err:
        raise CompareError(f"{path}: cannot be read as a results file: {err}") from None
    return columns


def _check_time(path):
    """CompareError unless `path` has a header with a `time` column, at least one row, and in
    every row the same number of cells and a time [s] that is a number larger than the row before's."""
    with open(path, newline="") as fh:
        lines = [(n, row) for n, row in enumerate(csv.reader(fh), start=1) if row]
    if not lines:
        raise CompareError(f"{path}: empty; expected a header 'time,<instance>.<variable>,...' and rows")
    header = lines[0][1]
    if "time" not in header:
        raise CompareError(f"{path}: no 'time' column in the header (line 1); expected a results.csv of a run")
    if len(lines) == 1:
        raise CompareError(f"{path}: only a header, no rows of values")
    i, previous = header.index("time"), None
    for n, row in lines[1:]:
        if len(row) != len(header):
            raise CompareError(f"{path}, line {n}: {len(row)} values, the header has {len(header)} columns")
        try:
            t = float(row[i])
        except ValueError:
            raise CompareError(f"{path}, line {n}: time {row[i]!r} is not a number") from None
        if previous is not None and not t > previous:
            raise CompareError(f"{path}, line {n}: time {t!r} s does not follow {previous!r} s of the "
                               f"line before; the time column must increase")
        previous = t


def check_folders(run_dir, reference_dir):
    """The columns of run_dir/results.csv and reference_dir/results.csv; CompareError unless
    both are readable."""
    return _results(run_dir, "RUN_DIR"), _results(reference_dir, "REFERENCE_DIR")


def _on(t, columns, name):
    """Column `name` of `columns` at the times t [s]: as it is when its times are t, else
    interpolated linearly."""
    times = columns["time"]
    if len(times) == len(t) and np.array_equal(times, t):
        return columns[name]
    return np.interp(t, times, columns[name])


def differences(run, ref):
    """Per common variable: {"max", "rms", "end", "t_max"} of run - ref [SI] within the time both
    cover, on the coarser file's times there (the run's when they have as many); the finer file is
    interpolated linearly onto them. Returns stats, (t, {variable: run - ref}) and `grid`, a
    sentence saying which times were used and what was interpolated."""
    t_run, t_ref = run["time"], ref["time"]
    lo, hi = max(t_run[0], t_ref[0]), min(t_run[-1], t_ref[-1])
    in_run, in_ref = t_run[(t_run >= lo) & (t_run <= hi)], t_ref[(t_ref >= lo) & (t_ref <= hi)]
    if lo > hi:
        raise CompareError(f"no common time: the run covers {t_run[0]:g}-{t_run[-1]:g} s, the reference "
                           f"{t_ref[0]:g}-{t_ref[-1]:g} s")
    if len(in_run) == 0 or 0 < len(in_ref) < len(in_run):
        t = in_ref
        grid = (f"on the reference's {len(t)} times in {t[0]:g}-{t[-1]:g} s (the coarser); the run's "
                f"{len(in_run)} there interpolated linearly onto them")
    else:
        t = in_run
        if len(in_ref) == len(t) and np.array_equal(in_ref, t):
            grid = f"on the {len(t)} times in {t[0]:g}-{t[-1]:g} s both files have; nothing interpolated"
        else:
            grid = (f"on the run's {len(t)} times in {t[0]:g}-{t[-1]:g} s; the reference's {len(in_ref)} "
                    f"there interpolated linearly onto them")
    stats, diffs = {}, {}
    for name in run:
        if name == "time" or name not in ref:
            continue
        d = _on(t, run, name) - _on(t, ref, name)
        k = int(np.argmax(np.abs(d)))
        stats[name] = {"max": float(abs(d[k])), "t_max": float(t[k]),
                       "rms": float(np.sqrt(np.mean(d * d))), "end": float(d[-1])}
        diffs[name] = d
    if not stats:
        raise CompareError("the two results.csv have no variable column in common")
    return stats, (t, diffs), grid


def plot_differences(t, diffs, path, title):
    """One panel per variable (at most MAX_PANELS) of run - reference against time."""
    import matplotlib  # here, not with the module: a slow import that only figures need

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(diffs)[:MAX_PANELS]
    cols = 2 if len(names) > 1 else 1
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.6 * rows), constrained_layout=True, squeeze=False)
    for ax, name in zip(axes.flat, names):
        ax.plot(t, diffs[name], lw=0.9)
        ax.set_title(f"{name}: run - reference [SI]", fontsize=9)
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def compare(run_dir, reference_dir, out_dir, columns=None):
    """Compare run_dir/results.csv with reference_dir/results.csv; write out_dir/compare.csv,
    compare.json and differences.png; returns the per-variable statistics and the `grid`
    sentence of `differences`. `columns` is what `check_folders` returned, if it was called."""
    run, ref = columns or check_folders(run_dir, reference_dir)
    stats, (t, diffs), grid = differences(run, ref)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "compare.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["variable", "max_abs", "t_of_max", "rms", "end"])
        for name, s in stats.items():
            writer.writerow([name, repr(s["max"]), repr(s["t_max"]), repr(s["rms"]), repr(s["end"])])
    (out / "compare.json").write_text(json.dumps({"run": str(run_dir), "reference": str(reference_dir),
                                                  "t_start": float(t[0]), "t_end": float(t[-1]),
                                                  "grid": grid,
                                                  "variables": stats}, indent=2) + "\n")
    plot_differences(t, diffs, out / "differences.png", f"{run_dir} against {reference_dir}")
    return stats, grid
