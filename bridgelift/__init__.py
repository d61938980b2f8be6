"""bridgelift: FMI 2.0 and 3.0 co-simulation of the TMM-3M heavy mechanized bridge frame lift.

The bridge's application, on top of the generic co-simulation master `bridgelift.master`
(which imports nothing of it) and of the models `bridgelift.mechanics`,
`bridgelift.hydraulics` and their FMUs `bridgelift.fmus`:

- `api`: the Python API, `simulate` a scenario through the master or solve its `reference`;
  the `Result` both return.
- `cli`: the `bridgelift` command.
- `coupled`: eqs. (17)-(21) as one ODE system, solved by scipy (the monolithic solver);
  `monolithic`: a bridge scenario onto it (`bridgelift reference`).
- `monitors`: `RegionMonitor`, the run's warnings when the model leaves its physics, from
  `validity` (where the model holds); `parameters`: the paper's Table 1.
- `study`: coupling-error studies against the reference (`bridgelift study`); `fidelity`:
  docs/fidelity.md.
- `sweeps`: parameter sweeps on the master's Dask engine (`bridgelift sweep`, `sweep`);
  `metrics`: the numbers a sweep computes per run; `sweep_plots`: its figures.
- `plots`: the figures of a run (the paper's Figs. 4-7, p1 and F_n).

This package must import only the Python standard library: it travels, with
`bridgelift.mechanics`, `bridgelift.hydraulics` and `bridgelift.fmus`, inside the FMUs'
resources. The API (`simulate`, `reference`, `sweep`, `Result`) is therefore imported on
first use (PEP 562).
"""

import os as _os

__version__ = "0.1.0"

# Installed, the sub-packages sit inside this folder (pyproject.toml's package-dir mapping).
# In a checkout they are its top-level folders beside this one: a `python` started in the
# checkout's root imports this folder, not the installed package, and must find them there.
_checkout = _os.path.dirname(_os.path.dirname(_os.path.abspath(__file__)))
if (_os.path.isfile(_os.path.join(_checkout, "pyproject.toml"))
        and _os.path.isdir(_os.path.join(_checkout, "master"))
        and not _os.path.isdir(_os.path.join(__path__[0], "master"))):
    __path__.append(_checkout)

_API = {"simulate": "api", "reference": "api", "Result": "api", "sweep": "sweeps"}
__all__ = ["simulate", "reference", "sweep", "Result"]


def __getattr__(name):
    # PEP 562: numpy, fmpy and the master load only when the API is used, not inside an FMU.
    import importlib

    if name in _API:
        return getattr(importlib.import_module(f"{__name__}.{_API[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
