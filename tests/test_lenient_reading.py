"""FMUs from other tools are read leniently (issue 19, point 1).

Each case is a copy of a vendored Reference FMU, made in the test with one defect written into
its modelDescription.xml, run through `bridgelift run` as a user would. A cosmetic defect that
fmpy's strict validation rejects runs, with one warning on the terminal and in summary.json,
and gives the results of the unchanged FMU; what makes a run impossible is refused by the
scenario check (exit 2, nothing written) with a message naming the file, the variable and what
was expected.
"""
from __future__ import annotations

import json
import re
import zipfile

import fmpy
import pytest

from bridgelift import cli
from bridgelift.master import fmucheck
from bridgelift.master.slaves import open_slave
from conftest import reference_fmu


def patched(src, dst, patch=None, drop=lambda name: False):
    """Copy FMU `src` to `dst` with its modelDescription.xml text passed through `patch`,
    and without the members `drop` names; returns dst."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if drop(item.filename):
                continue
            data = zin.read(item.filename)
            if patch is not None and item.filename == "modelDescription.xml":
                new = patch(data.decode())
                assert new != data.decode(), "the patch changed nothing"
                data = new.encode()
            zout.writestr(item, data)
    return dst


def no_unit_definitions(xml):
    return re.sub(r"\s*<UnitDefinitions>.*?</UnitDefinitions>", "", xml, flags=re.S)


def derivative_index_quirk(xml):
    # The first state derivative names h (index 2), which has no derivative attribute, instead
    # of der(h): strict validation rejects it; co-simulation never reads ModelStructure/Derivatives.
    return xml.replace('<Derivatives>\n      <Unknown index="3"', '<Derivatives>\n      <Unknown index="2"')


def undefined_display_unit(xml):
    return xml.replace('declaredType="Position"/>', 'declaredType="Position" displayUnit="mm"/>')


def scenario(tmp_path, fmu, *, record=("ball.h", "ball.v"), extra="", name="ball"):
    """A scenario file of one instance 'ball' of `fmu`, 1 s in steps of 0.01 s."""
    path = tmp_path / f"{name}.toml"
    path.write_text(f'[simulation]\nstep = 0.01\nstop = 1.0\n[fmus.ball]\nfmu = "{fmu}"\n{extra}'
                    f'[record]\nvariables = {json.dumps(list(record))}\n')
    return path


def run(path, out, capsys):
    """`bridgelift run path --out out --no-plots`: (exit code, stderr)."""
    code = cli.main(["run", str(path), "--out", str(out), "--no-plots"])
    return code, capsys.readouterr().err


@pytest.mark.parametrize("version, defect, expected", [
    (2, no_unit_definitions, 'The unit "m" of variable "h"'),
    (2, derivative_index_quirk, 'must have the attribute "derivative"'),
    (2, undefined_display_unit, 'The display unit "mm" of variable "h"'),
    # FMI 3.0's BouncingBall has a display unit of its own: fmpy 0.3.32's validation raises
    # KeyError on it once <UnitDefinitions> is gone, and is run again without it.
    (3, no_unit_definitions, 'The unit "m" of variable "h"'),
])
def test_a_cosmetic_defect_runs_with_one_warning(version, defect, expected, tmp_path, capsys):
    src = reference_fmu(version, "BouncingBall")
    fmu = patched(src, tmp_path / "BouncingBall.fmu", defect)
    with pytest.raises(Exception):  # what the strict reading of issue 19 did
        fmpy.read_model_description(str(fmu), validate=True, validate_model_structure=True)

    code, err = run(scenario(tmp_path, fmu), tmp_path / "out", capsys)
    assert code == 0, err
    warnings = [w for w in json.loads((tmp_path / "out" / "summary.json").read_text())["warnings"]
                if "strict validation" in w]
    assert len(warnings) == 1, warnings
    assert warnings[0].startswith("BouncingBall.fmu: read without strict validation: its modelDescription.xml has ")
    assert expected in warnings[0]
    assert f"warning: {warnings[0]}" in err

    code, err = run(scenario(tmp_path, src, name="original"), tmp_path / "original", capsys)
    assert code == 0 and "strict validation" not in err
    assert (tmp_path / "out" / "results.csv").read_text() == (tmp_path / "original" / "results.csv").read_text()


def test_the_warning_quotes_the_first_problems_and_counts_the_rest(tmp_path):
    fmu = patched(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu", no_unit_definitions)
    problems = fmucheck.validation_problems(fmu)
    # h, der(h), v, der(v), g and v_min use units of <UnitDefinitions>.
    assert len(problems) == 6, problems
    warning = fmucheck.validation_warning(fmu, problems)
    assert "has 6 problem(s)" in warning and warning.endswith("; and 3 more")
    assert all(p.rstrip(".") in warning for p in problems[:fmucheck.WARNING_PROBLEMS])
    assert problems[3] not in warning
    assert fmucheck.validation_problems(reference_fmu(2, "BouncingBall")) == []


def test_instantiation_reads_the_file_as_the_check_does(tmp_path):
    """The strict reading at instantiation was what refused the FMUs of issue 19."""
    fmu = patched(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu", no_unit_definitions)
    with open_slave(fmu, "ball") as slave:
        assert slave.variable("h").unit == "m" and slave.variable("g").start == -9.81  # from its declared type


def test_an_unreadable_start_value_of_a_variable_not_used_does_not_stop_the_run(tmp_path, capsys):
    fmu = patched(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu",
                  lambda xml: xml.replace('<Real start="0.1" declaredType="Velocity"/>',
                                          '<Real start="0.1 m/s" declaredType="Velocity"/>'))
    code, err = run(scenario(tmp_path, fmu), tmp_path / "out", capsys)
    assert code == 0, err
    assert "warning: BouncingBall.fmu: read without strict validation" in err and "0.1 m/s" in err


def refused(tmp_path, capsys, path):
    """Run `path`: it must be refused by the check (exit 2, no output folder); its stderr."""
    code, err = run(path, tmp_path / "out", capsys)
    assert code == 2, err
    assert not (tmp_path / "out").exists()
    return err


def test_no_binary_for_this_platform_is_refused(tmp_path, capsys):
    fmu = patched(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu",
                  drop=lambda n: n.startswith("binaries/linux64/"))
    err = refused(tmp_path, capsys, scenario(tmp_path, fmu))
    assert (f"[fmus.ball] fmu: {fmu} cannot run here: no binary for this platform "
            f"(binaries/linux64/BouncingBall.so); it has binaries for no platform") in err, err


def test_no_usable_interface_is_refused(tmp_path, capsys):
    fmu = patched(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu",
                  lambda xml: re.sub(r"\s*<(CoSimulation|ModelExchange)\b.*?</\1>", "", xml, flags=re.S))
    err = refused(tmp_path, capsys, scenario(tmp_path, fmu))
    assert (f"[fmus.ball] fmu: {fmu} is FMI 2.0 without co-simulation or model exchange; "
            f"expected FMI 2.0 or 3.0 co-simulation or model exchange") in err, err


def test_a_variable_that_does_not_exist_is_refused(tmp_path, capsys):
    fmu = patched(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu", no_unit_definitions)
    err = refused(tmp_path, capsys, scenario(tmp_path, fmu, record=("ball.hh",),
                                             extra="[fmus.ball.parameters]\ngravity = -9.81\n"))
    assert "[fmus.ball.parameters] gravity: BouncingBall.fmu has no variable 'gravity'" in err, err
    assert "[record] variables 'ball.hh': BouncingBall.fmu has no variable 'hh' (did you mean 'h'" in err, err


def test_a_variable_of_a_type_the_master_cannot_exchange_is_refused(tmp_path, capsys):
    fmu = reference_fmu(3, "Feedthrough")
    err = refused(tmp_path, capsys, scenario(tmp_path, fmu, record=("ball.Binary_output",)))
    assert ("[fmus.ball] fmu: Feedthrough.fmu: variable 'Binary_output' is of type Binary, which the master "
            "cannot read or write; expected a variable of a number, Boolean or String type") in err, err


def test_a_start_value_not_of_its_type_is_refused_where_it_is_used(tmp_path, capsys):
    fmu = patched(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu",
                  lambda xml: xml.replace('<Real start="1" reinit="true" declaredType="Position"/>',
                                          '<Real start="1 m" reinit="true" declaredType="Position"/>'))
    err = refused(tmp_path, capsys, scenario(tmp_path, fmu))
    assert ("[fmus.ball] fmu: BouncingBall.fmu: variable 'h' declares start=\"1 m\", not a value of type "
            "Real; expected a number") in err, err


def test_an_unconnected_input_with_an_unreadable_start_is_refused(tmp_path, capsys):
    fmu = patched(reference_fmu(2, "Feedthrough"), tmp_path / "Feedthrough.fmu",
                  lambda xml: re.sub(r'(name="Int32_input".*?<Integer start=")0"', r'\g<1>zero"', xml, flags=re.S))
    err = refused(tmp_path, capsys, scenario(tmp_path, fmu, record=("ball.Float64_continuous_output",)))
    assert ("[fmus.ball] fmu: Feedthrough.fmu: variable 'Int32_input' declares start=\"zero\", not a value "
            "of type Integer; expected an integer") in err, err


def test_an_fmi2_alias_set_twice_is_refused(tmp_path, capsys):
    # v gets g's value reference 5: the scenario's parameter g and start value of v would both set it.
    fmu = patched(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu",
                  lambda xml: xml.replace('name="v" valueReference="3"', 'name="v" valueReference="5"'))
    err = refused(tmp_path, capsys, scenario(tmp_path, fmu, extra="[fmus.ball.parameters]\ng = -9.0\n"
                                                                 "[fmus.ball.start]\nv = 1.0\n"))
    assert ("[fmus.ball] fmu: BouncingBall.fmu: 'g' and 'v' share value reference 5, and the scenario sets "
            "both; expected a value reference of its own for each variable the scenario uses") in err, err


def test_an_fmi3_value_reference_used_twice_is_refused(tmp_path, capsys):
    # FMI 3.0 value references are unique but for <Alias>: v_min takes h's.
    fmu = patched(reference_fmu(3, "BouncingBall"), tmp_path / "BouncingBall.fmu",
                  lambda xml: xml.replace('name="v_min" valueReference="7"', 'name="v_min" valueReference="1"'))
    err = refused(tmp_path, capsys, scenario(tmp_path, fmu, record=("ball.h", "ball.v_min")))
    assert ("[fmus.ball] fmu: BouncingBall.fmu: 'h' and 'v_min' share value reference 1, which FMI 3.0 allows "
            "an <Alias> only; expected a value reference of its own for each variable the scenario uses") in err, err


def test_an_fmi2_alias_set_through_one_name_and_read_through_another_runs(tmp_path, capsys):
    # FMI 2.0: variables of one type with one value reference are aliases of one value.
    fmu = patched(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu",
                  lambda xml: xml.replace('name="v" valueReference="3"', 'name="v" valueReference="1"'))
    code, err = run(scenario(tmp_path, fmu, extra="[fmus.ball.start]\nh = 2.0\n"), tmp_path / "out", capsys)
    assert code == 0, err
    header, *rows = (tmp_path / "out" / "results.csv").read_text().splitlines()
    assert header == "time,ball.h,ball.v" and all(r.split(",")[1] == r.split(",")[2] for r in rows)
    assert rows[0].split(",")[1] == "2.0"


def test_a_run_that_fails_at_instantiation_keeps_the_warning(tmp_path, capsys):
    # Another GUID than the binary's: BouncingBall's fmi2Instantiate refuses it.
    fmu = patched(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu",
                  lambda xml: no_unit_definitions(xml.replace('guid="{1AE5E10D', 'guid="{0AE5E10D')))
    code, err = run(scenario(tmp_path, fmu), tmp_path / "out", capsys)
    assert code == 1, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["reason"].startswith("instantiating ball: ")
    assert [w for w in summary["warnings"] if 'The unit "m" of variable "h"' in w]


def test_the_binary_checked_is_the_chosen_interfaces(tmp_path, capsys):
    # Co-simulation and Model Exchange may name different binaries; only the ME one is here.
    fmu = patched(reference_fmu(2, "BouncingBall"), tmp_path / "BouncingBall.fmu",
                  lambda xml: re.sub(r'(<CoSimulation\b[^>]*?modelIdentifier=")BouncingBall"', r'\1BouncingBallCS"',
                                     xml, count=1))
    err = refused(tmp_path, capsys, scenario(tmp_path, fmu))
    assert "cannot run here: no binary for this platform (binaries/linux64/BouncingBallCS.so)" in err, err
    me = scenario(tmp_path, fmu, extra='interface = "model-exchange"\n', name="me")
    code, err = run(me, tmp_path / "out", capsys)
    assert code == 0, err
