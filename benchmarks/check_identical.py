#!/usr/bin/env python3
"""Do two trees of bridgelift give the same results? results.csv compared bit for bit.

`run OUT` runs a fixed set of short co-simulations with the bridgelift of the tree this
script sits in (its root is put first on sys.path) and writes each run's results.csv and
summary.json into OUT/<run name>/. `compare A B` compares two such folders: for every run,
the same header, the same number of rows and every cell equal (numbers read back as floats
and compared bit for bit, by float.hex, so -0.0 and 0.0 differ and NaN equals NaN; text
cells as text). The summary.json files are compared too, without what a run cannot repeat
(wall time) and what names the output folder (the scenario's path). Every difference is
reported; the exit code is 1 if there is any, 2 if a run is missing on one side.

The runs, for every scenario in scenarios/ and, for the bridge's, for a copy of it with two
[[events]] (one off the time grid, one on it, so both ways of landing are exercised) and for
one whose event floods the pump (Q1 = 1e300, so the run fails part-way), stopped at
--stop (default 0.5 s):
- fixed step: jacobi, gauss-seidel, iterative-jacobi, iterative-gauss-seidel at the
  scenario's step, and gauss-seidel with extrapolation 2;
- error-controlled (tolerance 1e-4, extrapolation 2): each of the four algorithms with step
  doubling, gauss-seidel with check_every 3, and gauss-seidel with the connection-defect
  and the energy indicator.

Baseline and check, e.g.:
    git worktree add /tmp/wt-base <commit> && cp benchmarks/check_identical.py /tmp/wt-base/benchmarks/
    (cd /tmp/wt-base && python benchmarks/check_identical.py run /tmp/base)
    python benchmarks/check_identical.py run /tmp/new && python benchmarks/check_identical.py compare /tmp/base /tmp/new
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ALGORITHMS = ("jacobi", "gauss-seidel", "iterative-jacobi", "iterative-gauss-seidel")
EVENTS = ('\n[[events]]\ntime = 0.1005\nvariable = "hydraulics.Q1"\nvalue = 3.0e-4\n'
          '\n[[events]]\ntime = 0.3\nvariable = "hydraulics.Q1"\nvalue = 5.0e-4\n')
FLOOD = '\n[[events]]\ntime = 0.2\nvariable = "hydraulics.Q1"\nvalue = 1e300\n'
"""Makes the run fail part-way (a value not finite): what was recorded up to there must agree too."""
UNREPEATABLE = {"wall_time", "scenario"}
"""summary.json keys that differ between two runs of the same tree (at any depth)."""


def runs():
    """(name, scenario text modifier, simulate keyword arguments) of every run."""
    cases = [(f"fixed-{a}", {"algorithm": a}) for a in ALGORITHMS]
    cases.append(("fixed-gauss-seidel-x2", {"algorithm": "gauss-seidel", "extrapolation": 2}))
    tol = {"tolerance": 1e-4, "extrapolation": 2}
    cases += [(f"tol-{a}", {"algorithm": a, **tol}) for a in ALGORITHMS]
    cases.append(("tol-gauss-seidel-every3", {"algorithm": "gauss-seidel", "check_every": 3, **tol}))
    indicators = [("connections", 'error_indicator = "connections"'),
                  ("energy", 'error_indicator = "energy"\npower_bond = ["hydraulics.W_n", "mechanics.W_psi"]')]
    return cases, indicators


def run(out: Path, stop: float, only: str | None) -> int:
    """Write every run's results into out/<name>/; the number of runs that raised."""
    import bridgelift

    cases, indicators = runs()
    work = out / "_scenarios"
    work.mkdir(parents=True, exist_ok=True)
    failures = 0
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        text = path.read_text()
        # The event copies and the energy indicator name the bridge's instances and variables.
        bridge = "[fmus.hydraulics]" in text and "[fmus.mechanics]" in text
        variants = {path.stem: text}
        if bridge:
            variants.update({f"{path.stem}+events": text + EVENTS, f"{path.stem}+flood": text + FLOOD})
        for vname, vtext in variants.items():
            jobs = [(f"{vname}/{c}", vtext, kw) for c, kw in cases]
            for iname, line in indicators:
                if iname == "energy" and not bridge:
                    continue
                jobs.append((f"{vname}/tol-gauss-seidel-{iname}",
                             vtext.replace("[simulation]\n", f"[simulation]\n{line}\n", 1),
                             {"algorithm": "gauss-seidel", "tolerance": 1e-4, "extrapolation": 2}))
            for name, stext, kw in jobs:
                if only and only not in name:
                    continue
                scenario = work / (name.replace("/", "__") + ".toml")
                scenario.write_text(stext)
                t0 = time.perf_counter()
                try:
                    result = bridgelift.simulate(str(scenario), stop=stop, out=str(out / name), **kw)
                    status = f"{result.status} {result.reason or ''}".strip()
                except Exception as e:  # a run that cannot start is a difference too
                    failures += 1
                    (out / name).mkdir(parents=True, exist_ok=True)
                    (out / name / "error.txt").write_text(f"{type(e).__name__}: {e}\n")
                    status = f"raised {type(e).__name__}: {e}"
                print(f"{name:60s} {time.perf_counter() - t0:6.2f} s  {status}", flush=True)
    return failures


