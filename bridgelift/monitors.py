"""The bridge's monitor: warnings when the model leaves its physics (p1 < 0, block past upright, past the stroke).

`region_monitors` is the factory that `runner.execute(..., monitors=[region_monitors])`
calls once the slaves are open; a scenario that is not one bridge of built-in models gets none.
"""
from __future__ import annotations

from operator import itemgetter

from bridgelift.master.results import BlockObserver, Observer
from bridgelift.monolithic import roles
from bridgelift.validity import RegionCheck


class RegionMonitor(BlockObserver):
    """Warns when the bridge model leaves its physics (p1 < 0, block past upright, piston past
    its stroke); see bridgelift.validity.

    `mechanics` and `hydraulics` name the instances; parameters are read from the mechanics
    slave after initialization. `hydraulic_slave`, if given, is the hydraulic instance: when it
    has a vapour floor p_vap (HydraulicsCounterbalance), the warnings use that floor and past
    upright is no warning (its rod chamber holds the block); when it has a `stroke` it is the
    cylinder's, and a model with end stops (k_stop) may rest on them. It sees the points in
    blocks (results.BlockObserver).
    """

    def __init__(self, mechanics: str, hydraulics: str, slave, hydraulic_slave=None):
        self.names = (mechanics, hydraulics)
        self._slave, self._hydraulic = slave, hydraulic_slave
        self.regions: list[dict] = []
        """{"what", "from", "to"} [s] of every spell outside the model's physics (for the figures)."""
        self.columns = [(hydraulics, "p1"), (mechanics, "psi"), (mechanics, "phi"), (hydraulics, "x_cy")]

    def on_start(self, execution) -> None:
        self.execution = execution
        h = self._hydraulic
        two_chamber = h is not None and "p_vap" in h.parameters and "p2" in h.outputs
        self.check = RegionCheck({"alpha3": self._slave.get("alpha3")},
                                 floor=h.get("p_vap") if two_chamber else None,
                                 holds_overrun=two_chamber,
                                 stroke=h.get("stroke") if h is not None and "stroke" in h.parameters else None,
                                 end_stops=h is not None and "k_stop" in h.parameters)
        self.pick = itemgetter(*execution.positions(self.columns))
        self.check.update(execution.time, *execution.reader(self.columns)())

    def on_block(self, times: list[float], rows: list[list]) -> None:
        self.check.update_many(times, map(self.pick, rows))

    def on_end(self, result) -> None:
        if not hasattr(self, "check"):  # the run failed before its start
            return
        mechanics, hydraulics = self.names
        for message in self.check.messages(hydraulics=hydraulics, mechanics=mechanics):
            self.execution.warn(message)
        self.regions = self.check.spans()


def region_monitors(sc, slaves) -> list[Observer]:
    """[a RegionMonitor] for a scenario that is one bridge of built-in models (`monolithic.roles`), else []."""
    bridge, not_a_bridge = roles(sc)
    if not_a_bridge:
        return []
    mechanics, hydraulics = bridge["mechanics"], bridge["hydraulics"]
    return [RegionMonitor(mechanics, hydraulics, slaves[mechanics], slaves[hydraulics])]
