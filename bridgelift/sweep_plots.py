"""Figures of a sweep: each metric against each varied name, and for two names a heat map per metric.

Axes are in display units (MPa, deg, s: `DISPLAY`) with their unit in the label; sweep.csv
keeps SI. A run whose metric is empty because what it measures did not happen (a lift not
reached, a rate not settled: `metrics.UNREACHED`) is marked on the panel's top edge, and a
panel without any value says why in words instead of being drawn empty.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bridgelift.metrics import UNREACHED

#: SI unit -> (display unit, factor from SI): what the figures show.
DISPLAY = {"Pa": ("MPa", 1e-6), "rad": ("deg", 180 / math.pi), "rad/s": ("deg/s", 180 / math.pi),
           "N": ("kN", 1e-3)}
def _display(unit):
    """(label suffix, factor) of an SI unit (no unit: ("", 1))."""
    if not unit:
        return "", 1.0
    shown, factor = DISPLAY.get(unit, (unit, 1.0))
    return f" [{shown}]", factor


def _ticks(axis):
    """At most five ticks, large or small numbers as a common power of ten: labels that do not run together."""
    from matplotlib.ticker import MaxNLocator, ScalarFormatter

    axis.set_major_locator(MaxNLocator(nbins=5, steps=[1, 2, 2.5, 5, 10]))
    formatter = ScalarFormatter(useMathText=True)
    formatter.set_powerlimits((-3, 4))
    axis.set_major_formatter(formatter)


def _positions(values):
    """Numbers to plot `values` at, and tick labels when they are not numbers (an algorithm ...)."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return np.array(values, float), None
    labels = list(dict.fromkeys(map(str, values)))
    return np.array([labels.index(str(v)) for v in values], float), labels


def _grid_of(count):
    cols = min(3, count)
    return math.ceil(count / cols), cols


def _number(x):
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) else math.nan


def _unreached(rows, metric):
    """Mask of the completed rows whose `metric` is empty with no warning about it: not reached in the run."""
    return np.array([r["status"] == "completed" and _number(r.get(metric)) != _number(r.get(metric))
                     and f"metric {metric}:" not in (r.get("warnings") or "") for r in rows], bool)


def _say(ax, text):
    """Write `text` in the middle of an empty panel."""
    ax.text(0.5, 0.5, text, ha="center", va="center", wrap=True, transform=ax.transAxes, fontsize=9, color="0.3")
    ax.set_yticks([])


