"""bridgelift sweep: samplers, rows equal to serial simulate on a real LocalCluster and on separately
started `dask scheduler` / `dask worker` processes, failed runs as rows, --resume, Ctrl-C."""
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import bridgelift
from bridgelift import cli, metrics, study, sweeps
from bridgelift.master import scenario
import builtin_models

ROOT = Path(__file__).resolve().parents[1]
VALVE = ROOT / "scenarios" / "tmm3m_lift_relief_valve.toml"
STOP = 0.2
#: A combination the relief valve refuses (dp_open < 0) is the failing run of these sweeps.
VARY = ["hydraulics.p_set=30e6,60e6", "hydraulics.dp_open=-1e5:2e5:2"]
METRICS = ["p1_peak", "psi_end", "phi_max=0:0.1", "energy_residual", "psi_error"]


@pytest.fixture(scope="module")
def fmu_dir(built_fmus):
    return built_fmus["Mechanics"].parent


def _serial_rows(fmu_dir, runs, metric_specs=METRICS):
    """The rows computed by hand: bridgelift.simulate of every combination, then the metrics."""
    base = builtin_models.load(VALVE, stop=STOP, fmu_dir=fmu_dir)
    rows = []
    for values in runs:
        row = {**values}
        try:
            result = bridgelift.simulate(base, parameters=values)
        except scenario.ScenarioError as err:
            row.update(status="failed", reason="; ".join(err.problems))
            row.update(dict.fromkeys(metric_specs))
        else:
            row.update(status=result.status, reason=result.reason)
            ref = bridgelift.reference(base, parameters=values).data
            row.update(metrics.measure(metric_specs, result.data, ref)[0])
        rows.append(row)
    return rows


def _comparable(rows):
    keep = lambda r: {k: v for k, v in r.items() if k not in ("run", "wall_time", "warnings")}
    return [keep(r) for r in sorted(rows, key=lambda r: r["run"])] if "run" in rows[0] else [keep(r) for r in rows]


# -- samplers -------------------------------------------------------------------------------------

def test_grid_is_every_combination_in_order():
    vary = [sweeps.parse_vary("a.x=1:2:3"), sweeps.parse_vary("b.y=10,20")]
    runs = sweeps.samples(vary, "grid")
    assert runs == [{"a.x": x, "b.y": y} for x in (1.0, 1.5, 2.0) for y in (10, 20)]


@pytest.mark.parametrize("sample", ["random", "lhs"])
def test_random_and_lhs_are_reproducible_and_in_range(sample):
    vary = [sweeps.parse_vary("a.x=3e-4:6e-4"), sweeps.parse_vary("b.y=30e6:60e6:7"),
            sweeps.parse_vary("algorithm=jacobi,gauss-seidel")]
    runs = sweeps.samples(vary, sample, n=40, seed=7)
    assert runs == sweeps.samples(vary, sample, n=40, seed=7)
    assert runs != sweeps.samples(vary, sample, n=40, seed=8)
    assert len(runs) == 40
    assert all(3e-4 <= r["a.x"] < 6e-4 and 30e6 <= r["b.y"] < 60e6 for r in runs)
    assert {r["algorithm"] for r in runs} == {"jacobi", "gauss-seidel"}
    if sample == "lhs":
        # A Latin hypercube: each of the 40 equal strata of each range holds exactly one run,
        # and each list value half of them.
        for name, (low, high) in (("a.x", (3e-4, 6e-4)), ("b.y", (30e6, 60e6))):
            strata = sorted(int((r[name] - low) / (high - low) * 40) for r in runs)
            assert strata == list(range(40)), name
        assert sum(r["algorithm"] == "jacobi" for r in runs) == 20
    else:
        # Independent uniform draws: numpy's generator with the seed, column after column of one matrix.
        u = np.random.default_rng(7).random((40, 3))
        assert [r["a.x"] for r in runs] == [3e-4 + x * 3e-4 for x in u[:, 0]]


