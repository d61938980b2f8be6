"""The `bridgelift` command line: `run` a scenario, solve its monolithic `reference`, `compare` two runs,
`study` the coupling error, `sweep` parameters, regenerate `fidelity`, build the `fmus`, `export-ssp`,
`export-fmu`."""
from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import time
from pathlib import Path

from bridgelift import __version__, api, monolithic, plots
from bridgelift.catalogue import BUILTIN
from bridgelift.master import loader, rules, scenario as scenario_mod
from bridgelift.master.acceleration import ACCELERATIONS
from bridgelift.master.integrators import DEFAULT_SOLVER
from bridgelift.master.registry import ALGORITHMS, EXTRAPOLATION_ORDERS
from bridgelift.master.interrupts import Interrupts, ignore_until_exit
from bridgelift.master.results import OutputError, describe_os_error
from bridgelift.master.outputs import OutputFolder, OutputPathError, check_output_file

# The other subcommands (fmus, compare, study, sweep, fidelity, export-ssp, export-fmu) import their
# modules when they run, for start-up time: `bridgelift run` does not pay for them.

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def _seconds(text):
    # Range checks belong to the scenario check, which reports them with the others.
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None


class Progress:
    """Progress on stderr: one rewritten line on a terminal, a line per tenth of the run otherwise."""

    def __init__(self, stream=sys.stderr):
        self.stream = stream
        self.tty = stream.isatty()
        self.t0 = time.perf_counter()
        self.last_decile = -1

    def __call__(self, t, start, stop):
        frac = (t - start) / (stop - start) if stop > start else 1.0
        line = f"  t = {t:9.4f} s of {stop:g} s ({100 * frac:5.1f} %), {time.perf_counter() - self.t0:6.1f} s wall"
        if self.tty:
            self.stream.write("\r" + line)
        elif int(10 * frac) > self.last_decile:
            self.last_decile = int(10 * frac)
            self.stream.write(line + "\n")
        self.stream.flush()

    def done(self):
        """End the progress line."""
        if self.tty:
            self.stream.write("\n")


def cmd_fmus(args):
    """Build the built-in FMUs into args.out."""
    from bridgelift.fmus import build

    OutputFolder(args.out, "--out")
    for name, path in build.build_all(args.out, args.fmi_version).items():
        print(f"built {name} (FMI {args.fmi_version}.0): {path}")
    return EXIT_OK


#: Files a run or a reference writes into its folder, whose presence means an earlier one was there.
_RESULT_FILES = ("results.csv", "summary.json")


def _prepare(args, default_out):
    """(scenario, output folder), or None after printing why not (bad options, scenario or
    output folder); the folder is made only once the scenario is good. `default_out(stem)`
    is the folder when --out is not given."""
    out = Path(args.out) if args.out else default_out(Path(args.scenario).stem)
    folders = [("--out", out)] + ([("--fmu-dir", Path(args.fmu_dir))] if args.fmu_dir else [])
    try:
        not_folders = [f"{option}: {path} exists and is not a folder" for option, path in folders
                       if path.exists() and not path.is_dir()]
    except OSError as err:
        not_folders = [f"{err.filename}: {err.strerror}"]
    if not_folders:
        print("error: " + "; ".join(not_folders), file=sys.stderr)
        return None
    try:
        sc = _load_scenario(args)
    except scenario_mod.ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return None
    try:
        folder = OutputFolder(out, "--out")
    except OutputPathError as err:
        print(f"error: {err}", file=sys.stderr)
        return None
    print(f"bridgelift: {sc.path} ({sc.description or 'no description'})", file=sys.stderr)
    earlier = [name for name in _RESULT_FILES if (out / name).is_file()]
    if earlier:
        print(f"  replacing the results of an earlier run in {out} ({', '.join(earlier)} and its figures)",
              file=sys.stderr)
    # Figures of an earlier run must not pass for this run's, whether or not it draws any.
    for stem in plots.FIGURES:
        (out / f"{stem}.png").unlink(missing_ok=True)
    return sc, out, folder


def _plural(n, word):
    return f"{n} {word}{'' if n == 1 else 's'}"


