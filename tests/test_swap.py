"""Swappable hydraulic FMUs: the Q1(t) profile and the relief valve, as functions, as FMUs and
swapped into the default scenario through the same master run, against the monolithic reference."""


# ------------------------------------------------------------------ several models in one process

_ONE_AFTER_THE_OTHER = r"""
import json, sys
from bridgelift.master.slave import FmuSlave

out = []
for name, path in json.loads(sys.argv[1]).items():
    s = FmuSlave(path, name)
    s.setup(0.0); s.enter_initialization_mode(); s.exit_initialization_mode()
    s.do_step(0.0, 1e-3)
    out.append(s.get(s.outputs[0]))
    s.free()  # deletes the extracted folder, whose copy of the model code was imported
print(json.dumps(out))
"""


def test_an_fmu_of_another_model_loads_after_the_first_ones_folder_is_gone(built_fmus, tmp_path):
    # A fresh process, so that no model's slave class has been imported yet. All FMUs share
    # one embedded package (same sources); each next model's class must come from its own
    # FMU's copy, the first one's having been deleted by free().
    import json
    import subprocess
    import sys

    paths = {name: str(path) for name, path in built_fmus.items()}
    run = subprocess.run([sys.executable, "-c", _ONE_AFTER_THE_OTHER, json.dumps(paths)],
                         cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert len(json.loads(run.stdout.strip().splitlines()[-1])) == len(built_fmus)
