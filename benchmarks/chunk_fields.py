"""LAMMPS's own time-averaged fields (``fix ave/chunk``) against heapflow's binning of the
same run (issue 30).

Writes the standalone deck of the W = 10 cm heap of docs/measurement.md ("Checked on a
LAMMPS run from outside") with dumps every sampling interval (5 ms) and ``chunks.txt``
(``lammps-deck --chunks``: vx, density/mass, density/number, a block per 0.05 s window),
plus a second ``fix ave/chunk`` of a volume-weighted velocity (``vw.txt``, for the check
only), runs it with ``lmp``, and prints

* u and phi from the chunk file against heapflow's volumetric binning of the dumps over
  the same intervals (solid volume, bulk phi, u in the flowing bins, column and
  heap-total flux, and the flux with the volume-weighted chunk velocity);
* the flux-slope correlation r and the fits (A, B, the three angles) from the chunk
  fields, from the dumps averaged over each window's 10 frames, and from one dump per
  window (single instantaneous frames).

    nice -n 19 python benchmarks/chunk_fields.py --out /tmp/chunk_fields
"""

from __future__ import annotations

import argparse
import os
import subprocess
import time
from pathlib import Path

import numpy as np

CONFIG = """[geometry]
width = "10 cm"
gap = "6 mm"
feed_zone_width = "2 cm"
[feed]
kind = "step"
q1 = "11 cm^2/s"
q2 = "35 cm^2/s"
t_change = "0 s"
ramp = "0.05 s"
[contact]
collision_time = "5e-4 s"
[run]
duration = "0.5 s"
seed = 1
[preparation]
method = "packed"
angle = "27 deg"
base_height = "5 mm"
relax_time = "0.05 s"
duration = "0.4 s"
steady_window = "0.3 s"
[sampling]
window = "0.05 s"
interval = "0.005 s"
snapshot_interval = "0.01 s"
[static_bed]
enabled = false
[feeder]
drop_height = "5 cm"
"""

VOLUME_WEIGHTED = ("variable vol atom 4.0/3.0*PI*radius^3\nvariable vvx atom v_vol*vx\n"
                   "fix vw all ave/chunk {n} {r} {f} heapbins v_vol v_vvx norm none "
                   "format \" %.12g\" file vw.txt\n")


def run_deck(out: Path) -> Path:
    from heapflow.backends.lammps import build_scene
    from heapflow.backends.lammps_deck import write_deck
    from heapflow.backends.lammps_env import lmp_executable
    from heapflow.heap.run import resolve_config

    deck = out / "deck"
    if (deck / "chunks.txt").is_file() and "heapflow: run complete" in \
            (deck / "out.txt").read_text():
        print(f"reusing the run in {deck}")
        return deck
    out.mkdir(parents=True, exist_ok=True)
    (out / "heap.toml").write_text(CONFIG)
    write_deck(out / "heap.toml", deck, dump_every=0.005, chunks=True, overwrite=True)
    sc = build_scene(resolve_config(out / "heap.toml"))
    extra = VOLUME_WEIGHTED.format(n=sc.n_sample, r=sc.window_steps // sc.n_sample,
                                   f=sc.window_steps)
    text = (deck / "in.heap").read_text()
    (deck / "in.heap").write_text(text.replace("include in.feed", extra + "include in.feed"))
    t0 = time.time()
    res = subprocess.run([lmp_executable(), "-in", "in.heap", "-log", "log.lammps"], cwd=deck,
                         capture_output=True, text=True)
    (deck / "out.txt").write_text(res.stdout + res.stderr)
    if res.returncode != 0:
        raise SystemExit(f"lmp failed: {res.stdout[-2000:]}")
    print(f"LAMMPS run: {time.time() - t0:.1f} s wall, {len(list(deck.glob('dump.*')))} dumps")
    return deck


def single_frames(deck: Path, out: Path, steps_per_window: int) -> Path:
    """A folder with one dump per window (linked) and the deck's config."""
    single = out / "single"
    single.mkdir(exist_ok=True)
    (single / "config.toml").write_text((deck / "config.toml").read_text())
    for p in sorted(deck.glob("dump.*.lammpstrj")):
        step = int(p.name.split(".")[1])
        if step % steps_per_window == 0 and not (single / p.name).exists():
            os.link(p, single / p.name)
    return single


