"""Sweep and study figures a person can read: units, tick labels apart, unreached metrics said,
one colour per algorithm, the legend outside the data; and the metrics that say "not reached"."""
import itertools
import math

import numpy as np

from bridgelift import metrics, study, sweep_plots
from bridgelift.master.results import records


def _draw(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def _shown_labels(axis):
    """The tick labels of `axis` drawn within its view, not empty."""
    lo, hi = sorted(axis.get_view_interval())
    k = 0 if axis.axis_name == "x" else 1
    return [t for t in axis.get_ticklabels(which="both") if t.get_visible() and t.get_text()
            and lo <= t.get_position()[k] <= hi]


def _overlapping_ticks(fig):
    """(axis, label, label) of every two tick labels of one axis whose boxes overlap."""
    renderer = _draw(fig)
    found = []
    for ax in fig.axes:
        for name, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in _shown_labels(axis)]
            found += [(name, a, b) for (a, box_a), (b, box_b) in itertools.combinations(boxes, 2)
                      if box_a.overlaps(box_b)]
    return found


def _panels(fig):
    return [ax for ax in fig.axes if ax.get_visible() and ax.get_label() != "<colorbar>"]


def _texts(fig):
    return [t.get_text() for ax in fig.axes for t in ax.texts] + [ax.get_title() for ax in fig.axes]


def _rows():
    """Four runs of a Q1 sweep of 5 s: no lift, two runs whose chassis did not settle."""
    return [{"run": k, "hydraulics.Q1": q, "status": "completed", "warnings": None, "p1_peak": 8.85e7 + 2e6 * k,
             "lift_time": None, "psi_end": 2.26 - 0.08 * k, "y_dot_settling": None if k < 2 else 4.6 + 0.01 * k}
            for k, q in enumerate([3e-4, 4e-4, 5e-4, 6e-4])]


UNITS = {"hydraulics.Q1": "m3/s", "p1_peak": "Pa", "lift_time": "s", "psi_end": "rad", "y_dot_settling": "s"}


def test_sweep_axes_are_in_display_units_and_their_ticks_do_not_collide():
    fig = sweep_plots.against_figure(_rows(), "hydraulics.Q1", ["p1_peak", "lift_time", "psi_end", "y_dot_settling"],
                                     units=UNITS, title="t")
    labels = {ax.get_ylabel(): ax for ax in _panels(fig)}
    assert set(labels) == {"p1_peak [MPa]", "lift_time [s]", "psi_end [deg]", "y_dot_settling [s]"}
    assert all(ax.get_xlabel() == "hydraulics.Q1 [m3/s]" for ax in _panels(fig))
    assert _overlapping_ticks(fig) == []
    # Drawn in MPa and deg, not Pa and rad.
    p1 = labels["p1_peak [MPa]"].lines[0].get_ydata()
    assert np.allclose(p1, [88.5, 90.5, 92.5, 94.5])
    assert np.allclose(labels["psi_end [deg]"].lines[0].get_ydata(), np.degrees([2.26, 2.18, 2.10, 2.02]))


def test_a_metric_never_reached_is_said_and_an_unsettled_run_is_marked():
    fig = sweep_plots.against_figure(_rows(), "hydraulics.Q1", ["lift_time", "y_dot_settling"], units=UNITS)
    lift, settling = _panels(fig)
    assert not lift.lines and [t.get_text() for t in lift.texts] == ["lift not reached within any run"]
    assert "not settled within the run (2 of 4 runs)" in settling.get_title()
    marks = [line for line in settling.lines if line.get_marker() == "v"]
    assert len(marks) == 1 and list(marks[0].get_xdata()) == [3e-4, 4e-4]
    # The settled runs are the line: no point at the run's end for the others.
    drawn = settling.lines[0].get_ydata()
    assert np.allclose(drawn[2:], [4.62, 4.63]) and np.isnan(drawn[:2]).all()


def test_a_metric_that_failed_is_not_said_to_be_unreached():
    rows = [{**r, "lift_time": None, "warnings": "metric lift_time: KeyError: no recorded variable"} for r in _rows()]
    fig = sweep_plots.against_figure(rows, "hydraulics.Q1", ["lift_time"], units=UNITS)
    assert "not reached" not in " ".join(_texts(fig)) and "no value in any run" in " ".join(_texts(fig))