def _summary_marks(path):
    """The events and warned regions summary.json lists, for the figures ({} if it has none)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return {"events": data.get("events") or [], "regions": data.get("regions") or []}


def _report(result, out, title, plot=True):
    """Draw the figures of out/results.csv (unless not `plot`), print how the run ended, its
    warnings and what it wrote; the exit code."""
    csv_path = out / "results.csv"
    figures, unfinished = [], None
    try:
        if plot and csv_path.is_file() and not result.output_errors:
            marks = _summary_marks(out / "summary.json")
            figures = plots.plot_results(csv_path, out, title=title, **marks)
    except KeyboardInterrupt:
        unfinished = "interrupted while drawing them"
    except OSError as err:
        unfinished = f"{err.filename or out}: {describe_os_error(err)}"
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    if result.status == "completed":
        st = result.stepping
        rejected = (f" ({st['steps_rejected']} rejected, {st['step_min_used']:.3g} to {st['step_max_used']:.3g} s)"
                    if "tolerance" in st and st.get("steps_accepted") else "")
        print(f"completed: {result.n_steps} steps{rejected} in {result.wall_time:.2f} s wall", file=sys.stderr)
    elif result.status == "interrupted":
        print(f"INTERRUPTED at t = {result.t_end:g} s: {result.reason}", file=sys.stderr)
    elif result.status == "terminated":
        print(f"terminated at t = {result.t_end:g} s: {result.reason}", file=sys.stderr)
    else:
        print(f"FAILED at t = {result.t_end:g} s: {result.reason}", file=sys.stderr)
    for error in result.output_errors:
        print(f"error: {error}", file=sys.stderr)
    written = [str(p) for p in (out / "results.csv", out / "summary.json") if p.is_file()]
    print(f"  wrote {', '.join(written) or 'no result file'} and {_plural(len(figures), 'figure')}"
          + (f" (the figures are incomplete: {unfinished})" if unfinished else ""), file=sys.stderr)
    ok = result.status in ("completed", "terminated") and not result.output_errors and unfinished is None
    return EXIT_OK if ok else EXIT_FAILED


def cmd_run(args):
    """Run a scenario and write results.csv, summary.json and the figures into args.out."""
    with Interrupts() as interrupts:
        try:
            loaded = _prepare(args, lambda stem: Path("out") / stem)
            if loaded is None:
                return EXIT_USAGE
            sc, out, _ = loaded
            for warning in sc.warnings:
                print(f"warning: {warning}", file=sys.stderr)
            step = (f"step {sc.step:g} s" if sc.tolerance is None else
                    f"error-controlled step (tolerance {sc.tolerance:g}, {sc.error_indicator} indicator, "
                    f"first step {sc.step:g} s)")
            extrapolation, chosen = sc.run_extrapolation()
            print(f"  {sc.algorithm}, {step}, extrapolation order {extrapolation}"
                  f"{f' ({chosen})' if chosen else ''}, "
                  f"{sc.start:g} s to {sc.stop:g} s -> {out}", file=sys.stderr)
            if sc.algorithm_options():
                print(f"  {', '.join(f'{k} {v}' for k, v in sc.algorithm_options().items())}", file=sys.stderr)
            progress = Progress()
            result = api.simulate(sc, out=out, progress=progress, interrupts=interrupts,
                                  record_interval=args.record_interval, keep_data=False).run_result
            progress.done()
        except KeyboardInterrupt:
            if interrupts.ran:  # a second signal while the run was ending
                print(f"\ninterrupted twice: the run stopped at once; what it wrote stays in {out}",
                      file=sys.stderr)
                return EXIT_FAILED
            print(f"\ninterrupted ({interrupts.name or 'SIGINT (Ctrl-C)'}) before the run started: nothing ran",
                  file=sys.stderr)
            return interrupts.exit_code
        return _report(result, out, sc.path.stem, plot=not args.no_plots)


def cmd_reference(args):
    """Solve a scenario monolithically and write results.csv, summary.json and the figures."""
    with Interrupts() as interrupts:
        try:
            loaded = _prepare(args, lambda stem: Path("out") / stem / "reference")
            if loaded is None:
                return EXIT_USAGE
            sc, out, folder = loaded
            try:
                kind = monolithic.reference_kind(sc)
                how = (f"scipy {monolithic.method_of(sc)}" if kind == monolithic.BRIDGE else
                       f"{', '.join(sc.instances)} as one Model Exchange group, {DEFAULT_SOLVER}")
                print(f"  monolithic reference ({how}, rtol {args.rtol:g}), output every {sc.step:g} s, "
                      f"{sc.start:g} s to {sc.stop:g} s -> {out}", file=sys.stderr)
                progress = Progress() if kind == monolithic.MODEL_EXCHANGE else None
                result = api.reference(sc, out=out, rtol=args.rtol, progress=progress,
                                       interrupts=interrupts).run_result
                if progress is not None:
                    progress.done()
            except scenario_mod.ScenarioError as err:
                folder.discard()
                print(f"error: {err}", file=sys.stderr)
                return EXIT_USAGE
        except KeyboardInterrupt:
            print(f"\ninterrupted ({interrupts.name or 'SIGINT (Ctrl-C)'}): the reference was not "
                  f"completed", file=sys.stderr)
            return interrupts.exit_code
        return _report(result, out, f"{sc.path.stem} (reference)", plot=not args.no_plots)


def cmd_compare(args):
    """Compare a run's results.csv with a reference's: max, RMS and end error per variable, and a figure."""
    from bridgelift.master import compare

    out = Path(args.out) if args.out else Path(args.run_dir) / "compare"
    folder = None
    try:
        mapping = compare.parse_map(args.map)
        if Path(args.reference).is_file():
            columns = compare.check_external(args.run_dir, args.reference, time=args.time or "time",
                                             mapping=mapping, skip=args.skip or 0)
        else:
            given = _reference_file_flags(args)
            if given:
                raise compare.CompareError(f"{', '.join(given)}: for a reference CSV file from elsewhere; "
                                           f"REFERENCE {args.reference} is not a file (a folder's results.csv "
                                           f"is read as a run's)")
            columns = compare.check_folders(args.run_dir, args.reference)
        folder = OutputFolder(out, "--out")
        stats, grid = compare.compare(args.run_dir, args.reference, out, columns, mapping=mapping)
    except compare.CompareError as err:
        if folder is not None:  # no time in common: found once the folder was made
            folder.discard()
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    print(f"compared {grid}")
    print("| variable | max abs error | at t [s] | RMS error | end error |\n|---|---|---|---|---|")
    for name, s in stats.items():
        print(f"| {name} | {s['max']:.3e} | {s['t_max']:g} | {s['rms']:.3e} | {s['end']:.3e} |")
    print(f"wrote {out / 'compare.csv'}, {out / 'compare.json'} and {out / 'differences.png'}", file=sys.stderr)
    return EXIT_OK


def _list(kind, allowed=None):
    """An argparse type for a comma-separated list of `kind` values (each in `allowed`, if given)."""
    def parse(text):
        try:
            values = [kind(item) for item in text.split(",") if item.strip()]
        except ValueError:
            values = None
        if not values or (allowed is not None and any(v not in allowed for v in values)):
            expected = f"one or more of {', '.join(map(str, allowed))}" if allowed else f"{kind.__name__}s"
            raise argparse.ArgumentTypeError(f"expected a comma-separated list of {expected}, got {text!r}")
        return values
    return parse


def cmd_study(args):
    """Run a coupling-error study of a scenario against its monolithic reference."""
    from bridgelift import study
    from bridgelift.master.compare import CompareError, parse_map
    from bridgelift.master.engine import EngineError, SchedulerLost

    _quiet_dask()

    out = Path(args.out) if args.out else Path("out") / f"{Path(args.scenario).stem}_study"
    bad = ([p for t in args.tolerances or () for p in rules.tolerance(t, "--tolerances")]
           + [p for h in args.steps for p in rules.step(h, "--steps")])
    if bad:
        print(f"error: {bad[0]}", file=sys.stderr)
        return EXIT_USAGE
    if out.exists() and not out.is_dir():
        print(f"error: --out: {out} exists and is not a folder", file=sys.stderr)
        return EXIT_USAGE
    if args.jobs is not None and args.jobs < 1:
        print(f"error: --jobs: expected at least 1 process, got {args.jobs}", file=sys.stderr)
        return EXIT_USAGE
    if args.reference is None:
        given = _reference_file_flags(args)
        if given:
            print(f"error: {', '.join(given)}: for a reference file (--reference FILE)", file=sys.stderr)
            return EXIT_USAGE
    folder = OutputFolder(out, "--out")
    try:
        reference = None if args.reference is None else study.ReferenceFile(
            Path(args.reference), args.time or "time", tuple(parse_map(args.map).items()), args.skip or 0)
        rows, pairs = study.run_study(args.scenario, steps=args.steps, algorithms=args.algorithms,
                                      orders=args.extrapolation, out=out, stop=args.stop, jobs=args.jobs,
                                      fmu_dir=args.fmu_dir, progress=lambda line: print(line, file=sys.stderr),
                                      scheduler=args.scheduler, tolerances=args.tolerances or (),
                                      reference=reference, interfaces=args.interfaces)
    except SchedulerLost as err:  # the cluster's fault, not the input's: its one line, no traceback
        print(f"error: {err}", file=sys.stderr)
        return EXIT_FAILED
    except (scenario_mod.ScenarioError, EngineError, CompareError) as err:
        folder.discard()
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    written = json.loads((out / "study.json").read_text())
    _study_table(pairs, written["headline"])
    figures = len(list(out.glob("*.png")))
    print(f"wrote {out / 'study.csv'}, {out / 'study.json'} and {_plural(figures, 'figure')}", file=sys.stderr)
    interrupted = written["interrupted"]
    return EXIT_OK if not interrupted and all(r["status"] != "error" for r in rows) else EXIT_FAILED


def _study_table(pairs, headline):
    """Print a study's observed orders (of each `headline` variable) and largest stable steps, in Markdown."""
    def show(x, fmt):
        return "-" if x is None else format(x, fmt)

    interfaces = any("interface" in p for p in pairs)
    print(f"|{' interface |' if interfaces else ''} algorithm | extrapolation | "
          + "".join(f"observed order ({h}) | " for h in headline) + "largest stable step [s] |\n|"
          + "---|" * (3 + len(headline) + interfaces))
    for p in pairs:
        print(f"|{' ' + p['interface'] + ' |' if interfaces else ''} {p['algorithm']} | {p['extrapolation']} | "
              + "".join(f"{show(p[f'order_{h}'], '.2f')} | " for h in headline)
              + f"{show(p['largest_stable_step'], 'g')} |")


