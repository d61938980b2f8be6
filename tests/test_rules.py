"""master/rules.py: each setting's rule on good and bad values, and the message it gives."""
import math

import pytest

from bridgelift.master import loader, rules, scenario
from bridgelift.master.timegrid import TimeGrid

import builtin_models
from test_scenario import GOOD, write  # noqa: F401 (write: the fixture)


@pytest.mark.parametrize("rule", [rules.seconds, rules.start, rules.stop, rules.step, rules.record_interval,
                                  rules.algorithm, rules.extrapolation, rules.iteration_tolerance,
                                  rules.max_iterations, rules.acceleration, rules.substeps, rules.fmi_version,
                                  rules.tolerance, rules.check_every, rules.error_indicator])
def test_an_unset_setting_is_good(rule):
    assert rule(None, "key") == []


@pytest.mark.parametrize("value", [0.0, -2.5, 1e-12, 20, rules.MAX_SECONDS])
def test_seconds_good(value):
    assert rules.seconds(value, "[simulation] start") == []
    assert rules.start(value, "--start") == []


@pytest.mark.parametrize("value, message", [
    ("1", "[simulation] start: expected a number of seconds, got str '1'"),
    (True, "[simulation] start: expected a number of seconds, got bool True"),
    (math.inf, "[simulation] start: expected a finite number of seconds, got inf"),
    (math.nan, "[simulation] start: expected a finite number of seconds, got nan"),
    (1e300, "[simulation] start: expected at most 9.223e+09 s in magnitude (what the master's 1 ns time grid "
            "holds), got 1e+300"),
])
def test_seconds_bad(value, message):
    assert rules.seconds(value, "[simulation] start") == [message]


def test_step_is_at_least_one_tick():
    assert rules.step(1e-9, "--step") == [] and rules.step(0.001, "--step") == []
    assert rules.step(0.0, "--step") == ["--step: expected a positive number of seconds (at least 1e-9), got 0.0"]
    assert rules.step(-1, "step") == ["step: expected a positive number of seconds (at least 1e-9), got -1"]
    assert rules.step("x", "step") == ["step: expected a number of seconds, got str 'x'"]


def test_stop_is_after_start():
    assert rules.stop(1.0, "stop", 0.0) == [] and rules.stop(1.0, "stop") == []
    assert rules.stop(0.0, "[simulation] stop", 0.0) == [
        "[simulation] stop: stop time 0.0 s must be after start time 0.0 s"]
    assert rules.stop(math.inf, "stop", 0.0) == ["stop: expected a finite number of seconds, got inf"]


def test_step_range():
    assert rules.step_range(1e-3, 1e-2, "step_min") == [] and rules.step_range(None, 1e-2, "step_min") == []
    assert rules.step_range(0.1, 0.01, "--step-min") == ["--step-min: 0.1 s is larger than step_max 0.01 s"]


@pytest.mark.parametrize("value", [0, -1.0, True, "x", math.nan, math.inf])
def test_record_interval_bad(value):
    assert rules.record_interval(value, "record_interval") == [
        f"record_interval: expected a positive number of seconds, got {value!r}"]


def test_record_interval_good():
    assert rules.record_interval(0.01, "record_interval") == []


def test_algorithm():
    assert rules.algorithm("gauss-seidel", "--algorithm") == []
    assert rules.algorithm("iterative-jacobi", "--algorithm") == []
    assert rules.algorithm("newton", "[simulation] algorithm") == [
        "[simulation] algorithm: expected one of jacobi, gauss-seidel, iterative-jacobi, iterative-gauss-seidel, "
        "got 'newton'"]
    assert rules.algorithm(3, "algorithm") == ["algorithm: expected a string, got int 3"]


@pytest.mark.parametrize("value", [0, 1, 2])
def test_extrapolation_good(value):
    assert rules.extrapolation(value, "extrapolation") == []


