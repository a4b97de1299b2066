"""Write tests/data/heap_medium/run.h5: the sampled fields of a real DEM run, trimmed.

The source is ``heapflow simulate examples/heap_medium.toml -o runs/heap_medium_c`` (our
engine, seed 1: W = 0.3 m, 5 s at q1, q 11 -> 35 cm^2/s; that run's check window was 1 s,
the example's is now 2 s). Kept: the file attributes and the window-averaged ``/fields``
(u and phi on the 10 mm x 2 mm grid, the 5 mm surface bins) from T_FROM on (default
-0.5 s; the test data starts at -2 s for the steady-state check), cut above the highest
occupied z bin and stored as float32; no particles. ``heapflow analyze`` reads it like
the full run directory; copy the run's config.toml beside it.

    python tests/data/make_heap_medium_fields.py runs/heap_medium_c tests/data/heap_medium -2
"""

import sys
from pathlib import Path

import h5py
import numpy as np


def main(src: str, dst: str, t_from: float = -0.5) -> None:
    dst_dir = Path(dst)
    dst_dir.mkdir(parents=True, exist_ok=True)
    with h5py.File(Path(src) / "run.h5", "r") as fi:
        g = fi["fields"]
        t = g["t"][()]
        keep = t >= t_from
        phi = g["packing_fraction"][()][keep]
        occupied = np.nonzero((phi > 0).any(axis=(0, 1)))[0]
        nz = int(occupied[-1]) + 2 if occupied.size else phi.shape[2]
        tmp = dst_dir / ".run.h5.tmp"
        with h5py.File(tmp, "w") as fo:
            for k, v in fi.attrs.items():
                fo.attrs[k] = v
            fo.attrs["complete"] = 1
            fo.attrs["source"] = f"{src} /fields, t >= {t_from} s, z cut at {nz} bins, float32"
            go = fo.create_group("fields")
            for k, v in g.attrs.items():
                go.attrs[k] = v
            go["t"] = t[keep]
            go["x"] = g["x"][()]
            go["x_surface"] = g["x_surface"][()]
            go["z"] = g["z"][()][:nz]
            opts = {"compression": "gzip", "compression_opts": 9, "shuffle": True}
            go.create_dataset("surface_height", data=g["surface_height"][()][keep]
                              .astype(np.float32), **opts)
            for k in ("velocity_x", "packing_fraction"):
                go.create_dataset(k, data=g[k][()][keep][:, :, :nz].astype(np.float32),
                                  **opts)
        tmp.replace(dst_dir / "run.h5")
    print(dst_dir / "run.h5", (dst_dir / "run.h5").stat().st_size, "bytes")


if __name__ == "__main__":
    main(*sys.argv[1:3], *(float(a) for a in sys.argv[3:4]))
