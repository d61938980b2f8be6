"""PNG figures of a run: the paper's Figs. 4-7 (q, y, phi, psi and their rates) plus p1 (and p2,
when recorded) and F_n."""
from __future__ import annotations

import csv
import itertools
import math
from pathlib import Path

import numpy as np

from bridgelift.master.resultsfile import _is_float, column

#: file stem -> title, and two panels of (variable, label, scale from SI to the plotted unit).
FIGURES = {
    "fig4_front_axle": ("Fig. 4: front axle m1", [("q", "q [cm]", 100.0), ("q_dot", "dq/dt [m/s]", 1.0)]),
    "fig5_chassis": ("Fig. 5: chassis m2", [("y", "y [cm]", 100.0), ("y_dot", "dy/dt [m/s]", 1.0)]),
    "fig6_pitch": ("Fig. 6: chassis pitch", [("phi", "phi [deg]", 180 / math.pi),
                                             ("phi_dot", "dphi/dt [deg/s]", 180 / math.pi)]),
    "fig7_bridge_block": ("Fig. 7: bridge-span block", [("psi", "psi [deg]", 180 / math.pi),
                                                        ("psi_dot", "dpsi/dt [deg/s]", 180 / math.pi)]),
    "cylinder": ("Lifting cylinder", [("p1", "p1 [MPa]", 1e-6), ("F_n", "F_n [kN]", 1e-3)]),
}


#: variable -> (a variable drawn on the same panel when it is recorded, the panel's label then):
#: the rod-chamber pressure p2 of a two-chamber model (HydraulicsCounterbalance) next to p1.
OVERLAYS = {"p1": ("p2", "p1, p2 [MPa]")}

#: Panel titles in the figures' own words, by variable.
PANEL_TITLES = {
    "q": "front-axle displacement", "q_dot": "front-axle velocity",
    "y": "chassis displacement", "y_dot": "chassis velocity",
    "phi": "chassis pitch angle", "phi_dot": "chassis pitch rate",
    "psi": "bridge-block angle", "psi_dot": "bridge-block angular velocity",
    "p1": "piston-chamber pressure", "F_n": "cylinder force",
    "p2": "rod-chamber pressure",
}
#: Shading of the regions a run warned about, by the start of their "what".
REGION_COLOURS = (("p1 < 0", "tab:red"), ("past upright", "tab:orange"), ("", "tab:purple"))


def _mark(ax, events, regions, legend):
    """Dashed lines at the events, shaded spans over the warned regions (labelled once, when `legend`)."""
    labelled = set()
    for r in regions:
        colour = next(c for prefix, c in REGION_COLOURS if r["what"].startswith(prefix))
        label = r["what"] if legend and r["what"] not in labelled else None
        labelled.add(r["what"])
        ax.axvspan(r["from"], r["to"], color=colour, alpha=0.15, lw=0, label=label)
    for e in events:
        label = f"event: {e['variable']} = {e['value']:g}" if legend else None
        ax.axvline(e["acts_at"], color="0.3", ls="--", lw=0.8, label=label)
    if legend and (events or regions):
        ax.legend(fontsize=7, loc="best")


#: Height of a figure and width of one panel [in], resolution [dpi], and the fixed margins
#: [in] around the panels. Fixed rather than computed: matplotlib's constrained layout
#: measures every text of a figure, which made the five figures cost about 1.5 s.
PANEL_WIDTH, HEIGHT, DPI = 5.5, 4.0, 110
MARGINS_IN = {"left": 0.77, "right": 0.17, "bottom": 0.48, "top": 0.56}
WSPACE = 0.26


#: A curve of a run of more than 4 * SLICES rows is drawn from the envelope of its rows: the
#: first, lowest, highest and last value of each of SLICES runs of consecutive rows. At a
#: panel's width (about 480 pixels, 4 slices a pixel) that is the line every row draws.
SLICES = 2000
#: Rows of results.csv parsed at a time (about 0.5 MB of text): drawing a run of any length
#: takes the same memory.
CHUNK_ROWS = 2000


def read_curves(results_csv, variables):
    """The curves of `variables` in results.csv, name -> (t [s], values [SI]) as numpy arrays.

    A variable is found as by `column`; String columns and variables not recorded are left
    out. A long run's curves are envelopes (see SLICES), read a chunk at a time.
    """
    path = Path(results_csv)
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None) or []
        first = next(reader, None)
    if first is None or not header or header[0] != "time":
        return {}
    names = [n for n in dict.fromkeys(column(header, v) for v in variables) if n is not None]
    names = [n for n in names if _is_float(first[header.index(n)])]
    with open(path, "rb") as fh:  # an upper bound when a String holds a line break
        rows = sum(chunk.count(b"\n") for chunk in iter(lambda: fh.read(1 << 20), b"")) - 1
    every = rows // SLICES if rows > 4 * SLICES else 1
    size = max(every, CHUNK_ROWS - CHUNK_ROWS % every)
    use = [0, *(header.index(n) for n in names)]
    pieces, carry = [], np.empty((0, len(use)))
    with open(path, newline="") as fh:
        if all(map(_is_float, first)):  # numbers only: a line is a row, parsed by numpy
            next(fh)
            chunks = (np.loadtxt(lines, delimiter=",", usecols=use, ndmin=2)
                      for lines in iter(lambda: list(itertools.islice(fh, size)), []))
        else:  # a String may hold commas, quotes and line breaks: the csv module reads it
            reader = csv.reader(fh)
            next(reader)
            chunks = (np.array([[r[i] for i in use] for r in rows], dtype=float).reshape(-1, len(use))
                      for rows in iter(lambda: list(itertools.islice(reader, size)), []))
        for chunk in chunks:
            block = np.vstack([carry, chunk])
            whole = len(block) - len(block) % every
            pieces.append(_envelope(block[:whole], every))
            carry = block[whole:]
    if len(carry):
        pieces.append(_envelope(carry, len(carry)))
    return {name: (np.concatenate([p[j][0] for p in pieces]), np.concatenate([p[j][1] for p in pieces]))
            for j, name in enumerate(names)}


