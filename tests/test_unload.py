"""PythonFMU 0.7's interpreter guard is released before its library is unloaded and, for the
libraries still loaded, at exit (master/fmi.py's release_pythonfmu_state: without it, exit()
uses a freed block and now and then aborts with "corrupted double-linked list")."""
from __future__ import annotations

from bridgelift.master import fmi
from bridgelift.master.slaves import open_slave


def _record(s, calls):
    # ctypes keeps the function it made for an attribute; put a recorder in its place.
    real = s._fmu.dll.finalizePythonInterpreter
    s._fmu.dll.finalizePythonInterpreter = lambda: (calls.append(("release", s.name)), real())[1]
    unload = s._fmu.freeLibrary
    s._fmu.freeLibrary = lambda: (calls.append(("unload", s.name)), unload())[1]


def test_free_releases_the_guard_before_it_unloads(built_fmus):
    calls = []
    s = open_slave(built_fmus["Mechanics"], "m")
    _record(s, calls)
    s.free()
    assert calls == [("release", "m"), ("unload", "m")]


def test_the_libraries_still_loaded_at_exit_are_released(built_fmus):
    calls = []
    kept = open_slave(built_fmus["Hydraulics"], "kept")
    freed = open_slave(built_fmus["Mechanics"], "freed")
    _record(kept, calls)
    _record(freed, calls)
    freed.free()
    calls.clear()
    fmi._release_at_exit()  # what atexit calls
    assert calls == [("release", "kept")]
    kept.free()
    assert id(kept._fmu.dll) not in fmi._LOADED

