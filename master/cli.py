"""The `bridgelift` command line: `run` a scenario, build the `fmus`."""
from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from . import scenario as scenario_mod
from .algorithms import ALGORITHMS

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


def cmd_run(args):
    """Run a scenario and write results.csv, summary.json and the figures into args.out."""
    from . import plots, runner

    out = Path(args.out) if args.out else Path("out") / Path(args.scenario).stem
    folders = [("--out", out)] + ([("--fmu-dir", Path(args.fmu_dir))] if args.fmu_dir else [])
    not_folders = [f"{option}: {path} exists and is not a folder" for option, path in folders
                   if path.exists() and not path.is_dir()]
    if not_folders:
        print("error: " + "; ".join(not_folders), file=sys.stderr)
        return EXIT_USAGE
    try:
        sc = _load(args)
    except scenario_mod.ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    print(f"bridgelift: {sc.path} ({sc.description or 'no description'})", file=sys.stderr)
    print(f"  {sc.algorithm}, step {sc.step:g} s, {sc.start:g} s to {sc.stop:g} s -> {out}", file=sys.stderr)
    progress = Progress()
    result = runner.run_scenario(sc, out, progress=progress)
    progress.done()
    csv_path = out / "results.csv"
    figures = plots.plot_results(csv_path, out, title=sc.path.stem) if csv_path.is_file() else []
    if result.status == "completed":
        print(f"completed: {result.n_steps} steps in {result.wall_time:.2f} s wall", file=sys.stderr)
    else:
        print(f"FAILED at t = {result.t_end:g} s: {result.reason}", file=sys.stderr)
    written = [str(p) for p in (csv_path, out / "summary.json") if p.is_file()]
    print(f"  wrote {', '.join(written)} and {len(figures)} figures", file=sys.stderr)
    return EXIT_OK if result.status == "completed" else EXIT_FAILED


SSP_SUFFIXES = (".ssp", ".ssd")


def _load(args):
    """The checked scenario of args.scenario, with the command-line overrides: TOML, or SSP by suffix."""
    if Path(args.scenario).suffix.lower() in SSP_SUFFIXES:
        from . import ssp

        return ssp.load_ssp(args.scenario, step=args.step, algorithm=args.algorithm, stop=args.stop)
    return scenario_mod.load(args.scenario, step=args.step, algorithm=args.algorithm, stop=args.stop,
                             fmu_dir=args.fmu_dir)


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
        sc = _load(args)
    except scenario_mod.ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USAGE
    ssp.export_ssp(sc, output)
    print(f"wrote {output}: {len(sc.instances)} FMU instances, {len(sc.connections)} connections, "
          f"{sc.algorithm} step {sc.step:g} s, {sc.start:g} s to {sc.stop:g} s", file=sys.stderr)
    if sc.events or sc.order is not None:
        print("  events and the explicit order are bridgelift annotations: other SSP tools ignore them",
              file=sys.stderr)
    return EXIT_OK


def build_parser():
    """The argument parser of the `bridgelift` command."""
    parser = argparse.ArgumentParser(prog="bridgelift", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scenario file through the co-simulation master")
    run.add_argument("scenario", help="TOML scenario file (see docs/scenarios.md), or an SSP archive .ssp "
                                      "(or a bare .ssd) made by export-ssp or another tool (docs/interop.md)")
    run.add_argument("--step", type=_seconds, help="communication step [s] (overrides the scenario)")
    run.add_argument("--algorithm", choices=sorted(ALGORITHMS), help="coupling algorithm (overrides the scenario)")
    run.add_argument("--stop", type=_seconds, help="stop time [s] (overrides the scenario)")
    run.add_argument("--out", help="output folder (default: out/<scenario name>)")
    run.add_argument("--fmu-dir", help="where built-in FMUs are built and cached (default: user cache folder)")
    run.set_defaults(func=cmd_run)

    fmus = sub.add_parser("fmus", help="build the built-in FMUs (Mechanics.fmu, Hydraulics.fmu)")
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
