"""Bad input never gets a traceback, faults never lose a result (issue 13).

Each test stands for a class of input or fault: bad input is exit 2 with a message naming
the file and key and nothing written; a run that fails or is interrupted keeps its rows,
ending on a whole row at the summary's t_end.
"""
import copy
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
import zipfile
from pathlib import Path

import pytest

from bridgelift import cli
from bridgelift.master import scenario
from bridgelift.master.timegrid import TimeGrid
from bridgelift.master.execution import Execution
from bridgelift.master.results import CsvRecorder, Observer
from test_scenario import GOOD as SCENARIO_GOOD
from test_scenario import write  # noqa: F401 (a fixture)
import builtin_models

ROOT = Path(__file__).resolve().parents[1]
LIFT = ROOT / "scenarios" / "tmm3m_lift.toml"

#: test_scenario's good scenario, with every optional key written out (both kinds of
#: extrapolation, the iteration settings, sub-steps).
GOOD = (SCENARIO_GOOD.replace("stop = 0.01\n", "stop = 0.01\nextrapolation = 0\niteration_tolerance = 1e-8\n"
                                                "max_iterations = 5\nacceleration = \"aitken\"\n")
        .replace('to = "hydraulics.psi_dot"\n', 'to = "hydraulics.psi_dot"\nextrapolation = 1\n')
        .replace('fmu = "{hyd}"\n', 'fmu = "{hyd}"\nsubsteps = 2\n'))

#: Values of every kind a key might wrongly hold.
WRONG = [[], {}, "", "x", 1e308, -1e308, True, 0, -1, 2**70, [[[]]], {"a": {"b": []}}, 1.5]


def _leaves(data, path=()):
    """Every key path of a parsed TOML document (tables, arrays and values)."""
    if isinstance(data, dict):
        for k, v in data.items():
            yield path + (k,)
            yield from _leaves(v, path + (k,))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield path + (i,)
            yield from _leaves(v, path + (i,))


def _replaced(data, path, value):
    data = copy.deepcopy(data)
    target = data
    for k in path[:-1]:
        target = target[k]
    target[path[-1]] = value
    return data


def _cli(args, tmp_path, **kw):
    """Run the bridgelift CLI in a subprocess; returns the CompletedProcess."""
    env = {**os.environ, "XDG_CACHE_HOME": os.environ.get("XDG_CACHE_HOME", str(tmp_path / "cache"))}
    env.update(kw.pop("env", {}))
    return subprocess.run([sys.executable, "-m", "bridgelift.cli", *args], capture_output=True,
                          text=True, env=env, timeout=kw.pop("timeout", 300), **kw)


# ----------------------------------------------------------------- tracebacks on bad input

def test_no_value_of_any_kind_in_any_key_gets_anything_but_a_scenario_error(write):
    path = write(GOOD)
    data = tomllib.loads(path.read_text())
    assert builtin_models.check(path, data)  # the unchanged scenario is good
    tried = 0
    for key_path in _leaves(data):
        for value in WRONG:
            try:
                builtin_models.check(path, _replaced(data, key_path, value))
            except scenario.ScenarioError as err:
                assert all(len(p) <= scenario.PROBLEM_LENGTH for p in err.problems)
            tried += 1
    assert tried > 400


@pytest.mark.parametrize("text, expected", [
    (GOOD.replace("step = 1e-3", "step = 1e308"), "[simulation] step: expected at most 9.223e+09 s"),
    (GOOD.replace("stop = 0.01", "stop = 1e300"), "[simulation] stop: expected at most"),
    (GOOD.replace("start = 0.0", "start = -1e300"), "[simulation] start: expected at most"),
    (GOOD.replace("time = 0.005", "time = 1e300"), "[[events]] #1 time: expected at most"),
    (GOOD.replace('algorithm = "jacobi"', "algorithm = []"), "[simulation] algorithm: expected a string, got list []"),
    (GOOD.replace("extrapolation = 0\n", "extrapolation = {}\n", 1), "[simulation] extrapolation: expected an extrapolation order 0, 1, 2, got {}"),
    (GOOD.replace('algorithm = "jacobi"', 'algorithm = "jacobi"\norder = "mechanics"'),
     "[simulation] order: expected a list naming every instance once, got str 'mechanics'"),
])
def test_values_of_the_wrong_kind_or_beyond_the_time_grid_are_named(write, text, expected):
    with pytest.raises(scenario.ScenarioError) as err:
        builtin_models.load(write(text))
    assert any(p.startswith(expected) for p in err.value.problems), err.value.problems


