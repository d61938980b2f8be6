"""docs/fidelity.md, generated: the paper's quantitative claims next to our reference and co-simulation.

`bridgelift fidelity` runs `scenarios/paper_table1.toml` and `scenarios/tmm3m_lift.toml`
through the master and through the monolithic reference, measures every claim of the paper
on both (CLAIMS: what the paper says, how we measure it), writes the overlaid figures of the
paper's Figs. 4-7, the whole lift with a counterbalance valve next to the default
(`scenarios/tmm3m_lift_counterbalance.toml`) and, unless told not to, a coupling-error study
of the default scenario.
Only the generated file says what the numbers are, so it cannot drift from the code.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from math import degrees
from pathlib import Path

import numpy as np

from bridgelift import monolithic, study
from bridgelift.catalogue import BUILTIN
from bridgelift.master import loader, runner
from bridgelift.master.resultsfile import read_results
from bridgelift.monitors import region_monitors

SCENARIOS = ("paper_table1", "tmm3m_lift")
#: Settling tolerance: a rate has settled once it stays below this fraction of its first-second peak.
SETTLED = 0.05
LIFT_END_DEG = 53.0
#: The two-chamber scenario shown next to the default (its own section: the paper has no claim on it).
COUNTERBALANCE = "tmm3m_lift_counterbalance"
#: The heading the study section starts with; `--no-study` keeps the section found under it.
STUDY_HEADING = "## Coupling error of the default scenario"


def _mean(r, var, a, b):
    t = r["time"]
    m = (t >= a) & (t <= b)
    return float(np.mean(r[var][m])) if m.any() else float("nan")


def settling_time(r, var):
    """Time [s] after which |var| stays below SETTLED x its peak in the first second."""
    t, x = r["time"], np.abs(r[var])
    above = np.nonzero(x > SETTLED * np.max(x[t <= 1.0]))[0]
    return float(t[above[-1]]) if len(above) else 0.0


def crossing(r, var, level):
    """First time [s] var falls below level, or None."""
    below = np.nonzero(r[var] < level)[0]
    return float(r["time"][below[0]]) if len(below) else None


#: (key, the paper's words, its value, unit, how we measure it, measure(results) -> value).
CLAIMS = [
    ("q_settled", "Fig. 4: m1 lower than its start by about 6.2 cm in the stable phase", -6.2, "cm",
     "mean of q over 5-7 s", lambda r: 100 * _mean(r, "q", 5.0, 7.0)),
    ("q_dot_settled", "Fig. 4: velocity of m1 near zero from the 5th second", 5.0, "s",
     f"last time |q_dot| > {SETTLED:.0%} of its first-second peak", lambda r: settling_time(r, "q_dot")),
    ("y_settled", "Fig. 5: m2 lower than its start by about 13.5 cm", -13.5, "cm",
     "mean of y over 7-9 s", lambda r: 100 * _mean(r, "y", 7.0, 9.0)),
    ("y_dot_settled", "Fig. 5: oscillation of m2 stabilizes around the 7th second", 7.0, "s",
     f"last time |y_dot| > {SETTLED:.0%} of its first-second peak", lambda r: settling_time(r, "y_dot")),
    ("phi_amplitude", "Fig. 6: largest pitch amplitude about 1.5 deg", 1.5, "deg",
     "max |phi| over the first 5 s (the oscillation)",
     lambda r: degrees(float(np.max(np.abs(r["phi"][r["time"] <= 5.0]))))),
    ("damping_time", "Conclusion: oscillations damped in about 5 s", 5.0, "s",
     "latest settling time of q_dot, y_dot, phi_dot",
     lambda r: max(settling_time(r, v) for v in ("q_dot", "y_dot", "phi_dot"))),
    ("psi_start", "Fig. 7: psi starts at 144 deg", 144.0, "deg", "psi at t = 0",
     lambda r: degrees(float(r["psi"][0]))),
    ("psi_end", "Fig. 7: psi is 53 deg at the end of the phase", 53.0, "deg", "psi at 20 s",
     lambda r: degrees(float(r["psi"][-1]))),
    ("lift_time", "Conclusion: the lift takes about 20 s", 20.0, "s",
     f"first time psi < {LIFT_END_DEG:g} deg (none: never)",
     lambda r: crossing(r, "psi", np.radians(LIFT_END_DEG))),
    ("psi_dot_rises", "Fig. 7: |psi_dot| increases over time, slowly", None, "deg/s",
     "|psi_dot| at 5 s -> at 19 s",
     lambda r: tuple(abs(degrees(float(r["psi_dot"][np.searchsorted(r["time"], t)]))) for t in (5.0, 19.0))),
]

#: Why our value differs from the paper's, per claim and scenario.
EXPLANATIONS = {
    "paper_table1": "with k3 = 107 N/m the rear outriggers carry almost nothing and the chassis "
                    "sinks without bound (no ground contact in the model) and pitches over many turns, "
                    "so no chassis claim can hold. Q1 = 1.33e-5 m3/s moves the piston about 1 mm/s, so psi barely moves in 20 s "
                    "(the 0.72 m stroke would take about 690 s).",
    "q_settled": "Not reproduced by any reading of Table 1: with this geometry q stays within about "
                 "-3.5 .. +1 cm for every k3 (docs/model.md). The front-axle deflection is set by k1, k2 "
                 "and the share of the weight on the front axle, none of which the paper's lost "
                 "exponents touch.",
    "q_dot_settled": "Settles earlier than the paper's 5 s; the paper's Fig. 4b cannot be read "
                     "closely enough to say why.",
    "y_settled": "Close, with k3 read as 1e6 N/m (printed 107): k3 sets how far the rear sinks, and "
                 "the lost exponent of the printed value can only be guessed.",
    "y_dot_settled": "Earlier than the paper's 7 s, with b3 read as 2e4 N s/m (printed 200): with 200 "
                     "the rear-outrigger bounce, whose only damper is b3, rings for 12-15 s.",
    "phi_amplitude": "Smaller than the paper's 1.5 deg. After the oscillation the pitch drifts as the "
                     "block's weight moves forward; that drift is not oscillation and the measure leaves it out.",
    "damping_time": "Pitch is the slowest to settle. With the printed b3 = 200 N s/m the chassis rings "
                    "for 12-15 s (docs/model.md); the paper's 5 s needs b3 read as 2e4.",
    "psi_start": "psi_0 = 2.512 rad of the paper's initial conditions is 143.93 deg.",
    "psi_end": "Reached only with Q1 = 4.6e-4 m3/s (printed 1.33e-5) and the cylinder acting through "
               "Q_psi = F_n dS/dpsi: eq. (6)'s lever arm describes another cylinder and has the sign "
               "that pushes the block down (docs/model.md). Q1 was chosen for this claim, so it is "
               "a reading, not a prediction.",
    "lift_time": "Follows from the same Q1 reading.",
    "psi_dot_rises": "Reproduced: the block speeds up as the lever dS/dpsi shortens and, past upright "
                     "(72.5 deg), gravity helps; psi_dot also carries the 1.3 Hz ringing of the oil "
                     "column, which is why the paper calls psi 'not a smooth curve'.",
}

#: The overlaid figures: (title, variable, scale to the plotted unit, label) per panel, as Figs. 4-7.
PANELS = [("Fig. 4a", "q", 100.0, "q [cm]"), ("Fig. 4b", "q_dot", 1.0, "dq/dt [m/s]"),
          ("Fig. 5a", "y", 100.0, "y [cm]"), ("Fig. 5b", "y_dot", 1.0, "dy/dt [m/s]"),
          ("Fig. 6a", "phi", 57.29577951308232, "phi [deg]"),
          ("Fig. 6b", "phi_dot", 57.29577951308232, "dphi/dt [deg/s]"),
          ("Fig. 7a", "psi", 57.29577951308232, "psi [deg]"),
          ("Fig. 7b", "psi_dot", 57.29577951308232, "dpsi/dt [deg/s]")]


def _by_variable(results, roles):
    """Columns renamed to the bare variable names of the bridge (psi, p1, ...)."""
    out = {"time": results["time"]}
    for column, values in results.items():
        inst, _, var = column.partition(".")
        if inst in roles.values():
            out[var] = values
    return out


def measure(r):
    """Every claim measured on results r (bare variable names): key -> value."""
    return {key: fn(r) for key, _, _, _, _, fn in CLAIMS}


def _fmt(value, unit):
    if value is None:
        return "none"
    if isinstance(value, tuple):
        return " -> ".join(f"{v:.2f}" for v in value) + f" {unit}"
    if unit == "cm" and abs(value) >= 100:
        return f"{value / 100:.4g} m"
    return f"{value:.3g} {unit}" if abs(value) < 1e4 else f"{value:.3e} {unit}"


def runs(name, work, root, fmu_dir=None):
    """(co-simulation results, reference results, co-simulation RunResult, reference RunResult,
    scenario) of the scenario root/scenarios/<name>.toml, run in folder `work`."""
    sc = loader.load(Path(root) / "scenarios" / f"{name}.toml", fmu_dir, catalogue=BUILTIN)
    roles = monolithic.problem(sc).instances
    cosim = runner.run_scenario(sc, Path(work) / name / "cosim", monitors=[region_monitors])
    ref = monolithic.run_reference(sc, Path(work) / name / "reference")
    read = lambda kind: _by_variable(read_results(Path(work) / name / kind / "results.csv"), roles)
    return read("cosim"), read("reference"), cosim, ref, sc


def claims_section(measured):
    """The markdown of the claims: one table per scenario; `measured[name]` = (cosim, ref, run, ref run, sc)."""
    lines = []
    for name in SCENARIOS:
        cosim, ref, run, ref_run, sc = measured[name]
        m_ref, m_co = measure(ref), measure(cosim)
        lines += [f"### `scenarios/{name}.toml`", "", f"{sc.description}. Co-simulation: {sc.algorithm}, "
                  f"step {sc.step:g} s; reference: scipy DOP853 at rtol 1e-10.", "",
                  "| claim | paper | how we measure | reference | co-simulation | why it differs |",
                  "|---|---|---|---|---|---|"]
        for key, text, paper, unit, how, _ in CLAIMS:
            why = "see below" if name == "paper_table1" else EXPLANATIONS[key]
            lines.append(f"| {key} | {text} | {how} | {_fmt(m_ref[key], unit)} | {_fmt(m_co[key], unit)} | "
                         f"{why} |")
        if name == "paper_table1":
            lines += ["", f"Why Table 1 verbatim differs everywhere: {EXPLANATIONS['paper_table1']}"]
        lines += ["", "Warnings of the runs (the model outside its physics, an instability):", ""]
        for kind, result in (("reference", ref_run), ("co-simulation", run)):
            lines += [f"- {kind}: {w}" for w in result.warnings] or [f"- {kind}: none"]
        lines += ["", f"![Figs. 4-7, reference and co-simulation](img/fidelity_{name}.png)", ""]
    return "\n".join(lines)


def plot_overlay(cosim, ref, path, title):
    """Figs. 4-7 of the paper (value and rate of q, y, phi, psi), reference solid, co-simulation dashed."""
    import matplotlib  # here, not with the module: a slow import that only figures need

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 2, figsize=(11, 12), constrained_layout=True)
    for ax, (label, var, scale, ylabel) in zip(axes.flat, PANELS):
        ax.plot(ref["time"], ref[var] * scale, lw=1.6, label="monolithic reference")
        ax.plot(cosim["time"], cosim[var] * scale, "--", lw=1.0, label="co-simulation")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=90)
    plt.close(fig)


#: The cylinder panels added to Figs. 4-7 in the counterbalance figure.
CYLINDER_PANELS = [("cylinder a", "p1", 1e-6, "p1 [MPa] (p2 dotted)"), ("cylinder b", "F_n", 1e-3, "F_n [kN]")]


def counterbalance_section(measured, default, docs):
    """Markdown of the whole lift with HydraulicsCounterbalance next to the default, and its figure
    docs/img/fidelity_<COUNTERBALANCE>.png; `measured` and `default` are `runs` results."""
    cosim, ref, run, ref_run, sc = measured
    d_ref = default[1]
    at = lambda r, var, t: float(r[var][np.searchsorted(r["time"], t - 1e-9)])
    rows = [("psi at 16 s [deg]", lambda r: degrees(at(r, "psi", 16.0))),
            ("psi at 20 s [deg]", lambda r: degrees(at(r, "psi", 20.0))),
            ("lowest p1 [MPa]", lambda r: float(np.min(r["p1"])) / 1e6),
            ("p1 at 20 s [MPa]", lambda r: at(r, "p1", 20.0) / 1e6),
            ("lowest p2 [MPa]", lambda r: float(np.min(r["p2"])) / 1e6 if "p2" in r else None),
            ("highest p2 [MPa]", lambda r: float(np.max(r["p2"])) / 1e6 if "p2" in r else None),
            ("F_n at 20 s [kN]", lambda r: at(r, "F_n", 20.0) / 1e3)]
    p = monolithic.problem(sc).parameters
    cell = lambda v: "3 (constant)" if v is None else f"{v:.3g}"
    lines = ["## The whole lift with a counterbalance valve", "",
             f"`scenarios/{COUNTERBALANCE}.toml`: {sc.description}. Both chamber pressures are states, the "
             f"rod chamber returns to tank through a counterbalance valve set to {p['p_cb'] / 1e6:g} MPa with "
             f"pilot ratio {p['r_pilot']:g}, and an anti-cavitation flow keeps both pressures above "
             f"p_vap = {p['p_vap'] / 1e3:g} kPa (docs/model.md). Co-simulation: {sc.algorithm}, step "
             f"{sc.step:g} s; reference: scipy {monolithic.method_of(sc)} at rtol 1e-10.", "",
             "| | default (reference) | counterbalance (reference) | counterbalance (co-simulation) |",
             "|---|---|---|---|"]
    lines += [f"| {label} | {cell(fn(d_ref))} | {cell(fn(ref))} | {cell(fn(cosim))} |" for label, fn in rows]
    errors = ", ".join(f"{var} {float(np.max(np.abs(cosim[var] - ref[var]))):.2g} {unit}"
                       for var, unit in (("psi", "rad"), ("p1", "Pa"), ("p2", "Pa")))
    lines += ["", f"Largest difference co-simulation - reference over the 20 s: {errors}.", "",
              "Past upright (16.1 s) the default needs p1 below vacuum to hold the block back; here the "
              "valve closes until the rod pressure p2 holds it and meters the rod oil out at the rate the "
              "pump fills the piston chamber, so the block is lowered at the pump's pace and p1 stays "
              "positive. The valve starts to throttle before upright, once p1 falls below the pilot "
              "pressure that holds it wide open (p2 rises from about 9.5 s): the back pressure a "
              "counterbalance valve costs.", "",
              "Warnings of the counterbalance runs:", ""]
    for kind, result in (("reference", ref_run), ("co-simulation", run)):
        lines += [f"- {kind}: {w}" for w in result.warnings] or [f"- {kind}: none"]
    path = docs / "img" / f"fidelity_{COUNTERBALANCE}.png"
    plot_counterbalance(cosim, ref, d_ref, path)
    lines += ["", f"![Figs. 4-7 and the cylinder, counterbalance next to the default](img/{path.name})", ""]
    return "\n".join(lines)


def plot_counterbalance(cosim, ref, default, path):
    """Figs. 4-7 and the cylinder (p1 with p2, F_n): the default's reference, the counterbalance
    reference (solid) and co-simulation (dashed)."""
    import matplotlib  # here, not with the module: a slow import that only figures need

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(5, 2, figsize=(11, 15), constrained_layout=True)
    for ax, (label, var, scale, ylabel) in zip(axes.flat, PANELS + CYLINDER_PANELS):
        ax.plot(default["time"], default[var] * scale, color="0.6", lw=1.4, label="default (reference)")
        ax.plot(ref["time"], ref[var] * scale, lw=1.6, label="counterbalance (reference)")
        ax.plot(cosim["time"], cosim[var] * scale, "--", lw=1.0, label="counterbalance (co-simulation)")
        if var == "p1":
            ax.plot(ref["time"], ref["p2"] * scale, ":", color="tab:red", lw=1.4, label="p2 (reference)")
            ax.legend(fontsize=7)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{COUNTERBALANCE}: the whole lift with a counterbalance valve, next to the default", fontsize=10)
    fig.savefig(path, dpi=90)
    plt.close(fig)


HEADER = """# Fidelity: the paper's claims next to our numbers