def test_bad_specs_are_all_reported():
    with pytest.raises(sweeps.SweepError) as err:
        sweeps.samples([sweeps.parse_vary("a.x=1:2"), sweeps.parse_vary("a.x=3")], "grid", n=5)
    text = str(err.value)
    assert "a.x varied more than once" in text and "needs a number of points" in text and "--n" in text
    for bad in ("a.x", "a.x=2:1:3", "a.x=1:2:0", "a.x=1:b:3"):
        with pytest.raises(sweeps.SweepError, match="--vary"):
            sweeps.parse_vary(bad)
    with pytest.raises(sweeps.SweepError, match="lhs sampling needs the number of runs"):
        sweeps.samples([sweeps.parse_vary("a.x=1:2")], "lhs")


# -- the engine -----------------------------------------------------------------------------------

def test_local_cluster_gives_the_rows_of_serial_simulate(fmu_dir, tmp_path):
    rows = bridgelift.sweep(VALVE, VARY, metrics=METRICS, workers=2, stop=STOP, fmu_dir=fmu_dir,
                            out=tmp_path, keep_results=True)
    runs = sweeps.samples([sweeps.parse_vary(v) for v in VARY])
    assert _comparable(rows) == _comparable(_serial_rows(fmu_dir, runs))
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(failed) == 2 and all("dp_open: expected a finite value >= 0" in r["reason"] for r in failed)
    assert all(r["p1_peak"] is None for r in failed)
    # Gauss-Seidel at 1 ms over 0.2 s: a coupling error well below a milliradian, but not zero.
    assert all(0 < r["psi_error"] < 1e-3 for r in rows if r["status"] == "completed")
    # The table on disk is the rows, and the kept results are what simulate writes.
    with open(tmp_path / "sweep.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [float(r["p1_peak"]) for r in table if r["status"] == "completed"] == \
        [r["p1_peak"] for r in rows if r["status"] == "completed"]
    ok = next(r for r in rows if r["status"] == "completed")
    kept = tmp_path / "runs" / f"{ok['run']:05d}" / "results.csv"
    direct = bridgelift.simulate(VALVE, stop=STOP, fmu_dir=fmu_dir, out=tmp_path / "direct",
                                 parameters={k: ok[k] for k in ("hydraulics.p_set", "hydraulics.dp_open")})
    assert direct.ok and kept.read_bytes() == (tmp_path / "direct" / "results.csv").read_bytes()
    assert {p.name for p in tmp_path.glob("sweep_*.png")} == {
        "sweep_hydraulics.p_set.png", "sweep_hydraulics.dp_open.png", "sweep_heatmap.png"}
    summary = json.loads((tmp_path / "sweep.json").read_text())
    assert summary["done"] == 4 and summary["failed"] == 2 and "local cluster" in summary["engine"]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(process):
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(timeout=10)


def test_separate_scheduler_and_worker_give_the_same_rows(fmu_dir, tmp_path):
    """`dask scheduler` and `dask worker` started here, in their own folders: FMUs and a plug-in travel."""
    dask = Path(sys.executable).with_name("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    (tmp_path / "scheduler").mkdir()
    (tmp_path / "worker").mkdir()
    plugin = tmp_path / "lift_metrics.py"
    plugin.write_text("def p1_end(data):\n    return float(data['hydraulics.p1'][-1])\n")
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "worker-cache"),  # no built FMUs there
           # the worker imports this checkout's bridgelift, whatever the environment has installed
           "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    scheduler = subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                  "--no-dashboard"], cwd=tmp_path / "scheduler", env=env,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        worker = subprocess.Popen([str(dask), "worker", address, "--nthreads", "1", "--nworkers", "1",
                                   "--no-dashboard", "--local-directory", str(tmp_path / "worker")],
                                  cwd=tmp_path / "worker", env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(1, timeout=60)
        specs = [*METRICS, f"{plugin}:p1_end"]
        rows = bridgelift.sweep(VALVE, VARY, metrics=specs, scheduler=address, stop=STOP, fmu_dir=fmu_dir,
                                out=tmp_path / "out")
        assert not list((tmp_path / "worker-cache").glob("**/*.fmu"))
        assert list((tmp_path / "worker").glob("**/bridgelift-fmus/*.fmu"))
        # `bridgelift study` runs on the same cluster and gives the rows of a local study.
        study_args = dict(steps=[2e-3, 4e-3], algorithms=["jacobi"], orders=[1], stop=STOP, fmu_dir=fmu_dir,
                          progress=lambda line: None)
        remote, _ = study.run_study(VALVE, out=tmp_path / "study", scheduler=address, **study_args)
    finally:
        if worker is not None:
            _stop(worker)
        _stop(scheduler)
    sys.path.insert(0, str(tmp_path))
    try:
        runs = sweeps.samples([sweeps.parse_vary(v) for v in VARY])
        expected = _serial_rows(fmu_dir, runs, [*METRICS, "lift_metrics:p1_end"])
    finally:
        sys.path.remove(str(tmp_path))
    for row in expected:
        row[f"{plugin}:p1_end"] = row.pop("lift_metrics:p1_end")
    assert _comparable(rows) == _comparable(expected)
    assert all(r[f"{plugin}:p1_end"] is not None for r in rows if r["status"] == "completed")
    local, _ = study.run_study(VALVE, out=tmp_path / "local", jobs=1, **study_args)
    drop = lambda rs: [{k: v for k, v in r.items() if k != "wall_time"} for r in rs]
    assert drop(remote) == drop(local) and all(r["status"] == "completed" for r in remote)


