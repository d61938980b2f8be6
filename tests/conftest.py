"""Shared fixtures: the built-in FMUs, built once per test session, and the vendored Reference FMUs."""
from pathlib import Path

import pytest

from bridgelift.master.slave import FmuSlave

#: The Modelica Association's Reference FMUs, vendored in the checkout (README and LICENSE.txt there).
REFERENCE_FMUS = Path(__file__).resolve().parent / "data" / "reference-fmus"


def reference_fmu(version: int, name: str) -> Path:
    """Path of the vendored FMI `version` (2 or 3) Reference FMU `name`; fails the test if it is missing."""
    path = REFERENCE_FMUS / f"fmi{version}" / f"{name}.fmu"
    if not path.is_file():
        pytest.fail(f"{path} is missing: the Reference FMUs are vendored in {REFERENCE_FMUS} (README there)")
    return path


@pytest.fixture(scope="session")
def built_fmus(request, tmp_path_factory):
    """name -> Path of every FMU of bridgelift.fmus.build.BUILTIN, built into one directory.

    Cached in pytest's cache directory under the hash of the FMUs' sources, so an unchanged
    tree reuses the FMUs of an earlier session; without the cache plugin
    (-p no:cacheprovider) they are built into a fresh temporary directory.
    """
    from bridgelift.fmus import build

    cache = getattr(request.config, "cache", None)
    if cache is not None:
        directory = Path(cache.mkdir(f"bridgelift-fmus-{build.source_hash()[:16]}"))
    else:
        directory = tmp_path_factory.mktemp("fmus")
    return {name: build.ensure_built(name, directory) for name in build.BUILTIN}


@pytest.fixture
def open_slave(built_fmus):
    """open_slave(name, **values): a built-in FMU instance initialized with `values`, freed after the test."""
    opened = []

    def _open(name, **values):
        s = FmuSlave(built_fmus[name], f"{name.lower()}{len(opened)}")
        opened.append(s)
        s.setup(0.0)
        for k, v in values.items():
            s.set(k, v)
        s.enter_initialization_mode()
        s.exit_initialization_mode()
        return s

    yield _open
    for s in opened:
        s.free()