def _quiet_dask():
    """Keep Dask's INFO lines (each step of a cluster's start and shut-down) off the terminal,
    where main's logging shows INFO; set after the import, which sets Dask's own levels."""
    import importlib

    importlib.import_module("distributed")
    logging.getLogger("distributed").setLevel(logging.WARNING)


def cmd_sweep(args):
    """Run a parameter sweep of a scenario on Dask and write sweep.csv, sweep.json and the figures."""
    from bridgelift import sweeps
    from bridgelift.master.engine import EngineError, SchedulerLost

    _quiet_dask()
    out = Path(args.out) if args.out else Path("out") / f"{Path(args.scenario).stem}_sweep"
    if args.workers is not None and args.scheduler is not None:
        print("error: --workers: the cluster at --scheduler has its own workers; give one of the two",
              file=sys.stderr)
        return EXIT_USAGE
    if args.workers is not None and args.workers < 0:
        print(f"error: --workers: expected 0 (serially here) or more processes, got {args.workers}", file=sys.stderr)
        return EXIT_USAGE
    try:
        # The rows go to sweep.csv only: the client's memory does not grow with the runs.
        sweeps.sweep(args.scenario, args.vary, sample=args.sample, n=args.n, seed=args.seed,
                     metrics=args.metrics, scheduler=args.scheduler, workers=args.workers, out=out,
                     keep_results=args.keep_results, resume=args.resume, fmu_dir=args.fmu_dir,
                     step=args.step, stop=args.stop, algorithm=args.algorithm, keep_rows=False)
    except (sweeps.SweepError, scenario_mod.ScenarioError, EngineError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"interrupted: the rows so far are in {out / 'sweep.csv'}", file=sys.stderr)
        return EXIT_FAILED
    except SchedulerLost as err:  # the cluster's fault, not the input's: its one line, no traceback
        print(f"error: {err}", file=sys.stderr)
        return EXIT_FAILED
    runs, failed = sweeps.tally(out / "sweep.csv")
    print(f"{runs} runs, {failed} failed: wrote {out / 'sweep.csv'}, {out / 'sweep.json'} and the figures",
          file=sys.stderr)
    return EXIT_OK if not failed else EXIT_FAILED