# -- long sweeps ----------------------------------------------------------------------------------

def test_resume_does_not_redo_finished_rows(fmu_dir, tmp_path):
    args = ["sweep", str(VALVE), "--vary", "hydraulics.p_set=30e6,45e6", "--metrics", "p1_peak",
            "--workers", "0", "--stop", str(STOP), "--out", str(tmp_path), "--fmu-dir", str(fmu_dir)]
    assert cli.main(args) == 0
    first = (tmp_path / "sweep.csv").read_text().splitlines()
    assert len(first) == 3
    # A larger sweep over the same name: the two finished rows stay as they are (their wall
    # times too), only the new value runs.
    grown = [a if a != "hydraulics.p_set=30e6,45e6" else "hydraulics.p_set=30e6,45e6,60e6" for a in args]
    assert cli.main([*grown, "--resume"]) == 0
    second = (tmp_path / "sweep.csv").read_text().splitlines()
    assert second[:3] == first and len(second) == 4 and second[3].startswith("2,60000000.0,completed")
    summary = json.loads((tmp_path / "sweep.json").read_text())
    assert (summary["skipped"], summary["done"]) == (2, 1)
    # A value between the others: its place in the new plan is taken by a kept row, so it
    # runs under the next free number.
    between = [a if a != "hydraulics.p_set=30e6,45e6" else "hydraulics.p_set=30e6,37.5e6,45e6,60e6" for a in args]
    assert cli.main([*between, "--resume"]) == 0
    third = (tmp_path / "sweep.csv").read_text().splitlines()
    assert third[:4] == second and third[4].startswith("3,37500000.0,completed")
    # Other columns than the file's: refused, nothing changed.
    assert cli.main([*grown, "--resume", "--metrics", "psi_end"]) == 2
    assert (tmp_path / "sweep.csv").read_text().splitlines() == third


