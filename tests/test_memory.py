"""Flat memory (issue 20): ArrayRecorder's chunks, `simulate(keep_data=False)`, figures from
results.csv envelopes, a sweep that keeps no rows. The RSS figures are benchmarks/bench_memory.py's."""
import csv
from pathlib import Path

import numpy as np
import pytest

import bridgelift
from bridgelift import plots, sweeps
from bridgelift.master.resultsfile import read_results
from bridgelift.master.results import ArrayRecorder

from test_api import LIFT, MIXED, _same_as_csv
from test_reference_fmus import TYPES, instances


@pytest.fixture(scope="module")
def fmu_dir(built_fmus):
    return built_fmus["Mechanics"].parent


@pytest.mark.parametrize("path", [LIFT, MIXED])
def test_rows_across_chunks_are_the_csv_rows(path, fmu_dir, tmp_path, monkeypatch):
    whole = bridgelift.simulate(path, stop=0.05, fmu_dir=fmu_dir, out=tmp_path)
    monkeypatch.setattr(ArrayRecorder, "CHUNK_ROWS", 7)  # 51 rows: 7 full chunks and 2 rows
    chunked = bridgelift.simulate(path, stop=0.05, fmu_dir=fmu_dir)
    assert chunked.data.dtype == whole.data.dtype
    assert np.array_equal(chunked.data, whole.data)
    _same_as_csv(chunked.data, tmp_path / "results.csv")


def test_every_type_kept_in_chunks_of_its_own_type(tmp_path, monkeypatch):
    path = tmp_path / "ft.toml"
    path.write_text(instances(0.1, 1.0, "", ft="Feedthrough") + "[fmus.ft.start]\nString_input = 'a, \"b\"'\n"
                    "Int32_input = -7\nBoolean_input = true\nEnumeration_input = 2\n")
    monkeypatch.setattr(ArrayRecorder, "CHUNK_ROWS", 4)  # 11 rows
    result = bridgelift.simulate(path, out=tmp_path / "out")
    kinds = {name: result.data.dtype[name] for name in result.data.dtype.names}
    assert kinds["ft.String_output"] == object and kinds["ft.Int32_output"] == np.int64
    assert kinds["ft.Boolean_output"] == np.int64 and kinds["ft.Float64_continuous_output"] == np.float64
    with open(tmp_path / "out" / "results.csv", newline="") as fh:
        header, *rows = list(csv.reader(fh))
    assert list(result.data.dtype.names) == header and len(result.data) == len(rows) == 11
    for j, name in enumerate(header):
        assert [str(x) for x in result.data[name]] == [r[j] for r in rows], name
    assert set(result.data["ft.String_output"]) == {'a, "b"'}
    assert [f"ft.{t}_output" in header for t in TYPES] == [True] * len(TYPES)


def test_simulate_without_data_writes_the_same_file(fmu_dir, tmp_path):
    bridgelift.simulate(LIFT, stop=0.02, fmu_dir=fmu_dir, out=tmp_path / "kept")
    bare = bridgelift.simulate(LIFT, stop=0.02, fmu_dir=fmu_dir, out=tmp_path / "bare", keep_data=False)
    assert bare.data is None and bare.ok
    assert (tmp_path / "bare" / "results.csv").read_bytes() == (tmp_path / "kept" / "results.csv").read_bytes()
    with pytest.raises(ValueError, match="keep_data=False needs an output folder"):
        bridgelift.simulate(LIFT, stop=0.02, fmu_dir=fmu_dir, keep_data=False)


def _curves_of(path):
    return plots.read_curves(path, ["q", "psi", "p1", "F_n", "no_such_variable"])


def test_figures_read_every_row_of_a_short_run(fmu_dir, tmp_path):
    bridgelift.simulate(LIFT, stop=0.3, fmu_dir=fmu_dir, out=tmp_path)
    full = read_results(tmp_path / "results.csv")
    curves = _curves_of(tmp_path / "results.csv")
    assert sorted(curves) == ["hydraulics.F_n", "hydraulics.p1", "mechanics.psi", "mechanics.q"]
    for name, (t, values) in curves.items():
        assert np.array_equal(t, full["time"]) and np.array_equal(values, full[name]), name


