"""Parameter sweeps: many `bridgelift.simulate` runs of one scenario on the Dask engine, one row each.

What varies is given as specs `name=a:b:n` (n points from a to b), `name=v1,v2,...` or
`name=v`, where `name` is a parameter `<instance>.<parameter>` or one of the settings
`step`, `stop`, `algorithm`, `extrapolation`. `sample` says how the runs are chosen:

- `grid`: every combination of the values (a range needs its n);
- `random`: `n` independent draws, uniform in each range, or one of a list's values;
- `lhs`: `n` points of a Latin hypercube (scipy.stats.qmc.LatinHypercube): each range is
  cut into `n` equal strata and every stratum of every parameter holds exactly one run.

Each run goes through `run_one`, on a worker or (serial) here, so the local, the
distributed and the serial sweep cannot disagree. `sweep.csv` has one row per run (COLUMNS,
then the parameters, then the metrics): a failed run is a row with its reason; rows are
written as runs finish, so Ctrl-C keeps them. A run that did not run to its end because the
cluster lost it (its scheduler gone) has no row. `resume` skips runs that already have a
completed row with the same values (DONE) and runs again every other one.
"""
from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import math
import re
import resource
import sys
import tempfile
import time as wallclock
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bridgelift import metrics as metrics_mod
from bridgelift import monolithic
from bridgelift.api import prepare, reference, simulate
from bridgelift.master import scenario as scenario_mod
from bridgelift.master.engine import Engine, SchedulerLost, materialize, pack
from bridgelift.master.interrupts import Interrupts
from bridgelift.master.loader import SSP_SUFFIXES
from bridgelift.master.rules import did_you_mean
from bridgelift.master.variant import INTEGER_SETTINGS, SETTINGS, unknown_parameter

SAMPLES = ("grid", "random", "lhs")
#: The default metrics of a sweep of the bridge: every bridge metric that needs no reference
#: solution, with its default argument (other scenarios: see `metrics.defaults`).
DEFAULT_METRICS = tuple(metrics_mod.defaults(None, bridge=True))
#: Columns of sweep.csv before the varied values and after them come the metrics.
COLUMNS = ("run",)
OUTCOME = ("status", "reason", "warnings", "wall_time")
SWEEP_KEYS = {"vary", "sample", "n", "seed", "metrics"}
#: The statuses of a run that reached its end (stop time, or a terminate event): `resume` keeps
#: these rows and runs every other one again.
DONE = ("completed", "terminated")


class SweepError(ValueError):
    """A sweep that cannot start: every problem listed (a bad spec, an unknown parameter ...)."""

    def __init__(self, problems):
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


def value(text: str):
    """A value as written in a spec or a sweep.csv cell: int, float, true/false, else the text."""
    text = text.strip()
    if text in ("true", "false"):
        return text == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


@dataclass(frozen=True)
class Vary:
    """One varied name: `values` (a list), or a `low`..`high` range with `points` for the grid;
    `whole`: the range holds whole numbers only (an integer setting), given as ints."""

    name: str
    values: tuple | None = None
    low: float | None = None
    high: float | None = None
    points: int | None = None
    whole: bool = False

    def grid(self) -> list:
        """The grid's values: the list, or `points` evenly spaced from low to high."""
        if self.values is not None:
            return list(self.values)
        points = np.linspace(self.low, self.high, self.points)
        return [round(x) for x in points] if self.whole else [float(x) for x in points]

    def scale(self, u) -> list:
        """Values for unit-interval numbers `u` in [0, 1): a point of the range (each whole number
        from low to high equally likely when `whole`), or the list entry of its stratum."""
        if self.values is not None:
            return [self.values[min(int(x * len(self.values)), len(self.values) - 1)] for x in u]
        if self.whole:
            count = round(self.high - self.low) + 1
            return [round(self.low) + min(int(x * count), count - 1) for x in u]
        return [float(self.low + x * (self.high - self.low)) for x in u]

    def whole_problem(self, sample) -> str | None:
        """Why this range of a whole-number setting gives values that are not whole (None: it does not)."""
        ends_whole = float(self.low).is_integer() and float(self.high).is_integer()
        spacing = (self.high - self.low) / (self.points - 1) if sample == "grid" and (self.points or 0) > 1 else 1.0
        if ends_whole and float(spacing).is_integer():
            return None
        return (f"--vary {self.name}: {self.name} takes whole numbers; expected whole A and B"
                f"{' and N points a whole number apart (such as 0:2:3)' if sample == 'grid' else ''}, "
                f"got {self.low:g}:{self.high:g}{f':{self.points}' if self.points is not None else ''}")


