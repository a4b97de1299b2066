"""Ship the paper case's run (issue 26): its sampled fields, trimmed to float32 from t = -2 s
(tests/data/make_heap_medium_fields.py), its config.toml and a SOURCE.md that says how it
was made (the run's log: start, resumes, end, live particle counts; run.h5's counters),
into src/heapflow/data/heap_paper/ (or --out).

    python benchmarks/ship_paper_case.py /work/runs/paper_s1b [--out DIR] [--wall-log FILE]

``--wall-log`` (default RUNDIR/../paper_s1b.wall.txt) is the driver script's start/exit
record; the simulated time and counts come from run.h5 and log.txt.
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def log_summary(log: Path) -> dict:
    """Checkpoint lines of a run's log.txt: (time stamp, step, t, live) each."""
    rows = []
    pat = re.compile(r"^(\S+ \S+)\s+checkpoint at step (\d+) \(stage (\w+), t = (\S+) s, "
                     r"(\d+) live particles\)")
    for line in log.read_text().splitlines():
        m = pat.match(line)
        if m:
            rows.append((m[1], int(m[2]), m[3], float(m[4]), int(m[5])))
    return {"checkpoints": rows,
            "resumes": sum("resumed from the checkpoint" in ln
                           for ln in log.read_text().splitlines()),
            "steady": [ln for ln in log.read_text().splitlines() if "steady-state check" in ln]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rundir", type=Path)
    ap.add_argument("--out", type=Path, default=REPO / "src/heapflow/data/heap_paper")
    ap.add_argument("--wall-log", type=Path, default=None)
    args = ap.parse_args()
    sys.path.insert(0, str(REPO / "tests" / "data"))
    import h5py
    from make_heap_medium_fields import main as trim

    rd, out = args.rundir, args.out
    with h5py.File(rd / "run.h5", "r") as f:
        complete = bool(f.attrs.get("complete", 0))
        t_end = float(f["fields"]["t"][-1])
    if not complete:
        print(f"warning: {rd}/run.h5 is not marked complete (t_end = {t_end:.3f} s)")
    trim(str(rd), str(out), -2.0)
    shutil.copy2(rd / "config.toml", out / "config.toml")
    summ = log_summary(rd / "log.txt")
    cps = summ["checkpoints"]
    wall_log = args.wall_log or rd.parent / f"{rd.name}.wall.txt"
    wall = wall_log.read_text().strip() if wall_log.is_file() else "(no wall log)"
    live = [c[4] for c in cps if c[2] in ("q1", "main")]  # the relax has all of them live
    lo, hi = (min(live), max(live)) if live else ("?", "?")
    last = f"step {cps[-1][1]}, t = {cps[-1][3]} s" if cps else "?"
    steady = summ["steady"][-1].split("  ", 1)[-1] if summ["steady"] else "(none)"
    text = f"""# The shipped paper-case run of `heapflow demo --quick --case paper`

`run.h5` holds the window-averaged sampled fields (u and phi on 10 mm x 2 mm bins, the
surface on 5 mm bins; float32, no particles) from t = -2 s to t = {t_end:.2f} s of one real
DEM run of our engine; `config.toml` is that run's resolved configuration: the paper's
case (`examples/heap_paper.toml`, Xiao et al. Fig. 3): W = 0.69 m, T = 12 mm, d = 2 mm
+-10 %, dt = t_c/40, a lattice filled to a 28.5 deg plane (`compaction = "none"`), 3 s
at q1 = 11 cm^2/s, the step to q2 = 35 cm^2/s at t = 0 (0.2 s ramp), 10 s after it,
seed 1, static-bed skipping and the ballistic feed stream on. Made by

    cd /work/runs && bash run_paper_b.sh
    # = heapflow simulate paper_s1b.toml -o paper_s1b --threads 2 --quiet [--resume]
    python benchmarks/ship_paper_case.py /work/runs/paper_s1b

over several sittings ({summ['resumes']} resumes from its checkpoints; the driver's
start and exit lines):

```
{wall}
```

Live particles at the checkpoints after the relax: {lo} .. {hi} (last: {last}).
The log's steady-state check at t = 0: {steady}.
docs/paper_case.md compares it with the paper; `tests/test_paper_case_run.py` checks it.
`heapflow analyze` reads this folder like a full run directory.
"""
    (out / "SOURCE.md").write_text(text)
    print(f"wrote {out}: run.h5 {(out / 'run.h5').stat().st_size} bytes, config.toml, "
          "SOURCE.md")


if __name__ == "__main__":
    main()
