"""Timed events: set a variable to a value at a given simulation time.

`Events` is a `Manipulator` (libcosim's name for what acts on the slaves between steps,
where observers only watch), the simplest kind. An event takes effect between steps, at a
communication point: the first one at or after its time, compared in integer ticks of
1 ns, so an event at 0.3 s with 0.1 s steps lands on the fourth point exactly and an event
at 0.25 s waits for 0.3 s (an error-controlled run cuts its step to land on 0.25 s). At
that point the values recorded for it are those before the event; the step that starts
there is the first to see the new value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from .slave import ConfigurationError, format_time
from .timegrid import to_ticks


@dataclass(frozen=True)
class Event:
    """At simulation time `time` [s], set `instance.variable` to `value`."""

    time: float
    instance: str
    variable: str
    value: Any


def _problem(event: Event, slaves: Mapping, grid, connected_inputs) -> str | None:
    where = f"event at t={format_time(event.time)} s on {event.instance}.{event.variable}"
    if event.instance not in slaves:
        return f"{where}: unknown instance {event.instance!r}"
    try:
        v = slaves[event.instance].variable(event.variable)
    except KeyError as e:
        return f"{where}: {e}"
    if not (v.causality == "input" or (v.causality == "parameter" and v.variability == "tunable")):
        return f"{where}: is a {v.variability} {v.causality}; only inputs and tunable parameters can change during a run"
    if (event.instance, event.variable) in connected_inputs:
        return f"{where}: the input is connected, its connection would overwrite the value"
    n = grid.index_at_or_after(event.time)
    if n < 0:
        return f"{where}: before the start time"
    if n >= grid.n_steps:
        return f"{where}: would take effect at the stop time, after the last step"
    return None


class Manipulator:
    """Acts on the slaves between steps, before each one (libcosim's manipulator; observers only watch).

    `Execution.run` calls `step_commencing(tick)` on every manipulator before every step,
    with the communication point the step starts from in integer ticks of 1 ns
    (timegrid.TICKS_PER_SECOND); it may set variables or raise (KeyboardInterrupt ends the run
    as interrupted). `next_tick(tick)` is the first tick after `tick` at which it will act,
    None if none: an error-controlled step is cut short to land there.
    """

    def step_commencing(self, tick: int) -> None:
        """The step from `tick` [ns] is about to be taken."""

    def next_tick(self, tick: int) -> int | None:
        """The first tick [ns] after `tick` at which this manipulator acts (None: never)."""
        return None


class Events(Manipulator):
    """Applies timed events: before the step from a communication point, every event due at or before it.

    An event is due at its time in ticks; a fixed-step run applies it at the first
    communication point at or after that, an error-controlled one cuts its step to land
    on it exactly. `grid` is the execution's time grid (`index_at_or_after(t)`,
    `n_steps`); `connected_inputs` is the set of (instance, variable) fed by connections,
    on which an event would be overwritten and is therefore refused (ConfigurationError
    listing every bad event).
    """

    def __init__(self, events: Iterable[Event], slaves: Mapping, grid,
                 connected_inputs: set[tuple[str, str]] = frozenset()):
        events = sorted(events, key=lambda e: e.time)
        problems = [p for p in (_problem(e, slaves, grid, connected_inputs) for e in events) if p]
        if problems:
            raise ConfigurationError(problems)
        self._pending = [(to_ticks(e.time), slaves[e.instance], e) for e in events]
        self._pending.sort(key=lambda p: p[0])  # by tick; events of one tick keep their time order
        self._pending.reverse()  # the next one last, popped in O(1)
        self._due = self._pending[-1][0] if self._pending else math.inf

    def __len__(self) -> int:
        """The number of events not yet applied."""
        return len(self._pending)

    def step_commencing(self, tick: int) -> None:
        """Apply every event not yet applied whose tick is at or before `tick`, in time order."""
        if tick < self._due:
            return
        pending = self._pending
        while pending and pending[-1][0] <= tick:
            _, slave, e = pending.pop()
            slave.set(e.variable, e.value)
        self._due = pending[-1][0] if pending else math.inf

    def next_tick(self, tick: int) -> int | None:
        """The tick of the next event not yet applied (None: all applied)."""
        return self._pending[-1][0] if self._pending else None
