"""Figures of a sweep: each metric against each varied name, and for two names a heat map per metric."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np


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


def plot_sweep(rows, names, metrics, out, sample, title=""):
    """Write sweep_<name>.png per varied name (and sweep_heatmap.png for two) into `out`; their paths."""
    import matplotlib  # here, not with the module: a slow import that only figures need

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if any(_number(r.get(m)) == _number(r.get(m)) for m in metrics)]
    written = []
    if not rows or not metrics:
        return written
    failed = np.array([r["status"] == "failed" for r in rows])
    for name in names:
        x, labels = _positions([r[name] for r in rows])
        nr, nc = _grid_of(len(metrics))
        fig, axes = plt.subplots(nr, nc, figsize=(4.2 * nc, 3.3 * nr), constrained_layout=True, squeeze=False)
        for ax, metric in zip(axes.flat, metrics):
            y = np.array([_number(r.get(metric)) for r in rows])
            order = np.argsort(x, kind="stable")
            if len(names) == 1 and sample == "grid":
                ax.plot(x[order], y[order], "o-", ms=4, lw=1)
            else:
                ax.plot(x[~failed], y[~failed], "o", ms=4, alpha=0.7)
            if failed.any():
                ax.plot(x[failed], y[failed], "x", color="red", ms=8, label="failed run")
                ax.legend(fontsize=7)
            ax.set_xlabel(name)
            ax.set_ylabel(metric)
            ax.grid(True, alpha=0.3)
            if labels:
                ax.set_xticks(range(len(labels)), labels)
        for ax in list(axes.flat)[len(metrics):]:
            ax.set_visible(False)
        fig.suptitle(f"{title}: metrics against {name}", fontsize=10)
        path = Path(out) / f"sweep_{name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    if len(names) == 2:
        written.append(_heatmap(plt, rows, names, metrics, out, sample, title))
    return written


def _heatmap(plt, rows, names, metrics, out, sample, title):
    """One panel per metric over the two varied names: cells on a grid, coloured points otherwise."""
    (x, xl), (y, yl) = (_positions([r[n] for r in rows]) for n in names)
    nr, nc = _grid_of(len(metrics))
    fig, axes = plt.subplots(nr, nc, figsize=(4.6 * nc, 3.6 * nr), constrained_layout=True, squeeze=False)
    xs, ys = np.unique(x), np.unique(y)
    for ax, metric in zip(axes.flat, metrics):
        z = np.array([_number(r.get(metric)) for r in rows])
        if sample == "grid":
            cells = np.full((len(ys), len(xs)), np.nan)
            cells[np.searchsorted(ys, y), np.searchsorted(xs, x)] = z
            # Cell edges halfway between the values, so that uneven grids are drawn as they are.
            image = ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_invalid(cells), shading="flat")
        else:
            image = ax.scatter(x, y, c=z, s=25)
        fig.colorbar(image, ax=ax, label=metric)
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        if xl:
            ax.set_xticks(range(len(xl)), xl)
        if yl:
            ax.set_yticks(range(len(yl)), yl)
    for ax in list(axes.flat)[len(metrics):]:
        ax.set_visible(False)
    fig.suptitle(f"{title}: metrics over {names[0]} and {names[1]} (blank: no value)", fontsize=10)
    path = Path(out) / "sweep_heatmap.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _edges(centres):
    if len(centres) == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5]) if centres[0] == 0 else centres[0] * np.array([0.9, 1.1])
    mid = (centres[1:] + centres[:-1]) / 2
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])
