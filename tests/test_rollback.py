"""master.rollback: a restored snapshot continues bit-identically, on toy slaves and on our FMUs."""

from bridgelift.master.algorithms import GaussSeidel
from bridgelift.master.rollback import Snapshot, enable_rollback, missing_state_support
from builtin_models import load
from bridgelift.master.fmi2 import FmuSlave

from pathlib import Path

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "tmm3m_lift.toml"


def _lift():
    sc = load(SCENARIO)
    slaves = {n: FmuSlave(i.fmu, n) for n, i in sc.instances.items()}
    return sc, slaves


def test_snapshot_restores_the_lift_bit_identically():
    sc, slaves = _lift()
    try:
        enable_rollback(slaves)
        assert missing_state_support(slaves) == []
        for s in slaves.values():
            s.setup(0.0, 1.0)
        for inst in sc.instances.values():
            for name, value in inst.parameters.items():
                slaves[inst.name].set(name, value)
        algo = GaussSeidel(slaves, sc.master_connections(), extrapolation=2)
        for s in slaves.values():
            s.enter_initialization_mode()
        algo.initialize(0.0)
        for s in slaves.values():
            s.exit_initialization_mode()
        algo.initialize(0.0)
        h = 0.004
        for n in range(5):
            algo.step(n * h, h)
        snap = Snapshot(slaves, algo)
        first = []
        for n in range(5, 10):
            algo.step(n * h, h)
            first.append([list(v) for _, _, v in algo.connected_outputs()])
        snap.restore()
        again = []
        for n in range(5, 10):
            algo.step(n * h, h)
            again.append([list(v) for _, _, v in algo.connected_outputs()])
        snap.free()
        assert again == first
    finally:
        for s in slaves.values():
            s.free()
