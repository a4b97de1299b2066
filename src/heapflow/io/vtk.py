"""VTK XML PolyData (``.vtp``) particle files and a ParaView collection (``.pvd``).

Each snapshot becomes one ``.vtp`` file: the particle centres as points (one vertex cell
each) with point data (``radius``, ``velocity`` and any other per-particle arrays); the
``.pvd`` file lists them with their times so ParaView plays the series (use the Glyph
filter, scale by ``radius``, for spheres). Arrays are stored inline as base64 ("binary"
format, little-endian, UInt32 headers). Written atomically.

The points array is named ``Points`` (ParaView's name), which OVITO's VTP reader maps to
its ``Position`` property; point data named ``id``, ``radius``, ``Velocity`` and ``type``
become OVITO's ``Particle Identifier``, ``Radius``, ``Velocity`` and ``Particle Type``.
:func:`export_vtk` writes a run's snapshots that way.
"""

from __future__ import annotations

import base64
import struct
from collections.abc import Iterable
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .atomic import atomic_write_text

_TYPES = {
    np.dtype("<f8"): "Float64", np.dtype("<f4"): "Float32", np.dtype("<i8"): "Int64",
    np.dtype("<i4"): "Int32", np.dtype("u1"): "UInt8",
}


def _b64(arr: np.ndarray) -> str:
    raw = np.ascontiguousarray(arr).tobytes()
    return base64.b64encode(struct.pack("<I", len(raw)) + raw).decode("ascii")


def _array_xml(name: str, arr: np.ndarray) -> str:
    a = np.asarray(arr)
    if a.dtype == bool:
        a = a.astype("u1")
    a = a.astype(a.dtype.newbyteorder("<"))
    if a.dtype not in _TYPES:
        a = a.astype("<f8")
    ncomp = 1 if a.ndim == 1 else a.shape[1]
    return (f'<DataArray type="{_TYPES[a.dtype]}" Name={quoteattr(name)} '
            f'NumberOfComponents="{ncomp}" format="binary">{_b64(a)}</DataArray>')


def write_vtp(path: str | Path, position: np.ndarray, point_data: dict[str, np.ndarray]):
    """One particle file: ``position`` (N,3) m and per-particle arrays (N) or (N,k)."""
    pos = np.asarray(position, dtype="<f8").reshape(-1, 3)
    n = pos.shape[0]
    conn = np.arange(n, dtype="<i8")
    offs = np.arange(1, n + 1, dtype="<i8")
    pd = "".join(_array_xml(k, v) for k, v in point_data.items())
    text = (
        '<?xml version="1.0"?>\n'
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt32">\n<PolyData>\n'
        f'<Piece NumberOfPoints="{n}" NumberOfVerts="{n}" NumberOfLines="0" '
        'NumberOfStrips="0" NumberOfPolys="0">\n'
        f"<PointData>{pd}</PointData>\n"
        f"<Points>{_array_xml('Points', pos)}</Points>\n"
        f"<Verts>{_array_xml('connectivity', conn)}{_array_xml('offsets', offs)}</Verts>\n"
        "</Piece>\n</PolyData>\n</VTKFile>\n"
    )
    atomic_write_text(path, text)
    return Path(path)


def write_pvd(path: str | Path, entries: Iterable[tuple[float, str]]):
    """A ParaView collection of (time in s, file name relative to the .pvd)."""
    rows = "".join(f'<DataSet timestep="{t!r}" part="0" file={quoteattr(f)}/>\n'
                   for t, f in entries)
    text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="1.0" '
            f'byte_order="LittleEndian">\n<Collection>\n{rows}</Collection>\n</VTKFile>\n')
    atomic_write_text(path, text)
    return Path(path)


def read_vtp_points(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read back a file written by :func:`write_vtp` (positions and point data)."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    rev = {v: k for k, v in _TYPES.items()}
    piece = root.find("PolyData/Piece")
    n = int(piece.get("NumberOfPoints"))

    def decode(el):
        raw = base64.b64decode(el.text)
        (nbytes,) = struct.unpack("<I", raw[:4])
        a = np.frombuffer(raw[4:4 + nbytes], dtype=rev[el.get("type")])
        k = int(el.get("NumberOfComponents", "1"))
        return a.reshape(n, k) if k > 1 else a

    pos = decode(piece.find("Points/DataArray"))
    data = {el.get("Name"): decode(el) for el in piece.findall("PointData/DataArray")}
    return pos, data


def export_vtk(outdir: str | Path, snapshots: Iterable) -> Path:
    """Write ``snapshots`` (:class:`heapflow.io.runstore.Snapshot`, in time order) as
    ``outdir/snapshot_NNNNNN.vtp`` with point data ``id`` (as stored), ``radius``,
    ``Velocity`` and ``type`` (1 free, 2 frozen, 3 static), and the collection
    ``outdir/run.pvd``. Returns the .pvd path."""
    from .dump import particle_types

    outdir = Path(outdir)
    entries = []
    for i, snap in enumerate(snapshots):
        name = f"snapshot_{i:06d}.vtp"
        write_vtp(outdir / name, snap.position, {
            "id": snap.ids, "radius": snap.radius, "Velocity": snap.velocity,
            "type": particle_types(snap)})
        entries.append((snap.time, name))
    return write_pvd(outdir / "run.pvd", entries)
