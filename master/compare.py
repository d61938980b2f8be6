"""`bridgelift compare RUN_DIR REFERENCE_DIR`: the difference between two results.csv files
(a co-simulation and its monolithic reference, or any two runs), per variable.

Both files have a `time` column and one column `<instance>.<variable>` per recorded
variable. The reference is interpolated linearly onto the run's times where they differ
(they are the same when both used the same step), over the time both cover.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from .plots import read_results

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
        columns = read_results(path)
    except (ValueError, StopIteration, OSError) as err:
        raise CompareError(f"{path}: cannot be read as a results file: {err}") from None
    if "time" not in columns or len(columns["time"]) == 0:
        raise CompareError(f"{path}: no 'time' column or no rows")
    return columns


def check_folders(run_dir, reference_dir):
    """CompareError unless both folders hold a readable results.csv."""
    _results(run_dir, "RUN_DIR")
    _results(reference_dir, "REFERENCE_DIR")


def differences(run, ref):
    """Per common variable: {"max", "rms", "end", "t_max"} of run - ref [SI], ref interpolated
    onto the run's times within the time both cover; and (t, {variable: run - ref})."""
    t_run, t_ref = run["time"], ref["time"]
    inside = (t_run >= t_ref[0]) & (t_run <= t_ref[-1])
    t = t_run[inside]
    if len(t) == 0:
        raise CompareError(f"no common time: the run covers {t_run[0]:g}-{t_run[-1]:g} s, the reference "
                           f"{t_ref[0]:g}-{t_ref[-1]:g} s")
    same_grid = len(t_ref) >= len(t) and np.array_equal(t_ref[:len(t)], t)
    stats, diffs = {}, {}
    for name in run:
        if name == "time" or name not in ref:
            continue
        r = ref[name][:len(t)] if same_grid else np.interp(t, t_ref, ref[name])
        d = run[name][inside] - r
        k = int(np.argmax(np.abs(d)))
        stats[name] = {"max": float(abs(d[k])), "t_max": float(t[k]),
                       "rms": float(np.sqrt(np.mean(d * d))), "end": float(d[-1])}
        diffs[name] = d
    if not stats:
        raise CompareError("the two results.csv have no variable column in common")
    return stats, (t, diffs)


def plot_differences(t, diffs, path, title):
    """One panel per variable (at most MAX_PANELS) of run - reference against time."""
    import matplotlib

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


def compare(run_dir, reference_dir, out_dir):
    """Compare run_dir/results.csv with reference_dir/results.csv; write out_dir/compare.csv,
    compare.json and differences.png; returns the per-variable statistics."""
    run, ref = _results(run_dir, "RUN_DIR"), _results(reference_dir, "REFERENCE_DIR")
    stats, (t, diffs) = differences(run, ref)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "compare.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["variable", "max_abs", "t_of_max", "rms", "end"])
        for name, s in stats.items():
            writer.writerow([name, repr(s["max"]), repr(s["t_max"]), repr(s["rms"]), repr(s["end"])])
    (out / "compare.json").write_text(json.dumps({"run": str(run_dir), "reference": str(reference_dir),
                                                  "t_start": float(t[0]), "t_end": float(t[-1]),
                                                  "variables": stats}, indent=2) + "\n")
    plot_differences(t, diffs, out / "differences.png", f"{run_dir} against {reference_dir}")
    return stats
