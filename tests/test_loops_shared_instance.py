"""Two algebraic loops through one instance (master/algorithms.py, master/loops.py): after a loop
is solved, its members' other inputs from each other are set again, whichever loop is solved
last. Pure-Python LinearSlaves (tests/toy_slaves.py), so the exact solution is known."""
from __future__ import annotations

import math

import pytest

from bridgelift.master.algorithms import Connection, GaussSeidel, Jacobi
from toy_slaves import LinearSlave


def _slaves():
    # a: x' = x (x = e^t), y1 = a1/2 + x, y2 = a2/2 + x, y3 = a3; b: z1 = z2 = b1; c: w = c.
    a = LinearSlave("a", A=[[1.0]], B=[[0.0, 0.0, 0.0]], C=[[1.0], [1.0], [0.0]],
                    D=[[0.5, 0, 0], [0, 0.5, 0], [0, 0, 1.0]], inputs=["a1", "a2", "a3"],
                    outputs=["y1", "y2", "y3"], x0=[1.0])
    b = LinearSlave("b", A=[[0.0]], B=[[0.0]], C=[[0.0], [0.0]], D=[[1.0], [1.0]], inputs=["b1"],
                    outputs=["z1", "z2"])
    c = LinearSlave("c", A=[[0.0]], B=[[0.0]], C=[[0.0]], D=[[1.0]], inputs=["c"], outputs=["w"])
    return {"a": a, "b": b, "c": c}


# Loops a.y1 <-> b.z1 and a.y2 <-> c.w (each solved: y = 2 e^t); b.z2 -> a.a3 is no loop's
# connection, but its value comes from the first loop's solution.
CONNECTIONS = [Connection("a", "y1", "b", "b1"), Connection("b", "z1", "a", "a1"),
               Connection("a", "y2", "c", "c"), Connection("c", "w", "a", "a2"),
               Connection("b", "z2", "a", "a3")]


@pytest.mark.parametrize("algorithm", [Jacobi, GaussSeidel])
@pytest.mark.parametrize("connections", [CONNECTIONS, CONNECTIONS[2:4] + CONNECTIONS[:2] + CONNECTIONS[4:]],
                         ids=["b-loop-first", "c-loop-first"])
def test_an_input_fed_from_a_loop_member_follows_the_solution(algorithm, connections):
    slaves = _slaves()
    coupling = algorithm(slaves, connections)
    assert len(coupling.loops) == 2
    coupling.initialize(0.0)
    t, h = 0.0, 0.1
    for _ in range(3):
        coupling.step(t, h)
        t += h
        exact = 2 * math.exp(t)
        a = slaves["a"]
        assert a.get("y1") == pytest.approx(exact, rel=1e-9)
        assert a.get("y2") == pytest.approx(exact, rel=1e-9)
        # Before the fix, one exchange late (2 e^(t - h)) when the other loop was listed last.
        assert a.get("y3") == pytest.approx(exact, rel=1e-9)
