"""Timed events: set a variable to a value at a given simulation time.

These are libcosim's "manipulators" for the simplest case. An event takes
effect between steps, at a communication point: the first one at or after its
time, compared in integer ticks of the time grid, so an event at 0.3 s with
0.1 s steps lands on the fourth point exactly and an event at 0.25 s waits for
0.3 s. At that point the values recorded for it are those before the event;
the step that starts there is the first to see the new value.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from .slave import ConfigurationError, format_time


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


class EventSchedule:
    """Events grouped by the index of the communication point where they take effect.

    `grid` is the execution's time grid (`index_at_or_after(t)`, `n_steps`);
    `connected_inputs` is the set of (instance, variable) fed by connections,
    on which an event would be overwritten and is therefore refused.
    """

    def __init__(self, events: Iterable[Event], slaves: Mapping, grid,
                 connected_inputs: set[tuple[str, str]] = frozenset()):
        events = sorted(events, key=lambda e: e.time)
        problems = [p for p in (_problem(e, slaves, grid, connected_inputs) for e in events) if p]
        if problems:
            raise ConfigurationError(problems)
        self._slaves = slaves
        self.due: dict[int, list[Event]] = {}
        for e in events:
            self.due.setdefault(grid.index_at_or_after(e.time), []).append(e)

    def apply(self, n: int) -> None:
        """Apply the events due at communication point `n`, in time order."""
        for e in self.due.get(n, ()):
            self._slaves[e.instance].set(e.variable, e.value)
