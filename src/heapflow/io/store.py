"""The WRITE side of ``RUNDIR/run.h5`` (layout in docs/contracts.md; read side:
:mod:`heapflow.io.runstore`).

Each write opens the file, appends, flushes and closes it, so the file on disk is complete
between writes. Sampled fields and static records are buffered by the run and written at
checkpoints, snapshots when they are taken. A checkpoint records how many rows of each kind
the file held (:meth:`RunStoreWriter.counters`); on resume :meth:`RunStoreWriter.truncate`
drops whatever was written after it, so a resumed run writes exactly what an uninterrupted
run writes.
"""

from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path

import h5py
import numpy as np

from ..errors import DataFileError

FORMAT = "heapflow-run"
VERSION = 1
_PARTICLE_VECS = ("position", "velocity", "angular_velocity")
_COMPRESS = {"compression": "gzip", "compression_opts": 4, "shuffle": True}


def _chunks(shape, target=65536):
    """Chunk shape for an extendable dataset of rows ``shape[1:]`` (about ``target``
    elements per chunk)."""
    row = int(np.prod(shape[1:])) if len(shape) > 1 else 1
    return (max(1, target // max(row, 1)), *shape[1:])


#: The sampled fields' dimensions and units (HDF5 dimension scales, so that xarray and
#: netCDF readers see named dimensions).
FIELD_DIMS = {"surface_height": ("t", "x_surface"), "velocity_x": ("t", "x", "z"),
              "packing_fraction": ("t", "x", "z")}
FIELD_UNITS = {"t": "s", "x_surface": "m", "x": "m", "z": "m", "surface_height": "m",
               "velocity_x": "m/s", "packing_fraction": "1"}


def _name_dimensions(fl) -> None:
    for name in ("t", "x_surface", "x", "z"):
        fl[name].make_scale(name)
    for name, dims in FIELD_DIMS.items():
        for i, dim in enumerate(dims):
            fl[name].dims[i].attach_scale(fl[dim])
    for name, unit in FIELD_UNITS.items():
        fl[name].attrs["units"] = unit


class RunStoreWriter:
    """Writes run.h5. ``path`` the file; use :meth:`create` for a new run."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def _open(self, mode="a"):
        try:
            return h5py.File(self.path, mode)
        except OSError as exc:
            raise DataFileError(f"{self.path}: cannot open run file ({exc})") from None

    @contextlib.contextmanager
    def _writing(self, mode="a"):
        """The open file for a write; a write error (a full disk, a quota, the file-size
        limit, an I/O error) becomes a one-line DataFileError."""
        try:
            with self._open(mode) as f:
                yield f
                f.flush()
        except DataFileError:
            raise
        except (OSError, RuntimeError) as exc:
            raise DataFileError(f"{self.path}: cannot write the run file ({exc}); the last "
                                "checkpoint is kept: free space, then continue with "
                                "--resume") from None

    def sync(self) -> None:
        """Flush run.h5 to the disk (before a checkpoint that counts its rows)."""
        from .checkpoint import fsync_path

        try:
            fsync_path(self.path)
        except OSError as exc:
            raise DataFileError(f"{self.path}: cannot sync the run file ({exc})") from None

    def repair(self) -> str | None:
        """Make a run file that a crash left shorter than its header says readable again
        (pad it to the stored length; the rows past the checkpoint are dropped afterwards
        by :meth:`truncate`). Returns a note of what was done, or None."""
        try:
            with h5py.File(self.path, "r"):
                return None
        except OSError as exc:
            m = re.search(r"eof = (\d+).*stored_eof = (\d+)", str(exc))
            if not m or int(m.group(2)) <= int(m.group(1)):
                raise DataFileError(f"{self.path}: unreadable run file ({exc})") from None
            eof, stored = int(m.group(1)), int(m.group(2))
        os.truncate(self.path, stored)
        with h5py.File(self.path, "r"):
            pass
        return (f"{self.path.name} was {stored - eof} bytes shorter than its header says "
                f"(an interrupted write); padded to {stored} bytes")

    # --- creation -------------------------------------------------------------------
    def create(self, attrs: dict, x_surface, x, z, window: float, interval: float,
               fields: bool = True):
        """A new file with the root attributes and empty extendable datasets (without
        ``/fields`` when ``fields`` is false: a run of snapshots only)."""
        with self._writing("w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["version"] = VERSION
            for k, v in attrs.items():
                f.attrs[k] = v
            f.create_group("snapshots")
            if fields:
                self._create_fields(f, x_surface, x, z, window, interval)
            st = f.create_group("static")
            self._particle_datasets(st, extendable=True, n=0)
            st.create_dataset("time_removed", shape=(0,), maxshape=(None,),
                              chunks=(65536,), dtype="f8", **_COMPRESS)
            fd = f.create_group("feed")
            fd.attrs["description"] = (
                "feed accounting at every sample: target and inserted solid volume (m^3)")
            for name in ("t", "target_volume", "inserted_volume", "count"):
                fd.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(4096,),
                                  dtype="i8" if name == "count" else "f8", **_COMPRESS)

    @staticmethod
    def _create_fields(f, x_surface, x, z, window: float, interval: float | None):
        nxs, nx, nz = len(x_surface), len(x), len(z)
        fl = f.create_group("fields")
        fl.attrs["window"] = float(window)
        if interval is not None:
            fl.attrs["sample_interval"] = float(interval)
        fl.attrs["units"] = "SI: m, s, m/s; packing_fraction gap-averaged solid fraction"
        fl.create_dataset("x_surface", data=np.asarray(x_surface, float))
        fl.create_dataset("x", data=np.asarray(x, float))
        fl.create_dataset("z", data=np.asarray(z, float))
        for name, row in (("t", ()), ("surface_height", (nxs,)),
                          ("velocity_x", (nx, nz)), ("packing_fraction", (nx, nz))):
            fl.create_dataset(name, shape=(0, *row), maxshape=(None, *row),
                              chunks=_chunks((0, *row)), dtype="f8", **_COMPRESS)
        _name_dimensions(fl)


    @staticmethod
    def _particle_datasets(grp, extendable: bool, n: int, data: dict | None = None):
        spec = {"ids": ((), "i8"), "radius": ((), "f8"), "frozen": ((), "u1")}
        spec.update({k: ((3,), "f8") for k in _PARTICLE_VECS})
        for name, (row, dtype) in spec.items():
            kw = dict(dtype=dtype, **_COMPRESS)
            if extendable:
                grp.create_dataset(name, shape=(n, *row), maxshape=(None, *row),
                                   chunks=_chunks((n, *row)), **kw)
            else:
                arr = np.asarray(data[name]).astype(dtype)
                if arr.shape[0] == 0:
                    grp.create_dataset(name, data=arr, dtype=dtype)
                    continue
                ch = _chunks(arr.shape)
                ch = (min(ch[0], arr.shape[0]), *ch[1:])
                grp.create_dataset(name, data=arr, chunks=ch, **kw)

    def set_attrs(self, group: str = "/", **attrs):
        with self._writing() as f:
            g = f.require_group(group)
            for k, v in attrs.items():
                g.attrs[k] = v

    # --- appending ------------------------------------------------------------------
    @staticmethod
    def _append(ds, rows):
        rows = np.asarray(rows)
        if rows.shape[0] == 0:
            return
        n = ds.shape[0]
        ds.resize(n + rows.shape[0], axis=0)
        ds[n:] = rows

    def append(self, fields: dict | None = None, static: dict | None = None,
               feed: dict | None = None):
        """Append rows: ``fields`` {t, surface_height, velocity_x, packing_fraction},
        ``static`` {ids, radius, position, velocity, angular_velocity, frozen,
        time_removed}, ``feed`` {t, target_volume, inserted_volume, count}."""
        with self._writing() as f:
            for grp, data in (("fields", fields), ("static", static), ("feed", feed)):
                if not data:
                    continue
                for k, v in data.items():
                    self._append(f[grp][k], v)
            f.flush()

    def write_snapshot(self, index: int, time: float, step: int, particles: dict):
        """``/snapshots/NNNNNN`` with attrs time (s) and step, datasets ids, radius,
        position, velocity, angular_velocity, frozen."""
        with self._writing() as f:
            name = f"{index:06d}"
            snaps = f["snapshots"]
            if name in snaps:
                del snaps[name]
            g = snaps.create_group(name)
            g.attrs["time"] = float(time)
            g.attrs["step"] = int(step)
            self._particle_datasets(g, extendable=False, n=0, data=particles)
            f.flush()

    # --- resume ---------------------------------------------------------------------
    def counters(self) -> dict[str, int]:
        """Rows held now: fields, static, feed, snapshots."""
        with self._open("r") as f:
            return {
                "fields": int(f["fields/t"].shape[0]),
                "static": int(f["static/ids"].shape[0]),
                "feed": int(f["feed/t"].shape[0]),
                "snapshots": len(f["snapshots"]),
            }

    def rewrite(self, counters: dict[str, int]) -> None:
        """Copy the rows a checkpoint counts (``counters``) into a new run.h5 and rename it
        into place: the repair of a file whose end was lost (objects written after the
        checkpoint may have broken headers; nothing the checkpoint counts is read from
        them)."""
        from .atomic import atomic_path

        keep = int(counters["snapshots"])
        try:
            with atomic_path(self.path, suffix=".h5.tmp") as tmp:
                with h5py.File(self.path, "r") as src, h5py.File(tmp, "w") as dst:
                    dst.attrs.update(src.attrs)
                    for name, obj in src.items():
                        if name == "snapshots":
                            snaps = dst.create_group("snapshots")
                            for key in sorted(obj)[:keep]:
                                src.copy(obj[key], snaps, name=key)
                        else:
                            src.copy(obj, dst, name=name)
                    for grp, key in (("fields", "fields"), ("static", "static"),
                                     ("feed", "feed")):
                        for ds in dst[grp].values() if grp in dst else ():
                            if isinstance(ds, h5py.Dataset) and ds.maxshape[0] is None:
                                ds.resize(min(ds.shape[0], int(counters[key])), axis=0)
        except (OSError, KeyError, RuntimeError) as exc:
            raise DataFileError(f"{self.path}: cannot repair the run file ({exc})") from None

    def truncate(self, counters: dict[str, int]):
        """Drop everything written after a checkpoint that recorded ``counters``."""
        with self._writing() as f:
            for grp, key in (("fields", "fields"), ("static", "static"), ("feed", "feed")):
                n = int(counters[key])
                for ds in f[grp].values():
                    if isinstance(ds, h5py.Dataset) and ds.maxshape[0] is None:
                        if ds.shape[0] < n:
                            raise DataFileError(
                                f"{self.path}: /{grp} holds fewer rows than the checkpoint "
                                "expects; the run file does not belong to this checkpoint")
                        ds.resize(n, axis=0)
            snaps = f["snapshots"]
            for name in list(snaps.keys()):
                if int(name) >= int(counters["snapshots"]):
                    del snaps[name]
            f.flush()


def append_buffered(store: RunStoreWriter, fields_rows: list, feed_rows: list,
                    static_rows: list) -> None:
    """Write a run's buffered rows to ``store``: ``fields_rows`` of (t, surface_height,
    velocity_x, packing_fraction), ``feed_rows`` of (t, target_volume, inserted_volume,
    count), ``static_rows`` of particle-record dicts (concatenated per key). Nothing is
    written when all three are empty."""
    fields = feed = static = None
    if fields_rows:
        fields = {"t": np.array([r[0] for r in fields_rows]),
                  "surface_height": np.stack([r[1] for r in fields_rows]),
                  "velocity_x": np.stack([r[2] for r in fields_rows]),
                  "packing_fraction": np.stack([r[3] for r in fields_rows])}
    if feed_rows:
        arr = np.array(feed_rows)
        feed = {"t": arr[:, 0], "target_volume": arr[:, 1], "inserted_volume": arr[:, 2],
                "count": arr[:, 3].astype(np.int64)}
    if static_rows:
        static = {k: np.concatenate([r[k] for r in static_rows]) for k in static_rows[0]}
    if fields or feed or static:
        store.append(fields=fields, static=static, feed=feed)
