"""A `python` started in the checkout's root imports the checkout's bridgelift, as a new user's would.

After a non-editable `pip install .` the folder bridgelift/ in the root shadows the installed
package, and the package-dir mapping (bridgelift.master -> master/ ...) is nowhere to be
seen: bridgelift/__init__.py must find the sub-packages in the root's folders itself. The
child process removes setuptools' editable finder from sys.meta_path, which would otherwise
map the sub-packages to wherever the editable install was made from, and then does what the
README tells a user to do: simulate, solve the reference, reach every documented name.
"""
import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Run in the child, with `fmu_dir`, `documented` (dotted names) and `entry` ("module:function").
CHILD = r'''
import importlib, json, os, sys
sys.meta_path[:] = [f for f in sys.meta_path if "__editable__" not in getattr(f, "__module__", "")]
root = os.getcwd()

import bridgelift

sim = bridgelift.simulate("scenarios/tmm3m_lift.toml", stop=0.01, fmu_dir=fmu_dir)
ref = bridgelift.reference("scenarios/tmm3m_lift.toml", stop=0.01, fmu_dir=fmu_dir)
psi = "mechanics.psi"


def resolve(dotted):
    """The object a dotted name means: its longest importable module, then attributes."""
    parts = dotted.split(".")
    for n in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:n]))
        except ModuleNotFoundError as err:
            if not ".".join(parts[:n]).startswith(err.name or "\0"):
                raise  # a module that exists failed to import one of its own
            continue
        for attr in parts[n:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(dotted)


# Every module of the package, as the README's layout names them (bridgelift.<folder>.<module>).
modules = []
for folder, package in (("bridgelift", "bridgelift"), ("master", "bridgelift.master"),
                        ("mechanics", "bridgelift.mechanics"), ("hydraulics", "bridgelift.hydraulics"),
                        ("fmus", "bridgelift.fmus")):
    for name in sorted(os.listdir(os.path.join(root, folder))):
        if name.endswith(".py"):
            modules.append(package if name == "__init__.py" else f"{package}.{name[:-3]}")
files = {m: importlib.import_module(m).__file__ for m in modules}
reached = {d: type(resolve(d)).__name__ for d in documented}
module, _, function = entry.partition(":")
print(json.dumps({
    "sim": [sim.status, len(sim.data), float(sim.data["time"][-1]), list(sim.data.dtype.names)],
    "ref": [ref.status, len(ref.data), float(ref.data["time"][-1]), list(ref.data.dtype.names)],
    "psi_difference": float(abs(sim.data[psi] - ref.data[psi]).max()),
    "psi_moved": float(abs(sim.data[psi][-1] - sim.data[psi][0])),
    "files": files,
    "all": {name: [callable(getattr(bridgelift, name)), type(getattr(bridgelift, name)).__name__]
            for name in bridgelift.__all__},
    "reached": reached,
    "entry": callable(getattr(importlib.import_module(module), function)),
    "meta_path": [getattr(f, "__module__", "") for f in sys.meta_path],
}))
'''


def _documented():
    """Every dotted name `bridgelift.<...>` that the README and docs/ name."""
    texts = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    return sorted({m for t in texts for m in re.findall(r"\bbridgelift(?:\.[A-Za-z_]\w*)+", t.read_text())})


def test_a_python_started_in_the_checkout_root_imports_and_runs_the_checkouts_bridgelift(built_fmus):
    documented = _documented()
    assert "bridgelift.master.loader.load" in documented  # the README still names what users import
    entry = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]["bridgelift"]
    setup = (f"fmu_dir = {str(built_fmus['Mechanics'].parent)!r}\ndocumented = {documented!r}\n"
             f"entry = {entry!r}\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "-c", setup + CHILD], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.splitlines()[-1])

    assert not any("__editable__" in m for m in out["meta_path"])
    for module, file in out["files"].items():  # the checkout's own files, not an installed copy
        assert Path(file).resolve().is_relative_to(ROOT), (module, file)
    for kind in ("sim", "ref"):
        status, rows, t_end, names = out[kind]
        assert status == "completed" and rows == 11 and abs(t_end - 0.01) < 1e-12, (kind, out[kind])
        assert names[0] == "time" and "mechanics.psi" in names and "hydraulics.p1" in names
    assert out["sim"][3] == out["ref"][3]
    # 10 ms of the lift: the block has started to move, and both solve the same system (measured:
    # psi moved 5.6e-5 rad, the two differ by 7e-7 rad, coupling error at 1 ms).
    assert out["psi_moved"] > 0 and out["psi_difference"] < 0.05 * out["psi_moved"]
    # The API functions stay functions once every module has been imported (a submodule of
    # the same name would replace the package's attribute).
    assert out["all"] == {"simulate": [True, "function"], "reference": [True, "function"],
                          "sweep": [True, "function"], "Result": [True, "type"]}
    assert set(out["reached"]) == set(documented)
    assert out["entry"]
