"""The `Slave` protocol (master/slave.py) is what FMI 2.0, FMI 3.0 and the test slaves implement."""
import typing

import pytest

from bridgelift.fmus import build
from bridgelift.master.fmi import FmiSlave
from bridgelift.master.fmi2 import FmuSlave
from bridgelift.master.fmi3 import Fmu3Slave
from bridgelift.master.slave import Slave
from bridgelift.master.slaves import open_slave

import toy_slaves

MEMBERS = [name for name in dir(Slave) if not name.startswith("_")] + list(typing.get_type_hints(Slave))


def _missing(slave) -> list[str]:
    return sorted({name for name in MEMBERS if not hasattr(slave, name)})


def test_the_protocol_lists_what_the_master_uses():
    # A member list that grows or shrinks by accident would pass a test that only calls isinstance.
    assert sorted(set(MEMBERS)) == sorted([
        "can_get_set_state", "can_interpolate_inputs", "do_step", "enter_initialization_mode",
        "exit_initialization_mode", "feedthrough", "fixed_step", "free", "free_state", "get",
        "get_reals", "get_state", "get_values", "inputs", "name", "outputs", "parameters",
        "real_refs", "rolls_back", "set", "set_real_input_derivatives", "set_reals", "set_state",
        "set_values", "setup", "terminate", "time", "value_refs", "variable"])


def test_fmi2_and_fmi3_slaves_are_siblings():
    assert FmuSlave.__bases__ == (FmiSlave,) and Fmu3Slave.__bases__ == (FmiSlave,)
    assert not issubclass(Fmu3Slave, FmuSlave) and not issubclass(FmuSlave, Fmu3Slave)


@pytest.mark.parametrize("version", [2, 3])
def test_fmi_slaves_implement_the_protocol(built_fmus, version):
    # The FMI 3.0 build lands in the cache folder of the FMI 2.0 ones (as test_fmi3's fixture).
    path = build.ensure_built("Mechanics", built_fmus["Mechanics"].parent, version)
    with open_slave(path, "m") as slave:
        assert type(slave) is (FmuSlave, Fmu3Slave)[version - 2]
        assert _missing(slave) == []
        assert isinstance(slave, Slave)


@pytest.mark.parametrize("make", [
    lambda: toy_slaves.LinearSlave("lin", [[-1.0]], [[1.0]], [[1.0]], [[0.0]], ["u"], ["y"]),
    lambda: toy_slaves.EchoSlave("echo", 2),
    lambda: toy_slaves.Clock("clock", 1.0, 2.0),
    lambda: toy_slaves.InterpolatingIntegrator("int"),
])
def test_toy_slaves_implement_the_protocol(make):
    slave = make()
    assert _missing(slave) == []
    assert isinstance(slave, Slave)


def test_an_object_missing_a_member_is_not_a_slave():
    slave = toy_slaves.EchoSlave("echo")
    del slave.feedthrough
    assert _missing(slave) == ["feedthrough"]
    assert not isinstance(slave, Slave)