def test_command_line_times_beyond_the_grid_are_bad_input(write, tmp_path, capsys):
    out = tmp_path / "out"
    for option in ("--stop", "--step"):
        assert cli.main(["run", str(write(GOOD)), option, "1e300", "--out", str(out)]) == 2
        assert f"{option}: expected at most" in capsys.readouterr().err
    assert not out.exists()
    assert cli.main(["study", str(write(GOOD)), "--steps", "1e-3,1e300", "--out", str(out)]) == 2
    assert "--steps: expected at most 9.223e+09 s in magnitude" in capsys.readouterr().err
    assert not out.exists()


def test_deeply_nested_toml_is_a_scenario_error(tmp_path):
    for text in ("a = " + "[" * 600 + "]" * 600, "a = " + "{b = " * 400 + "1" + "}" * 400):
        path = tmp_path / "deep.toml"
        path.write_text(text)
        with pytest.raises(scenario.ScenarioError, match="nested too deeply"):
            builtin_models.load(path)


def test_file_names_the_os_refuses_are_problems_of_their_key(write, tmp_path):
    long = "x" * 300
    text = GOOD.replace('fmu = "{hyd}"', f'fmu = "{long}.fmu"')
    with pytest.raises(scenario.ScenarioError) as err:
        builtin_models.load(write(text))
    assert any(p.startswith("[fmus.hydraulics] fmu: ") and "too long" in p for p in err.value.problems)
    with pytest.raises(scenario.ScenarioError) as err:  # a cache folder the built-in FMUs cannot go into
        builtin_models.load(write(GOOD.replace('fmu = "{mech}"', 'fmu = "Mechanics"')), fmu_dir="/proc/bridgelift")
    assert any(p.startswith("[fmus.mechanics] fmu: the built-in Mechanics cannot be built into /proc/bridgelift")
               for p in err.value.problems), err.value.problems
    (tmp_path / "via.toml").write_text(f'ssp = "{long}.ssp"\n')
    with pytest.raises(scenario.ScenarioError, match="ssp: ") as err:
        builtin_models.load(tmp_path / "via.toml")
    assert err.value.path == tmp_path / "via.toml"


@pytest.mark.parametrize("case", ["proc", "existing file", "fmus existing file", "export-ssp into /proc",
                                  "too long", "export-ssp too long"])
