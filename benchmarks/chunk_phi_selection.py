"""The bulk packing fraction of LAMMPS's fix ave/chunk bins against our binning of the same
dumps, by selection (issue 30): both above 0.45, either above 0.45, and by depth under the
surface. Needs the deck of benchmarks/chunk_fields.py (default /tmp/chunk_fields/deck).

    nice -n 19 python benchmarks/chunk_phi_selection.py [DECK]
"""

import sys
from pathlib import Path

import numpy as np

from heapflow.analysis.base import DumpFrames
from heapflow.analysis.dumpset import chunk_windows
from heapflow.analysis.fields import ParticleFields
from heapflow.analysis.pipeline import analyze_run
from heapflow.io.ave_chunk import read_ave_chunk

deck = Path(sys.argv[1] if len(sys.argv) > 1 else "/tmp/chunk_fields/deck")
ds = analyze_run(deck, source="dumps", chunks={"path": deck / "chunks.txt"})
series = DumpFrames(sorted(deck.glob("dump.*.lammpstrj"))).series
cf = read_ave_chunk(deck / "chunks.txt")
t_end, interval, origin = chunk_windows(series, cf)
r = ParticleFields(series, 0.1, 0.006, window=interval, t_origin=origin).run().results
wi = [int(np.flatnonzero(np.isclose(r.t, t))[0]) for t in ds.t.values]
nz = min(r.z.size, ds.sizes["z"])
phi_c, phi_d = ds.packing_fraction.values[:, :, :nz], r.packing_fraction[wi][:, :, :nz]
both = (phi_c > 0.45) & (phi_d > 0.45)
print("both > 0.45:", both.sum(), phi_c[both].mean(), phi_d[both].mean())
# a selection independent of either estimate: by depth of the bin centre under the surface
z = ds.z.values[:nz]
h = ds.surface_height.values  # (t, x)
depth = h[:, :, None] - z[None, None, :]
x = ds.x.values
for lo, hi in ((0.005, 0.01), (0.01, 0.02), (0.02, 0.04)):
    sel = ((depth > lo) & (depth < hi) & (z[None, None, :] > 0.004)
           & (x[None, :, None] > 0.03) & (x[None, :, None] < 0.09))
    print(f"depth {lo * 100:.1f}-{hi * 100:.1f} cm: n {sel.sum()}, chunks "
          f"{phi_c[sel].mean():.4f}, ours {phi_d[sel].mean():.4f}")
either = (phi_c > 0.45) | (phi_d > 0.45)
print("either > 0.45:", either.sum(), phi_c[either].mean(), phi_d[either].mean())
print("solid volume ratio", phi_c.sum() / phi_d.sum())
