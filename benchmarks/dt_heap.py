"""The time step at heap level (issue 25): one transition run with dt = t_c/N for several N
and seeds, each analysed and fitted with the defaults; per N the mean and seed spread of
alpha_1, alpha_w, alpha_2, A, B (Deming), C, the front exponent, t_wall and the flux-slope
correlation, and each N against the reference N (first in --n) as Welch's test
(:func:`heapflow.analysis.ensemble.compare_sets`). Runs are kept in OUT/N<n>_s<seed> and
a finished one is not run again, so the script resumes where it stopped.

    nice -n 19 python benchmarks/dt_heap.py CONFIG.toml --out /tmp/dt_heap --n 40 30 20 15 \\
        --seeds 1 2 3 --threads 1
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

KEYS = ("a_1", "a_w", "a_2", "A", "B", "C", "exponent", "t_wall", "r")


def finished(rundir: Path) -> bool:
    import h5py

    try:
        with h5py.File(rundir / "run.h5", "r") as f:
            return bool(f.attrs.get("complete", 0))
    except OSError:
        return False


def make_config(base: Path, out: Path, n: int, seed: int) -> Path:
    """BASE with [run] dt = t_c/n and seed = seed (as a table at the end of the file)."""
    import tomli_w

    from heapflow.config import read_toml

    data = read_toml(base)
    tc = data.get("contact", {}).get("collision_time", 1e-4)
    if isinstance(tc, str):
        from heapflow.units import parse_quantity

        tc = parse_quantity(tc, "time")
    data.setdefault("run", {})
    data["run"]["dt"] = float(tc) / n
    data["run"]["seed"] = int(seed)
    path = out / f"N{n}_s{seed}.toml"
    path.write_text(f"# dt_heap: {base.name}, dt = t_c/{n}, seed {seed}\n" + tomli_w.dumps(data))
    return path


def measure(rundir: Path) -> dict:
    from heapflow.analysis.fits import fit_all
    from heapflow.analysis.pipeline import analyze_run

    f = fit_all(analyze_run(rundir))
    row = {k: f[k]["value"] for k in ("a_1", "a_w", "a_2", "A", "B", "C", "exponent",
                                       "t_wall") if isinstance(f.get(k), dict)}
    row["r"] = f["flux_slope"]["r"] if "flux_slope" in f else float("nan")
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", type=Path)
    ap.add_argument("--out", type=Path, default=Path("/tmp/dt_heap"))
    ap.add_argument("--n", type=int, nargs="+", default=[40, 30, 20, 15])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows: dict[int, list[dict]] = {}
    walls: dict[str, float] = {}
    for n in args.n:
        for seed in args.seeds:
            rd = args.out / f"N{n}_s{seed}"
            if not finished(rd):
                cfg = make_config(args.config, args.out, n, seed)
                t0 = time.perf_counter()
                cmd = ["heapflow", "simulate", str(cfg), "-o", str(rd), "--threads",
                       str(args.threads), "--quiet", "--overwrite"]
                res = subprocess.run(cmd, capture_output=True, text=True)
                if res.returncode != 0:
                    print(f"N{n} seed {seed}: simulate failed: {res.stderr.strip()[-300:]}")
                    continue
                walls[rd.name] = time.perf_counter() - t0
                print(f"N{n} seed {seed}: {walls[rd.name]:.1f} s", flush=True)
            try:
                rows.setdefault(n, []).append(measure(rd))
            except Exception as exc:  # a fit that fails is a row of NaN, said
                print(f"N{n} seed {seed}: analysis failed: {exc}")
                rows.setdefault(n, []).append({})
    from heapflow.analysis.ensemble import compare_sets

    ref = args.n[0]
    print(f"\nper dt = t_c/N: mean (seed sd) over {len(args.seeds)} seeds; against "
          f"t_c/{ref}: difference / pooled sd, Welch p")
    table = {}
    for n in args.n:
        cmp = compare_sets(rows.get(n, []), rows.get(ref, []), KEYS)
        table[n] = cmp
        cells = []
        for k in KEYS:
            c = cmp[k]
            cells.append(f"{k} {c['mean_a']:.4g} ({c['sd_a']:.2g})"
                         + ("" if n == ref else f" [{c['ratio']:+.2f}, p {c['p']:.2f}]"))
        print(f"N = {n}: " + "; ".join(cells))
    (args.out / "dt_heap.json").write_text(json.dumps(
        {"config": str(args.config), "n": args.n, "seeds": args.seeds, "rows":
         {str(k): v for k, v in rows.items()}, "compare": {str(k): v for k, v in
                                                             table.items()},
         "walls": walls}, indent=1, default=float))
    print(f"wrote {args.out / 'dt_heap.json'}")


if __name__ == "__main__":
    sys.exit(main())