def _same_cell(a: str, b: str) -> bool:
    try:
        return float(a).hex() == float(b).hex()
    except ValueError:
        return a == b


def compare_csv(a: Path, b: Path) -> list[str]:
    """Every difference between two results.csv files, in words."""
    with open(a, newline="") as fa, open(b, newline="") as fb:
        ra, rb = list(csv.reader(fa)), list(csv.reader(fb))
    if not ra or not rb:
        return [] if ra == rb else ["one file is empty"]
    problems = []
    if ra[0] != rb[0]:
        problems.append(f"header differs: {ra[0]} vs {rb[0]}")
    if len(ra) != len(rb):
        problems.append(f"{len(ra) - 1} rows vs {len(rb) - 1}")
    header = ra[0]
    shown = 0
    for n, (x, y) in enumerate(zip(ra[1:], rb[1:]), start=1):
        if x == y:
            continue
        cells = [(header[i] if i < len(header) else str(i), p, q)
                 for i, (p, q) in enumerate(zip(x, y)) if not _same_cell(p, q)]
        if len(x) != len(y):
            cells.append(("(row length)", str(len(x)), str(len(y))))
        if cells:
            shown += 1
            if shown <= 5:
                problems.append(f"row {n} (time {x[0]} / {y[0]}): "
                                + ", ".join(f"{c}: {p} vs {q}" for c, p, q in cells[:6])
                                + (f" and {len(cells) - 6} more" if len(cells) > 6 else ""))
    if shown > 5:
        problems.append(f"... {shown} rows differ in all")
    return problems


def _strip(value):
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k not in UNREPEATABLE}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def _diff(a, b, where: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in {'the first' if k in a else 'the second'}")
            else:
                _diff(a[k], b[k], f"{where}.{k}", out)
    elif a != b:
        out.append(f"{where}: {a!r} vs {b!r}")


def compare(a: Path, b: Path) -> int:
    """Print every difference between the runs in folders a and b; the exit code."""
    names_a = {p.parent.relative_to(a).as_posix() for p in a.glob("*/*/summary.json")}
    names_a |= {p.parent.relative_to(a).as_posix() for p in a.glob("*/*/error.txt")}
    names_b = {p.parent.relative_to(b).as_posix() for p in b.glob("*/*/summary.json")}
    names_b |= {p.parent.relative_to(b).as_posix() for p in b.glob("*/*/error.txt")}
    code = 0
    for name in sorted(names_a ^ names_b):
        print(f"{name}: only in {a if name in names_a else b}")
        code = 2
    differing = 0
    for name in sorted(names_a & names_b):
        problems = []
        for f in ("error.txt",):
            ea, eb = (a / name / f), (b / name / f)
            if ea.exists() or eb.exists():
                ta = ea.read_text() if ea.exists() else None
                tb = eb.read_text() if eb.exists() else None
                if ta != tb:
                    problems.append(f"{f}: {ta!r} vs {tb!r}")
        csv_a, csv_b = a / name / "results.csv", b / name / "results.csv"
        if csv_a.exists() != csv_b.exists():
            problems.append("results.csv exists on one side only")
        elif csv_a.exists():
            problems += compare_csv(csv_a, csv_b)
        sa, sb = a / name / "summary.json", b / name / "summary.json"
        if sa.exists() and sb.exists():
            summary = []
            _diff(_strip(json.loads(sa.read_text())), _strip(json.loads(sb.read_text())), "summary", summary)
            problems += summary
        if problems:
            differing += 1
            print(f"{name}: DIFFERS")
            for p in problems:
                print(f"    {p}")
    total = len(names_a & names_b)
    print(f"{total - differing} of {total} runs identical" + (f", {differing} differ" if differing else ""))
    return code or (1 if differing else 0)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="write every run's results into OUT")
    r.add_argument("out")
    r.add_argument("--stop", type=float, default=0.5, help="stop time of every run [s] (default 0.5)")
    r.add_argument("--only", help="only the runs whose name contains this")
    c = sub.add_parser("compare", help="compare two folders written by `run`")
    c.add_argument("a")
    c.add_argument("b")
    args = parser.parse_args(argv)
    if args.command == "run":
        return 1 if run(Path(args.out), args.stop, args.only) else 0
    return compare(Path(args.a), Path(args.b))


if __name__ == "__main__":
    sys.exit(main())