def test_figures_of_a_long_run_draw_its_envelope(fmu_dir, tmp_path, monkeypatch):
    bridgelift.simulate(LIFT, stop=0.3, fmu_dir=fmu_dir, out=tmp_path)
    full = read_results(tmp_path / "results.csv")
    monkeypatch.setattr(plots, "SLICES", 20)  # 301 rows: slices of 15, then one of 1
    monkeypatch.setattr(plots, "CHUNK_ROWS", 40)  # chunks of 30 rows
    for name, (t, values) in _curves_of(tmp_path / "results.csv").items():
        assert len(t) == len(values) == 4 * 20 + 1 and np.all(np.diff(t) >= 0)
        at = np.searchsorted(full["time"], t)
        assert np.array_equal(full["time"][at], t) and np.array_equal(full[name][at], values), name
        for k in range(20):  # each slice's lowest and highest value are drawn
            piece = full[name][15 * k:15 * (k + 1)]
            assert {piece.min(), piece.max()} <= set(values[4 * k:4 * k + 4]), (name, k)
        assert (t[0], t[-1], values[-1]) == (0.0, full["time"][-1], full[name][-1])


def test_sweep_without_rows_writes_the_same_sweep_csv(fmu_dir, tmp_path):
    vary = ["hydraulics.Q1=3e-4:6e-4:3"]
    kept = sweeps.sweep(LIFT, vary, stop=0.01, workers=0, out=tmp_path / "kept", fmu_dir=fmu_dir)
    bare = sweeps.sweep(LIFT, vary, stop=0.01, workers=0, out=tmp_path / "bare", fmu_dir=fmu_dir, keep_rows=False)
    assert bare is None and len(kept) == 3

    def without_wall(path):
        with open(path, newline="") as fh:
            return [{k: v for k, v in r.items() if k != "wall_time"} for r in csv.DictReader(fh)]

    assert without_wall(tmp_path / "bare" / "sweep.csv") == without_wall(tmp_path / "kept" / "sweep.csv")
    assert [r["run"] for r in without_wall(tmp_path / "bare" / "sweep.csv")] == ["0", "1", "2"]
    assert sweeps.tally(tmp_path / "bare" / "sweep.csv") == (3, 0)
    assert sorted(p.name for p in Path(tmp_path / "bare").glob("sweep_*.png")) == \
        sorted(p.name for p in Path(tmp_path / "kept").glob("sweep_*.png"))
    with pytest.raises(sweeps.SweepError, match="keep_rows=False: needs an output folder"):
        sweeps.sweep(LIFT, vary, stop=0.01, workers=0, fmu_dir=fmu_dir, keep_rows=False)


@pytest.mark.parametrize("with_string", [False, True])
def test_envelopes_of_a_written_file_with_and_without_strings(with_string, tmp_path, monkeypatch):
    t = np.arange(1000) * 1e-3
    q, p1 = np.sin(40 * t), np.cos(7 * t) * 1e6
    path = tmp_path / "results.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["time", "m.q", *(["m.label"] if with_string else []), "h.p1"])
        for k in range(len(t)):
            label = [f'row {k}, "quoted"\nnext line'] if with_string else []
            w.writerow([repr(float(t[k])), repr(float(q[k])), *label, repr(float(p1[k]))])
    monkeypatch.setattr(plots, "SLICES", 10)
    monkeypatch.setattr(plots, "CHUNK_ROWS", 250)
    curves = plots.read_curves(path, ["q", "label", "p1"])
    assert sorted(curves) == ["h.p1", "m.q"]
    # The line breaks inside the strings make the row count an upper bound: slices of 200 then.
    every = 200 if with_string else 100
    for name, column in (("m.q", q), ("h.p1", p1)):
        times, values = curves[name]
        at = np.rint(times / 1e-3).astype(int)
        assert np.array_equal(column[at], values) and np.all(np.diff(at) >= 0)
        for k in range(len(t) // every):
            piece = column[every * k:every * (k + 1)]
            assert list(at[4 * k:4 * k + 4][[0, 3]]) == [every * k, every * (k + 1) - 1]
            assert {piece.min(), piece.max()} <= set(values[4 * k:4 * k + 4])
