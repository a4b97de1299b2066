"""Other people's dumps, as they really write them (issue 30): one LAMMPS run rewritten in
every variant ``heapflow analyze`` is meant to take (units, the feed side, tilted boxes,
damaged frames, column sets, namings, a chunk file), each analysed and fitted, against the
run as LAMMPS wrote it.

Input: a folder with the run's dumps and its config.toml (default: the deck of
``benchmarks/chunk_fields.py``, W = 10 cm, dumps every 5 ms, of which every
``--every``-th is used). Each variant is written to a scratch folder, analysed with
``heapflow analyze`` (the command line: its exit status and its notes), fitted, and
removed. Prints a markdown table: what the tool did and alpha_1, alpha_w, alpha_2, A, B
and the largest surface difference against the original.

    nice -n 19 python benchmarks/outside_variants.py --run /tmp/chunk_fields/deck
"""

from __future__ import annotations

import argparse
import contextlib
import gzip
import io
import shutil
import tempfile
from pathlib import Path

import numpy as np

COLS = ("id", "type", "x", "y", "z", "vx", "vy", "vz", "radius")


def load(run: Path, every: int) -> list[dict]:
    from heapflow.io.dump import iter_dump

    out = []
    for k, p in enumerate(sorted(run.glob("dump.*.lammpstrj"))):
        if k % every:
            continue
        for fr in iter_dump(p):
            d = {c: fr[c] for c in COLS}
            d.update(timestep=fr.timestep, time=fr.time, box=fr.box)
            out.append(d)
    return out


def write(folder: Path, frames, cfg: Path, name=lambda s: f"dump.{s:010d}.lammpstrj",
          one_file: str | None = None, **kw) -> Path:
    from heapflow.io.dump import write_dump

    folder.mkdir(parents=True)
    shutil.copy(cfg, folder / "config.toml")
    if one_file:
        write_dump(folder / one_file, frames, **kw)
    else:
        for fr in frames:
            write_dump(folder / name(fr["timestep"]), [fr], **kw)
    return folder


def scaled(frames, style):
    from heapflow.io.dump import UNIT_STYLES

    L, T = UNIT_STYLES[style]
    out = []
    for fr in frames:
        g = dict(fr, box=fr["box"] / L, time=fr["time"] / T)
        for c in ("x", "y", "z", "radius"):
            g[c] = fr[c] / L
        for c in ("vx", "vy", "vz"):
            g[c] = fr[c] * T / L
        out.append(g)
    return out


def tilted_text(fr, tilt, scaled_coords=True) -> str:
    """The frame in a restricted triclinic box of tilt (xy, xz, yz) over its own box."""
    (xlo, xhi), (ylo, yhi), (zlo, zhi) = fr["box"]
    xy, xz, yz = tilt
    edges = np.array([[xhi - xlo, 0, 0], [xy, yhi - ylo, 0], [xz, yz, zhi - zlo]])
    pos = np.column_stack([fr["x"], fr["y"], fr["z"]])
    bounds = [(xlo + min(0, xy, xz, xy + xz), xhi + max(0, xy, xz, xy + xz), xy),
              (ylo + min(0, yz), yhi + max(0, yz), xz), (zlo, zhi, yz)]
    c = np.linalg.solve(edges.T, (pos - [xlo, ylo, zlo]).T).T if scaled_coords else pos
    names = "xs ys zs" if scaled_coords else "x y z"
    head = [f"ITEM: TIME\n{fr['time']!r}", f"ITEM: TIMESTEP\n{fr['timestep']}",
            f"ITEM: NUMBER OF ATOMS\n{len(pos)}", "ITEM: BOX BOUNDS xy xz yz ff ff ff"]
    head += [" ".join(repr(float(v)) for v in b) for b in bounds]
    head.append(f"ITEM: ATOMS id type {names} vx vy vz radius")
    body = np.column_stack([fr["id"], fr["type"], c, fr["vx"], fr["vy"], fr["vz"],
                            fr["radius"]])
    rows = [f"{int(r[0])} {int(r[1])} " + " ".join(repr(float(v)) for v in r[2:])
            for r in body]
    return "\n".join(head + rows) + "\n"


def damaged_one_file(folder: Path, frames, cfg: Path, k: int | None) -> Path:
    """All frames in one file; frame ``k`` cut after 100 atoms with the next frame glued
    to its cut line (None: the last frame cut inside an atom line)."""
    write(folder, frames, cfg, one_file="run.dump")
    p = folder / "run.dump"
    lines = p.read_text().splitlines(keepends=True)
    starts = [i for i, ln in enumerate(lines) if ln.startswith("ITEM: TIME\n")]
    if k is None:
        cut = starts[-1] + 9 + 100
        p.write_text("".join(lines[:cut]) + lines[cut][:10])
    else:
        cut = starts[k] + 9 + 100
        p.write_text("".join(lines[:cut]) + lines[cut][:10] +
                     "".join(lines[starts[k + 1]:]))
    return folder


