"""benchmarks/bench_master.py runs end to end on a very short stop time and prints its figures.

Nothing here is about speed: timings on a shared machine are noise at 50 steps.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_master.py"
STOP, STEP = 0.05, 1e-3
STEPS = round(STOP / STEP)


def run(args, hide_libcosim=False, timeout=300):
    """Run the script in a fresh interpreter; with hide_libcosim, as if libcosimpy were not installed."""
    if hide_libcosim:
        # None in sys.modules makes every `import libcosimpy...` raise ImportError.
        code = ("import runpy, sys; sys.modules['libcosimpy'] = None; "
                f"sys.argv = [{str(SCRIPT)!r}] + {list(args)!r}; "
                f"runpy.run_path({str(SCRIPT)!r}, run_name='__main__')")
        command = [sys.executable, "-c", code]
    else:
        command = [sys.executable, str(SCRIPT), *args]
    # The checkout's bridgelift, not an installed one: the script imports the code under test.
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(SCRIPT.parents[1])] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else []))}
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout,
                          cwd=SCRIPT.parents[1], env=env)


def has_libcosim():
    try:
        import libcosimpy.CosimExecution  # noqa: F401
        return True
    except (ImportError, OSError):
        return False


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """One short run of the whole benchmark with --json: (completed process, JSON report)."""
    out = tmp_path_factory.mktemp("bench") / "figures.json"
    proc = run(["--stop", str(STOP), "--step", str(STEP), "--repeat", "2", "--json", str(out)])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc, json.loads(out.read_text())


def test_prints_the_figures_of_every_case(full):
    proc, report = full
    expected = ["ours jacobi", "ours gauss-seidel", "ours gs csv", "floor", "floor+fmi", "bare gs",
                "simulate", "simulate csv"]
    if has_libcosim():
        expected += ["libcosim ts", "libcosim lv"]
    for case in expected:
        assert case in report["cases"], case
        figures = report["cases"][case]
        assert figures["steps"] == STEPS
        assert len(figures["wall_s"]) == 2
        for key in ("best_s", "median_s", "steps_per_s", "us_per_step"):
            assert figures[key] > 0, (case, key)
        assert any(line.startswith(case + " ") for line in proc.stdout.splitlines()), case
    assert report["settings"]["stop"] == STOP and report["settings"]["step"] == STEP
    assert "hydraulics.F_n" in report["settings"]["recorded"]
    assert "µs/step" in proc.stdout
    # The floors must do exactly our Jacobi's work, or their figures mean nothing.
    assert report["floor_identical_to_ours_jacobi"] == {"floor": True, "floor+fmi": True}
    # The floor by FMU: each call timed, and the rhs evaluations of its integrator counted:
    # a Dormand-Prince step is 6 new ones, and each do_step starts with one for its inputs;
    # Hydraulics' held step has a closed-form solution and needs none.
    split = report["floor_split"]
    assert set(split) == {"mechanics", "hydraulics"}
    for name, f in split.items():
        assert f["do_step_set_us"] > 0 and f["get_us"] >= 0, name
    mech, hyd = split["mechanics"], split["hydraulics"]
    assert mech["exact_per_step"] == 0 and mech["rhs_per_step"] >= 1 + 6 * mech["accepted_per_step"]
    assert hyd["exact_per_step"] == hyd["accepted_per_step"] == 1 and hyd["rhs_per_step"] == 0
    assert "Floor by FMU" in proc.stdout and "rhs evaluations/step" in proc.stdout
    assert "Writing results.csv" in proc.stdout
    # bridgelift.simulate against the bare ctypes loop: a ratio only if both kept the same values.
    assert report["simulate_over_bare"]["identical"] is True
    assert report["simulate_over_bare"]["best"] > 0
    assert "bridgelift.simulate / bare ctypes loop" in proc.stdout
    assert "results.csv written by bridgelift.simulate" in proc.stdout


@pytest.mark.skipif(not has_libcosim(), reason="libcosimpy not installed")
def test_compares_with_libcosim(full):
    proc, report = full
    assert "libcosim wall time / our wall time" in proc.stdout
    assert set(report["ratios"]) >= {"libcosim ts / ours jacobi", "libcosim ts / ours gauss-seidel"}
    sanity = report["sanity"]
    assert sanity["same_number_of_steps"]
    # Both Jacobi, same step: close; in libcosim's exchange order, the same to rounding.
    assert abs(sanity["diff_end_ours_jacobi_minus_libcosim_rad"]) < 1e-3
    assert abs(sanity["diff_end_libcosim_order_minus_libcosim_rad"]) < 1e-12
    assert sanity["psi_end_libcosim_ts"] == sanity["psi_end_libcosim_lv"]
    assert report["libcosim_threads"]["worker_threads"] >= 0


def test_without_libcosim_still_measures_our_master(tmp_path):
    out = tmp_path / "figures.json"
    proc = run(["--stop", str(STOP), "--json", str(out)], hide_libcosim=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "libcosim cases SKIPPED" in proc.stdout
    report = json.loads(out.read_text())
    assert report["libcosim"] is None and "not importable" in report["libcosim_skipped"]
    assert set(report["cases"]) == {"ours jacobi", "ours gauss-seidel", "ours gs csv", "floor", "floor+fmi",
                                    "bare gs", "simulate", "simulate csv"}
    assert "ratios" not in report


def test_startup_benchmark_runs(tmp_path):
    out = tmp_path / "startup.json"
    script = SCRIPT.parent / "bench_startup.py"
    proc = subprocess.run([sys.executable, str(script), "--repeat", "1", "--json", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=SCRIPT.parents[1])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(out.read_text())
    assert set(report["variants"]) == {"figures", "no plots"}
    for figures in report["variants"].values():
        assert figures["wall_s"] > figures["loop_s"] > 0 and figures["cpu_s"] > 0
    assert len(report["parts_s"]) == 3 and "beyond loop" in proc.stdout