@pytest.mark.parametrize("value", [3, -1, 1.0, True, "linear"])
def test_extrapolation_bad(value):
    assert rules.extrapolation(value, "[[connections]] #1 extrapolation") == [
        f"[[connections]] #1 extrapolation: expected an extrapolation order 0, 1, 2, got {value!r}"]


def test_iteration_settings():
    assert rules.iteration_tolerance(1e-6, "k") == [] and rules.max_iterations(1, "k") == []
    assert rules.acceleration("aitken", "k") == []
    assert rules.iteration_tolerance(1.0, "--iteration-tolerance") == [
        "--iteration-tolerance: expected a number between 0 and 1 (relative to nominal), got 1.0"]
    assert rules.iteration_tolerance("a", "k") == ["k: expected a number, got str 'a'"]
    assert rules.iteration_tolerance(math.nan, "k") == ["k: expected a finite number, got nan"]
    assert rules.max_iterations(0, "max_iterations") == [
        "max_iterations: expected a whole number of iterations >= 1, got 0"]
    assert rules.max_iterations(2.0, "max_iterations") == ["max_iterations: expected a whole number, got float 2.0"]
    assert rules.acceleration("newton", "acceleration") == [
        "acceleration: expected one of none, aitken, iqn-ils, got 'newton'"]


def test_substeps():
    assert rules.substeps(1, "k") == [] and rules.substeps(rules.MAX_SUBSTEPS, "k") == []
    for bad in (0, rules.MAX_SUBSTEPS + 1, 2.0, True):
        assert rules.substeps(bad, "[fmus.a] substeps") == [
            f"[fmus.a] substeps: expected a whole number of sub-steps per communication step from 1 to 100000, "
            f"got {bad!r}"]


def test_substep_length():
    assert rules.substep_length({"a": 1000}, 1e-6, "step 1e-06 s") == []
    assert rules.substep_length({"a": 1001}, 1e-6, "step 1e-06 s") == [
        "[fmus.a] substeps: 1001 sub-steps of step 1e-06 s are shorter than the master's 1 ns time grid; "
        "expected at most 1000"]


def test_fmi_version():
    assert rules.fmi_version(2, "k") == [] and rules.fmi_version(3, "k") == []
    assert rules.fmi_version(1, "[fmus.a] fmi_version") == ["[fmus.a] fmi_version: expected 2 or 3, got 1"]


def test_tolerance_and_check_every():
    assert rules.tolerance(1e-4, "k") == [] and rules.check_every(3, "k") == []
    assert rules.tolerance(0, "--tolerance") == ["--tolerance: expected a number between 0 and 1, got 0"]
    assert rules.tolerance(1.5, "tolerance") == ["tolerance: expected a number between 0 and 1, got 1.5"]
    assert rules.tolerance("x", "tolerance") == ["tolerance: expected a number, got str 'x'"]
    assert rules.check_every(0, "check_every") == ["check_every: expected a whole number of steps, at least 1, got 0"]
    assert rules.check_every(2.0, "check_every") == ["check_every: expected a whole number, got float 2.0"]


def test_error_indicator():
    assert rules.error_indicator("doubling", "k") == []
    assert rules.error_indicator("energy", "k", power_bond=(("a", "W"), ("b", "W"))) == []
    assert rules.error_indicator("guess", "[simulation] error_indicator") == [
        "[simulation] error_indicator: expected one of doubling, connections, energy, got 'guess'"]
    assert rules.error_indicator("energy", "[simulation] error_indicator") == [
        "[simulation] error_indicator: 'energy' needs [simulation] power_bond = "
        "[\"<instance>.<work>\", \"<instance>.<work>\"]"]


