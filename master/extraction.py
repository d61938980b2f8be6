"""Where the master unpacks FMUs: one folder per instance in the temporary folder, named by
the process that made it, so that folders a killed process left behind are found and removed.

A run that ends normally, fails or is interrupted frees its instances, which removes their
folders; folders left at interpreter exit are removed then; SIGKILL leaves them, and the next
process to extract an FMU removes those of processes that no longer exist.
"""
from __future__ import annotations

import atexit
import os
import re
import shutil
import signal
import tempfile
import threading
from pathlib import Path

import fmpy

PREFIX = "bridgelift-fmu-"
_NAME = re.compile(re.escape(PREFIX) + r"(\d+)-")
_live: set[str] = set()
_cleaned = False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def clean_stale(folder=None) -> list[Path]:
    """Remove the extraction folders of processes that no longer exist; returns those removed."""
    removed = []
    root = Path(folder or tempfile.gettempdir())
    try:
        entries = list(root.iterdir())
    except OSError:
        return removed
    for entry in entries:
        m = _NAME.match(entry.name)
        if m and int(m.group(1)) != os.getpid() and not _alive(int(m.group(1))):
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


def extract(fmu_path) -> str:
    """Unpack the FMU at fmu_path into a new folder of this process; returns the folder."""
    global _cleaned
    if not _cleaned:
        _cleaned = True
        clean_stale()
    folder = tempfile.mkdtemp(prefix=f"{PREFIX}{os.getpid()}-")
    _live.add(folder)
    try:
        fmpy.extract(str(fmu_path), unzipdir=folder)
    except BaseException:
        remove(folder)
        raise
    return folder


def remove(folder) -> None:
    """Delete an extraction folder (idempotent)."""
    shutil.rmtree(folder, ignore_errors=True)
    _live.discard(str(folder))


@atexit.register
def _remove_all() -> None:
    if not _live:
        return
    # A Ctrl-C or SIGTERM that landed inside rmtree would stop it half-way and leave the
    # folder: the signals stay blocked for what is left of the process, and one already
    # caught (it raises here) does not keep the other folders.
    if threading.current_thread() is threading.main_thread():
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    for folder in list(_live):
        try:
            remove(folder)
        except KeyboardInterrupt:
            remove(folder)