Generated by `bridgelift fidelity` (do not edit by hand): every number below is measured on
the runs that command makes. "Reference" is the monolithic solution of eqs. (17)-(21) (scipy
DOP853, rtol 1e-10, `bridgelift reference`); "co-simulation" is the two FMUs through the
master as the scenario sets it. Their difference is coupling error only; their difference
from the paper is the model reading, explained per claim (docs/model.md has the details).

## The paper's claims
"""


def study_section(out, root, fmu_dir=None, progress=None):
    """Markdown of a coupling-error study of root/scenarios/tmm3m_lift.toml (steps 0.5-16 ms)
    and of the accuracy-per-cost race, both on one local cluster."""
    from bridgelift.master.engine import Engine

    with Engine(None, os.cpu_count() or 1) as engine:
        rows, pairs = study.run_study(Path(root) / "scenarios" / "tmm3m_lift.toml",
                                      steps=[0.5e-3, 1e-3, 2e-3, 4e-3, 8e-3, 16e-3],
                                      algorithms=["jacobi", "gauss-seidel"], orders=[0, 1, 2], out=out,
                                      fmu_dir=fmu_dir, progress=progress or (lambda line: None), engine=engine)
        race = race_lines(Path(out).parent / "race", root, fmu_dir, progress, engine)
    lines = [STUDY_HEADING, "",
             "`bridgelift study scenarios/tmm3m_lift.toml --steps 0.5e-3,1e-3,2e-3,4e-3,8e-3,16e-3`: max |psi "
             "error| [rad] against the reference over the 20 s, per algorithm, input extrapolation order "
             "and step; 'unstable' where the master's divergence monitor fired.", "",
             "| algorithm | extrapolation | " + " | ".join(f"{h * 1e3:g} ms" for h in sorted({r['step'] for r in rows}))
             + " | observed order | largest stable step |",
             "|---|---|" + "---|" * (len({r['step'] for r in rows}) + 2)]
    for p in pairs:
        rs = sorted((r for r in rows if (r["algorithm"], r["extrapolation"]) == (p["algorithm"], p["extrapolation"])),
                    key=lambda r: r["step"])
        cells = [f"{r['max_psi']:.1e}" + ("" if r["stable"] else " (unstable)") if "max_psi" in r else r["status"]
                 for r in rs]
        order = "-" if p["order_psi"] is None else f"{p['order_psi']:.2f}"
        largest = "none" if p["largest_stable_step"] is None else f"{p['largest_stable_step'] * 1e3:g} ms"
        lines.append(f"| {p['algorithm']} | {p['extrapolation']} | " + " | ".join(cells) + f" | {order} | {largest} |")
    lines += ["", "The order is fitted on the stable steps. Zero-order hold is first order; first-order "
              "extrapolation makes both algorithms second order; second-order extrapolation cannot raise "
              "the order further, because the FMUs hold each input constant over a step (the master sets "
              "the mean of the extrapolating polynomial over the step, docs/scenarios.md), but it lowers the "
              "error constant. Jacobi with zero-order hold is close to its stability limit at 8 ms (anti-"
              "damping of the 1.3 Hz oil-column mode), which steepens its fitted slope; extrapolation keeps "
              "it stable to 16 ms.", "", "![error against step](img/study_error_vs_step.png)", ""]
    return "\n".join(lines + race)


#: The configurations of the accuracy-per-cost comparison: fixed steps [s] and tolerances.
RACE_STEPS, RACE_TOLERANCES = (4e-3, 8e-3), (1e-3, 1e-4)


def race_lines(out, root, fmu_dir=None, progress=None, engine=None):
    """Markdown lines comparing fixed-step, error-controlled and iterative runs of the default scenario
    (Gauss-Seidel family, extrapolation 2) by max psi error [rad] and wall time [s], measured here
    (on `engine`, a started master.engine.Engine, if given)."""
    path = Path(root) / "scenarios" / "tmm3m_lift.toml"
    rows, _ = study.run_study(path, steps=list(RACE_STEPS), algorithms=["gauss-seidel", "iterative-gauss-seidel"],
                              orders=[2], tolerances=list(RACE_TOLERANCES), out=out, fmu_dir=fmu_dir,
                              progress=progress or (lambda line: None), engine=engine)
    steps = ", ".join(f"{h:g}" for h in RACE_STEPS)
    tols = ", ".join(f"{t:g}" for t in RACE_TOLERANCES)
    lines = ["### Accuracy per cost", "",
             f"`bridgelift study scenarios/tmm3m_lift.toml --algorithms gauss-seidel,iterative-gauss-seidel "
             f"--extrapolation 2 --steps {steps.replace(' ', '')} --tolerances {tols.replace(' ', '')}`: "
             f"fixed steps and error-controlled runs (step doubling, from the first step) against the "
             f"reference. Wall times are those of the study's runs, two at a time on this 2-CPU machine "
             f"when this file was generated, so compare them with each other; the wall-time ratios to the "
             f"reference, measured one run at a time, are `benchmarks/bench_accuracy.py`'s (docs/performance.md, Accuracy).", "",
             "| algorithm | step | tolerance | max psi error [rad] | steps (rejected) | iterations | wall time [s] |",
             "|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["algorithm"], r.get("tolerance") or 0.0, r["step"])):
        if "max_psi" not in r:
            lines.append(f"| {r['algorithm']} | {r['step'] * 1e3:g} ms | {r.get('tolerance') or '-'} | "
                         f"{r['status']} | | | |")
            continue
        tol = "-" if r.get("tolerance") is None else f"{r['tolerance']:g}"
        step = f"{r['step'] * 1e3:g} ms" + (" (first)" if r.get("tolerance") is not None else "")
        rejected = f" ({r['steps_rejected']})" if r.get("steps_rejected") else ""
        lines.append(f"| {r['algorithm']} | {step} | {tol} | {r['max_psi']:.1e} | {r['steps']}{rejected} | "
                     f"{r.get('iterations') or '-'} | {r['wall_time']:.2f} |")
    lines += ["", "Error control does not pay on this model: the error it bounds (the inputs each FMU "
              "holds over a step) needs about the same step along the whole lift, and step doubling "
              "takes three steps per accepted one; iteration buys stability at long steps rather than "
              "accuracy per cost (docs/scenarios.md).", ""]
    return lines


def existing_study(root):
    """The study section of root/docs/fidelity.md as it stands (to its end), or None if there is none."""
    try:
        text = (Path(root) / "docs" / "fidelity.md").read_text()
    except OSError:
        return None
    start = text.find("\n" + STUDY_HEADING + "\n")
    return text[start + 1:] if start >= 0 else None


def generate(root, fmu_dir=None, with_study=True, progress=None):
    """Write root/docs/fidelity.md and its figures (docs/img/fidelity_*.png, study_*.png) from the
    scenarios of the checkout `root`; returns the path. Without the study the existing study
    section is kept (ValueError if there is none)."""
    kept = None if with_study else existing_study(root)
    if not with_study and kept is None:
        raise ValueError(f"{Path(root) / 'docs' / 'fidelity.md'} has no study section ('{STUDY_HEADING}') "
                         f"to keep; run without --no-study once")
    docs = Path(root) / "docs"
    (docs / "img").mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as work:
        measured = {name: runs(name, work, root, fmu_dir) for name in SCENARIOS}
        for name, (cosim, ref, *_rest) in measured.items():
            plot_overlay(cosim, ref, docs / "img" / f"fidelity_{name}.png", f"{name}: reference and co-simulation")
        text = HEADER + "\n" + claims_section(measured)
        text += "\n" + counterbalance_section(runs(COUNTERBALANCE, work, root, fmu_dir),
                                               measured["tmm3m_lift"], docs)
        if with_study:
            text += "\n" + study_section(Path(work) / "study", root, fmu_dir, progress)
            shutil.copy(Path(work) / "study" / "error_vs_step.png", docs / "img" / "study_error_vs_step.png")
        else:
            text += "\n" + kept
    path = docs / "fidelity.md"
    path.write_text(text)
    return path
