"""Input jumps into an ME instance (master/groups.py, master/integrators.py): one event each,
with either solver, and the same again when the step is retried from a saved state (rollback).
The Latch FMU (tests/data/me-latch) switches its slope only in the event iteration that an
input jump across zero asks for, and counts those iterations."""
from __future__ import annotations

from pathlib import Path

import pytest

from bridgelift.master.groups import Group
from bridgelift.master.me import open_model
from bridgelift.master.slaves import open_slave

import c_fmus

LATCH = Path(__file__).resolve().parent / "data" / "me-latch"


@pytest.fixture(scope="module")
def latch_fmu(tmp_path_factory):
    """tests/data/me-latch built into an ME-only FMI 2.0 FMU."""
    return c_fmus.build("Latch", LATCH / "Latch.c", (LATCH / "modelDescription.xml").read_text(),
                        tmp_path_factory.mktemp("latch"))


def test_a_step_retried_from_a_saved_state_handles_the_input_event_again(latch_fmu):
    latch = open_slave(latch_fmu, "latch")
    try:
        latch.setup(0.0, 1.0)
        latch.enter_initialization_mode()
        latch.exit_initialization_mode()
        u, x = latch.real_refs(["u"]), latch.real_refs(["x"])
        latch.do_step(0.0, 0.1)  # slope +1
        latch.set_reals(u, [-1.0])  # across zero: the next step starts with an event, slope -1
        saved = latch.get_state()
        latch.do_step(0.1, 0.1)
        first = latch.get_reals(x)[0]
        latch.set_state(saved)  # the step rejected: taken again from the same state
        latch.do_step(0.1, 0.1)
        again = latch.get_reals(x)[0]
        latch.free_state(saved)
        assert first == pytest.approx(0.0, abs=1e-9)
        assert again == pytest.approx(first, abs=1e-9)  # before the fix: 0.2, the event was lost
    finally:
        latch.free()


@pytest.mark.parametrize("solver", ["cvode", "RK45"])
def test_an_input_jump_is_one_event_not_two(latch_fmu, solver):
    # The jump is handled by the event iteration before the solver starts; the solver must see
    # the indicators as that iteration left them, not a value remembered from before the jump
    # (solve_ivp then saw a sign change at the step's start that its root finder could not
    # bracket, and the run ended in scipy's "f(a) and f(b) must have different signs").
    latch = Group("latch", {"latch": open_model(latch_fmu, "latch")}, solver=solver, prefixed=False)
    try:
        latch.setup(0.0, 1.0)
        latch.enter_initialization_mode()
        latch.exit_initialization_mode()  # the first event iteration: one update
        u, x, updates = latch.real_refs(["u"]), latch.real_refs(["x"]), latch.real_refs(["updates"])
        latch.do_step(0.0, 0.1)
        latch.set_reals(u, [-1.0])
        latch.do_step(0.1, 0.1)
        assert latch.get_reals(x)[0] == pytest.approx(0.0, abs=1e-9)
        assert latch.get_reals(updates)[0] == 2.0
    finally:
        latch.free()