_RANGE = re.compile(r"^([^:,]+):([^:,]+)(?::([^:,]+))?$")


def parse_vary(spec) -> Vary:
    """A Vary from `name=a:b[:n]`, `name=v1,v2,...`, `name=v` (or TOML's name and value); SweepError if bad."""
    name, eq, text = spec.partition("=")
    name, text = name.strip(), text.strip()
    where = f"--vary {spec!r}"
    if not eq or not name or not text:
        raise SweepError([f"{where}: expected NAME=A:B:N, NAME=V1,V2,... or NAME=V"])
    m = _RANGE.match(text)
    if m:
        low, high = value(m.group(1)), value(m.group(2))
        points = value(m.group(3)) if m.group(3) is not None else None
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in (low, high)):
            raise SweepError([f"{where}: a range A:B needs two numbers, got {m.group(1)!r} and {m.group(2)!r}"])
        if points is not None and not (isinstance(points, int) and not isinstance(points, bool) and points >= 1):
            raise SweepError([f"{where}: the number of points N must be a positive integer, got {m.group(3)!r}"])
        if not low < high:
            raise SweepError([f"{where}: a range needs A < B, got {low!r}:{high!r}"])
        return Vary(name, low=float(low), high=float(high), points=points)
    values = tuple(value(v) for v in text.split(",") if v.strip())
    if not values:
        raise SweepError([f"{where}: no values"])
    return Vary(name, values=values)


def vary_from_toml(name, spec) -> Vary:
    """A Vary from a [sweep.vary] entry: a spec string ("3e-4:6e-4:7"), a list of values or one value."""
    if isinstance(spec, str):
        return parse_vary(f"{name}={spec}")
    if isinstance(spec, list) and spec:
        return Vary(name, values=tuple(spec))
    if isinstance(spec, (int, float, bool)):
        return Vary(name, values=(spec,))
    raise SweepError([f"[sweep.vary] {name}: expected \"A:B:N\", a list of values or a value, got {spec!r}"])


