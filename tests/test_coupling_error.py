"""benchmarks/coupling_error.py prints the README's accuracy table from real runs."""
import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "coupling_error.py"


def test_table_at_one_step(built_fmus, capsys):
    spec = importlib.util.spec_from_file_location("coupling_error", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main(["--steps", "4e-3", "--fmu-dir", str(built_fmus["Mechanics"].parent)])
    rows = [line.split("|") for line in capsys.readouterr().out.splitlines()[2:]]
    errors = {row[2].strip(): float(row[3]) for row in rows}
    assert set(errors) == {"jacobi", "gauss-seidel"}
    # As in the README: 2.4e-3 and 2.9e-4 rad at 4 ms.
    assert 1e-3 < errors["jacobi"] < 5e-3
    assert 1e-4 < errors["gauss-seidel"] < 6e-4