def test_output_paths_that_cannot_be_written_get_one_line_and_exit_2(case, write, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    args = {"proc": ["run", str(write(GOOD)), "--out", "/proc/bridgelift-out"],
            "existing file": ["run", str(write(GOOD)), "--out", str(afile)],
            "fmus existing file": ["fmus", "--out", str(afile)],
            "export-ssp into /proc": ["export-ssp", str(write(GOOD)), "-o", "/proc/bridgelift/lift.ssp"],
            "too long": ["reference", str(write(GOOD)), "--out", str(tmp_path / ("y" * 300))],
            "export-ssp too long": ["export-ssp", str(write(GOOD)), "-o", str(tmp_path / ("y" * 300 + ".ssp"))]}[case]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert afile.read_text() == ""


def _unshare(script, tmp_path):
    """Run `script` (sh) in a private mount namespace as root of a user namespace; skip if impossible."""
    probe = subprocess.run(["unshare", "-rm", "sh", "-c", f"mount -t tmpfs -o size=16k none {tmp_path}"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs in a user namespace here: {probe.stderr.strip()}")
    return subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})


def test_a_read_only_output_folder_is_bad_input(write, tmp_path, built_fmus):
    mnt = tmp_path / "ro"
    mnt.mkdir()
    path = write(GOOD)
    r = _unshare(f"mount -t tmpfs -o ro,size=16k none {mnt} && {sys.executable} -m bridgelift.cli run "
                 f"{path} --out {mnt}/out", mnt)
    assert r.returncode == 2, r.stderr
    assert "error: --out: cannot write into" in r.stderr and "Read-only file system" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def _check_whole_rows(csv_text, t_end):
    assert csv_text.endswith("\n")
    lines = csv_text.splitlines()
    assert len({line.count(",") for line in lines}) == 1, "a row is cut"
    assert float(lines[-1].split(",")[0]) == t_end


def test_a_full_disk_during_a_run_keeps_whole_rows_and_says_so(write, tmp_path, built_fmus):
    mnt, kept = tmp_path / "small", tmp_path / "kept"
    mnt.mkdir()
    kept.mkdir()
    path = write(GOOD.replace("stop = 0.01", "stop = 2.0").replace('"mechanics.psi", ', '"mechanics.*", '))
    r = _unshare(f"mount -t tmpfs -o size=64k none {mnt} && {sys.executable} -m bridgelift.cli run {path} "
                 f"--out {mnt}/out; echo rc=$?; cp {mnt}/out/* {kept}/ 2>/dev/null; true", mnt)
    assert "rc=1" in r.stdout, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    assert "(the disk is full)" in r.stderr, r.stderr
    text = (kept / "results.csv").read_text()
    if (kept / "summary.json").is_file():  # there was room for it
        summary = json.loads((kept / "summary.json").read_text())
        assert summary["status"] == "failed" and "the disk is full" in summary["reason"]
        _check_whole_rows(text, summary["t_end"])
    else:
        assert "summary.json: not written: No space left on device (the disk is full)" in r.stderr, r.stderr
        _check_whole_rows(text, float(text.splitlines()[-1].split(",")[0]))


def test_a_file_size_limit_during_a_run_keeps_whole_rows_and_the_summary(write, tmp_path, built_fmus):
    # RLIMIT_FSIZE gives EFBIG, not ENOSPC: the same path (a row that cannot be written), with
    # room left for summary.json, which is small.
    import resource

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))  # above the FMU binaries

    path = write(GOOD.replace("stop = 0.01", "stop = 5.0"))  # about 500 B a row, 2.5 MB in all
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "bridgelift.cli", "run", str(path), "--out", str(out)],
                       capture_output=True, text=True, preexec_fn=limit, timeout=300,
                       env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "MPLBACKEND": "Agg"})
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and "File too large" in summary["reason"], summary["reason"]
    _check_whole_rows((out / "results.csv").read_text(), summary["t_end"])
    assert 0 < summary["t_end"] < 5.0


# ----------------------------------------------------------------- bad input found too late

def _rezip(src, dst, rename=lambda n: n, drop=lambda n: False, patch=None):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if drop(item.filename):
                continue
            data = zin.read(item.filename)
            if patch and item.filename == "modelDescription.xml":
                data = patch(data)
            zout.writestr(rename(item.filename), data)
    return dst