def _envelope(block, every):
    """Per value column of `block` (time first), (t, values) at the first, lowest, highest and
    last row of each `every` consecutive rows, in time order (all rows when every is 1)."""
    t = block[:, 0]
    if every == 1:
        return [(t, block[:, j]) for j in range(1, block.shape[1])]
    slices = block.reshape(-1, every, block.shape[1])
    t = slices[:, :, 0]
    out = []
    for j in range(1, block.shape[1]):
        v = slices[:, :, j]
        low, high = v.argmin(axis=1), v.argmax(axis=1)
        at = np.column_stack([np.zeros_like(low), np.minimum(low, high), np.maximum(low, high),
                              np.full_like(low, every - 1)])
        out.append((np.take_along_axis(t, at, axis=1).ravel(), np.take_along_axis(v, at, axis=1).ravel()))
    return out


def plot_results(results_csv, out_dir, title="", events=(), regions=()):
    """Write the figures whose variables were recorded as PNG files into out_dir; returns their paths.

    `events` ({"acts_at" [s], "variable", "value"}, as summary.json lists the applied ones) are
    marked by dashed lines, `regions` ({"what", "from" [s], "to" [s]}, the spans a run warned
    about) shaded. A figure shows only the panels whose variable was recorded. The curves of a
    long run are envelopes of its rows (`read_curves`), read back a chunk at a time.
    """
    # matplotlib is imported here, not with the module: runs without figures do not pay for
    # its import. Its object API with the Agg canvas, not pyplot: no figure manager, no backend
    # selection, no global state. One figure per number of panels, redrawn for every file:
    # making the axes and their ticks is a good part of a figure's cost.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    variables = [v for _, panels in FIGURES.values() for v, _, _ in panels] + [o for o, _ in OVERLAYS.values()]
    curves_of = read_curves(results_csv, variables)
    written = []
    if not curves_of:
        return written
    made = {}  # number of panels -> (figure, its axes, their curves)

    def figure(n):
        if n not in made:
            width = PANEL_WIDTH * n
            fig = Figure(figsize=(width, HEIGHT))
            FigureCanvasAgg(fig)
            axes = fig.subplots(1, n, squeeze=False)[0]
            fig.subplots_adjust(left=MARGINS_IN["left"] / width, right=1 - MARGINS_IN["right"] / width,
                                bottom=MARGINS_IN["bottom"] / HEIGHT, top=1 - MARGINS_IN["top"] / HEIGHT,
                                wspace=WSPACE)
            curves = []
            for ax in axes:
                curves.append(ax.plot([], [], lw=1.0)[0])
                ax.set_xlabel("t [s]")
                ax.grid(True, alpha=0.3)
            made[n] = fig, axes, curves
        return made[n]

    for stem, (fig_title, panels) in FIGURES.items():
        found = [(column(curves_of, v), v, label, scale) for v, label, scale in panels]
        found = [f for f in found if f[0] is not None]
        if not found:
            continue
        fig, axes, curves = figure(len(found))
        for k, (ax, curve, (name, variable, label, scale), letter) in enumerate(
                zip(axes, curves, found, "ab")):
            t, values = curves_of[name]
            curve.set_data(t, values * scale)
            overlay, overlay_label = OVERLAYS.get(variable, (None, None))
            overlay = overlay and column(curves_of, overlay)
            curve.set_label(variable if overlay else "_nolegend_")
            panel_title = PANEL_TITLES.get(variable, variable)
            if overlay:
                other = overlay.split(".", 1)[-1]
                t, values = curves_of[overlay]
                ax.plot(t, values * scale, lw=1.0, label=other)
                label, panel_title = overlay_label, f"{panel_title} and {PANEL_TITLES.get(other, other)}"
            ax.relim()
            ax.autoscale_view()
            ax.set_ylabel(label)
            ax.set_title(f"{letter}: {panel_title}, {label}", fontsize=9)
            _mark(ax, [e for e in events if e.get("applied", True)], regions, legend=k == 0 or bool(overlay))
            if overlay and not (events or regions):
                ax.legend(fontsize=7, loc="best")
        fig.suptitle(f"{fig_title}{' - ' + title if title else ''}", fontsize=10)
        path = Path(out_dir) / f"{stem}.png"
        # zlib level 1 instead of 6: a third of the time, files about 1.4 times as large.
        fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 1})
        written.append(path)
        for ax, curve in zip(axes, curves):  # the marks are this file's: off for the next
            for artist in [a for a in ax.lines if a is not curve] + list(ax.patches):
                artist.remove()
            if ax.get_legend() is not None:
                ax.get_legend().remove()
    return written