def _figure(panels, width, height):
    """A Figure of `panels` axes in rows of at most three (the unused ones hidden), on the Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    nr, nc = _grid_of(panels)
    fig = Figure(figsize=(width * nc, height * nr), layout="constrained")
    FigureCanvasAgg(fig)
    axes = list(fig.subplots(nr, nc, squeeze=False).flat)
    for ax in axes[panels:]:
        ax.set_visible(False)
    return fig, axes[:panels]


def _shown(rows, metrics):
    """The rows that have a value of a metric, or a metric that was not reached (a run to mark)."""
    return [r for r in rows if any(_number(r.get(m)) == _number(r.get(m)) for m in metrics)
            or any(m.partition("=")[0] in UNREACHED and _unreached([r], m)[0] for m in metrics)]


def against_figure(rows, name, metrics, line=True, units=None, title=""):
    """Figure of every metric of `rows` against the varied `name`, one panel each (a line through
    the points when `line`, else points); in display units; red x: a failed run."""
    units = units or {}
    rows = _shown(rows, metrics)
    failed = np.array([r["status"] == "failed" for r in rows], bool)
    x, labels = _positions([r[name] for r in rows])
    xunit, xscale = _display(units.get(name))
    if labels is None:
        x = x * xscale
    fig, axes = _figure(len(metrics), 4.2, 3.3)
    for ax, metric in zip(axes, metrics):
        yunit, yscale = _display(units.get(metric))
        y = np.array([_number(r.get(metric)) for r in rows]) * yscale
        unreached = _unreached(rows, metric)
        why = UNREACHED.get(metric.partition("=")[0])
        ax.set_xlabel(name + xunit)
        ax.set_ylabel(metric + yunit)
        ax.grid(True, alpha=0.3)
        if labels:
            ax.set_xticks(range(len(labels)), labels)
        else:
            _ticks(ax.xaxis)
        if not np.isfinite(y).any():
            _say(ax, f"{why} within any run" if why and unreached.size and unreached.all() else
                 "no value in any run\n(see the warnings in sweep.csv)")
            if len(x) and not labels:
                pad = 0.05 * np.ptp(x) or 0.05 * abs(x[0]) or 1.0
                ax.set_xlim(x.min() - pad, x.max() + pad)
            continue
        _ticks(ax.yaxis)
        order = np.argsort(x, kind="stable")
        if line:
            ax.plot(x[order], y[order], "o-", ms=4, lw=1)
        else:
            ax.plot(x[~failed], y[~failed], "o", ms=4, alpha=0.7)
        if why and unreached.any():
            # On the top edge, in axes coordinates: no value to plot, but a run to show.
            ax.plot(x[unreached], np.full(unreached.sum(), 0.97), "v", color="tab:gray", ms=7,
                    transform=ax.get_xaxis_transform())
            ax.set_title(f"\u25bc: {why} within the run ({unreached.sum()} of {len(rows)} runs)", fontsize=8)
        if failed.any():
            ax.plot(x[failed], y[failed], "x", color="red", ms=8, label="failed run")
            ax.legend(fontsize=7)
    fig.suptitle(f"{title}: metrics against {name}", fontsize=10)
    return fig


def heatmap_figure(rows, names, metrics, grid=True, units=None, title=""):
    """Figure of one panel per metric over the two varied `names`: cells when `grid`, else
    coloured points; blank: no value (said in the panel's title when the metric was not reached)."""
    units = units or {}
    rows = _shown(rows, metrics)
    (x, xl), (y, yl) = (_positions([r[n] for r in rows]) for n in names)
    (xunit, xscale), (yunit, yscale) = (_display(units.get(n)) for n in names)
    x, y = (x if xl else x * xscale), (y if yl else y * yscale)
    fig, axes = _figure(len(metrics), 4.6, 3.6)
    xs, ys = np.unique(x), np.unique(y)
    for ax, metric in zip(axes, metrics):
        zunit, zscale = _display(units.get(metric))
        z = np.array([_number(r.get(metric)) for r in rows]) * zscale
        why = UNREACHED.get(metric.partition("=")[0])
        unreached = _unreached(rows, metric)
        ax.set_xlabel(names[0] + xunit)
        ax.set_ylabel(names[1] + yunit)
        for axis, ticklabels in ((ax.xaxis, xl), (ax.yaxis, yl)):
            if ticklabels:
                axis.set_ticks(range(len(ticklabels)), ticklabels)
            else:
                _ticks(axis)
        if not np.isfinite(z).any():
            ax.set_title(metric + zunit, fontsize=9)
            _say(ax, f"{why} within any run" if why and unreached.size and unreached.all() else
                 "no value in any run")
            continue
        if grid:
            cells = np.full((len(ys), len(xs)), np.nan)
            cells[np.searchsorted(ys, y), np.searchsorted(xs, x)] = z
            # Cell edges halfway between the values, so that uneven grids are drawn as they are.
            image = ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_invalid(cells), shading="flat")
        else:
            image = ax.scatter(x, y, c=z, s=25)
        bar = fig.colorbar(image, ax=ax, label=metric + zunit)
        _ticks(bar.ax.yaxis)
        if why and unreached.any():
            ax.set_title(f"blank: {why} within the run", fontsize=8)
    fig.suptitle(f"{title}: metrics over {names[0]} and {names[1]} (blank: no value)", fontsize=10)
    return fig


def plot_sweep(rows, names, metrics, out, sample, title="", units=None):
    """Write sweep_<name>.png per varied name (and sweep_heatmap.png for two) into `out`; their paths.

    `units`: {varied name or metric: SI unit} (`metrics.units_of`), shown in display units."""
    written = []
    if not metrics or not _shown(rows, metrics):
        return written
    figures = [(f"sweep_{name}.png", against_figure(rows, name, metrics, len(names) == 1 and sample == "grid",
                                                    units, title)) for name in names]
    if len(names) == 2:
        figures.append(("sweep_heatmap.png", heatmap_figure(rows, names, metrics, sample == "grid", units, title)))
    for file, fig in figures:
        fig.savefig(Path(out) / file, dpi=100)
        written.append(Path(out) / file)
    return written


def _edges(centres):
    if len(centres) == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5]) if centres[0] == 0 else centres[0] * np.array([0.9, 1.1])
    mid = (centres[1:] + centres[:-1]) / 2
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])