def test_ctrl_c_keeps_the_rows_so_far(fmu_dir, tmp_path):
    """A KeyboardInterrupt (what Ctrl-C raises) during the third run: two rows stay, exit code 1."""
    plugin = tmp_path / "interrupting.py"
    plugin.write_text("calls = []\n\ndef third(data):\n    calls.append(1)\n"
                      "    if len(calls) == 3:\n        raise KeyboardInterrupt\n    return 0.0\n")
    code = cli.main(["sweep", str(VALVE), "--vary", "hydraulics.p_set=30e6:60e6:4", "--workers", "0",
                     "--metrics", f"p1_peak,{plugin}:third", "--stop", "0.05", "--out", str(tmp_path / "out"),
                     "--fmu-dir", str(fmu_dir)])
    assert code == 1
    lines = (tmp_path / "out" / "sweep.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[1].startswith("0,") and lines[2].startswith("1,")
    assert json.loads((tmp_path / "out" / "sweep.json").read_text())["interrupted"] is True


def test_bad_input_exits_2_and_writes_nothing(fmu_dir, tmp_path, capsys):
    out = tmp_path / "out"
    code = cli.main(["sweep", str(VALVE), "--vary", "hydraulics.p_sett=30e6,45e6", "--metrics", "p1_peek",
                     "--workers", "0", "--out", str(out), "--fmu-dir", str(fmu_dir)])
    assert code == 2 and not out.exists()
    err = capsys.readouterr().err
    assert "did you mean 'p1_peak'" in err
    code = cli.main(["sweep", str(VALVE), "--vary", "hydraulics.p_sett=30e6,45e6", "--workers", "0",
                     "--out", str(out), "--fmu-dir", str(fmu_dir)])
    assert code == 2 and not out.exists()
    assert "'hydraulics.p_sett'" in capsys.readouterr().err


def test_default_metrics_of_a_scenario_that_is_not_the_bridge(fmu_dir, tmp_path):
    """Another model's `hyd.p1` is no bridge's p1: its final, least and greatest values instead."""
    path = tmp_path / "alone.toml"
    path.write_text('[simulation]\nstep = 1e-3\nstop = 0.05\n\n[fmus.hyd]\nfmu = "Hydraulics"\n\n'
                    '[fmus.hyd.start]\npsi = 2.5\npsi_dot = 0.0\n\n'
                    '[record]\nvariables = ["hyd.p1", "hyd.F_n"]\n')
    sc = builtin_models.load(path, fmu_dir=fmu_dir)
    assert sc.record == [("hyd", "p1"), ("hyd", "F_n")]
    rows = bridgelift.sweep(path, ["hyd.Q1=3e-4,6e-4"], workers=0, fmu_dir=fmu_dir, out=tmp_path / "out")
    specs = [f"{kind}=hyd.{v}" for v in ("p1", "F_n") for kind in ("final", "min", "max")]
    assert list(rows[0])[-6:] == specs and "p1_peak" not in rows[0]
    for r in rows:
        assert r["status"] == "completed" and not r["warnings"], r
        assert r["min=hyd.p1"] <= r["final=hyd.p1"] <= r["max=hyd.p1"]
    assert rows[1]["max=hyd.p1"] > rows[0]["max=hyd.p1"]  # more flow, more pressure
    record = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert record["metrics"] == specs
    assert record["units"] == {**{f"{k}=hyd.p1": "Pa" for k in ("final", "min", "max")},
                               **{f"{k}=hyd.F_n": "N" for k in ("final", "min", "max")}}
    # The bridge keeps the bridge's metrics.
    assert sweeps.plan(VALVE, ["hydraulics.Q1=3e-4,6e-4"], fmu_dir=fmu_dir).metrics == list(sweeps.DEFAULT_METRICS)


def test_sweep_table_in_the_scenario_file(fmu_dir, tmp_path):
    text = VALVE.read_text() + ('\n[sweep]\nsample = "lhs"\nn = 3\nseed = 1\nmetrics = ["p1_peak"]\n'
                                '[sweep.vary]\n"hydraulics.p_set" = "30e6:60e6"\n')
    path = tmp_path / "valve.toml"
    path.write_text(text)
    assert builtin_models.load(path, fmu_dir=fmu_dir).instances  # load() accepts the table
    rows = bridgelift.sweep(path, workers=0, stop=0.05, fmu_dir=fmu_dir)
    expected = sweeps.samples([sweeps.parse_vary("hydraulics.p_set=30e6:60e6")], "lhs", n=3, seed=1)
    assert [r["hydraulics.p_set"] for r in rows] == [e["hydraulics.p_set"] for e in expected]
    assert list(rows[0])[-1] == "p1_peak" and all(r["status"] == "completed" for r in rows)


def test_ctrl_c_on_a_local_cluster_keeps_the_rows(fmu_dir, tmp_path):
    """SIGINT to the whole process group, as a terminal's Ctrl-C sends it, while a local cluster runs."""
    out = tmp_path / "out"
    process = subprocess.Popen(
        [str(Path(sys.executable).with_name("bridgelift")), "sweep", str(VALVE), "--vary",
         "hydraulics.p_set=30e6:60e6:60", "--metrics", "p1_peak", "--workers", "1", "--stop", str(STOP),
         "--out", str(out), "--fmu-dir", str(fmu_dir)],
        start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and process.poll() is None:
            if (out / "sweep.csv").is_file() and len((out / "sweep.csv").read_text().splitlines()) >= 3:
                break
            time.sleep(0.1)
        os.killpg(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)
    assert process.returncode == 1, err[-2000:]
    lines = (out / "sweep.csv").read_text().splitlines()
    assert 3 <= len(lines) < 61 and all(line.split(",")[2] == "completed" for line in lines[1:])
    assert json.loads((out / "sweep.json").read_text())["interrupted"] is True
    assert "run again with --resume" in err
    # The worker processes ignore the terminal's SIGINT: only the client stops, and it shuts them down.
    assert "Traceback" not in err and "KeyboardInterrupt" not in err


def test_the_documented_sweep_table_is_valid(tmp_path):
    text = (ROOT / "docs" / "scenarios.md").read_text()
    block = text.split("## A sweep in the file", 1)[1].split("```toml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "documented.toml"
    path.write_text(block)
    table = sweeps.sweep_table(path)
    vary = [sweeps.vary_from_toml(k, v) for k, v in table["vary"].items()]
    runs = sweeps.samples(vary, table["sample"], table["n"], table["seed"])
    assert len(runs) == 20 and {r["algorithm"] for r in runs} == {"jacobi", "gauss-seidel"}
    assert not [p for p in map(metrics.check, table["metrics"]) if p]


def test_the_sweep_benchmark_runs(fmu_dir, capsys, monkeypatch):
    """benchmarks/bench_sweep.py end to end on a tiny sweep (its figures are measured by hand, not here)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_sweep
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    from bridgelift.fmus import build

    monkeypatch.setattr(build, "default_cache_dir", lambda: fmu_dir)
    assert bench_sweep.main(["--runs", "2", "--stop", "0.02", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "serial" in out and "local cluster / serial:" in out and out.count("runs/min") == 4


def test_a_scheduler_that_does_not_answer_is_bad_input(fmu_dir, tmp_path, monkeypatch, capsys):
    from bridgelift.master import engine

    monkeypatch.setattr(engine, "CONNECT_TIMEOUT", 2)
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    for command in (["sweep", str(VALVE), "--vary", "hydraulics.p_set=30e6,45e6"],
                    ["study", str(VALVE), "--steps", "2e-3"]):
        out = tmp_path / command[0]
        assert cli.main([*command, "--scheduler", address, "--stop", str(STOP), "--out", str(out),
                         "--fmu-dir", str(fmu_dir)]) == 2
        assert f"--scheduler {address}: no Dask scheduler" in capsys.readouterr().err
        assert not out.exists()


# -- defects found in review ----------------------------------------------------------------------

LIFT = ROOT / "scenarios" / "tmm3m_lift.toml"


def test_a_bad_seed_or_n_is_bad_input(fmu_dir, tmp_path, capsys):
    out = tmp_path / "out"
    code = cli.main(["sweep", str(LIFT), "--sample", "random", "--n", "2", "--seed", "-1", "--vary",
                     "hydraulics.Q1=3e-4:5e-4", "--stop", "0.01", "--workers", "0", "--out", str(out),
                     "--fmu-dir", str(fmu_dir)])
    assert code == 2 and not out.exists()
    assert "--seed: expected a whole number, 0 or more, got -1" in capsys.readouterr().err
    for key, text, expected in [("seed", '"x"', "expected a whole number"), ("seed", "1.5", "expected a whole number"),
                                ("seed", "true", "expected a whole number"), ("n", "true", "a positive integer")]:
        path = tmp_path / f"{key}.toml"
        other = 'seed = 1' if key == "n" else 'n = 2'
        path.write_text(LIFT.read_text() + f'\n[sweep]\nsample = "lhs"\n{other}\n{key} = {text}\n'
                        '[sweep.vary]\n"hydraulics.Q1" = "3e-4:5e-4"\n')
        with pytest.raises(sweeps.SweepError) as err:
            sweeps.plan(path, fmu_dir=fmu_dir)
        assert err.value.problems == [f"{path}: [sweep] {key}: " + err.value.problems[0].split(": ", 2)[2]]
        assert expected in err.value.problems[0] and text.strip('"') in err.value.problems[0].lower()


def test_ranges_of_integer_settings_give_ints(fmu_dir, tmp_path, capsys):
    rows = bridgelift.sweep(LIFT, ["max_iterations=1:3:3"], algorithm="iterative-gauss-seidel", stop=0.01,
                            workers=0, fmu_dir=fmu_dir, metrics=["p1_peak"])
    assert [r["max_iterations"] for r in rows] == [1, 2, 3]
    assert all(type(r["max_iterations"]) is int for r in rows)
    assert "got 1.0" not in str([r["reason"] for r in rows]) and rows[-1]["status"] == "completed"
    rows = bridgelift.sweep(LIFT, ["extrapolation=0:2:3"], stop=0.01, workers=0, fmu_dir=fmu_dir,
                            metrics=["p1_peak"])
    assert [r["extrapolation"] for r in rows] == [0, 1, 2] and all(r["status"] == "completed" for r in rows)
    drawn = sweeps.plan(LIFT, ["max_iterations=1:4"], sample="lhs", n=8, seed=1, fmu_dir=fmu_dir).runs
    assert sorted(r["max_iterations"] for r in drawn) == [1, 1, 2, 2, 3, 3, 4, 4]  # every stratum once
    # Points between whole numbers: refused before anything runs.
    out = tmp_path / "out"
    assert cli.main(["sweep", str(LIFT), "--vary", "extrapolation=0:2:4", "--workers", "0", "--out", str(out),
                     "--fmu-dir", str(fmu_dir)]) == 2 and not out.exists()
    assert "extrapolation takes whole numbers" in capsys.readouterr().err


def test_resume_refuses_other_settings(fmu_dir, tmp_path, capsys):
    args = ["sweep", str(LIFT), "--vary", "hydraulics.Q1=3e-4,4e-4", "--metrics", "p1_peak", "--workers", "0",
            "--stop", "0.01", "--out", str(tmp_path), "--fmu-dir", str(fmu_dir)]
    assert cli.main(args) == 0
    settings = json.loads((tmp_path / "sweep.json").read_text())["settings"]
    assert (settings["stop"], settings["step"], settings["algorithm"]) == (0.01, 0.001, "gauss-seidel")
    before = (tmp_path / "sweep.csv").read_text()
    capsys.readouterr()
    for change in (["--stop", "0.02"], ["--step", "0.002"], ["--algorithm", "jacobi"]):
        assert cli.main([*args, "--resume", *change]) == 2
        assert "computed with other settings" in capsys.readouterr().err
        assert (tmp_path / "sweep.csv").read_text() == before
    assert cli.main([*args, "--resume"]) == 0  # the same settings: nothing to redo
    assert json.loads((tmp_path / "sweep.json").read_text())["skipped"] == 2


def test_sigterm_stops_a_sweep_like_ctrl_c(fmu_dir, tmp_path):
    out = tmp_path / "out"
    process = subprocess.Popen(
        [str(Path(sys.executable).with_name("bridgelift")), "sweep", str(VALVE), "--vary",
         "hydraulics.p_set=30e6:60e6:60", "--metrics", "p1_peak", "--workers", "1", "--stop", str(STOP),
         "--out", str(out), "--fmu-dir", str(fmu_dir)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and process.poll() is None:
            if (out / "sweep.csv").is_file() and len((out / "sweep.csv").read_text().splitlines()) >= 3:
                break
            time.sleep(0.1)
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=10)
    assert process.returncode == 1, err[-2000:]
    assert json.loads((out / "sweep.json").read_text())["interrupted"] is True
    assert "interrupted (SIGTERM)" in err and "Traceback" not in err and "leaked" not in err
    assert list(out.glob("sweep_*.png"))


def _worker_processes(pid):
    """The child processes of `pid` (made by any of its threads) that multiprocessing spawned:
    a local cluster's workers."""
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            children = (task / "children").read_text().split()
            found += [c for c in children if "multiprocessing.spawn" in Path(f"/proc/{c}/cmdline").read_text()]
        except OSError:  # ended meanwhile
            pass
    return found


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_while_the_cluster_starts_is_not_lost(signum, fmu_dir, tmp_path):
    """A signal as the study's cluster starts (its worker process starting up): study.json
    interrupted, exit 1, no traceback; not lost, nor killing the study outright."""
    out = tmp_path / "study"
    process = subprocess.Popen(
        [str(Path(sys.executable).with_name("bridgelift")), "study", str(LIFT), "--steps", "0.002",
         "--algorithms", "jacobi,gauss-seidel", "--extrapolation", "0,1", "--stop", "0.5", "--jobs", "1",
         "--out", str(out), "--fmu-dir", str(fmu_dir)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and process.poll() is None and not _worker_processes(process.pid):
            time.sleep(0.02)
        time.sleep(0.2)  # the worker process is starting up (importing for a second or so)
        process.send_signal(signum)
        _, err = process.communicate(timeout=90)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=10)
    assert process.returncode == 1, err[-2000:]
    assert json.loads((out / "study.json").read_text())["interrupted"] is True
    assert f"interrupted ({'SIGTERM' if signum == signal.SIGTERM else 'SIGINT (Ctrl-C)'})" in err
    assert "Traceback" not in err and "ignored" not in err


def test_resume_runs_again_every_row_that_did_not_complete(fmu_dir, tmp_path):
    """A failed row and a missing one are run again by --resume; the completed rows stay as they are."""
    args = ["sweep", str(LIFT), "--vary", "hydraulics.Q1=3e-4:6e-4:3", "--metrics", "p1_peak", "--workers", "0",
            "--stop", "0.01", "--out", str(tmp_path), "--fmu-dir", str(fmu_dir)]
    assert cli.main(args) == 0
    header, first, second, third = (tmp_path / "sweep.csv").read_text().splitlines()
    cells = second.split(",")
    cells[header.split(",").index("status")] = "failed"
    (tmp_path / "sweep.csv").write_text("\n".join([header, first, ",".join(cells)]) + "\n")
    assert cli.main([*args, "--resume"]) == 0
    lines = (tmp_path / "sweep.csv").read_text().splitlines()
    status = header.split(",").index("status")
    assert lines[:2] == [header, first] and len(lines) == 4
    assert [line.split(",")[0] for line in lines[2:]] == ["1", "2"]
    assert all(line.split(",")[status] == "completed" for line in lines[1:])
    summary = json.loads((tmp_path / "sweep.json").read_text())
    assert (summary["skipped"], summary["done"]) == (1, 2)


# -- a cluster that loses a worker or its scheduler -------------------------------------------------

#: The runs of the cluster tests: each takes about a second, so that a process is killed mid-sweep.
CLUSTER_RUNS = 12
CLUSTER_SWEEP = ["sweep", str(LIFT), "--vary", f"hydraulics.Q1=3e-4:6e-4:{CLUSTER_RUNS}", "--metrics", "p1_peak",
                 "--stop", "1"]


@pytest.fixture
def cluster(tmp_path):
    """A `dask scheduler` and two `dask worker` processes (no nanny: killing one kills the worker)
    on a free loopback port: (address, scheduler process, worker processes); all ended after the test."""
    dask = Path(sys.executable).with_name("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    processes = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                   "--no-dashboard"], cwd=tmp_path, env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for k in range(2):
            (tmp_path / f"worker{k}").mkdir()
            processes.append(subprocess.Popen(
                [str(dask), "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                 "--host", "127.0.0.1", "--local-directory", str(tmp_path / f"worker{k}")],
                cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address, processes[0], processes[1:]
    finally:
        for process in reversed(processes):
            if process.poll() is None:
                process.kill()
            process.wait(timeout=10)


def _sweep_process(args, out):
    """`python -m bridgelift.cli` with `args`, from the checkout's root (this checkout's bridgelift)."""
    return subprocess.Popen([sys.executable, "-m", "bridgelift.cli", *args, "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _rows_written(out, count, process, timeout=120):
    """Wait until out/sweep.csv has `count` rows (or the process ended, or `timeout` s passed)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        table = out / "sweep.csv"
        if table.is_file() and len(table.read_text().splitlines()) > count:
            return
        time.sleep(0.05)


def _statuses(out):
    with open(out / "sweep.csv", newline="") as fh:
        return [row["status"] for row in csv.DictReader(fh)]


def _end(process):
    if process.poll() is None:
        process.kill()
        process.wait(timeout=10)


def test_a_sweep_survives_a_killed_worker(fmu_dir, cluster, tmp_path):
    address, _, workers = cluster
    out = tmp_path / "out"
    process = _sweep_process([*CLUSTER_SWEEP, "--scheduler", address, "--fmu-dir", str(fmu_dir)], out)
    try:
        _rows_written(out, 2, process)
        assert process.poll() is None, "the sweep ended before a worker could be killed"
        workers[0].kill()
        _, err = process.communicate(timeout=180)
    finally:
        _end(process)
    assert process.returncode == 0, err[-2000:]
    assert _statuses(out) == ["completed"] * CLUSTER_RUNS


def test_a_lost_scheduler_ends_the_sweep_and_resume_completes_it(fmu_dir, cluster, tmp_path):
    address, scheduler, _ = cluster
    out = tmp_path / "out"
    process = _sweep_process([*CLUSTER_SWEEP, "--scheduler", address, "--fmu-dir", str(fmu_dir)], out)
    try:
        _rows_written(out, 2, process)
        assert process.poll() is None, "the sweep ended before the scheduler could be killed"
        scheduler.kill()
        killed = time.monotonic()
        _, err = process.communicate(timeout=90)
        took = time.monotonic() - killed
    finally:
        _end(process)
    assert process.returncode == 1, err[-2000:]
    assert took < 60, f"the sweep took {took:.0f} s to end after its scheduler was killed"
    assert "Traceback" not in err and "Failed to reconnect" not in err, err[-2000:]
    statuses = _statuses(out)
    assert 2 <= len(statuses) < CLUSTER_RUNS and set(statuses) == {"completed"}
    lines = [line for line in err.splitlines() if "lost the Dask scheduler" in line]
    assert lines == [f"error: lost the Dask scheduler at {address}: {len(statuses)} of {CLUSTER_RUNS} runs done "
                     f"(in {out / 'sweep.csv'}), 0 of them failed, {CLUSTER_RUNS - len(statuses)} did not run; "
                     f"run again with --resume for the rest"], err[-2000:]
    assert json.loads((out / "sweep.json").read_text())["scheduler_lost"] == address
    kept = (out / "sweep.csv").read_text().splitlines()
    resumed = _sweep_process([*CLUSTER_SWEEP, "--workers", "2", "--resume", "--fmu-dir", str(fmu_dir)], out)
    try:
        _, err = resumed.communicate(timeout=180)
    finally:
        _end(resumed)
    assert resumed.returncode == 0, err[-2000:]
    assert _statuses(out) == ["completed"] * CLUSTER_RUNS
    assert set(kept[1:]) <= set((out / "sweep.csv").read_text().splitlines()[1:])