def analyse(folder, extra=()):
    """(exit status, stdout notes, stderr, fields, fit) of heapflow analyze + fit."""
    from heapflow.analysis.fits import fit_all
    from heapflow.cli import main
    from heapflow.io.netcdf import read_fields

    nc = Path(tempfile.mkdtemp()) / "f.nc"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["analyze", *map(str, folder if isinstance(folder, list) else [folder]),
                   "-o", str(nc), "--quiet", *extra])
    if rc != 0:
        return rc, out.getvalue(), err.getvalue().strip(), None, None
    ds = read_fields(nc)
    shutil.rmtree(nc.parent)
    return rc, out.getvalue(), err.getvalue(), ds, fit_all(ds)


def row(name, result, ref, says):
    rc, out, err, ds, fit = result
    if ds is None:
        return f"| {name} | exit {rc}: {err[:400]} | | | | | | |"
    vals = [fit["a_1"]["value"], fit["a_w"]["value"], fit["a_2"]["value"],
            fit["flux_slope"]["methods"]["deming"]["A"],
            fit["flux_slope"]["methods"]["deming"]["B"]]
    rv = None if ref is None else ref[1]
    cells = []
    for k, v in enumerate(vals):
        fmt = "{:.2f}" if k < 3 else "{:.4f}"
        d = "" if rv is None else (" ({:+.2f})" if k < 3 else " ({:+.4f})").format(v - rv[k])
        cells.append(fmt.format(v) + d)
    if ref is None:
        dh = ""
    else:
        a, b = ds["surface_height"].values, ref[0]["surface_height"].values
        n = min(a.shape[0], b.shape[0])
        same_t = np.allclose(ds.t.values[:n], ref[0].t.values[:n], atol=1e-9)
        dh = (f"{np.nanmax(np.abs(a[:n] - b[:n])) * 1e3:.2g} mm" if same_t else
              "other windows")
    words = " ".join(out.split())
    said = [s for s in says if s in words]
    return (f"| {name} | exit {rc}; {'; '.join(said) or '-'} | " + " | ".join(cells) +
            f" | {dh} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, default=Path("/tmp/chunk_fields/deck"))
    ap.add_argument("--every", type=int, default=2, help="use every N-th dump")
    ap.add_argument("--scratch", type=Path, default=Path("/tmp/outside_variants"))
    args = ap.parse_args()
    cfg = args.run / "config.toml"
    frames = load(args.run, args.every)
    W = 0.1
    shutil.rmtree(args.scratch, ignore_errors=True)
    args.scratch.mkdir(parents=True)
    notes = ["feed side: right", "atom types: 5 types pooled", "damaged dump frame(s)",
             "the record ends", "u and phi from LAMMPS fix ave/chunk"]
    orig = write(args.scratch / "orig", frames, cfg)
    res = analyse(orig)
    ref = (res[3], [res[4]["a_1"]["value"], res[4]["a_w"]["value"], res[4]["a_2"]["value"],
                    res[4]["flux_slope"]["methods"]["deming"]["A"],
                    res[4]["flux_slope"]["methods"]["deming"]["B"]])
    print(f"{len(frames)} frames of {args.run}")
    print("| variant | what heapflow analyze does | alpha_1 (deg) | alpha_w (deg) | "
          "alpha_2 (deg) | A (m^2/s) | B (m^2/s) | max abs dh |")
    print("|---|---|---|---|---|---|---|---|")
    print(row("as LAMMPS wrote it (dump.<10-digit step>.lammpstrj, units si)", res, None,
              notes))
    variants = []

    def add(name, make, extra=(), ref_extra=()):
        variants.append((name, make, extra, ref_extra))

    def gz(folder):
        for p in sorted(folder.glob("dump.*")):
            with open(p, "rb") as a, gzip.open(folder / f"d.{int(p.name.split('.')[1])}.gz",
                                               "wb") as b:
                shutil.copyfileobj(a, b)
            p.unlink()
        return folder

    add("gzipped, named d.<step>.gz", lambda f: gz(write(f, frames, cfg)))
    add("unpadded dump.<step> (name order is not time order)",
        lambda f: write(f, frames, cfg, name=lambda s: f"dump.{s}"))
    add("units cgs, ITEM: UNITS cgs", lambda f: write(f, scaled(frames, "cgs"), cfg,
                                                     units="cgs"))
    add("units cgs, no ITEM: UNITS, --units cgs",
        lambda f: write(f, scaled(frames, "cgs"), cfg), ("--units", "cgs"))
    add("units cgs, no ITEM: UNITS, nothing said", lambda f: write(f, scaled(frames, "cgs"),
                                                                  cfg))
    add("units micro, ITEM: UNITS micro", lambda f: write(f, scaled(frames, "micro"), cfg,
                                                         units="micro"))
    mirrored = [dict(fr, x=W - fr["x"], vx=-fr["vx"]) for fr in frames]
    add("fed at x = W (mirrored)", lambda f: write(f, mirrored, cfg))

    def tilted(f, sc):
        write(f, frames[:0], cfg)
        for fr in frames:
            (f / f"dump.{fr['timestep']}").write_text(tilted_text(fr, (0.003, -0.002, 0.0),
                                                                  sc))
        return f

    add("tilted box (xy 3 mm, xz -2 mm), scaled xs ys zs", lambda f: tilted(f, True))
    add("tilted box, unscaled x y z", lambda f: tilted(f, False))
    add("one file, the last frame cut (a crash)",
        lambda f: damaged_one_file(f, frames, cfg, None))
    k_prep = 2  # early in the preparation: inside the default 0.5 s reference window
    add(f"one file, frame {k_prep} cut (t = {frames[k_prep]['time']:.3g} s)",
        lambda f: damaged_one_file(f, frames, cfg, k_prep))
    add("the same, --reference-window 0.2 s (against the original with it)",
        lambda f: damaged_one_file(f, frames, cfg, k_prep), ("--reference-window", "0.2 s"),
        ("--reference-window", "0.2 s"))
    k_late = int(np.flatnonzero(np.array([fr["time"] for fr in frames]) > 0.2)[0])
    add(f"one file, frame {k_late} cut after the change (t = {frames[k_late]['time']:.3g} s)",
        lambda f: damaged_one_file(f, frames, cfg, k_late))
    add("columns x y z vx diameter (no id, type, vy, vz)",
        lambda f: write(f, [dict(fr, diameter=2 * fr["radius"]) for fr in frames], cfg,
                        columns=("x", "y", "z", "vx", "diameter")))

    def xs(fr):
        b = fr["box"]
        return dict(fr, **{c + "s": (fr[c] - b[k, 0]) / (b[k, 1] - b[k, 0])
                           for k, c in enumerate("xyz")})

    add("scaled xs ys zs, orthogonal box",
        lambda f: write(f, [xs(fr) for fr in frames], cfg,
                        columns=("id", "type", "xs", "ys", "zs", "vx", "radius")))
    refs = {(): ref}
    for name, make, extra, ref_extra in variants:
        if ref_extra not in refs:
            r = analyse(orig, ref_extra)
            refs[ref_extra] = (r[3], [r[4]["a_1"]["value"], r[4]["a_w"]["value"],
                                      r[4]["a_2"]["value"],
                                      r[4]["flux_slope"]["methods"]["deming"]["A"],
                                      r[4]["flux_slope"]["methods"]["deming"]["B"]])
            print(row(f"the original, {' '.join(ref_extra)}", r, refs[()], notes))
        folder = args.scratch / "variant"
        shutil.rmtree(folder, ignore_errors=True)
        make(folder)
        print(row(name, analyse(folder, extra), refs[ref_extra], notes), flush=True)
        shutil.rmtree(folder)
    chunks = args.run / "chunks.txt"
    if chunks.is_file():
        print(row("chunks.txt (fix ave/chunk, ave one, norm all) + the dumps",
                  analyse(orig, ("--chunks", str(chunks))), ref, notes))
        from heapflow.io.ave_chunk import read_ave_chunk

        cf = read_ave_chunk(chunks)
        running = args.scratch / "running.txt"
        lines = chunks.read_text().splitlines(keepends=True)
        head = [ln for ln in lines[:3] if ln.startswith("#")]
        out = list(head)
        k = np.arange(1, cf.timesteps.size + 1)[:, None, None]
        mean = {c: np.cumsum(v, axis=0) / k for c, v in cf.values.items()}
        ncount = np.cumsum(cf.ncount, axis=0) / k
        for b, step in enumerate(cf.timesteps):
            out.append(f"{step} {cf.coord1.size * cf.coord2.size} 0\n")
            n = 0
            for i, x in enumerate(cf.coord1):
                for j, z in enumerate(cf.coord2):
                    n += 1
                    vals = " ".join(f"{mean[c][b, i, j]:.10g}" for c in cf.values)
                    out.append(f"  {n} {x:.10g} {z:.10g} {ncount[b, i, j]:.10g} {vals}\n")
        running.write_text("".join(out))
        print(row("the same blocks as a running mean (ave running), --chunk-ave running",
                  analyse(orig, ("--chunks", str(running), "--chunk-ave", "running")),
                  ref, notes))


if __name__ == "__main__":
    main()
