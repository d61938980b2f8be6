"""The `bridgelift` command line: `run` a scenario, solve its monolithic `reference`, build the `fmus`."""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from . import scenario as scenario_mod
from .algorithms import ALGORITHMS, EXTRAPOLATION_ORDERS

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
    from ..fmus import build

    for name, path in build.build_all(args.out).items():
        print(f"built {name}: {path}")
    return EXIT_OK


def _prepare(args):
    """(scenario, output folder), or None after printing why not (bad options or scenario)."""
    out = Path(args.out) if args.out else Path("out") / Path(args.scenario).stem
    folders = [("--out", out)] + ([("--fmu-dir", Path(args.fmu_dir))] if args.fmu_dir else [])
    not_folders = [f"{option}: {path} exists and is not a folder" for option, path in folders
                   if path.exists() and not path.is_dir()]
    if not_folders:
        print("error: " + "; ".join(not_folders), file=sys.stderr)
        return None
    try:
        sc = _load_scenario(args)
    except scenario_mod.ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return None
    print(f"bridgelift: {sc.path} ({sc.description or 'no description'})", file=sys.stderr)
    return sc, out


def _report(result, out, title):
    """Draw the figures of out/results.csv, print how the run ended, its warnings and what it wrote; the exit code."""
    from . import plots

    csv_path = out / "results.csv"
    figures = plots.plot_results(csv_path, out, title=title) if csv_path.is_file() else []
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    if result.status == "completed":
        st = result.stepping
        rejected = (f" ({st['steps_rejected']} rejected, {st['step_min_used']:.3g} to {st['step_max_used']:.3g} s)"
                    if "tolerance" in st and st.get("steps_accepted") else "")
        print(f"completed: {result.n_steps} steps{rejected} in {result.wall_time:.2f} s wall", file=sys.stderr)
    elif result.status == "terminated":
        print(f"terminated at t = {result.t_end:g} s: {result.reason}", file=sys.stderr)
    else:
        print(f"FAILED at t = {result.t_end:g} s: {result.reason}", file=sys.stderr)
    written = [str(p) for p in (out / "results.csv", out / "summary.json") if p.is_file()]
    print(f"  wrote {', '.join(written)} and {len(figures)} figures", file=sys.stderr)
    return EXIT_OK if result.status in ("completed", "terminated") else EXIT_FAILED


def cmd_run(args):
    """Run a scenario and write results.csv, summary.json and the figures into args.out."""
    from . import runner

    loaded = _prepare(args)
    if loaded is None:
        return EXIT_USAGE
    sc, out = loaded
    step = (f"step {sc.step:g} s" if sc.tolerance is None else
            f"error-controlled step (tolerance {sc.tolerance:g}, {sc.error_indicator} indicator, first step {sc.step:g} s)")
    print(f"  {sc.algorithm}, {step}, extrapolation order {sc.extrapolation}, "
          f"{sc.start:g} s to {sc.stop:g} s -> {out}", file=sys.stderr)
    if sc.algorithm_options():
        print(f"  {', '.join(f'{k} {v}' for k, v in sc.algorithm_options().items())}", file=sys.stderr)
    progress = Progress()
    result = runner.run_scenario(sc, out, progress=progress)
    progress.done()
    return _report(result, out, sc.path.stem)


