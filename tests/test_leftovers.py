"""No folder is left in the temporary folder by `bridgelift run`, whatever way it ends short of
SIGKILL: completed, failed, bad input and interrupted, for a TOML scenario, an SSP archive and a
bare .ssd (issue 20). Each run is a process of its own with a private TMPDIR (and a private
cache, where SSP archives are unpacked), checked empty afterwards."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIFT = ROOT / "scenarios" / "tmm3m_lift.toml"
FLOOD = '\n[[events]]\ntime = 0.05\nvariable = "hydraulics.Q1"\nvalue = 1e300\n'


def _env(work: Path) -> dict:
    (work / "tmp").mkdir(parents=True, exist_ok=True)
    return {**os.environ, "TMPDIR": str(work / "tmp"), "XDG_CACHE_HOME": str(work / "cache"),
            "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _cli(work: Path, *args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "bridgelift.cli", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(work), cwd=work)


def _left(work: Path) -> list[str]:
    left = [p.name for p in (work / "tmp").iterdir()]
    ssp_cache = work / "cache" / "bridgelift" / "ssp"
    if ssp_cache.is_dir():
        left += [p.name for p in ssp_cache.iterdir() if p.name.startswith(".unpacking-")]
    return left


@pytest.fixture(scope="module")
def sources(built_fmus, tmp_path_factory):
    """{"toml", "ssp", "ssd"} -> (the default scenario in that form, the same with a flood
    event that makes the Hydraulics FMU fail at t = 0.05 s)."""
    folder = tmp_path_factory.mktemp("sources")
    fmu_dir = built_fmus["Mechanics"].parent
    found = {}
    for kind, text in (("ok", LIFT.read_text()), ("flood", LIFT.read_text() + FLOOD)):
        toml = folder / f"{kind}.toml"
        toml.write_text(text)
        ssp = folder / f"{kind}.ssp"
        done = subprocess.run([sys.executable, "-m", "bridgelift.cli", "export-ssp", str(toml),
                               "-o", str(ssp), "--fmu-dir", str(fmu_dir)], capture_output=True,
                              text=True, env=_env(folder / "export"), cwd=folder)
        assert done.returncode == 0, done.stderr
        with zipfile.ZipFile(ssp) as zf:
            zf.extractall(folder / kind)
        found[kind] = {"toml": toml, "ssp": ssp, "ssd": folder / kind / "SystemStructure.ssd"}
    return {fmt: (found["ok"][fmt], found["flood"][fmt]) for fmt in ("toml", "ssp", "ssd")}


@pytest.mark.parametrize("fmt", ["toml", "ssp", "ssd"])
def test_completed_failed_and_bad_input_runs_leave_no_folder(fmt, sources, built_fmus, tmp_path):
    ok, flood = sources[fmt]
    truncated = flood.parent / f"truncated-{fmt}{ok.suffix}"  # beside it: an .ssd names its FMUs relatively
    truncated.write_bytes(ok.read_bytes()[: len(ok.read_bytes()) // 2])
    fmu_dir = built_fmus["Mechanics"].parent
    for path, stop, expected in ((ok, 0.05, 0), (flood, 0.2, 1), (truncated, 0.05, 2)):
        work = tmp_path / path.stem
        proc = _cli(work, "run", path, "--stop", stop, "--out", work / "out", "--fmu-dir", fmu_dir)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == expected, (path, err)
        assert "Traceback" not in err, err
        assert _left(work) == [], (path, err)


@pytest.mark.parametrize("fmt", ["ssp", "ssd"])
def test_an_interrupted_run_leaves_no_folder(fmt, sources, built_fmus, tmp_path):
    # (A TOML run interrupted so is test_badinput's test of a signal during a run.)
    ok, _ = sources[fmt]
    out = tmp_path / "out"
    proc = _cli(tmp_path, "run", ok, "--stop", 30, "--out", out, "--fmu-dir", built_fmus["Mechanics"].parent)
    end = time.monotonic() + 120
    while not ((out / "results.csv").is_file() and len((out / "results.csv").read_bytes()) > 2000):
        assert proc.poll() is None and time.monotonic() < end, proc.communicate()
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1 and "INTERRUPTED" in err, err
    assert _left(tmp_path) == [], err
