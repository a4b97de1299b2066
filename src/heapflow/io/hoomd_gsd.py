"""GSD files (HOOMD-blue's format, PyPI ``gsd``) of a run's snapshots, for OVITO and HOOMD.

One frame per snapshot: ``configuration.step`` and ``box`` (Lx, Ly, Lz of the heap's box,
no tilt), ``particles.position`` (double precision), ``velocity``, ``diameter``,
``typeid`` with ``types`` ``free``, ``frozen``, ``static``; the heapflow ids and the time
are in the frame's log (``particles/heapflow_id``, ``heapflow/time``).

HOOMD's box is centred on the origin, so positions are written relative to the centre of
the heap's box; the shift is in the log (``heapflow/origin``: add it to get heapflow's
coordinates, the left wall, front wall and floor at 0). A GSD box has no boundary flags:
readers take it as periodic (the heap has walls: the particles never cross it).

Needs the optional ``gsd`` package (``pip install 'heapflow[gsd]'``).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .atomic import atomic_path
from .dump import TYPE_NAMES, particle_types


def _gsd_hoomd():
    try:
        import gsd.hoomd
    except ImportError:
        raise ConfigError("--format gsd needs the gsd package: pip install 'heapflow[gsd]'") \
            from None
    return gsd.hoomd


def export_gsd(path: str | Path, snapshots: Iterable, box: np.ndarray) -> Path:
    """Write ``snapshots`` (:class:`heapflow.io.runstore.Snapshot`, in time order) in
    the box ``box`` ((3, 2) lo/hi, m) as the GSD file ``path``, atomically. Returns it."""
    hoomd = _gsd_hoomd()
    path = Path(path)
    box = np.asarray(box, dtype=float)
    lengths = box[:, 1] - box[:, 0]
    centre = box.mean(axis=1)
    types = [TYPE_NAMES[k] for k in sorted(TYPE_NAMES)]
    with atomic_path(path, suffix=".gsd.tmp") as tmp:
        with hoomd.open(str(tmp), mode="w", precision="double") as traj:
            for snap in snapshots:
                fr = hoomd.Frame()
                fr.configuration.step = max(int(snap.step), 0)
                fr.configuration.box = [*lengths.tolist(), 0.0, 0.0, 0.0]
                fr.configuration.dimensions = 3
                fr.particles.N = int(snap.ids.size)
                fr.particles.types = types
                fr.particles.typeid = (particle_types(snap) - 1).astype(np.uint32)
                fr.particles.position = snap.position - centre
                fr.particles.velocity = snap.velocity
                fr.particles.diameter = 2.0 * snap.radius
                fr.log = {"particles/heapflow_id": snap.ids.astype(np.int64),
                          "heapflow/time": np.array([float(snap.time)]),
                          "heapflow/origin": centre.copy()}
                traj.append(fr)
    return path
