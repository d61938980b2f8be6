"""benchmarks/bench_accuracy.py runs end to end on a very short stop time and prints its figures.

Nothing here is about speed: timings on a shared machine are noise at 50 ms of simulated time.
"""
import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_accuracy.py"


def test_bench_accuracy_prints_every_configuration_and_the_ratio(built_fmus, tmp_path):
    out = tmp_path / "figures.json"
    run = subprocess.run([sys.executable, str(SCRIPT), "--stop", "0.05", "--scenarios", "tmm3m_lift.toml",
                          "--json", str(out)], capture_output=True, text=True, timeout=600, cwd=SCRIPT.parents[1])
    assert run.returncode == 0, run.stderr
    assert "reference rtol 1e-10:" in run.stdout and "## summary" in run.stdout
    figures = json.loads(out.read_text())
    [scenario] = figures
    labels = [r["configuration"] for r in scenario["runs"]]
    assert "fixed GS x2 8 ms" in labels and "adaptive GS x2 tol 0.0001 doubling" in labels
    for r in scenario["runs"]:
        assert r["status"] == "completed" and 0 <= r["max_psi"] < 1e-3 and r["ratio"] > 0
        assert f"| {r['configuration']} |" in run.stdout
    by = {r["configuration"]: r for r in scenario["runs"]}
    adaptive = by["adaptive GS x2 tol 0.0001 doubling"]
    assert adaptive["rejected"] is not None and adaptive["steps"] > 0
    # Issue 21's target, from the same rows: the tolerance run against the fixed 10 ms step.
    target, tol, fixed = scenario["target"], by["--tolerance 1e-4 --extrapolation 2"], by["fixed GS x2 10 ms"]
    assert target["wall_ratio"] == tol["wall_time"] / fixed["wall_time"] and target["cpu_ratio"] > 0
    assert target["calls_ratio"] == tol["counters"]["n_do_step_calls"] / fixed["counters"]["n_do_step_calls"]
    assert target["tolerances"] == tol["max_psi"] / 1e-4 and "issue 21 target:" in run.stdout
    # Step doubling on every step costs three steps per accepted one (two FMUs: 6 calls).
    every = by["adaptive GS x2 tol 1e-4 doubling every step"]
    assert every["counters"]["n_do_step_calls"] == 6 * (every["steps"] + every["rejected"])