def test_the_heat_map_has_units_and_says_what_blank_means():
    rows = [{**r, "hydraulics.p_set": p, "run": 4 * j + r["run"]} for j, p in enumerate([3e7, 6e7]) for r in _rows()]
    fig = sweep_plots.heatmap_figure(rows, ["hydraulics.p_set", "hydraulics.Q1"], ["p1_peak", "lift_time",
                                                                                    "y_dot_settling"],
                                     units={**UNITS, "hydraulics.p_set": "Pa"})
    assert {ax.get_xlabel() for ax in _panels(fig)} == {"hydraulics.p_set [MPa]"}
    assert "lift not reached within any run" in _texts(fig)
    assert "blank: not settled within the run" in _texts(fig)
    assert {ax.get_ylabel() for ax in fig.axes} >= {"p1_peak [MPa]", "y_dot_settling [s]"}
    assert _overlapping_ticks(fig) == []


def _study_rows():
    rows = []
    for alg, k, h in itertools.product(["gauss-seidel", "iterative-gauss-seidel", "iterative-jacobi", "jacobi"],
                                       [0, 1, 2], [2.5e-4, 5e-4, 1e-3, 2e-3, 4e-3, 8e-3]):
        error = 1e-4 * (h / 1e-3) ** (1 if k == 0 and not alg.startswith("iterative") else 2)
        rows.append({"algorithm": alg, "extrapolation": k, "step": h, "tolerance": None, "stable": h < 8e-3,
                     "max_psi": error, "wall_time": 1e-3 / h, "energy_residual_max": 1e4 * error})
    return rows


def test_study_figure_one_colour_per_algorithm_one_style_per_order_legend_outside():
    fig = study.error_figure(_study_rows(), "step", "max_psi", "max |psi error| [rad]", "t")
    panels = _panels(fig)
    # Small multiples: every algorithm its own panel, so that coinciding curves are not hidden.
    assert [ax.get_title() for ax in panels] == ["gauss-seidel", "iterative-gauss-seidel", "iterative-jacobi",
                                                 "jacobi"]
    colours = {}
    for ax in panels:
        own = [line for line in ax.get_lines() if line.get_label().startswith(ax.get_title() + ",")]
        assert len(own) == 3
        assert len({line.get_color() for line in own}) == 1
        assert len({(line.get_linestyle(), line.get_marker()) for line in own}) == 3
        colours[ax.get_title()] = own[0].get_color()
    assert len(set(colours.values())) == 4
    renderer = _draw(fig)
    legend = fig.legends[0].get_window_extent(renderer)
    assert not any(legend.overlaps(ax.get_window_extent(renderer)) for ax in panels)
    assert _overlapping_ticks(fig) == []
    assert [t.get_text() for t in _shown_labels(panels[-1].xaxis)] == ["0.5", "1", "2", "5"]


def test_study_figure_against_wall_time_keeps_the_legend_outside():
    fig = study.error_figure(_study_rows(), "wall_time", "max_psi", "max |psi error| [rad]")
    renderer = _draw(fig)
    (ax,) = _panels(fig)
    assert not fig.legends[0].get_window_extent(renderer).overlaps(ax.get_window_extent(renderer))
    assert _overlapping_ticks(fig) == []


def _data(t, **columns):
    return records(["time", *columns], zip(t, *columns.values()))


def test_an_unsettled_rate_has_no_settling_time():
    t = np.linspace(0, 5, 501)
    settles = np.exp(-3 * t) * np.sin(20 * t)
    rings = np.sin(20 * t)  # the same amplitude to the end
    data = _data(t, **{"m.q_dot": settles, "m.y_dot": rings, "m.phi_dot": settles})
    values, problems = metrics.measure(["q_dot_settling", "y_dot_settling", "damping_time"], data)
    assert problems == []
    assert 0 < values["q_dot_settling"] < 2.0
    assert values["y_dot_settling"] is None and values["damping_time"] is None


def test_final_min_max_of_a_recorded_variable():
    t = np.linspace(0, 1, 11)
    data = _data(t, **{"hyd.p1": 5 - (t - 0.3) ** 2})
    values, problems = metrics.measure(["final=hyd.p1", "min=hyd.p1", "max=hyd.p1", "max=hyd.nope"], data)
    assert values["final=hyd.p1"] == 5 - 0.49 and values["min=hyd.p1"] == 5 - 0.49
    assert values["max=hyd.p1"] == 5.0 and values["max=hyd.nope"] is None
    assert problems and "hyd.nope" in problems[0]
    assert metrics.check("max") and "expected a recorded variable" in metrics.check("max")
    assert metrics.check("final=hyd.p1") is None
    assert math.isclose(values["final=hyd.p1"], 4.51)