def _whole(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def samples(vary, sample="grid", n=None, seed=None, where=None) -> list[dict]:
    """The runs' values, {name: value} each, in a fixed order (see the module's docstring).

    `where` names the keys "sample", "n" and "seed" in messages (default: their options)."""
    where = {"sample": "--sample", "n": "--n", "seed": "--seed", **(where or {})}
    problems = []
    if sample not in SAMPLES:
        problems.append(f"{where['sample']}: expected one of {', '.join(SAMPLES)}, got {sample!r}")
    if seed is not None and not (_whole(seed) and seed >= 0):
        problems.append(f"{where['seed']}: expected a whole number, 0 or more, got {seed!r}")
    names = [v.name for v in vary]
    twice = sorted({x for x in names if names.count(x) > 1})
    if twice:
        problems.append(f"--vary: {', '.join(twice)} varied more than once")
    if not vary:
        problems.append("--vary: nothing to vary; expected at least one NAME=...")
    if sample == "grid":
        problems += [f"--vary {v.name}: the grid needs a number of points (A:B:N)" for v in vary
                     if v.values is None and v.points is None]
        if n is not None:
            problems.append(f"{where['n']}: the grid's size comes from --vary; n is for random and lhs")
    elif sample in SAMPLES and not (_whole(n) and n >= 1):
        problems.append(f"{where['n']}: {sample} sampling needs the number of runs (a positive integer), got {n!r}")
    problems += [p for v in vary if v.whole and (p := v.whole_problem(sample))]
    if problems:
        raise SweepError(problems)
    if sample == "grid":
        return [dict(zip(names, combination)) for combination in itertools.product(*(v.grid() for v in vary))]
    if sample == "random":
        rng = np.random.default_rng(seed)
        units = rng.random((n, len(vary)))
    else:
        from scipy.stats import qmc  # here: a slow import that only LHS sampling needs

        units = qmc.LatinHypercube(d=len(vary), rng=np.random.default_rng(seed)).random(n)
    columns = [v.scale(units[:, k]) for k, v in enumerate(vary)]
    return [dict(zip(names, row)) for row in zip(*columns)]


def run_one(shipped, job) -> dict:
    """One run of a sweep (on a worker, or serially): its sweep.csv row, and its files if kept.

    `job` has `run` (the index), `values` ({name: value}), `metrics` (specs) and `keep`
    (return results.csv and summary.json as bytes). Never raises for a bad run: a problem
    of the values (ScenarioError) or of the run is the row's `reason`.
    """
    t0 = wallclock.perf_counter()
    row = {"run": job["run"], **job["values"]}
    settings = {k: v for k, v in job["values"].items() if k in SETTINGS}
    parameters = {k: v for k, v in job["values"].items() if k not in SETTINGS}
    files = {}
    try:
        # Checked once, for the run and for its reference alike.
        sc = prepare(materialize(shipped), None, parameters, **settings)
        with tempfile.TemporaryDirectory(prefix="bridgelift-run-") as tmp:
            out = Path(tmp) if job["keep"] else None
            result = simulate(sc, out=out)
            if out is not None:
                files = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    except scenario_mod.ScenarioError as err:
        row.update(status="failed", reason="; ".join(err.problems), warnings=None)
        data = None
    except Exception as err:  # an FMU that cannot load, a bug: this run's failure, not the sweep's
        row.update(status="failed", reason=f"{type(err).__name__}: {err}", warnings=None)
        data = None
    else:
        row.update(status=result.status, reason=result.reason, warnings="; ".join(result.warnings) or None)
        data = result.data
    ref, problems = None, []
    if data is not None and metrics_mod.needs_reference(job["metrics"]):
        try:
            ref = reference(sc).data
        except scenario_mod.ScenarioError as err:
            problems.append(f"no reference for the coupling errors: {'; '.join(err.problems)}")
    values, measured = metrics_mod.measure(job["metrics"], data, ref) if data is not None else (
        dict.fromkeys(job["metrics"]), [])
    problems += measured
    if problems:
        row["warnings"] = "; ".join(filter(None, [row["warnings"], *problems]))
    row["wall_time"] = wallclock.perf_counter() - t0
    row.update(values)
    return {"row": row, "files": files}


def _cell(x):
    if x is None:
        return ""
    if isinstance(x, bool):
        return "true" if x else "false"
    return repr(x) if isinstance(x, float) else x


class Table:
    """sweep.csv: a header, then one row appended and flushed per finished run.

    `rows` holds the rows of an earlier sweep.csv (with `resume`: those whose status is in DONE;
    the others, `redo` of them, leave the file, to be run again), then every row added
    unless `keep` is false: the rows are then on disk only, and memory does not grow with them.
    """

    def __init__(self, path, columns, resume=False, keep=True):
        self.path, self.columns, self.rows, self.keep = Path(path) if path else None, list(columns), [], keep
        self.redo = 0
        if self.path is None:
            return
        if resume and self.path.is_file():
            earlier = self.read()
            self.rows = [r for r in earlier if r.get("status") in DONE]
            self.redo = len(earlier) - len(self.rows)
            if self.redo:
                self._write(self.rows)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "w", newline="") as fh:
                csv.writer(fh).writerow(self.columns)

    def read(self) -> list[dict]:
        """The rows already in the file; SweepError if its columns are not this sweep's."""
        with open(self.path, newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header != self.columns:
                raise SweepError([f"--resume: {self.path} has the columns {header}, this sweep "
                                  f"{self.columns}; vary the same names and compute the same metrics, "
                                  f"or start in another --out"])
            return [{k: (value(x) if x != "" else None) for k, x in zip(header, r)} for r in reader if r]

    def add(self, row) -> None:
        """Keep `row` (if `keep`) and append it to the file."""
        if self.keep:
            self.rows.append(row)
        if self.path is not None:
            with open(self.path, "a", newline="") as fh:
                csv.writer(fh).writerow([_cell(row.get(c)) for c in self.columns])

    def rewrite_sorted(self) -> list[dict]:
        """Rewrite the file with the rows in the order of their run index; returns them so
        ordered (those kept, or, without `keep`, those read back from the file)."""
        if self.keep:
            self.rows.sort(key=lambda r: r["run"])
            rows = self.rows
        else:
            rows = sorted(self.read(), key=lambda r: r["run"])
        if self.path is not None:
            self._write(rows)
        return rows

    def _write(self, rows) -> None:
        with open(self.path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.columns)
            for row in rows:
                w.writerow([_cell(row.get(c)) for c in self.columns])


class Progress:
    """Progress of a sweep on a stream: runs done and failed, rate and ETA; one rewritten line on a terminal."""

    def __init__(self, total, stream=sys.stderr):
        self.total, self.stream = total, stream
        self.tty = stream.isatty()
        self.t0 = wallclock.perf_counter()
        self.done = self.failed = 0
        self.last_decile = -1

    def line(self) -> str:
        """The current state as one line."""
        elapsed = wallclock.perf_counter() - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        return (f"  {self.done}/{self.total} runs done, {self.failed} failed, {60 * rate:.1f} runs/min, "
                f"ETA {eta:.0f} s" if math.isfinite(eta) else
                f"  {self.done}/{self.total} runs done, {self.failed} failed")

    def update(self, row) -> None:
        """Count a finished run and show the line (on a non-terminal: once per tenth of the sweep)."""
        self.done += 1
        self.failed += row["status"] == "failed"
        if self.tty:
            self.stream.write("\r" + self.line())
        elif int(10 * self.done / max(self.total, 1)) > self.last_decile:
            self.last_decile = int(10 * self.done / max(self.total, 1))
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def finish(self) -> None:
        """End the rewritten line."""
        if self.tty:
            self.stream.write("\n")


def sweep_table(path):
    """The [sweep] table of a TOML scenario file ({} if none, or not TOML); SweepError if malformed."""
    path = Path(path)
    if path.suffix.lower() in SSP_SUFFIXES or not path.is_file():
        return {}
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8")).get("sweep", {})
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        return {}  # load() reports it
    if not isinstance(table, dict):
        raise SweepError([f"{path}: [sweep]: expected a table"])
    problems = [f"{path}: [sweep]: unknown key {k!r}{did_you_mean(k, SWEEP_KEYS)}; expected one "
                f"of {', '.join(sorted(SWEEP_KEYS))}" for k in table if k not in SWEEP_KEYS]
    if not isinstance(table.get("vary", {}), dict):
        problems.append(f"{path}: [sweep] vary: expected a table name = \"A:B:N\" or [values]")
    if not isinstance(table.get("metrics", []), list):
        problems.append(f"{path}: [sweep] metrics: expected a list of metric names")
    if problems:
        raise SweepError(problems)
    return table


def _plugins(specs, engine):
    """Metric specs with each `file.py:function` uploaded to the workers and renamed `module:function`."""
    out = []
    for spec in specs:
        module, sep, function = spec.partition(":")
        if sep and "=" not in spec and module.endswith(".py"):
            path = Path(module)
            if not path.is_file():
                raise SweepError([f"metric {spec!r}: file not found: {path}"])
            engine.upload(path)
            spec = f"{path.stem}:{function}"
        out.append(spec)
    return out


@dataclass
class Plan:
    """A checked sweep: the scenario, what varies and how, the metric specs and every run's values."""

    scenario: object
    vary: list
    sample: str
    n: int | None
    seed: int | None
    metrics: list
    runs: list

    def columns(self) -> list[str]:
        """The columns of sweep.csv."""
        return [*COLUMNS, *(v.name for v in self.vary), *OUTCOME, *self.metrics]

    def settings(self) -> dict:
        """The settings every run shares (those not varied; times in s), as sweep.json records them."""
        varied = {v.name for v in self.vary}
        return {k: getattr(self.scenario, k) for k in ("start", *SETTINGS) if k not in varied}


def _check_resume(out, settings) -> None:
    """SweepError unless the rows of out/sweep.csv were computed with `settings` (sweep.json says so)."""
    table, record = out / "sweep.csv", out / "sweep.json"
    if not table.is_file():
        return
    try:
        kept = json.loads(record.read_text()).get("settings")
    except (OSError, ValueError, AttributeError):
        kept = None
    if not isinstance(kept, dict):
        raise SweepError([f"--resume: {record} does not say which settings the rows of {table} were computed "
                          f"with; start in another --out"])
    changed = [f"{k} {kept.get(k)!r} -> {v!r}" for k, v in json.loads(json.dumps(settings)).items()
               if kept.get(k) != v]
    if changed:
        raise SweepError([f"--resume: the rows in {table} were computed with other settings "
                          f"({', '.join(changed)}); give the same settings, or start in another --out"])


def plan(scenario, vary=(), *, sample=None, n=None, seed=None, metrics=None, fmu_dir=None, step=None,
         stop=None, algorithm=None) -> Plan:
    """The checked Plan of a sweep (see `sweep`); SweepError or ScenarioError listing the problems."""
    table = sweep_table(scenario) if not isinstance(scenario, scenario_mod.Scenario) else {}
    if not vary:
        vary = [vary_from_toml(k, v) for k, v in table.get("vary", {}).items()]
    vary = [v if isinstance(v, Vary) else parse_vary(v) for v in vary]
    # A range of a whole-number setting gives ints (a float fails every run).
    vary = [dataclasses.replace(v, whole=True) if v.name in INTEGER_SETTINGS and v.values is None else v
            for v in vary]
    where = {key: f"{scenario}: [sweep] {key}" for key, given in (("sample", sample), ("n", n), ("seed", seed))
             if given is None and key in table}
    sample = sample or table.get("sample", "grid")
    n = n if n is not None else table.get("n")
    seed = seed if seed is not None else table.get("seed")
    runs, problems = [], []
    try:
        runs = samples(vary, sample, n, seed, where)
    except SweepError as err:
        problems += err.problems
    sc = prepare(scenario, fmu_dir, None, step=step, stop=stop, algorithm=algorithm)
    specs = metrics if metrics is not None else table.get("metrics")
    if specs is None:  # the bridge's metrics only where they mean what they say
        specs = metrics_mod.defaults(sc, bridge=not monolithic.roles(sc)[1])
    specs = list(specs)
    problems[:0] = [p for p in map(metrics_mod.check, specs) if p]
    # Misspelt names stop the sweep before anything runs; a value that a run cannot take
    # (out of range, of the wrong type) is that run's row.
    problems += [p for v in vary if v.name not in SETTINGS and (p := unknown_parameter(sc.instances, v.name))]
    if problems:
        raise SweepError(problems)
    return Plan(sc, vary, sample, n, seed, specs, runs)


def _numbered(runs, rows):
    """(run number, values) of the runs without a row: a run's number is its place in the plan,
    unless a kept row of another plan has it; then the next number after all of them."""
    seen = {tuple(r[name] for name in runs[0]) for r in rows} if runs else set()
    taken = {r["run"] for r in rows}
    spare = max(taken, default=-1) + 1
    todo = []
    for k, values in enumerate(runs):
        if tuple(values.values()) in seen:
            continue
        if k in taken:
            k, spare = spare, spare + 1
        todo.append((k, values))
    return todo


def _row(k, values, outcome, specs, specs_here, out):
    """The sweep.csv row of run k from its task's outcome (kept files written into out/runs/<k>)."""
    if isinstance(outcome, BaseException):
        return {"run": k, **values, "status": "failed", "warnings": None,
                "reason": f"the worker failed: {type(outcome).__name__}: {outcome}"}
    row = outcome["row"]
    row["run"] = k
    for name, blob in outcome["files"].items():
        folder = out / "runs" / f"{k:05d}"
        folder.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(blob)
    # The names as the specs give them (a metric plug-in may have been renamed for the workers).
    row.update({s: row.pop(h) for s, h in zip(specs, specs_here) if h in row and s != h})
    return row


def sweep(scenario, vary=(), *, sample=None, n=None, seed=None, metrics=None, scheduler=None, workers=None,
          out=None, keep_results=False, resume=False, fmu_dir=None, step=None, stop=None, algorithm=None,
          progress=None, stream=sys.stderr, keep_rows=True) -> list[dict] | None:
    """Run a sweep of `scenario` (a path, or a loaded Scenario) and return its rows (dicts, by run number).

    `vary` is a list of specs (`"hydraulics.Q1=3e-4:6e-4:7"`, ...) or Vary objects; with a
    TOML path, its [sweep] table gives what is not passed. `metrics` are metric specs
    (default: `metrics.defaults`). `scheduler`/`workers` choose the engine (see master.engine;
    workers=0: serial here). `out` is the folder for sweep.csv, sweep.json and the figures
    (None: nothing written); `keep_results` keeps each run's results.csv and summary.json
    in out/runs/<run>/; `resume` keeps the rows of an earlier sweep.csv there and runs only
    the others. `step`, `stop`, `algorithm` override the scenario's; `progress(line)` gets
    the lines about the sweep, `stream` the progress of the runs. Raises SweepError or
    ScenarioError (nothing run, nothing written) for bad input. SIGINT (Ctrl-C) or SIGTERM
    stops it: no new run starts, the rows so far and sweep.json (`interrupted`) are written,
    then KeyboardInterrupt is raised. A lost scheduler ends it the same way (the runs in flight
    get no row), then raises master.engine.SchedulerLost saying how many ran. sweep.json
    records the shared settings; `resume` refuses an earlier sweep.csv computed with other ones
    and runs again every run whose row is not in DONE. `keep_rows=False` (with `out`) keeps
    no row in memory, only in sweep.csv, and returns None (`tally` counts them): the client's
    memory then does not grow with the number of runs, as `bridgelift sweep` does.
    """
    p = plan(scenario, vary, sample=sample, n=n, seed=seed, metrics=metrics, fmu_dir=fmu_dir, step=step,
             stop=stop, algorithm=algorithm)
    say = progress or (lambda line: stream.write(line + "\n"))
    out = Path(out) if out is not None else None
    if keep_results and out is None:
        raise SweepError(["keep_results: needs an output folder"])
    if not keep_rows and out is None:
        raise SweepError(["keep_rows=False: needs an output folder for sweep.csv"])
    if out is not None and out.exists() and not out.is_dir():
        raise SweepError([f"--out: {out} exists and is not a folder"])
    if resume and out is not None:
        _check_resume(out, p.settings())
    t0 = wallclock.perf_counter()
    interrupted, lost = False, None
    record = {"scenario": str(p.scenario.path), "settings": p.settings(), "sample": p.sample, "n": p.n,
              "seed": p.seed, "vary": [v.__dict__ for v in p.vary], "metrics": p.metrics,
              "units": metrics_mod.units_of(p.scenario, [], p.metrics), "runs": len(p.runs)}
    # SIGINT and SIGTERM only set `received` (the engine's start, the runs and FMU code are not
    # cut anywhere); the loop below then stops, and the rows so far are kept. A second one raises.
    with Interrupts() as interrupts, interrupts.deferred(), Engine(scheduler, workers) as engine:
        # The engine first: a scheduler that does not answer changes no file.
        if out is not None and not resume:
            for stale in ("sweep.csv", "sweep.json", *(f.name for f in out.glob("sweep_*.png"))):
                (out / stale).unlink(missing_ok=True)
        rows = Table(None if out is None else out / "sweep.csv", p.columns(), resume, keep=keep_rows)
        if out is not None:  # what the rows are computed with, for --resume, also if the sweep is killed
            _write_json(out / "sweep.json", {**record, "interrupted": None})
        todo = _numbered(p.runs, rows.rows)
        if not keep_rows:
            rows.rows = []  # the earlier rows stay in sweep.csv
        skipped = len(p.runs) - len(todo)
        show = Progress(len(todo), stream)
        specs_here = _plugins(p.metrics, engine)
        # Asked now: a lost scheduler cannot answer at the end.
        where = engine.describe()
        say(f"sweep of {p.scenario.path}: {len(p.runs)} runs ({p.sample}), {len(todo)} to do"
            f"{f', {skipped} already in sweep.csv' if skipped else ''}"
            f"{f', {rows.redo} rows that did not complete taken out to run again' if rows.redo else ''}, {where}"
            f"{f' -> {out}' if out else ''}")
        shipped = engine.share(pack(p.scenario))
        t_ready = wallclock.perf_counter()
        jobs = ({"run": k, "values": r, "metrics": specs_here, "keep": keep_results} for k, r in todo)
        outcomes = engine.map(run_one, shipped, jobs, stop=lambda: interrupts.received is not None)
        try:
            for index, outcome in outcomes:
                row = _row(*todo[index], outcome, p.metrics, specs_here, out)
                rows.add(row)
                show.update(row)
        except KeyboardInterrupt:  # a second signal
            interrupted = True
        except SchedulerLost as err:  # the runs in flight get no row: they neither failed nor ended
            lost = err
        finally:
            outcomes.close()
            show.finish()
        run_wall = wallclock.perf_counter() - t_ready
        engine.close()
        ordered = rows.rewrite_sorted()
        if out is not None:
            from bridgelift.sweep_plots import plot_sweep

            plot_sweep(ordered, [v.name for v in p.vary], p.metrics, out, p.sample,
                       title=Path(p.scenario.path).stem,
                       units=metrics_mod.units_of(p.scenario, [v.name for v in p.vary], p.metrics))
        # A signal up to here (the figures included) is this sweep's interruption, never lost.
        interrupted = interrupted or interrupts.received is not None
        signal_name = interrupts.name or "SIGINT (Ctrl-C)"
    if interrupted:
        say(f"  interrupted ({signal_name}): {show.done} of {len(todo)} runs in sweep.csv; "
            f"run again with --resume for the rest")
    if out is not None:
        wall = wallclock.perf_counter() - t0
        _write_json(out / "sweep.json", {
            **record, "engine": where, "done": show.done, "failed": show.failed,
            "skipped": skipped, "interrupted": interrupted, "scheduler_lost": lost.address if lost else None,
            "wall_time": wall,
            "runs_wall_time": run_wall,  # from the engine being ready to the last row
            "runs_per_minute": 60 * show.done / run_wall if run_wall > 0 else None,
            "client_max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        })
    if interrupted:
        raise KeyboardInterrupt
    if lost is not None:
        kept = f" (in {out / 'sweep.csv'})" if out is not None else ""
        raise SchedulerLost(lost.address, f"lost the Dask scheduler at {lost.address}: {show.done} of {len(todo)} "
                                          f"runs done{kept}, {show.failed} of them failed, {len(todo) - show.done} "
                                          f"did not run; run again with --resume for the rest")
    return rows.rows if keep_rows else None


def tally(path) -> tuple[int, int]:
    """(rows, failed rows) of the sweep.csv at `path`, read a row at a time."""
    total = failed = 0
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            total += 1
            failed += row.get("status") == "failed"
    return total, failed


def _write_json(path, data) -> None:
    path.write_text(json.dumps(data, indent=2, default=str) + "\n")
