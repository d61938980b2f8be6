"""Timed tries of Ctrl-C (SIGINT) while `bridgelift run` draws its figures; counts the exit codes.

Issue 20 saw such a process end by the signal (exit -2) instead of exit 1, 2 times in about 12
test runs. Each try runs the default scenario for 0.2 s with a private TMPDIR and sends one
SIGINT:

- `--when figure` (the default): as soon as the first figure file exists, so the signal lands
  while the others are drawn; every try should end with exit 1 ("the figures are incomplete");
- `--when late`: a random time after summary.json exists, between 0.7 and 1.1 times the time
  an uninterrupted run takes from there to its end, so it lands at the last figures, after
  them or while the process exits; every try should end with exit 1, or 0 when the signal
  came after the command had finished (never by the signal, never with a traceback).

Prints the exit codes counted and the leftover extraction folders; exits 1 if any try ended
otherwise than the mode allows.

    python benchmarks/ctrl_c_figures.py [--tries 50] [--when figure|late]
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
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # this checkout's bridgelift, not whichever is installed
SCENARIO = ROOT / "scenarios" / "tmm3m_lift.toml"


def wait_for(predicate, proc, seconds=120.0) -> bool:
    """Poll `predicate` every 5 ms until it holds (True) or `proc` ends or `seconds` pass (False)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.005)
    return False


def one_try(work: Path, fmu_dir: Path, when: str, tail: float = 0.0) -> tuple[int, str, int, float]:
    """One run interrupted as `when` says ('figure', 'late' after about `tail` [s] or 'never'):
    (exit code, its stderr, extraction folders left, seconds from summary.json to the end)."""
    out, tmp = work / "out", work / "tmp"
    tmp.mkdir(parents=True)
    env = dict(os.environ, TMPDIR=str(tmp),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "bridgelift.cli", "run", str(SCENARIO),
                             "--stop", "0.2", "--out", str(out), "--fmu-dir", str(fmu_dir)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=work)
    t_summary = time.monotonic()
    if when == "figure":
        arrived = wait_for(lambda: any(out.glob("*.png")), proc)
    else:
        arrived = wait_for((out / "summary.json").is_file, proc)
        t_summary = time.monotonic()
        time.sleep(random.uniform(0.7, 1.1) * tail)
    if arrived and when != "never":
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err, len(list(tmp.iterdir())), time.monotonic() - t_summary


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tries", type=int, default=50)
    parser.add_argument("--when", choices=("figure", "late"), default="figure")
    args = parser.parse_args(argv)
    from bridgelift.fmus.build import ensure_built

    allowed = {1} if args.when == "figure" else {0, 1}
    codes: collections.Counter = collections.Counter()
    bad, left = [], 0
    with tempfile.TemporaryDirectory(prefix="bridgelift-ctrl-c-") as tmp:
        fmu_dir = Path(tmp) / "fmus"
        for name in ("Mechanics", "Hydraulics"):
            ensure_built(name, fmu_dir)
        tail = 0.0
        if args.when == "late":  # how long the figures and the exit take, uninterrupted
            tail = one_try(Path(tmp) / "calibrate", fmu_dir, "never")[3]
        for i in range(args.tries):
            code, err, n_left, _ = one_try(Path(tmp) / f"try{i}", fmu_dir, args.when, tail)
            codes[code] += 1
            left += n_left
            if code not in allowed or "Traceback" in err or n_left:
                bad.append(f"try {i}: exit {code}, {n_left} folders left: {err.strip()[-300:]}")
    print(f"{args.tries} tries, SIGINT {'at the first figure' if args.when == 'figure' else 'late'}: "
          + ", ".join(f"exit {c}: {n}" for c, n in sorted(codes.items()))
          + f"; extraction folders left: {left}")
    for line in bad[:5]:
        print("  " + line)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
