"""Strongly coupled groups (master/groups.py): ME instances integrated as one ODE, alone and
mixed with co-simulation, their events together, the generic monolithic reference
(`whole_scenario`) and the [[groups]] checks. The two-mass oscillator's C FMUs (fmus/c/) have
an analytic solution (fmus/oscillator.py)."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import fmpy
import numpy as np
import pytest

from bridgelift.catalogue import BUILTIN
from bridgelift.fmus import oscillator
from bridgelift.master import groups, loader, runner
from bridgelift.master import slaves as opening
from bridgelift.master.scenario import ScenarioError
from bridgelift.master.slave import Slave
from conftest import reference_fmu
from test_model_exchange import me_only

OSCILLATOR = Path(__file__).resolve().parents[1] / "scenarios" / "two_mass_oscillator.toml"
PAIR = '\n[[groups]]\nname = "pair"\ninstances = ["mass1", "mass2"]\nrtol = 1e-10\n'


def _load(tmp_path, text, name="s"):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return loader.load(path, tmp_path / "fmus", catalogue=BUILTIN)


def _oscillator(tmp_path, extra="", stop=2.0, name="s", replace=()):
    text = OSCILLATOR.read_text().replace("stop = 10.0", f"stop = {stop}")
    for old, new in replace:
        text = text.replace(old, new)
    return _load(tmp_path, text + extra, name)


def _results(out):
    with open(Path(out) / "results.csv") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(x) for x in r] for r in rows[1:]])


def _error(header, data):
    exact = oscillator.analytic(data[:, 0])
    return max(float(np.abs(data[:, k] - exact[h.split(".")[1]]).max()) for k, h in enumerate(header) if k)


def test_group_solves_the_two_mass_oscillator_as_one_ode(tmp_path):
    sc = _oscillator(tmp_path, PAIR)
    result = runner.run_scenario(sc, tmp_path / "out")
    assert result.status == "completed", result.reason
    header, data = _results(tmp_path / "out")
    assert header == ["time", "mass1.x1", "mass1.v1", "mass2.x2", "mass2.v2", "mass2.F"]
    error = _error(header, data)
    print(f"group at rtol 1e-10 against the analytic solution: {error:.3g}")
    assert error < 1e-6  # against 0.047 N of Gauss-Seidel co-simulation at 1 ms
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert sorted(summary["instances"]) == ["mass1", "mass2"]
    assert summary["instances"]["mass1"]["interface"] == "model-exchange"
    assert summary["groups"] == [{"name": "pair", "instances": ["mass1", "mass2"], "solver": "cvode", "rtol": 1e-10}]


def test_whole_scenario_is_the_monolithic_reference_with_the_same_columns(tmp_path):
    sc = _oscillator(tmp_path)
    assert groups.all_model_exchange(sc)
    whole = groups.whole_scenario(sc)
    assert [g.instances for g in whole.groups] == [["mass1", "mass2"]] and whole.step == sc.step
    result, _ = runner.run_into(whole, tmp_path / "ref")
    assert result.status == "completed", result.reason
    header, data = _results(tmp_path / "ref")
    assert header == ["time", *[f"{i}.{v}" for i, v in sc.record]]
    assert len(data) == sc.grid.n_steps + 1
    assert _error(header, data) < 1e-6
    assert sc.groups == [] and not sc.instances["mass1"].model_exchange  # the original is unchanged


def test_whole_scenario_refuses_co_simulation_only_fmus(tmp_path, built_fmus):
    sc = _load(tmp_path, f'[simulation]\nstep = 0.01\nstop = 0.1\n[fmus.m]\nfmu = "{built_fmus["Mechanics"]}"\n'
                         f'[fmus.m.start]\nF_n = 0.0\n')
    assert not groups.all_model_exchange(sc)
    with pytest.raises(Exception, match="does not offer Model Exchange"):
        groups.whole_scenario(sc)


def test_a_group_of_one_steps_as_the_lone_me_instance(tmp_path):
    # mass1 co-simulation (its own RK4), mass2 integrated by the master: once as a lone ME
    # instance, once as a named group of one; the same numbers, the same column names.
    lone = _oscillator(tmp_path, name="lone", replace=[('fmu = "Oscillator2"\n',
                                                        'fmu = "Oscillator2"\ninterface = "model-exchange"\n')])
    named = _oscillator(tmp_path, '\n[[groups]]\nname = "g"\ninstances = ["mass2"]\n', name="named")
    for sc, out in ((lone, "lone"), (named, "named")):
        result = runner.run_scenario(sc, tmp_path / out)
        assert result.status == "completed", result.reason
    assert _results(tmp_path / "lone")[0] == _results(tmp_path / "named")[0]
    assert np.array_equal(_results(tmp_path / "lone")[1], _results(tmp_path / "named")[1])


def test_group_mixed_with_a_co_simulation_fmu(tmp_path):
    # The group drives a co-simulation Feedthrough FMU (FMI 3.0) with mass2.F, which passes it on.
    fb = reference_fmu(3, "Feedthrough")
    extra = (PAIR + f'\n[fmus.fb]\nfmu = "{fb}"\n\n[[connections]]\nfrom = "mass2.F"\n'
             f'to = "fb.Float64_continuous_input"\n')
    sc = _oscillator(tmp_path, extra, stop=0.5)
    sc.record.append(("fb", "Float64_continuous_output"))
    result = runner.run_scenario(sc, tmp_path / "out")
    assert result.status == "completed", result.reason
    header, data = _results(tmp_path / "out")
    F, passed = data[:, header.index("mass2.F")], data[:, header.index("fb.Float64_continuous_output")]
    # Gauss-Seidel steps the group first: Feedthrough passes on the force of the same point.
    assert np.array_equal(passed[1:], F[1:])
    assert _error(header[:-1], data[:, :-1]) < 1e-6


def test_events_of_group_members_are_handled_together(tmp_path):
    # Two bouncing balls (different restitution) in one group: each bounces as simulate_fmu
    # bounces it alone.
    ball = me_only(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu")
    text = (f'[simulation]\nstep = 0.01\nstop = 3.0\n[fmus.a]\nfmu = "{ball}"\n[fmus.b]\nfmu = "{ball}"\n'
            f'[fmus.b.parameters]\ne = 0.5\n[[groups]]\nname = "balls"\ninstances = ["a", "b"]\nrtol = 1e-8\n'
            f'[record]\nvariables = ["a.h", "b.h"]\n')
    result = runner.run_scenario(_load(tmp_path, text), tmp_path / "out")
    assert result.status == "completed", result.reason
    header, data = _results(tmp_path / "out")
    for k, e in ((1, 0.7), (2, 0.5)):
        alone = fmpy.simulate_fmu(str(ball), fmi_type="ModelExchange", relative_tolerance=1e-8, output_interval=0.01,
                                  stop_time=3.0, record_events=False, output=["h"], start_values={"e": e})
        difference = np.abs(data[:, k] - alone["h"]).max()
        print(f"ball with e = {e} in a group of two against simulate_fmu alone: {difference:.3g} m")
        assert difference < 1e-5


def test_groups_are_checked(tmp_path, built_fmus):
    ball = me_only(reference_fmu(2, "BouncingBall"), tmp_path / "B.fmu")
    text = (f'[simulation]\nstep = 0.01\nstop = 1.0\n[fmus.a]\nfmu = "{ball}"\n[fmus.b]\nfmu = "{ball}"\n'
            f'[fmus.m]\nfmu = "{built_fmus["Mechanics"]}"\n[fmus.m.start]\nF_n = 0.0\n'
            f'[fmus.c]\nfmu = "{ball}"\nsolver = "BDF"\n'
            '[[groups]]\nname = "a"\ninstances = ["b"]\n'
            '[[groups]]\nname = "g1"\ninstances = ["a", "x"]\n'
            '[[groups]]\nname = "g2"\ninstances = ["b", "m"]\nsolver = "ode45"\n'
            '[[groups]]\nname = "g3"\ninstances = ["b"]\n'
            '[[groups]]\nname = "g4"\ninstances = ["c"]\n'
            '[[groups]]\nname = "g5"\ninstances = []\n')
    with pytest.raises(ScenarioError) as raised:
        _load(tmp_path, text)
    problems = raised.value.problems
    expected = [
        "[[groups]] #1 name: 'a' is already an instance's or a group's name",
        "[[groups]] #2 instances: no FMU instance 'x'",
        "[[groups]] #3 solver: expected one of cvode, RK45, RK23, DOP853, Radau, BDF, LSODA (did you mean "
        "'cvode'?), got 'ode45'",
        "[[groups]] #3 instances: Mechanics.fmu (m) does not offer Model Exchange",
        "[[groups]] #4 instances: 'b' is already in group 'g2'; an instance belongs to one group at most",
        "[[groups]] #6 instances: expected a list of instance names, got []",
        "[fmus.c] solver: its group's solver integrates it; set it in the [[groups]] entry",
    ]
    assert problems == expected, "\n".join(problems)


def test_groups_and_member_views_are_slaves(tmp_path):
    sc = _oscillator(tmp_path, PAIR)
    slaves = {}
    try:
        for _, open_ in opening.openers(sc):
            slaves.update(open_())
        assert sorted(slaves) == ["mass1", "mass2", "pair"]
        assert all(isinstance(s, Slave) for s in slaves.values())
        pair = slaves["pair"]
        assert pair.inputs == [] and sorted(pair.outputs) == ["mass1.v1", "mass1.x1", "mass2.F", "mass2.v2", "mass2.x2"]
        # F feeds through x1, v1, which mass1 drives inside the group: no external dependency.
        assert pair.feedthrough["mass2.F"] == set()
        assert opening.master_connections(sc) == []
    finally:
        for s in slaves.values():
            s.free()


def test_substeps_of_a_group_member_are_refused(tmp_path):
    """The group steps its members together: mass1's substeps were ignored (the same results.csv
    as without them) while summary.json listed them."""
    with pytest.raises(ScenarioError) as raised:
        _oscillator(tmp_path, PAIR, replace=[('fmu = "Oscillator1"\n', 'fmu = "Oscillator1"\nsubsteps = 2\n')])
    assert raised.value.problems == ["[fmus.mass1] substeps: mass1 is in a [[groups]] entry, whose solver "
                                     "steps its members together; remove substeps"]