def test_fixed_step_instances():
    fits, does_not = TimeGrid.from_seconds(0, 0.1, 1.0), TimeGrid.from_seconds(0, 0.3, 1.0)
    assert rules.whole_steps(["a"], fits, "step") == [] and rules.whole_steps([], does_not, "step") == []
    assert rules.whole_steps(["a"], does_not, "--step") == [
        "--step: a cannot change the communication step (canHandleVariableCommunicationStepSize=\"false\"), "
        "but stop - start = 1.0 s is not a whole number of steps of 0.3 s; choose a step that divides it"]
    assert rules.error_control([], "tolerance") == []
    assert rules.error_control(["a", "b"], "--tolerance") == [
        "--tolerance: a, b declares canHandleVariableCommunicationStepSize=\"false\" (its step cannot change), "
        "so the communication step cannot be error-controlled; run without a tolerance"]


def test_settings_checks_stop_against_a_good_start_only():
    where = {k: f"[simulation] {k}" for k in ("start", "stop", "step")}
    assert rules.settings({"stop": 1.0, "start": 2.0, "step": 0.1}, where) == {
        "stop": ["[simulation] stop: stop time 1.0 s must be after start time 2.0 s"]}
    assert list(rules.settings({"stop": 1.0, "start": "x"}, where)) == ["start"]


def test_a_model_name_without_a_catalogue_is_a_clear_error(write, built_fmus):
    path = write(GOOD.replace('"{mech}"', '"Mechanics"').replace('"{hyd}"', '"Hydraulics"'))
    with pytest.raises(scenario.ScenarioError) as err:
        loader.load(path)
    assert (f"[fmus.mechanics] fmu: file not found: {path.parent / 'Mechanics'} (expected an .fmu file; model "
            f"names need the application's catalogue of built-in models)") in err.value.problems
    sc = builtin_models.load(path, fmu_dir=built_fmus["Mechanics"].parent)
    assert sc.instances["mechanics"].fmu == built_fmus["Mechanics"]


class _Catalogue:
    """A catalogue that knows the built FMUs' model names and makes up its own rules for them."""

    names = ()

    def __init__(self, models):
        self.models = models

    def knows(self, model_name):
        return model_name in self.models

    def parameter_problems(self, model_name, values):
        return [f"k3: {values['k3']!r} is too stiff"] if values.get("k3", 0) > 1e5 else []

    def needs_inputs_driven(self, model_name):
        return model_name == "Hydraulics"

    def shared_parameters(self, model_a, model_b, common):
        return {"psi_0"} & common


def test_the_catalogue_checks_its_models(write):
    text = GOOD.replace('[fmus.hydraulics.parameters]', '[fmus.hydraulics.parameters]\npsi_0 = 0.1')
    with pytest.raises(scenario.ScenarioError) as err:
        loader.load(write(text), catalogue=_Catalogue({"Mechanics", "Hydraulics"}))
    problems = err.value.problems
    assert "[fmus.mechanics.parameters] k3: 1000000.0 is too stiff" in problems
    assert any(p.startswith("[fmus.mechanics.parameters] psi_0:") and "differs from 0.1 in hydraulics" in p
               or p.startswith("[fmus.hydraulics.parameters] psi_0: 0.1 differs from") for p in problems), problems
    # Without the catalogue's rules the same file is good; an unconnected input is then a warning only.
    unconnected = text.replace('[[connections]]\nfrom = "mechanics.psi_dot"\nto = "hydraulics.psi_dot"\n', '')
    assert loader.load(write(text)).instances
    assert any("hydraulics.psi_dot is not connected" in w for w in loader.load(write(unconnected)).warnings)
    with pytest.raises(scenario.ScenarioError, match="the Hydraulics model needs it driven"):
        loader.load(write(unconnected), catalogue=_Catalogue({"Hydraulics"}))


def test_a_scenario_carries_its_time_grid(write):
    sc = loader.load(write(GOOD))
    assert sc.grid == TimeGrid.from_seconds(sc.start, sc.step, sc.stop)
    from bridgelift.master.variant import variant

    assert variant(sc, step=sc.step / 2).grid.step == sc.grid.step // 2
