"""Coupling error of a scenario against the monolithic reference, as the README's table.

    python benchmarks/coupling_error.py [SCENARIO] [--steps 0.5e-3,1e-3,4e-3,8e-3] [--fmu-dir DIR]

Runs the scenario through the master with Jacobi and Gauss-Seidel at each step and
prints the largest absolute error of psi [rad] and p1 [MPa] against
`bridgelift.reference.solve` (DOP853, rtol 1e-10) with the same parameters, compared at
every 40 ms (a communication point of every step listed by default).
"""
import argparse
import tempfile
from pathlib import Path

import numpy as np

from bridgelift import parameters, reference
from bridgelift.master import runner, scenario
from bridgelift.master.plots import read_results

ROOT = Path(__file__).resolve().parents[1]


def scenario_parameters(sc):
    """Table 1 defaults overridden by every instance's parameters (the models share names)."""
    p = parameters.values()
    for inst in sc.instances.values():
        p.update(inst.parameters)
    return p


def main(argv=None):
    """Print the coupling-error table of a scenario."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "tmm3m_lift.toml"))
    ap.add_argument("--steps", default="0.5e-3,1e-3,4e-3,8e-3", help="communication steps [s]")
    ap.add_argument("--every", type=float, default=0.04, help="comparison interval [s]")
    ap.add_argument("--fmu-dir", help="where built-in FMUs are built and cached")
    args = ap.parse_args(argv)
    steps = [float(h) for h in args.steps.split(",")]
    base = scenario.load(args.scenario, fmu_dir=args.fmu_dir)
    t = np.arange(base.start, base.stop + 0.5 * args.every, args.every)
    ref = reference.solve(scenario_parameters(base), t)
    print("| step | algorithm | max abs psi error [rad] | max abs p1 error [MPa] | wall [s] |")
    print("|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for h in steps:
            for algorithm in ("jacobi", "gauss-seidel"):
                sc = scenario.load(args.scenario, step=h, algorithm=algorithm, fmu_dir=args.fmu_dir)
                out = Path(tmp) / f"{algorithm}_{h}"
                result = runner.run_scenario(sc, out)
                r = read_results(out / "results.csv")
                # Every comparison time is a communication point; interp only picks it out.
                psi = np.interp(t, r["time"], r["mechanics.psi"])
                p1 = np.interp(t, r["time"], r["hydraulics.p1"])
                print(f"| {h * 1e3:g} ms | {algorithm} | {np.max(np.abs(psi - ref['psi'])):.2e} | "
                      f"{np.max(np.abs(p1 - ref['p1'])) / 1e6:.3f} | {result.wall_time:.2f} |"
                      + ("" if result.status == "completed" else f" {result.status}: {result.reason}"))


if __name__ == "__main__":
    main()
