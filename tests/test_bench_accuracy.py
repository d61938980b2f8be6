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
    adaptive = {r["configuration"]: r for r in scenario["runs"]}["adaptive GS x2 tol 0.0001 doubling"]
    assert adaptive["rejected"] is not None and adaptive["steps"] > 0