def cmd_reference(args):
    """Solve a scenario monolithically and write results.csv, summary.json and the figures."""
    from . import monolithic

    loaded = _prepare(args)
    if loaded is None:
        return EXIT_USAGE
    sc, out = loaded
    print(f"  monolithic reference (scipy DOP853, rtol {args.rtol:g}), output every {sc.step:g} s, "
          f"{sc.start:g} s to {sc.stop:g} s -> {out}", file=sys.stderr)
    try:
        result = monolithic.run_reference(sc, out, rtol=args.rtol)
    except scenario_mod.ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    return _report(result, out, f"{sc.path.stem} (reference)")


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
    from . import study

    out = Path(args.out) if args.out else Path("out") / f"{Path(args.scenario).stem}_study"
    bad_tol = [t for t in args.tolerances or () if not 0 < t < 1]
    if bad_tol:
        print(f"error: --tolerances: every tolerance must be between 0 and 1, got {bad_tol}", file=sys.stderr)
        return EXIT_USAGE
    bad = [h for h in args.steps if not h >= 1e-9]
    if bad:
        print(f"error: --steps: every step must be at least 1e-9 s, got {bad}", file=sys.stderr)
        return EXIT_USAGE
    if out.exists() and not out.is_dir():
        print(f"error: --out: {out} exists and is not a folder", file=sys.stderr)
        return EXIT_USAGE
    if args.jobs is not None and args.jobs < 1:
        print(f"error: --jobs: expected at least 1 process, got {args.jobs}", file=sys.stderr)
        return EXIT_USAGE
    try:
        rows, pairs = study.run_study(args.scenario, steps=args.steps, algorithms=args.algorithms,
                                      orders=args.extrapolation, out=out, stop=args.stop, jobs=args.jobs,
                                      fmu_dir=args.fmu_dir, progress=lambda line: print(line, file=sys.stderr),
                                      tolerances=args.tolerances or ())
    except scenario_mod.ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    print("| algorithm | extrapolation | observed order (psi) | observed order (p1) | largest stable step [s] |"
          "\n|---|---|---|---|---|")
    def show(x, fmt):
        return "-" if x is None else format(x, fmt)

    for s in pairs:
        print(f"| {s['algorithm']} | {s['extrapolation']} | {show(s['order_psi'], '.2f')} | "
              f"{show(s['order_p1'], '.2f')} | {show(s['largest_stable_step'], 'g')} |")
    print(f"wrote {out / 'study.csv'}, {out / 'study.json'} and 3 figures", file=sys.stderr)
    interrupted = json.loads((out / "study.json").read_text())["interrupted"]
    return EXIT_OK if not interrupted and all(r["status"] != "error" for r in rows) else EXIT_FAILED


def cmd_fidelity(args):
    """Regenerate docs/fidelity.md: the paper's claims next to the reference and the co-simulation."""
    from . import fidelity

    root = Path(args.root)
    missing = [str(root / d) for d in ("scenarios", "docs") if not (root / d).is_dir()]
    if missing:
        print(f"error: --root: {root} is not a bridgelift checkout (no {' or '.join(missing)})", file=sys.stderr)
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


def _load_scenario(args):
    """The checked scenario of args.scenario (TOML, or SSP by suffix) with the command-line overrides."""
    return scenario_mod.load(args.scenario, step=args.step, algorithm=getattr(args, "algorithm", None),
                             stop=args.stop, extrapolation=getattr(args, "extrapolation", None),
                             fmu_dir=args.fmu_dir,
                             **{k: getattr(args, k, None) for k in scenario_mod.ITERATION_KEYS},
                             tolerance=getattr(args, "tolerance", None),
                             step_min=getattr(args, "step_min", None), step_max=getattr(args, "step_max", None),
                             check_every=getattr(args, "check_every", None))


def cmd_export_ssp(args):
    """Write a scenario (TOML or SSP) as an SSP 1.0 archive: FMUs, connections, parameter values, settings."""
    from . import ssp

    output = Path(args.output)
    if output.suffix.lower() != ".ssp":
        print(f"error: -o: {output}: an SSP archive's name must end in .ssp", file=sys.stderr)
        return EXIT_USAGE
    if output.is_dir():
        print(f"error: -o: {output} is a folder; expected a file name ending in .ssp", file=sys.stderr)
        return EXIT_USAGE
    try:
        sc = _load_scenario(args)
    except scenario_mod.ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    ssp.export_ssp(sc, output)
    print(f"wrote {output}: {len(sc.instances)} FMU instances, {len(sc.connections)} connections, "
          f"{sc.algorithm} step {sc.step:g} s, {sc.start:g} s to {sc.stop:g} s", file=sys.stderr)
    if sc.events or sc.order is not None:
        print("  events and the explicit order are bridgelift annotations: other SSP tools ignore them",
              file=sys.stderr)
    if sc.substeps or any(getattr(sc, k) is not None for k in scenario_mod.ITERATION_KEYS):
        print("  substeps and the iteration settings are not written (SSP has no place for them)",
              file=sys.stderr)
    return EXIT_OK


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
    from .acceleration import ACCELERATIONS

    parser.add_argument("--iteration-tolerance", type=_number(float, "a number"), metavar="TOL",
                        help="iterative algorithms: converged when every interface value changes by at most "
                             "TOL x (nominal + |value|) (default 1e-8)")
    parser.add_argument("--max-iterations", type=_number(int, "a whole number"), metavar="N",
                        help="iterative algorithms: iterations per step before the run fails (default 20)")
    parser.add_argument("--acceleration", choices=list(ACCELERATIONS),
                        help="iterative algorithms: acceleration of the iterations (default none)")


