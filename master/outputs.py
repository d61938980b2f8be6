"""Output folders and files of the commands, checked before anything runs: one clear line
naming the path and why it cannot be written, instead of a traceback half-way."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from .results import describe_os_error


class OutputPathError(Exception):
    """An output path that cannot be written; the message names the option, the path and why."""


def _missing(path: Path) -> list[Path]:
    """path and its ancestors that do not exist yet, deepest first."""
    missing = []
    while not path.exists():
        missing.append(path)
        if path.parent == path:
            break
        path = path.parent
    return missing


class OutputFolder:
    """A folder a command writes into (`option` names it in messages), made and probed at once.

    `OutputFolder(path, option)` creates the folder and its parents, writes and removes a probe
    file, and raises OutputPathError if any of it fails, leaving nothing it made. `discard()`
    removes the folders it made (for a command that then writes nothing).
    """

    def __init__(self, path, option):
        self.path, self.option = Path(path), option
        self.created: list[Path] = []
        try:
            if self.path.exists() and not self.path.is_dir():
                raise OutputPathError(f"{option}: {self.path} exists and is not a folder")
            self.created = _missing(self.path)
            self.path.mkdir(parents=True, exist_ok=True)
            fd, probe = tempfile.mkstemp(prefix=".bridgelift-probe-", dir=self.path)
            os.close(fd)
            os.unlink(probe)
        except OSError as err:
            self.discard()
            raise OutputPathError(f"{option}: cannot write into {_short(self.path)}: "
                                  f"{describe_os_error(err)}") from None

    def discard(self) -> None:
        """Remove the folders this made (if still empty of anything but what a failed command left)."""
        if self.created:  # deepest first: the last is the outermost
            shutil.rmtree(self.created[-1], ignore_errors=True)
        self.created = []


def check_output_file(path, option, suffix=None) -> Path:
    """The output file `path` for `option`, after checking its folder can be written (made if
    missing) and it is not a folder; OutputPathError otherwise. Returns the path."""
    path = Path(path)
    if suffix is not None and path.suffix.lower() != suffix:
        raise OutputPathError(f"{option}: {_short(path)}: the file name must end in {suffix}")
    try:
        is_dir = path.is_dir()
    except OSError as err:
        raise OutputPathError(f"{option}: {_short(path)}: {describe_os_error(err)}") from None
    if is_dir:
        raise OutputPathError(f"{option}: {_short(path)} is a folder; expected a file name")
    OutputFolder(path.parent, option)
    return path


def _short(path: Path) -> str:
    text = str(path)
    return text if len(text) <= 120 else text[:117] + "..."
