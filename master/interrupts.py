"""Ctrl-C (SIGINT) and SIGTERM during a command: a run stops cleanly at its next communication
point instead of wherever the signal lands.

Without this, Python raises KeyboardInterrupt in whatever Python code runs when the signal
arrives; during a run that is usually a PythonFMU's own code, which turns it into fmi2Fatal,
so the run would end as an FMU failure. While a run is `deferred`, the first signal only
sets `received`; `StopOnSignal`, a manipulator (called before every step), ends the run at
the next communication point, between FMU calls, and the runner reports it as interrupted.
A second signal raises at once (a step that hangs can still be stopped). Outside a run a
signal raises KeyboardInterrupt at once, SIGTERM included.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

from .events import Manipulator

#: What each handled signal is called in messages.
SIGNALS = {signal.SIGINT: "SIGINT (Ctrl-C)", signal.SIGTERM: "SIGTERM"}


class Interrupts:
    """Handles SIGINT and SIGTERM inside `with Interrupts() as interrupts:` (main thread only).

    `received` is the signal number of the first signal (None: none yet).
    """

    def __init__(self):
        self.received: int | None = None
        self.ran = False
        """True once a run started under `deferred` (a later KeyboardInterrupt comes from a second signal)."""
        self._deferring = False
        self._previous = {}

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            for signum in SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous = {}

    def _handle(self, signum, frame) -> None:
        first = self.received is None
        if first:
            self.received = signum
        if not (self._deferring and first):
            raise KeyboardInterrupt

    @contextmanager
    def deferred(self):
        """Within this block the first signal only sets `received`."""
        self._deferring = self.ran = True
        try:
            yield self
        finally:
            self._deferring = False

    @property
    def name(self) -> str:
        """The received signal in words ('' when none)."""
        return SIGNALS.get(self.received, "") if self.received is not None else ""

    @property
    def exit_code(self) -> int:
        """The shell's exit code of a command ended by the received signal: 128 + its number."""
        return 128 + int(self.received or signal.SIGINT)


def ignore_until_exit() -> None:
    """Ignore SIGINT and SIGTERM from now until the process exits (main thread only).

    For a command that has its exit code. A signal after that point would otherwise end the
    process by the signal (exit -2) instead of that code: Python's finalization puts SIGINT
    back to SIG_DFL before it tears down the modules (a good part of a second with matplotlib
    and the FMUs loaded), and until then a KeyboardInterrupt raised outside every handler
    does the same.
    """
    if threading.current_thread() is threading.main_thread():
        for signum in SIGNALS:
            signal.signal(signum, signal.SIG_IGN)


class StopOnSignal(Manipulator):
    """Ends a run before its next step once a signal was received: every observer has then
    seen the last point reached, which is the run's t_end."""

    def __init__(self, interrupts: Interrupts):
        self.interrupts = interrupts

    def step_commencing(self, tick: int) -> None:
        """Raise KeyboardInterrupt if a signal came in (the execution reports it as interrupted)."""
        if self.interrupts.received is not None:
            raise KeyboardInterrupt