def compare_fields(deck: Path, dsc, width: float, gap: float) -> None:
    from heapflow.analysis.base import DumpFrames
    from heapflow.analysis.dumpset import chunk_windows
    from heapflow.analysis.fields import ParticleFields
    from heapflow.io.ave_chunk import read_ave_chunk

    series = DumpFrames(sorted(deck.glob("dump.*.lammpstrj"))).series
    cf = read_ave_chunk(deck / "chunks.txt")
    _, interval, origin = chunk_windows(series, cf)
    r = ParticleFields(series, width, gap, window=interval, t_origin=origin).run().results
    wi = [int(np.flatnonzero(np.isclose(r.t, t))[0]) for t in dsc.t.values]
    nz = min(r.z.size, dsc.sizes["z"])
    pc, pd = dsc.packing_fraction.values[:, :, :nz], r.packing_fraction[wi][:, :, :nz]
    uc, ud = dsc.velocity_x.values[:, :, :nz], r.velocity_x[wi][:, :, :nz]
    dz = float(dsc.z.values[1] - dsc.z.values[0])
    bulk = (pc > 0.45) & (pd > 0.45)
    flow = bulk & (np.abs(ud) > 0.01) & np.isfinite(uc)
    qc = (np.nan_to_num(uc) * pc).sum(2) * dz
    qd = (np.nan_to_num(ud) * pd).sum(2) * dz
    big = np.abs(qd) > 2e-4
    rel = np.abs(qc[big] / qd[big] - 1)
    vw = read_ave_chunk(deck / "vw.txt", norm="none")
    keep = (vw.coord1 > 0) & (vw.coord1 < width)
    dx = float(vw.coord1[1] - vw.coord1[0])
    qv = vw.values["v_vvx"][:, keep][:, :, vw.coord2 > 0].sum(2) / (dx * gap)
    qv = qv[-len(wi):]
    print(f"{len(wi)} windows of {interval:g} s, {r.frames_per_window[wi].min()}.."
          f"{r.frames_per_window[wi].max()} dump frames each (the chunk's samples)")
    print(f"solid volume per window, chunks / dumps: max |1 - ratio| "
          f"{np.abs(pc.sum((1, 2)) / pd.sum((1, 2)) - 1).max():.2e}")
    print(f"bulk phi (both > 0.45, {bulk.sum()} bins): chunks {pc[bulk].mean():.4f}, dumps "
          f"{pd[bulk].mean():.4f}, rms difference {np.sqrt(((pc - pd)[bulk] ** 2).mean()):.4f}")
    print(f"u in flowing bulk bins (|u| > 1 cm/s, {flow.sum()} bins): rms u "
          f"{np.sqrt((ud[flow] ** 2).mean()):.4f} m/s, rms difference "
          f"{np.sqrt(((uc - ud)[flow] ** 2).mean()):.4f} m/s")
    print(f"column flux (|q| > 2 cm^2/s, {big.sum()} points): |relative difference| median "
          f"{np.median(rel):.4f}, 90th percentile {np.percentile(rel, 90):.4f}, max "
          f"{rel.max():.4f}")
    tot = np.abs(qc.sum(1)[1:] / qd.sum(1)[1:] - 1)
    totv = np.abs(qv.sum(1)[1:] / qd.sum(1)[1:] - 1)
    print(f"heap-total flux per window: max |1 - ratio| {tot.max():.4f} (vx of the chunks); "
          f"{totv.max():.2e} (volume-weighted chunk velocity)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/chunk_fields"))
    args = ap.parse_args()
    from heapflow.analysis.fits import fit_all
    from heapflow.analysis.pipeline import analyze_run

    deck = run_deck(args.out)
    single = single_frames(deck, args.out, steps_per_window=4000)
    t0 = time.time()
    dsc = analyze_run(deck, source="dumps", chunks={"path": deck / "chunks.txt"})
    t1 = time.time()
    dsd = analyze_run(deck, source="dumps")
    t2 = time.time()
    dss = analyze_run(single, source="dumps")
    print(f"analysis wall: --chunks {t1 - t0:.1f} s, dumps {t2 - t1:.1f} s")
    compare_fields(deck, dsc, 0.1, 0.006)
    print("| source | frames per window | flux-slope points | r | A (m^2/s) | B (m^2/s) | "
          "alpha_1 | alpha_w | alpha_2 | phi_bar |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, ds in (("fix ave/chunk (u, phi) + dumps (h)", dsc),
                     ("dumps, averaged over the window", dsd),
                     ("dumps, one frame per window", dss)):
        f = fit_all(ds)
        fs = f["flux_slope"]
        m = fs["methods"]["deming"]
        print(f"| {name} | {ds.attrs['frames_per_window']} | {fs['n']} | {fs['r']:.3f} | "
              f"{m['A']:.4f} | {m['B']:.4f} | {f['a_1']['value']:.2f} | "
              f"{f['a_w']['value']:.2f} | {f['a_2']['value']:.2f} | "
              f"{ds.attrs['phi_bar']:.4f} |")


if __name__ == "__main__":
    main()
