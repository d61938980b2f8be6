"""Initialization through the connections: in initialization mode every connected input is set
from its source, in the order of the InitialUnknowns dependencies, before any FMU leaves it
(master/loops.py's initial_exchange); summary.json records the values."""
import pytest

from bridgelift.master.algorithms import Connection
from bridgelift.master.execution import Execution
from bridgelift.master.timegrid import TimeGrid

import loop_fmus
from test_algebraic_loops import run, scenario
from toy_slaves import LinearSlave

pytest.importorskip("pythonfmu.builder")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("init_fmus")
    affine, lag = loop_fmus.build("Affine", folder), loop_fmus.build("Lag", folder)
    return {"Source": loop_fmus.declare(affine, folder / "Source.fmu", {"y": []}, {"y": []}),
            "Affine": loop_fmus.declare(affine, folder / "AffineDeclared.fmu", {"y": ["u"]}, {"y": ["u"]}),
            # y = x while stepping, x starting at u: y depends on u in initialization mode only.
            "Lag": loop_fmus.declare(lag, folder / "LagDeclared.fmu", {"y": []}, {"y": ["u"]})}


# Listed downstream first, so that the listed order is the wrong one.
CHAIN = {"aff": ("Affine", {"a": 2.0, "b": 1.0}, {}), "lag": ("Lag", {"tau": 0.5}, {}),
         "src": ("Source", {"a": 0.0, "b": 4.0}, {})}


def test_a_chain_initializes_from_its_sources(tmp_path, fmus):
    """src.y = 4 -> lag (x starts at its input) -> aff.y = 2 lag.y + 1: lag starts at 4, not at 0."""
    sc = scenario(tmp_path, fmus, CHAIN, ["src.y -> lag.u", "lag.y -> aff.u"], name="chain")
    result, rows, summary = run(tmp_path, sc, "chain")
    assert result.status == "completed", result.reason
    assert rows[0]["lag.y"] == 4.0 and rows[0]["aff.y"] == 9.0
    assert all(row["lag.y"] == 4.0 for row in rows)  # its input is 4 from the start: it stays there
    assert summary["initialization"] == {"inputs": {"lag.u": 4.0, "aff.u": 4.0}, "loops": []}


def test_an_explicit_order_initializes_in_that_order(tmp_path, fmus):
    """With order aff, lag, src, initialization mode keeps that order (as the steps do): aff reads
    lag before lag has its input, so aff is given lag's start value 0 there (4 only after it)."""
    sc = scenario(tmp_path, fmus, CHAIN, ["src.y -> lag.u", "lag.y -> aff.u"],
                  'order = ["aff", "lag", "src"]', name="ordered")
    result, rows, summary = run(tmp_path, sc, "ordered")
    assert result.status == "completed", result.reason
    assert summary["initialization"]["inputs"] == {"lag.u": 4.0, "aff.u": 0.0}
    assert rows[0]["lag.y"] == 4.0 and rows[0]["aff.y"] == 9.0


class Logging(LinearSlave):
    """A LinearSlave that logs its input sets and its leaving initialization mode in one shared `log`."""

    log: list = []

    def set_reals(self, handle, values):
        self.log.append((self.name, "set", tuple(handle), tuple(values)))
        super().set_reals(handle, values)

    def exit_initialization_mode(self):
        self.log.append((self.name, "exit"))
        super().exit_initialization_mode()


def test_every_input_is_set_before_any_slave_leaves_initialization_mode():
    # c <- b <- a, listed c, b, a; every output feeds through from its input (y = u + x).
    feed = dict(A=[[-1.0]], B=[[1.0]], C=[[1.0]], D=[[1.0]], inputs=["u"], outputs=["y"])
    slaves = {n: Logging(n, **feed, x0=[k + 1.0]) for k, n in enumerate("cba")}
    connections = [Connection("a", "y", "b", "u"), Connection("b", "y", "c", "u")]
    execution = Execution(slaves, connections, "jacobi", grid=TimeGrid.from_seconds(0.0, 0.1, 0.1))
    Logging.log.clear()
    assert execution.run().status == "completed"
    # a.y = x_a = 3, b.y = 3 + x_b = 5: what b and c were given in initialization mode.
    assert execution.initialization["inputs"] == {"b.u": 3.0, "c.u": 5.0}
    first_exit = min(k for k, entry in enumerate(Logging.log) if entry[1] == "exit")
    assert Logging.log[:first_exit] == [("b", "set", ("u",), (3.0,)), ("c", "set", ("u",), (5.0,))]
