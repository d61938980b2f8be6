"""Recording fewer rows (`--record-interval`, `results.EveryInterval`) and runs without figures (`--no-plots`)."""
import csv
from pathlib import Path

import pytest

from bridgelift import cli
from bridgelift.master import CsvRecorder
from bridgelift.master.results import EveryInterval

from test_master import RECORDED, bridge_like, run
from toy_slaves import NanAfter

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def thinned(interval, step=0.1, stop=1.0, **slave_kw):
    """Rows of a full Memory and of an EveryInterval(Memory) of the same toy run."""
    from test_master import Memory

    inner = Memory(RECORDED)
    result, full = run(bridge_like(**slave_kw), "gauss-seidel", step, stop,
                       observers=[EveryInterval(inner, interval)])
    return result, full, inner


@pytest.mark.parametrize("interval, times", [
    (0.3, [0.0, 0.3, 0.6, 0.9, 1.0]),        # the last point although it is not due
    (0.25, [0.0, 0.3, 0.5, 0.8, 1.0]),       # the first point at or after each multiple
    (0.1, [k / 10 for k in range(11)]),      # the step itself: every point
    (5.0, [0.0, 1.0]),
])
def test_one_point_per_interval_with_the_values_of_that_point(interval, times):
    result, full, inner = thinned(interval)
    assert result.ok
    assert inner.times == pytest.approx(times, abs=1e-12)
    for t, row in zip(inner.times, inner.rows):
        assert row == full.rows[full.times.index(t)]
    assert inner.result is result


def test_a_failed_run_keeps_its_last_point():
    result, full, inner = thinned(0.3, mech_cls=NanAfter, mech_kw={"t_nan": 0.5})
    assert not result.ok and "mech.x is nan at t=0.5 s" in result.reason
    assert inner.times == pytest.approx([0.0, 0.3, 0.4]) and inner.rows[-1] == full.rows[-1]


def test_interval_must_be_a_positive_number():
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="record interval"):
            EveryInterval(CsvRecorder("unused.csv", RECORDED), bad)


def rows(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def test_run_with_record_interval_and_no_plots(built_fmus, tmp_path):
    fmu_dir = str(built_fmus["Mechanics"].parent)
    lift = str(SCENARIOS / "tmm3m_lift.toml")
    full, thin = tmp_path / "full", tmp_path / "thin"
    assert cli.main(["run", lift, "--stop", "0.02", "--out", str(full), "--fmu-dir", fmu_dir]) == 0
    assert cli.main(["run", lift, "--stop", "0.02", "--record-interval", "0.005", "--no-plots",
                     "--out", str(thin), "--fmu-dir", fmu_dir]) == 0
    every, some = rows(full / "results.csv"), rows(thin / "results.csv")
    assert some[0] == every[0] and len(every) == 22
    assert [float(r[0]) for r in some[1:]] == pytest.approx([0.0, 0.005, 0.01, 0.015, 0.02])
    by_time = {float(r[0]): r for r in every[1:]}
    for r in some[1:]:
        assert r == by_time[float(r[0])]
    assert list(full.glob("*.png")) and not list(thin.glob("*.png"))
    assert (thin / "summary.json").is_file()
    # An earlier run's figures do not pass for this run's, drawn or not (the CLI removes them).
    assert cli.main(["run", lift, "--stop", "0.02", "--no-plots", "--out", str(full), "--fmu-dir", fmu_dir]) == 0
    assert not list(full.glob("*.png"))


@pytest.mark.parametrize("bad", ["0", "-1e-3", "inf", "nan", "often"])
def test_bad_record_interval_is_bad_input(tmp_path, capsys, bad):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_:
        cli.main(["run", str(SCENARIOS / "tmm3m_lift.toml"), "--record-interval", bad, "--out", str(out)])
    assert exit_.value.code == 2
    assert "--record-interval" in capsys.readouterr().err and not out.exists()


def test_simulate_keeps_a_row_per_interval(built_fmus, tmp_path):
    import bridgelift

    fmu_dir = built_fmus["Mechanics"].parent
    lift = SCENARIOS / "tmm3m_lift.toml"
    full = bridgelift.simulate(lift, stop=0.02, fmu_dir=fmu_dir)
    thin = bridgelift.simulate(lift, stop=0.02, fmu_dir=fmu_dir, record_interval=0.005,
                               out=tmp_path / "thin")
    assert list(thin.data["time"]) == pytest.approx([0.0, 0.005, 0.01, 0.015, 0.02])
    picked = [list(full.data["time"]).index(t) for t in thin.data["time"]]
    assert list(full.data["mechanics.psi"][picked]) == list(thin.data["mechanics.psi"])
    assert len(rows(tmp_path / "thin" / "results.csv")) == 1 + 5


def test_csv_rows_read_back_bit_for_bit_integers_as_integers(tmp_path):
    import types

    values = [0.1, 2 / 3, -0.0, 5e-324, 1.7976931348623157e308, -1.2345678901234567e-300, 2 ** 63 + 1]
    columns = [("a", f"v{k}") for k in range(len(values))]
    kinds = {name: ("UInt64" if name == "v6" else "Real") for _, name in columns}
    slave = types.SimpleNamespace(variable=lambda name: types.SimpleNamespace(type=kinds[name]))
    execution = types.SimpleNamespace(reader=lambda c: (lambda: values), slaves={"a": slave}, time=0.0)
    recorder = CsvRecorder(tmp_path / "r.csv", columns)
    recorder.on_start(execution)
    recorder.on_step(0.001)
    recorder._file.close()
    header, *rows = list(csv.reader(open(tmp_path / "r.csv")))
    assert [r[0] for r in rows] == ["0.0", "0.001"]  # the time as repr
    for row in rows:
        assert [float(v).hex() for v in row[1:-1]] == [v.hex() for v in values[:-1]]
        assert int(row[-1]) == 2 ** 63 + 1