def cmd_fidelity(args):
    """Regenerate docs/fidelity.md: the paper's claims next to the reference and the co-simulation."""
    from bridgelift import fidelity

    root = Path(args.root)
    missing = [str(root / d) for d in ("scenarios", "docs") if not (root / d).is_dir()]
    if missing:
        print(f"error: --root: {root} is not a bridgelift checkout (no {' or '.join(missing)})", file=sys.stderr)
        return EXIT_USAGE
    if not args.no_study:
        _quiet_dask()  # the study runs on a local Dask cluster
    if args.no_study and fidelity.existing_study(root) is None:
        print(f"error: --no-study: {root / 'docs' / 'fidelity.md'} has no study section to keep; run without "
              f"--no-study once", file=sys.stderr)
        return EXIT_USAGE
    path = fidelity.generate(root, fmu_dir=args.fmu_dir, with_study=not args.no_study,
                             progress=lambda line: print(line, file=sys.stderr))
    print(f"wrote {path}", file=sys.stderr)
    return EXIT_OK


def _positive(text):
    try:
        value = float(text)
    except ValueError:
        value = None
    if value is None or not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _interval(text):
    """A record interval: a finite number of seconds > 0."""
    value = _positive(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds, got {text!r}")
    return value


def _load_scenario(args):
    """The checked scenario of args.scenario (TOML, or SSP by suffix) with the command-line overrides."""
    return loader.load(args.scenario, args.fmu_dir, catalogue=BUILTIN, step=args.step,
                       algorithm=getattr(args, "algorithm", None),
                       stop=args.stop, extrapolation=getattr(args, "extrapolation", None),
                       **{k: getattr(args, k, None) for k in scenario_mod.ITERATION_KEYS},
                       tolerance=getattr(args, "tolerance", None),
                       step_min=getattr(args, "step_min", None), step_max=getattr(args, "step_max", None),
                       check_every=getattr(args, "check_every", None))


def cmd_export_ssp(args):
    """Write a scenario (TOML or SSP) as an SSP 1.0 archive: FMUs, connections, parameter values, settings."""
    from bridgelift.master import ssp_writer

    output = Path(args.output)
    if output.suffix.lower() != ".ssp":
        print(f"error: -o: {output}: an SSP archive's name must end in .ssp", file=sys.stderr)
        return EXIT_USAGE
    try:
        if output.is_dir():
            print(f"error: -o: {output} is a folder; expected a file name ending in .ssp", file=sys.stderr)
            return EXIT_USAGE
    except OSError as err:
        print(f"error: -o: {rules.shown_path(output)}: {describe_os_error(err)}", file=sys.stderr)
        return EXIT_USAGE
    try:
        sc = _load_scenario(args)
    except scenario_mod.ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    check_output_file(output, "-o", ".ssp")
    try:
        ssp_writer.export_ssp(sc, output, generation_tool=f"bridgelift {__version__}")
    except ValueError as err:  # a value SSP 1.0 has no type for
        print(f"error: {sc.path}: {err}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {output}: {len(sc.instances)} FMU instances, {len(sc.connections)} connections, "
          f"{sc.algorithm} step {sc.step:g} s, {sc.start:g} s to {sc.stop:g} s", file=sys.stderr)
    if sc.events or sc.order is not None:
        print("  events and the explicit order are bridgelift annotations: other SSP tools ignore them",
              file=sys.stderr)
    if sc.substeps or any(getattr(sc, k) is not None for k in scenario_mod.ITERATION_KEYS):
        print("  substeps and the iteration settings are not written (SSP has no place for them)",
              file=sys.stderr)
    return EXIT_OK


def cmd_export_fmu(args):
    """Write a scenario (TOML or SSP) as one FMI 2.0 co-simulation FMU (FMPy's container FMU)."""
    from bridgelift.master import container

    try:
        sc = _load_scenario(args)
    except scenario_mod.ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    problems = container.export_problems(sc)
    if problems:
        print(f"error: {container.ExportError(sc.path, problems)}", file=sys.stderr)
        return EXIT_USAGE
    output = check_output_file(args.output, "-o", ".fmu")  # OutputPathError: main says why, exit 2
    container.export_fmu(sc, output, generation_tool=f"bridgelift {__version__}")
    print(f"wrote {output}: {len(sc.instances)} FMUs in one FMI 2.0 co-simulation FMU (FMPy's container), "
          f"jacobi step {sc.step:g} s, {sc.start:g} s to {sc.stop:g} s; its description gives the "
          f"exchange order", file=sys.stderr)
    return EXIT_OK


class _Parser(argparse.ArgumentParser):
    """argparse, with the values its error messages echo cut short (an argument can be huge)."""

    def error(self, message):
        super().error(rules.cut(message, 300))


def _number(kind, what):
    """An argparse type for a number of `kind`; ranges are the scenario check's."""
    def parse(text):
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    return parse


def _iteration_arguments(parser):
    """The iterative algorithms' settings (master/iterative.py); the other algorithms ignore them."""
    parser.add_argument("--iteration-tolerance", type=_number(float, "a number"), metavar="TOL",
                        help="iterative algorithms: converged when every interface value changes by at most "
                             "TOL x (nominal + |value|) (default 1e-8)")
    parser.add_argument("--max-iterations", type=_number(int, "a whole number"), metavar="N",
                        help="iterative algorithms: iterations per step before the run fails (default 20)")
    parser.add_argument("--acceleration", choices=list(ACCELERATIONS),
                        help="iterative algorithms: acceleration of the iterations (default none)")


def _external_reference_arguments(parser):
    """How a reference CSV file from elsewhere is read (master/compare.py `read_reference`)."""
    parser.add_argument("--time", metavar="COLUMN", help="reference file: its time column [s] (default: time)")
    parser.add_argument("--map", action="append", metavar="RUN_COLUMN=REFERENCE_COLUMN",
                        help="reference file: compare the run's column with the reference's column of "
                             "another name, values as given (e.g. mass1.x1=pos_7); repeat for each column")
    parser.add_argument("--skip", type=_number(int, "a whole number"), metavar="N",
                        help="reference file: header lines to skip above its line of column names (default 0)")


def _reference_file_flags(args) -> list[str]:
    """The flags of `_external_reference_arguments` given (for a reference file only)."""
    return [f for f, v in (("--time", args.time), ("--map", args.map), ("--skip", args.skip)) if v]


def build_parser():
    """The argument parser of the `bridgelift` command."""
    parser = _Parser(prog="bridgelift", description=__doc__)
    parser.add_argument("--version", action="version", version=f"bridgelift {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run a scenario file through the co-simulation master")
    run.add_argument("scenario", help="TOML scenario file (see docs/scenarios.md), or an SSP archive .ssp "
                                      "(or a bare .ssd) made by export-ssp or another tool (docs/interop.md)")
    run.add_argument("--step", type=_seconds, help="communication step [s] (overrides the scenario)")
    run.add_argument("--algorithm", choices=sorted(ALGORITHMS), help="coupling algorithm (overrides the scenario)")
    run.add_argument("--extrapolation", type=int, choices=EXTRAPOLATION_ORDERS,
                     help="global input-extrapolation order (overrides the scenario)")
    run.add_argument("--stop", type=_seconds, help="stop time [s] (overrides the scenario)")
    _iteration_arguments(run)
    run.add_argument("--tolerance", type=_positive, metavar="TOL",
                     help="error-controlled communication step with this tolerance of the coupling error "
                          "indicator (docs/scenarios.md); --step is then the first step")
    run.add_argument("--step-min", type=_seconds, metavar="H", help="smallest error-controlled step [s] (default 1e-6)")
    run.add_argument("--step-max", type=_seconds, metavar="H", help="largest error-controlled step [s] (default: the run)")
    run.add_argument("--check-every", type=int, metavar="N",
                     help="estimate the error (step doubling) on every N-th step only (default 1)")
    run.add_argument("--out", help="output folder (default: out/<scenario name>)")
    run.add_argument("--fmu-dir", help="where built-in FMUs are built and cached (default: user cache folder)")
    run.add_argument("--record-interval", type=_interval, metavar="T",
                     help="write a row of results.csv every T seconds of simulated time (the first "
                          "communication point at or after each multiple of T, and the last one) "
                          "instead of at every communication point [s]")
    run.add_argument("--no-plots", action="store_true", help="write no figures (for sweeps and scripts)")
    run.set_defaults(func=cmd_run)

    ref = sub.add_parser("reference", help="solve a scenario's coupled equations as one system (scipy for the "
                                           "bridge; one Model Exchange group when every FMU offers it)")
    ref.add_argument("scenario", help="TOML scenario file of the built-in bridge models, or one whose FMUs "
                                      "all offer Model Exchange")
    ref.add_argument("--rtol", type=_positive, default=1e-10, help="relative tolerance (default 1e-10)")
    ref.add_argument("--step", type=_seconds, help="output interval [s] (default: the scenario's step)")
    ref.add_argument("--stop", type=_seconds, help="stop time [s] (overrides the scenario)")
    ref.add_argument("--out", help="output folder (default: out/<scenario name>/reference, "
                                   "beside the run's out/<scenario name>)")
    ref.add_argument("--fmu-dir", help="where built-in FMUs are built and cached (default: user cache folder)")
    ref.add_argument("--no-plots", action="store_true", help="write no figures (for sweeps and scripts)")
    ref.set_defaults(func=cmd_reference)

    cmp = sub.add_parser("compare", help="difference between a run and its reference (or any two runs), "
                                         "per variable, on the coarser file's times (a reference file from "
                                         "elsewhere: on the run's), and a figure of it")
    cmp.add_argument("run_dir", help="output folder of `bridgelift run` (with results.csv)")
    cmp.add_argument("reference", help="output folder of `bridgelift reference` (default out/<name>/reference), "
                                       "or a CSV file from elsewhere (another tool, a paper), compared at the "
                                       "run's times with --time, --map and --skip")
    cmp.add_argument("--out", help="where compare.csv, compare.json and differences.png go (default: RUN_DIR/compare)")
    _external_reference_arguments(cmp)
    cmp.set_defaults(func=cmd_compare)

    st = sub.add_parser("study", help="coupling error of every algorithm, extrapolation and step against the reference")
    st.add_argument("scenario", help="TOML scenario file of the built-in bridge models, or one whose FMUs all "
                                     "offer Model Exchange (or any, with --reference)")
    st.add_argument("--steps", type=_list(float), default=[0.25e-3, 0.5e-3, 1e-3, 2e-3, 4e-3, 8e-3],
                    help="communication steps [s], comma-separated (default 0.25e-3,...,8e-3)")
    st.add_argument("--algorithms", type=_list(str, sorted(ALGORITHMS)), default=sorted(ALGORITHMS),
                    help="coupling algorithms, comma-separated (default: all)")
    st.add_argument("--extrapolation", type=_list(int, EXTRAPOLATION_ORDERS), default=list(EXTRAPOLATION_ORDERS),
                    help="extrapolation orders, comma-separated (default 0,1,2)")
    st.add_argument("--stop", type=_seconds, help="stop time [s] (overrides the scenario)")
    st.add_argument("--tolerances", type=_list(float),
                    help="comma-separated tolerances: error-controlled runs of every algorithm and "
                         "extrapolation order as well, from the first of --steps (e.g. 1e-3,1e-4,1e-5)")
    st.add_argument("--jobs", type=int, help="parallel runs (default: the number of CPUs)")
    st.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:8786) to run on; "
                                        "default: a local cluster of --jobs processes")
    st.add_argument("--out", help="output folder (default: out/<scenario name>_study)")
    st.add_argument("--fmu-dir", help="where built-in FMUs are built and cached (default: user cache folder)")
    st.add_argument("--interfaces", type=_list(str, rules.INTERFACES),
                    help="run every combination through these, comma-separated: co-simulation (the FMUs' own "
                         "solvers), model-exchange (each instance integrated by the master on its own) "
                         "(default: both when every FMU offers both, else as the scenario says)")
    st.add_argument("--reference", metavar="FILE", help="compare the runs with this reference CSV from elsewhere "
                                                        "(another tool, a paper) at their own times, instead of "
                                                        "solving the monolithic reference")
    _external_reference_arguments(st)
    st.set_defaults(func=cmd_study)

    sw = sub.add_parser("sweep", help="run a scenario for many parameter values on Dask and tabulate metrics")
    sw.add_argument("scenario", help="TOML scenario file (its [sweep] table gives defaults), or an SSP archive")
    sw.add_argument("--vary", action="append", default=[], metavar="NAME=SPEC",
                    help="what varies: instance.parameter (or a setting: step, stop, algorithm, extrapolation, "
                         "iteration_tolerance, max_iterations, acceleration, tolerance, step_min, step_max, "
                         "check_every) = A:B:N (N points from A to B), V1,V2,... or V; repeat for each name")
    sw.add_argument("--sample", choices=("grid", "random", "lhs"),
                    help="grid (every combination, default), random or lhs (Latin hypercube) with --n runs")
    sw.add_argument("--n", type=int, help="number of runs of random and lhs sampling")
    sw.add_argument("--seed", type=int, help="seed of random and lhs sampling")
    sw.add_argument("--metrics", type=_list(str), help="metrics, comma-separated: built-in names "
                    "(p1_peak, lift_time[=DEG], psi_end, phi_max[=A:B], q_dot_settling, y_dot_settling, "
                    "phi_dot_settling, damping_time, energy_residual; psi_error, p1_error against the reference; "
                    "final=VAR, min=VAR, max=VAR of a recorded variable) or module:function / file.py:function "
                    "(default: for a bridge of built-in models the bridge's ones but the errors, else final, min "
                    "and max of each recorded variable)")
    sw.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:8786); "
                                        "default: a local cluster")
    sw.add_argument("--workers", type=int, help="worker processes of the local cluster (default: the CPUs; "
                                                "0: serially in this process)")
    sw.add_argument("--step", type=_seconds, help="communication step [s] (overrides the scenario)")
    sw.add_argument("--stop", type=_seconds, help="stop time [s] (overrides the scenario)")
    sw.add_argument("--algorithm", choices=sorted(ALGORITHMS), help="coupling algorithm (overrides the scenario)")
    sw.add_argument("--out", help="output folder (default: out/<scenario name>_sweep)")
    sw.add_argument("--keep-results", action="store_true", help="keep every run's results.csv and summary.json "
                                                                "in OUT/runs/<run>/")
    sw.add_argument("--resume", action="store_true", help="keep OUT/sweep.csv and run only what has no row yet")
    sw.add_argument("--fmu-dir", help="where built-in FMUs are built and cached (default: user cache folder)")
    sw.set_defaults(func=cmd_sweep)

    fid = sub.add_parser("fidelity", help="regenerate docs/fidelity.md (the paper's claims against our runs)")
    fid.add_argument("--root", default=".", help="the bridgelift checkout: scenarios/ are read, "
                     "docs/fidelity.md and docs/img/ written (default: the current folder)")
    fid.add_argument("--no-study", action="store_true", help="do not rerun the coupling-error study (about 1 min): "
                     "keep the study section docs/fidelity.md has")
    fid.add_argument("--fmu-dir", help="where built-in FMUs are built and cached (default: user cache folder)")
    fid.set_defaults(func=cmd_fidelity)

    fmus = sub.add_parser("fmus", help="build the built-in FMUs (Mechanics, Hydraulics and the swappable hydraulic models)")
    fmus.add_argument("--out", required=True, help="folder to write the .fmu files into")
    fmus.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                      help="FMI 2.0 (pythonfmu, the default) or FMI 3.0 (pythonfmu3) co-simulation FMUs")
    fmus.set_defaults(func=cmd_fmus)

    export = sub.add_parser("export-ssp", help="write a scenario as an SSP 1.0 archive (FMUs, connections, "
                                                "parameter values, settings) for other FMI tools")
    export.add_argument("scenario", help="TOML scenario file, or an SSP archive to rewrite")
    export.add_argument("-o", "--output", required=True, help="the .ssp file to write")
    export.add_argument("--step", type=_seconds, help="communication step [s] (overrides the scenario)")
    export.add_argument("--algorithm", choices=sorted(ALGORITHMS), help="coupling algorithm (overrides the scenario)")
    export.add_argument("--stop", type=_seconds, help="stop time [s] (overrides the scenario)")
    export.add_argument("--fmu-dir", help="where built-in FMUs are built and cached (default: user cache folder)")
    export.set_defaults(func=cmd_export_ssp)

    fmu = sub.add_parser("export-fmu", help="write a scenario as one FMI 2.0 co-simulation FMU (FMPy's container "
                                            "FMU) for tools that cannot co-simulate")
    fmu.add_argument("scenario", help="TOML scenario file, or an SSP archive")
    fmu.add_argument("-o", "--output", required=True, help="the .fmu file to write")
    fmu.add_argument("--step", type=_seconds, help="communication step [s] (overrides the scenario)")
    fmu.add_argument("--algorithm", choices=sorted(ALGORITHMS),
                     help="coupling algorithm (overrides the scenario); the container steps as jacobi")
    fmu.add_argument("--stop", type=_seconds, help="stop time [s] of its default experiment (overrides the scenario)")
    fmu.add_argument("--fmu-dir", help="where built-in FMUs are built and cached (default: user cache folder)")
    fmu.set_defaults(func=cmd_export_fmu)
    return parser


def main(argv=None):
    """Entry point of the `bridgelift` command; returns the exit code."""
    args = build_parser().parse_args(argv)
    # Our modules report slow steps (such as building an FMU) through logging; other
    # libraries' INFO messages (matplotlib's font cache) are not for the user.
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    logging.getLogger("bridgelift").setLevel(logging.INFO)
    try:
        return args.func(args)
    except OutputPathError as err:  # found before anything ran
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except OutputError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as err:  # an output the OS refused half-way: one line, not a traceback
        where = f"{err.filename}: " if err.filename else ""
        print(f"error: {where}{describe_os_error(err)}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:  # a command without its own handling (fmus, study's set-up ...)
        print("\ninterrupted (SIGINT (Ctrl-C))", file=sys.stderr)
        return 128 + signal.SIGINT
    finally:
        if argv is None:  # this process's own command, not a call from Python code (tests)
            ignore_until_exit()


if __name__ == "__main__":
    sys.exit(main())