@pytest.mark.parametrize("case, expected", [
    ("no binary", "cannot run here: no binary for this platform (binaries/linux64/"),
    ("backslashes", "cannot run here: "),
    ("FMI 1.0", "cannot run here: modelDescription.xml says fmiVersion=\"1.0\"; expected FMI 2.0"),
    ("no version", "cannot run here: modelDescription.xml has no fmiVersion attribute"),
])
def test_an_fmu_that_cannot_run_here_is_bad_input(case, expected, write, tmp_path, built_fmus, capsys):
    src, dst = built_fmus["Hydraulics"], tmp_path / "H.fmu"
    if case == "no binary":
        _rezip(src, dst, drop=lambda n: n.startswith("binaries/linux64/"))
    elif case == "backslashes":
        _rezip(src, dst, rename=lambda n: n.replace("/", "\\") if n.startswith("resources/") else n)
        renamed = sum(n.startswith("resources/") for n in zipfile.ZipFile(src).namelist())
        expected += f"{renamed} archive member name(s) contain backslashes"
    elif case == "FMI 1.0":  # the unusual FMI 1.0 description that made fmpy fail on int(None)
        (tmp_path / "md.xml").write_text('<?xml version="1.0"?><fmiModelDescription fmiVersion="1.0" '
                                         'modelName="x" modelIdentifier="x" guid="{1}"><ModelVariables/>'
                                         '</fmiModelDescription>')
        with zipfile.ZipFile(dst, "w") as zf:
            zf.write(tmp_path / "md.xml", "modelDescription.xml")
    else:
        _rezip(src, dst, patch=lambda d: d.replace(b'fmiVersion="2.0"', b""))
    out = tmp_path / "out"
    assert cli.main(["run", str(write(GOOD.replace('fmu = "{hyd}"', f'fmu = "{dst}"'))), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"[fmus.hydraulics] fmu: {dst} {expected}" in err, err
    assert not out.exists()


@pytest.mark.parametrize("instance, name, value, expected", [
    ("mechanics", "m1", 0.0, "m1: expected a finite value > 0 [kg], got 0.0"),
    ("mechanics", "m2", -1000.0, "m2: expected a finite value > 0 [kg], got -1000.0"),
    ("mechanics", "J_s", -1.0, "J_s: expected a finite value > 0 [kg.m2]"),
    ("mechanics", "k2", -1e6, "k2: expected a finite value > 0 [N/m]"),
    ("mechanics", "b3", -1.0, "b3: expected a finite value >= 0 [N.s/m]"),
    ("mechanics", "rtol", -1.0, "rtol: expected a finite value > 0 [1]"),
    ("hydraulics", "atol", 0.0, "atol: expected a finite value > 0 [1]"),
    ("hydraulics", "E_o", 0.0, "E_o: expected a finite value > 0 [Pa]"),
    ("hydraulics", "f_v", -1.0, "f_v: expected a finite value >= 0 [N.s/m]"),
])
def test_physically_impossible_parameters_are_refused_before_the_run(instance, name, value, expected, write,
                                                                     tmp_path, capsys):
    text = GOOD.replace(f"[fmus.{instance}.parameters]\n", f"[fmus.{instance}.parameters]\n{name} = {value!r}\n")
    out = tmp_path / "out"
    assert cli.main(["run", str(write(text)), "--out", str(out)]) == 2
    assert f"[fmus.{instance}.parameters] {expected}" in capsys.readouterr().err
    assert not out.exists()


def test_every_impossible_parameter_is_listed(write):
    text = GOOD.replace("[fmus.mechanics.parameters]\n", "[fmus.mechanics.parameters]\nm1 = 0.0\nrtol = -1.0\nb1 = -1.0\n")
    with pytest.raises(scenario.ScenarioError) as err:
        builtin_models.load(write(text))
    assert [p.split(":")[0] for p in err.value.problems] == [
        "[fmus.mechanics.parameters] rtol", "[fmus.mechanics.parameters] m1", "[fmus.mechanics.parameters] b1"]


def test_the_fmus_refuse_impossible_parameters_themselves(built_fmus):
    # The same check runs inside the FMU when initialization ends, for masters that check nothing.
    from bridgelift.master.slave import FmuError
    from bridgelift.master.fmi2 import FmuSlave

    with FmuSlave(built_fmus["Mechanics"], "m") as slave:
        slave.setup(0.0, 1.0)
        slave.set("m1", 0.0)
        slave.enter_initialization_mode()
        with pytest.raises(FmuError, match="m1: expected a finite value > 0"):
            slave.exit_initialization_mode()


# ----------------------------------------------------------------- messages

def test_a_huge_value_is_echoed_short(write, tmp_path, capsys):
    huge = "x" * 1_000_000
    for text in (GOOD.replace('algorithm = "jacobi"', f'algorithm = "{huge}"'),
                 GOOD.replace('k3 = 1e6', f'k3 = "{huge}"'),
                 GOOD.replace('stop = 0.01', f'stop = 0.01\n{huge} = 1'),
                 GOOD.replace('variable = "hydraulics.Q1"', f'variable = "{huge}"')):
        assert cli.main(["run", str(write(text)), "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert len(err) < 2000 and "..." in err, err[:3000]
    with pytest.raises(SystemExit):  # argparse's own messages echo the argument
        cli.main(["run", str(write(GOOD)), "--algorithm", huge[:100_000]])
    err = capsys.readouterr().err
    assert len(err) < 2000 and "..." in err, err[:3000]


def test_a_toml_that_points_to_a_missing_ssp_names_itself_and_its_key(tmp_path):
    (tmp_path / "via.toml").write_text('ssp = "missing.ssp"\n')
    with pytest.raises(scenario.ScenarioError) as err:
        builtin_models.load(tmp_path / "via.toml")
    assert err.value.path == tmp_path / "via.toml"
    assert err.value.problems[0].startswith(f"ssp: file not found: {tmp_path / 'missing.ssp'}")


# ----------------------------------------------------------------- interruptions

class _InterruptAt(Observer):
    """Raises KeyboardInterrupt at communication point t: as Ctrl-C landing after the recorder."""

    def __init__(self, t):
        self.t = t

    def on_step(self, t):
        if t >= self.t:
            raise KeyboardInterrupt


def test_the_last_row_and_t_end_agree_whatever_observer_the_interrupt_lands_in(tmp_path):
    from toy_slaves import Clock

    path = tmp_path / "results.csv"
    result = Execution({"c": Clock("c", 0.0, 1.0)}, [], grid=TimeGrid.from_seconds(0.0, 0.1, 1.0),
                       observers=[CsvRecorder(path, [("c", "y")]), _InterruptAt(0.5)]).run()
    assert "interrupted" in result.reason
    _check_whole_rows(path.read_text(), result.t_end)


def _wait_for(predicate, proc, seconds=120):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.02)
    return False


def _start_run(built_fmus, tmp_path, *extra):
    env = {**os.environ, "TMPDIR": str(tmp_path / "tmp")}
    (tmp_path / "tmp").mkdir(exist_ok=True)
    return subprocess.Popen([sys.executable, "-m", "bridgelift.cli", "run", str(LIFT), "--out",
                             str(tmp_path / "out"), "--fmu-dir", str(built_fmus["Mechanics"].parent), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _rows(tmp_path):
    path = tmp_path / "out" / "results.csv"
    return path.is_file() and path.stat().st_size > 20000


@pytest.mark.parametrize("signum, name", [(signal.SIGINT, "SIGINT (Ctrl-C)"), (signal.SIGTERM, "SIGTERM")])
def test_a_signal_during_a_run_ends_it_as_interrupted_with_its_rows(signum, name, built_fmus, tmp_path):
    proc = _start_run(built_fmus, tmp_path)
    assert _wait_for(lambda: _rows(tmp_path), proc), proc.communicate()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "Traceback" not in err, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "interrupted", summary
    assert summary["reason"] == f"interrupted by the user ({name}) after t={summary['t_end']:.10g} s"
    _check_whole_rows((tmp_path / "out" / "results.csv").read_text(), summary["t_end"])
    assert list((tmp_path / "tmp").iterdir()) == []  # the FMUs were freed, their folders removed


def test_ctrl_c_before_the_run_says_nothing_ran(tmp_path):
    # A fresh FMU cache: the run first builds the FMUs, which gives time to interrupt it.
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    proc = subprocess.Popen([sys.executable, "-m", "bridgelift.cli", "run", str(LIFT), "--out",
                             str(tmp_path / "out")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)
    assert _wait_for(lambda: (tmp_path / "cache" / "bridgelift" / "fmus").is_dir(), proc), proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "before the run started: nothing ran" in err, err
    assert not (tmp_path / "out" / "summary.json").exists()


def test_ctrl_c_while_the_figures_are_drawn_keeps_the_results(built_fmus, tmp_path):
    for _ in range(3):  # the window is about a second long; try again if the signal missed it
        # A summary.json left by the attempt before would let the signal go before this run starts.
        shutil.rmtree(tmp_path / "out", ignore_errors=True)
        proc = _start_run(built_fmus, tmp_path, "--stop", "0.2")
        summary = tmp_path / "out" / "summary.json"
        assert _wait_for(summary.is_file, proc), proc.communicate()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        if proc.returncode == 0:
            continue
        assert proc.returncode == 1, err
        assert "Traceback" not in err and "the figures are incomplete: interrupted while drawing them" in err, err
        assert json.loads(summary.read_text())["status"] == "completed"
        return
    pytest.fail("the signal never arrived while the figures were drawn")


def test_folders_a_killed_run_leaves_are_removed_by_the_next(built_fmus, tmp_path):
    proc = _start_run(built_fmus, tmp_path)
    assert _wait_for(lambda: _rows(tmp_path), proc), proc.communicate()
    proc.kill()
    proc.communicate()
    left = list((tmp_path / "tmp").iterdir())
    assert len(left) == 2 and all(str(proc.pid) in p.name for p in left)
    proc = _start_run(built_fmus, tmp_path, "--stop", "0.01")
    proc.communicate(timeout=120)
    assert proc.returncode == 0
    assert list((tmp_path / "tmp").iterdir()) == []
