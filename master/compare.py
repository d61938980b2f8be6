"""The difference between two results.csv files (a co-simulation and a reference solution
of the same system, or any two runs), per variable; the `compare` command's work.

Both files have a `time` column (increasing) and one column `<instance>.<variable>` per
recorded variable. Over the time both cover, the comparison is on the run's times, or on the
reference's when the reference has fewer of them there (a coarser step or --record-interval):
the finer file is interpolated linearly onto the coarser one's times, so that the interpolation
of a coarse file does not show up as error. When both have the same times nothing is
interpolated. `grid` (printed, and in compare.json) says which times were used.

A reference from elsewhere (another tool, a paper) is a CSV file read by `read_reference`:
its time column may have another name, its columns are mapped onto the run's, header lines
above its column names are skipped, and its values are taken as given (no unit conversion).
It is compared at the run's own times, the reference interpolated linearly onto them
(`differences` with at_run), so that a variable-step run's long steps do not count as error.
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
                           f"(with results.csv)" + (" or a reference CSV file" if what == "REFERENCE_DIR" else ""))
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


def parse_map(items, option="--map"):
    """{run column: reference column} of `items` ('RUN_COLUMN=REFERENCE_COLUMN' each);
    CompareError naming the item that is not of that form or maps a run column twice."""
    mapping = {}
    for item in items or ():
        run_name, sep, ref_name = (part.strip() for part in str(item).partition("="))
        if not sep or not run_name or not ref_name:
            raise CompareError(f"{option} {item!r}: expected RUN_COLUMN=REFERENCE_COLUMN, "
                               f"for example mass1.x1=pos_7")
        if run_name in mapping:
            raise CompareError(f"{option} {item!r}: {run_name} is already mapped to {mapping[run_name]!r}")
        mapping[run_name] = ref_name
    return mapping


def _delimiter(lines):
    """The delimiter of CSV `lines` (the header and a few rows): , ; or tab, as the csv module's
    sniffer finds it, else the first of them the header has (comma when none)."""
    try:
        return csv.Sniffer().sniff("\n".join(lines), delimiters=",;\t").delimiter
    except csv.Error:
        return next((d for d in ",;\t" if d in lines[0]), ",")


def _ordinal(n):
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


def read_reference(path, run_names, *, time="time", mapping=None, skip=0):
    """The columns of a reference CSV from elsewhere that the run's columns `run_names` are
    compared with: {"time": t [s], <run column>: values as given}.

    The file's first `skip` lines are passed over, the next non-blank one names its columns
    (delimiter , ; or tab, `_delimiter`); `time` names its time column, which must increase; `mapping`
    ({run column: reference column}) pairs columns whose names differ, and a column with a
    run column's name is paired with it unless mapped. Only the paired columns are read (the
    others may hold text). CompareError naming the file, the line and the column otherwise.
    """
    path, mapping = Path(path), dict(mapping or {})
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:  # -sig: a spreadsheet's byte-order mark
            text = fh.read().splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise CompareError(f"REFERENCE {path}: cannot be read: {getattr(err, 'strerror', None) or err}") from None
    if skip < 0:
        raise CompareError(f"--skip {skip}: expected 0 or more header lines to skip")
    lines = [(n, line) for n, line in enumerate(text, start=1) if n > skip and line.strip()]
    if not lines:
        raise CompareError(f"{path}: no header line after the {skip} skipped (the file has {len(text)} lines); "
                           f"expected a line of column names, then rows")
    n_header, header_line = lines[0]
    delimiter = _delimiter([line for _, line in lines[:6]])
    header = [name.strip() for name in next(csv.reader([header_line], delimiter=delimiter))]
    where = f"{path}, line {n_header} (the header)"
    shown = ", ".join(repr(h) for h in header)
    if time not in header:
        raise CompareError(f"{where}: no {time!r} column; the columns are {shown}; name the time "
                           f"column with --time COLUMN (or --skip the lines above the header)")
    for run_name, ref_name in mapping.items():
        if run_name not in run_names:
            raise CompareError(f"--map {run_name}={ref_name}: the run has no column {run_name!r}; its "
                               f"columns are {', '.join(n for n in run_names if n != 'time')}")
        if ref_name not in header:
            raise CompareError(f"--map {run_name}={ref_name}: {where} has no column {ref_name!r}; "
                               f"the columns are {shown}")
    mapped = set(mapping.values())
    pairs = {"time": time, **{n: n for n in run_names if n != "time" and n in header and n not in mapped
                              and n not in mapping}, **mapping}
    if len(pairs) == 1:
        raise CompareError(f"{path}: no variable column in common with the run: the run has "
                           f"{', '.join(n for n in run_names if n != 'time')}, the reference {shown}; "
                           f"pair them with --map RUN_COLUMN=REFERENCE_COLUMN")
    for ref_name in set(pairs.values()):
        if header.count(ref_name) > 1:
            raise CompareError(f"{where}: column {ref_name!r} appears {header.count(ref_name)} times")
    index = {run_name: header.index(ref_name) for run_name, ref_name in pairs.items()}
    values = {run_name: [] for run_name in pairs}
    rows = csv.reader((line for _, line in lines[1:]), delimiter=delimiter)
    for (n, _), row in zip(lines[1:], rows):
        for run_name, i in index.items():
            if i >= len(row):
                raise CompareError(f"{path}, line {n}: {len(row)} values; column {pairs[run_name]!r} is "
                                   f"the {_ordinal(i + 1)}")
            try:
                value = float(row[i])
            except ValueError:
                value = None
            if value is None or not np.isfinite(value):
                raise CompareError(f"{path}, line {n}, column {pairs[run_name]!r}: {row[i].strip()!r} is not "
                                   f"a finite number")
            values[run_name].append(value)
        t = values["time"]
        if len(t) > 1 and not t[-1] > t[-2]:
            raise CompareError(f"{path}, line {n}: time {t[-1]!r} (column {time!r}) does not follow "
                               f"{t[-2]!r} of the row before; the time column must increase")
    if not values["time"]:
        raise CompareError(f"{path}: only a header (line {n_header}), no rows of values")
    return {name: np.array(column) for name, column in values.items()}


def check_external(run_dir, reference_file, *, time="time", mapping=None, skip=0):
    """The columns of run_dir/results.csv and of the reference CSV `reference_file` from elsewhere
    (`read_reference`, keyed by the run's column names); CompareError unless both are readable."""
    run = _results(run_dir, "RUN_DIR")
    return run, read_reference(reference_file, list(run), time=time, mapping=mapping, skip=skip)


def _on(t, columns, name):
    """Column `name` of `columns` at the times t [s]: as it is when its times are t, else
    interpolated linearly."""
    times = columns["time"]
    if len(times) == len(t) and np.array_equal(times, t):
        return columns[name]
    return np.interp(t, times, columns[name])


def differences(run, ref, at_run=False):
    """Per common variable: {"max", "rms", "end", "t_max"} of run - ref [SI] within the time both
    cover, on the coarser file's times there (the run's when they have as many, and always with
    `at_run`); the other file is interpolated linearly onto them. Returns stats, (t, {variable:
    run - ref}) and `grid`, a sentence saying which times were used and what was interpolated."""
    t_run, t_ref = run["time"], ref["time"]
    if not (len(t_run) and len(t_ref)):  # a reference solved in memory that failed at once
        raise CompareError(f"no common time: the run has {len(t_run)} rows, the reference {len(t_ref)}")
    lo, hi = max(t_run[0], t_ref[0]), min(t_run[-1], t_ref[-1])
    if lo > hi:
        raise CompareError(f"no common time: the run covers {t_run[0]:g}-{t_run[-1]:g} s, the reference "
                           f"{t_ref[0]:g}-{t_ref[-1]:g} s")
    in_run, in_ref = t_run[(t_run >= lo) & (t_run <= hi)], t_ref[(t_ref >= lo) & (t_ref <= hi)]
    if not at_run and (len(in_run) == 0 or 0 < len(in_ref) < len(in_run)):
        t = in_ref
        grid = (f"on the reference's {len(t)} times in {t[0]:g}-{t[-1]:g} s (the coarser); the run's "
                f"{len(in_run)} there interpolated linearly onto them")
    elif len(in_run) == 0:
        raise CompareError(f"no time of the run within the reference's {t_ref[0]:g}-{t_ref[-1]:g} s")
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
    if not stats and not at_run:  # a reference file's columns are paired by read_reference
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


def compare(run_dir, reference_dir, out_dir, columns=None, mapping=None):
    """Compare run_dir/results.csv with reference_dir/results.csv; write out_dir/compare.csv,
    compare.json and differences.png; returns the per-variable statistics and the `grid`
    sentence of `differences`. `columns` is what `check_folders` returned, if it was called,
    or what `check_external` returned for a reference file from elsewhere, which is then
    compared at the run's times (`differences` with at_run); `mapping` is the latter's --map,
    written into compare.json."""
    external = Path(reference_dir).is_file()
    run, ref = columns or (check_external(run_dir, reference_dir, mapping=mapping) if external
                           else check_folders(run_dir, reference_dir))
    stats, (t, diffs), grid = differences(run, ref, at_run=external)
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
                                                  **({"map": dict(mapping or {})} if external else {}),
                                                  "variables": stats}, indent=2) + "\n")
    plot_differences(t, diffs, out / "differences.png", f"{run_dir} against {reference_dir}")
    return stats, grid
