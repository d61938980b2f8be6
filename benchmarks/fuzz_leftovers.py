"""Fuzz `bridgelift run` a little and count the folders each process leaves in its temp folder.

Issue 20: short runs of fuzzed scenario files (TOML and bare .ssd) left 8 FMU extraction
folders in one battery, an SSP with odd zip entries left 1. Every case here runs the CLI as
its own process with a private TMPDIR (and a private cache, where SSP archives are unpacked)
and counts what is left in both afterwards:

- the default scenario as TOML, SSP and bare .ssd: completed, and interrupted by SIGINT at
  a random time (before, during or after the run);
- each of the three truncated at random, or with random bytes changed;
- SSP archives with odd entries: a directory entry, a duplicated name, a name with `..`, an
  absolute name, an empty or truncated FMU, a truncated archive.

Prints the counts per kind of case; exits 1 if any case left a folder, or ended by a signal or
with a traceback after the CLI had started.

    python benchmarks/fuzz_leftovers.py [--cases 60] [--seed 1]
"""
from __future__ import annotations

import argparse
import collections
import os
import random
import signal
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # this checkout's bridgelift, not whichever is installed
SCENARIO = ROOT / "scenarios" / "tmm3m_lift.toml"


def cli(args: list[str], work: Path, sigint_after: float | None = None) -> tuple[int, str]:
    """`bridgelift ARGS` with TMPDIR work/tmp and XDG_CACHE_HOME work/cache, optionally sent
    SIGINT `sigint_after` [s] after its start: (exit code, stderr)."""
    env = dict(os.environ, TMPDIR=str(work / "tmp"), XDG_CACHE_HOME=str(work / "cache"),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "bridgelift.cli", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=work)
    if sigint_after is not None:
        try:
            proc.wait(timeout=sigint_after)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    return proc.returncode, err


def leftovers(work: Path) -> list[Path]:
    """What a run left in its private temp folder, and unpacking folders in its SSP cache."""
    left = list((work / "tmp").iterdir())
    ssp_cache = work / "cache" / "bridgelift" / "ssp"
    if ssp_cache.is_dir():
        left += [p for p in ssp_cache.iterdir() if p.name.startswith(".unpacking-")]
    return left


def mangle(data: bytes, rng: random.Random) -> bytes:
    """`data` truncated at a random point, or with a few random bytes changed."""
    if rng.random() < 0.5:
        return data[:rng.randrange(len(data))]
    data = bytearray(data)
    for _ in range(rng.randint(1, 8)):
        data[rng.randrange(len(data))] = rng.randrange(256)
    return bytes(data)


def odd_ssp(source: Path, target: Path, kind: str) -> None:
    """A copy of the SSP archive `source` at `target` with the odd entries of `kind`."""
    with zipfile.ZipFile(source) as zf:
        entries = [(i.filename, zf.read(i)) for i in zf.infolist()]
    if kind == "truncated archive":
        whole = source.read_bytes()
        target.write_bytes(whole[:len(whole) * 2 // 3])
        return
    fmus = [n for n, _ in entries if n.endswith(".fmu")]
    with zipfile.ZipFile(target, "w") as zf:
        for name, blob in entries:
            if kind == "empty fmu" and name == fmus[0]:
                blob = b""
            elif kind == "truncated fmu" and name == fmus[0]:
                blob = blob[:len(blob) // 2]
            zf.writestr(name, blob)
        if kind == "directory entry":
            zf.writestr("resources/extra/", b"")
        elif kind == "duplicate name":
            zf.writestr(fmus[0], b"not an FMU")
        elif kind == "dot-dot name":
            zf.writestr("../outside.txt", b"x")
        elif kind == "absolute name":
            zf.writestr("/abs/outside.txt", b"x")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=60, help="random cases after the fixed ones")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    rng = random.Random(args.seed)
    from bridgelift.fmus.build import ensure_built

    with tempfile.TemporaryDirectory(prefix="bridgelift-fuzz-") as tmp:
        tmp = Path(tmp)
        fmu_dir = tmp / "fmus"
        for name in ("Mechanics", "Hydraulics"):
            ensure_built(name, fmu_dir)
        toml = tmp / "lift.toml"
        toml.write_text(SCENARIO.read_text())
        ssp = tmp / "lift.ssp"
        subprocess.run([sys.executable, "-m", "bridgelift.cli", "export-ssp", str(toml),
                        "-o", str(ssp), "--fmu-dir", str(fmu_dir), "--stop", "0.05"],
                       check=True, capture_output=True, cwd=tmp,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
        ssd_dir = tmp / "ssd"
        with zipfile.ZipFile(ssp) as zf:
            zf.extractall(ssd_dir)
        sources = {"toml": toml, "ssp": ssp, "ssd": ssd_dir / "SystemStructure.ssd"}

        cases = []  # (kind, scenario file, SIGINT after [s] or None)
        for fmt, path in sources.items():
            cases.append((f"{fmt} completed", path, None))
        for kind in ("directory entry", "duplicate name", "dot-dot name", "absolute name",
                     "empty fmu", "truncated fmu", "truncated archive"):
            cases.append((f"ssp {kind}", ("odd", kind), None))
        for i in range(args.cases):
            fmt = rng.choice(sorted(sources))
            if rng.random() < 0.4:
                cases.append((f"{fmt} interrupted", sources[fmt], rng.uniform(0.3, 4.0)))
            else:
                cases.append((f"{fmt} mangled", ("mangle", fmt), None))

        counts: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
        bad = []
        for i, (kind, source, after) in enumerate(cases):
            work = tmp / f"case{i}"
            (work / "tmp").mkdir(parents=True)
            if isinstance(source, tuple) and source[0] == "odd":
                path = work / "odd.ssp"
                odd_ssp(ssp, path, source[1])
            elif isinstance(source, tuple):
                original = sources[source[1]]
                # A bare .ssd names its FMUs relative to its folder: mangle it in place there.
                folder = ssd_dir if source[1] == "ssd" else work
                path = folder / f"case{i}{original.suffix}"
                path.write_bytes(mangle(original.read_bytes(), rng))
            else:
                path = source
            code, err = cli(["run", str(path), "--stop", "0.3", "--out", str(work / "out"),
                             "--fmu-dir", str(fmu_dir)], work, after)
            left = leftovers(work)
            counts[kind][f"exit {code}"] += 1
            counts[kind]["folders left"] += len(left)
            # A Ctrl-C while Python still imports the CLI ends with Python's own traceback and
            # exit -2 before any of our code runs: counted, not a problem of ours.
            at_startup = "Traceback" in err and "in main" not in err and err.rstrip().endswith("KeyboardInterrupt")
            if at_startup:
                counts[kind]["interrupted while starting"] += 1
            if left or (("Traceback" in err or code < 0) and not at_startup):
                bad.append(f"{kind} (case {i}): exit {code}, left {[p.name for p in left]}: "
                           f"{err.strip()[-300:]}")
        for kind in sorted(counts):
            print(f"{kind}: " + ", ".join(f"{k} {n}" for k, n in sorted(counts[kind].items())))
        for line in bad[:10]:
            print("  " + line)
        total = sum(c["folders left"] for c in counts.values())
        print(f"{len(cases)} cases, folders left: {total}, cases with a problem: {len(bad)}")
        return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
