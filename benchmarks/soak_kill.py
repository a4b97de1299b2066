"""Soak test of the recovery path (issue 28): the tiny heap of tests/test_scene_pin.py run
N times, each killed with SIGKILL at a random moment of its wall time and resumed (a resume
may be killed again, up to --kills times; the last resume then runs to the end), and every
finished run compared bit for bit with one uninterrupted run (the pin's digest: last
snapshot, fields, feed record, static bed).

    python benchmarks/soak_kill.py [--runs 20] [--kills 3] [--seed 1] [--out DIR]

Prints one line per run (kill times, resumes, digest equal) and a summary; exit status 1
if any run differs or fails to finish. Each run is a separate process started through the
command line, as a user would run it.
"""

from __future__ import annotations

import argparse
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_scene_pin import pin_config, run_digest  # noqa: E402

DURATION = 0.03


def simulate(config: Path, out: Path, resume: bool) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "heapflow.cli", "simulate", str(config), "-o", str(out),
           "--quiet"] + (["--resume"] if resume else [])
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--kills", type=int, default=3, help="most kills of one run")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("/tmp/heapflow-soak"))
    args = ap.parse_args()
    import tomli_w

    shutil.rmtree(args.out, ignore_errors=True)
    args.out.mkdir(parents=True)
    config = args.out / "tiny.toml"
    config.write_text(tomli_w.dumps(pin_config(DURATION)))

    t0 = time.perf_counter()
    ref = args.out / "reference"
    p = simulate(config, ref, False)
    _, err = p.communicate()
    if p.returncode != 0:
        print(f"reference run failed: {err.strip()[-500:]}")
        return 1
    wall = time.perf_counter() - t0
    digest = run_digest(ref)
    print(f"reference: {wall:.1f} s wall, digest {digest[:16]}")

    rng = random.Random(args.seed)
    bad = 0
    kills_total = 0
    for k in range(args.runs):
        out = args.out / f"run{k:02d}"
        kills = []
        resume = False
        while True:
            proc = simulate(config, out, resume)
            # the first kill inside the run's wall time, a resume's sometimes after its end
            at = rng.uniform(0.05, 0.95 if not kills else 1.1) * wall
            if len(kills) >= args.kills:
                at = None  # the last resume runs to the end
            try:
                _, err = proc.communicate(timeout=at)
                break  # finished before the kill
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGKILL)
                proc.communicate()
                kills.append(at)
                resume = (out / "config.toml").is_file() and (out / "checkpoint").is_dir() \
                    and any((out / "checkpoint").iterdir())
                if not resume:
                    shutil.rmtree(out, ignore_errors=True)  # killed before its first
                    # checkpoint: a resume refuses it, so start it again
        ok = proc.returncode == 0 and (out / "run.h5").is_file() and run_digest(out) == digest
        bad += not ok
        kills_total += len(kills)
        times = ", ".join(f"{t:.1f}" for t in kills) or "none"
        print(f"run {k:2d}: killed at {times} s; exit {proc.returncode}; "
              f"bitwise {'yes' if ok else 'NO: ' + (err or '').strip()[-300:]}")
    print(f"{args.runs - bad} of {args.runs} runs bitwise equal to the uninterrupted one "
          f"after {kills_total} SIGKILLs ({time.perf_counter() - t0:.0f} s in all)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