def build_parser():
    """The argument parser of the `bridgelift` command."""
    parser = argparse.ArgumentParser(prog="bridgelift", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scenario file through the co-simulation master")
    run.add_argument("scenario", help="TOML scenario file (see docs/scenarios.md), or an SSP archive .ssp "
                                      "(or a bare .ssd) made by export-ssp or another tool (docs/interop.md)")
    run.add_argument("--step", type=_seconds, help="communication step [s] (overrides the scenario)")
    run.add_argument("--algorithm", choices=sorted(ALGORITHMS), help="coupling algorithm (overrides the scenario)")
    run.add_argument("--extrapolation", type=int, choices=EXTRAPOLATION_ORDERS,
                     help="global input-extrapolation order (overrides the scenario)")
    run.add_argument("--stop", type=_seconds, help="stop time [s] (overrides the scenario)")
    _iteration_arguments(run)
    run.add_argument("--tolerance", type=_positive,
                     help="error-controlled communication step with this tolerance of the coupling error "
                          "indicator (docs/scenarios.md); --step is then the first step")
    run.add_argument("--step-min", type=_seconds, help="smallest error-controlled step [s] (default 1e-6)")
    run.add_argument("--step-max", type=_seconds, help="largest error-controlled step [s] (default: the run)")
    run.add_argument("--check-every", type=int,
                     help="estimate the error (step doubling) on every N-th step only (default 1)")
    run.add_argument("--out", help="output folder (default: out/<scenario name>)")
    run.add_argument("--fmu-dir", help="where built-in FMUs are built and cached (default: user cache folder)")
    run.set_defaults(func=cmd_run)

    ref = sub.add_parser("reference", help="solve a scenario's coupled equations as one system (scipy)")
    ref.add_argument("scenario", help="TOML scenario file of the built-in bridge models")
    ref.add_argument("--rtol", type=_positive, default=1e-10, help="relative tolerance (default 1e-10)")
    ref.add_argument("--step", type=_seconds, help="output interval [s] (default: the scenario's step)")
    ref.add_argument("--stop", type=_seconds, help="stop time [s] (overrides the scenario)")
    ref.add_argument("--out", help="output folder (default: out/<scenario name>)")
    ref.add_argument("--fmu-dir", help="where built-in FMUs are built and cached (default: user cache folder)")
    ref.set_defaults(func=cmd_reference)

    st = sub.add_parser("study", help="coupling error of every algorithm, extrapolation and step against the reference")
    st.add_argument("scenario", help="TOML scenario file of the built-in bridge models")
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
    st.add_argument("--out", help="output folder (default: out/<scenario name>_study)")
    st.add_argument("--fmu-dir", help="where built-in FMUs are built and cached (default: user cache folder)")
    st.set_defaults(func=cmd_study)

    fid = sub.add_parser("fidelity", help="regenerate docs/fidelity.md (the paper's claims against our runs)")
    fid.add_argument("--root", default=".", help="the bridgelift checkout: scenarios/ are read, "
                     "docs/fidelity.md and docs/img/ written (default: the current folder)")
    fid.add_argument("--no-study", action="store_true", help="leave out the coupling-error study (about 1 min)")
    fid.add_argument("--fmu-dir", help="where built-in FMUs are built and cached (default: user cache folder)")
    fid.set_defaults(func=cmd_fidelity)

    fmus = sub.add_parser("fmus", help="build the built-in FMUs (Mechanics, Hydraulics and the swappable hydraulic models)")
    fmus.add_argument("--out", required=True, help="folder to write the .fmu files into")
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
    return parser


def main(argv=None):
    """Entry point of the `bridgelift` command; returns the exit code."""
    args = build_parser().parse_args(argv)
    # Library modules report slow steps (such as building an FMU) through logging.
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
