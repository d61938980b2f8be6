"""bridgelift: FMI 2.0 co-simulation of the TMM-3M heavy mechanized bridge frame lift.

This package must import only the Python standard library: it travels, with
`bridgelift.mechanics`, `bridgelift.hydraulics` and `bridgelift.fmus`, inside the
FMUs' resources. The Python API (`simulate`, `reference`, `sweep`, `Result`, in
`bridgelift.api` and `bridgelift.master.sweep`) is therefore imported on first use;
`bridgelift.reference` is the module of the monolithic solver, which calling runs the API's.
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

_API = {"simulate": "api", "Result": "api", "sweep": "master.sweep"}
__all__ = ["simulate", "reference", "sweep", "Result"]


def __getattr__(name):
    # PEP 562: numpy, fmpy and the master load only when the API is used, not inside an FMU.
    import importlib

    if name == "reference":  # the solver's module; calling it runs the API function
        return importlib.import_module(f"{__name__}.reference")
    if name in _API:
        return getattr(importlib.import_module(f"{__name__}.{_API[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
