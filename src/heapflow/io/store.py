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
import gc
import io
import os
import re
import sys
from pathlib import Path

import h5py
import numpy as np

from ..errors import DataFileError, WriteError

FORMAT = "heapflow-run"
VERSION = 1
_PARTICLE_VECS = ("position", "velocity", "angular_velocity")
_RECORD_KEYS = ("ids", "radius", "frozen", *_PARTICLE_VECS)
_COMPRESS = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
#: While a run appends rows, its extendable datasets are not compressed: HDF5 rewrites an
#: uncompressed chunk in place, so a kill -9 in the middle of an append can only leave the
#: new rows half-written, never the rows before them (a compressed chunk is recompressed
#: and moved; the soak of benchmarks/soak_kill.py lost the rows of a checkpoint that way).
#: The finished run is compacted: rewritten with every dataset compressed.
_APPENDING: dict = {}
_APPEND_CHUNK = 8192  # elements per chunk of an appended dataset (64 kB of float64)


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


#: Failed run-file writes in this process (see :func:`write_failures`).
_FAILURES: list[str] = []


def _note_broken(path) -> None:
    _FAILURES.append(str(path))


def _quiet_failed_writes(previous):
    """An unraisable-exception hook that drops h5py's errors from closing the objects of a
    failed write (they repeat the write error, which is reported once) and passes
    everything else on."""
    def hook(unraisable):
        text = f"{unraisable.exc_value} {unraisable.object!r} {unraisable.err_msg}"
        if isinstance(unraisable.exc_value, OSError | RuntimeError) and "h5py" in text:
            return
        previous(unraisable)

    return hook


def write_failures() -> int:
    """How many run-file writes failed in this process. After one, HDF5 holds metadata
    it could not write and tries again when the interpreter exits (and may crash doing
    so): the console script ends with ``os._exit`` after reporting the error."""
    return len(_FAILURES)


def foreign_objects(f) -> list[str]:
    """What in an open HDF5 file reaches outside it: external links and virtual datasets
    (a crafted run.h5 could send a resume's truncation or appends into another file)."""
    found = []

    def visit(name, link):
        if isinstance(link, h5py.ExternalLink):
            found.append(f"an external link /{name} -> {link.filename}:{link.path}")
        elif isinstance(link, h5py.HardLink):
            obj = f.get(name)
            if isinstance(obj, h5py.Dataset) and obj.is_virtual:
                found.append(f"a virtual dataset /{name}")

    f.visititems_links(visit)
    return found


class RunStoreWriter:
    """Writes run.h5. ``path`` the file; use :meth:`create` for a new run."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def _open(self, mode="a"):
        if self.path.is_symlink():
            raise DataFileError(f"{self.path}: is a symbolic link; refusing to write through "
                                "it (a run directory's files must be its own)")
        try:
            # no HDF5 file lock: the run directory's own lock (.lock) keeps out a second
            # writer, and a reader's lock (h5py, xarray) must never stop the run
            f = h5py.File(self.path, mode, locking=False)
        except OSError as exc:
            raise DataFileError(f"{self.path}: cannot open run file ({exc})") from None
        if mode != "w" and not getattr(self, "_links_checked", False):
            bad = foreign_objects(f)
            if bad:
                f.close()
                raise DataFileError(f"{self.path}: holds {bad[0]}; refusing to write to a "
                                    "file whose writes could land in another file")
            self._links_checked = True
        return f

    @contextlib.contextmanager
    def _writing(self, mode="a"):
        """The open file for a write; a write error (a full disk, a quota, the file-size
        limit, an I/O error) becomes a one-line WriteError. What HDF5 prints while it drops
        the objects of a failed write repeats that error and is kept off the terminal
        (anything printed during a write that succeeds is passed on)."""
        captured = io.StringIO()
        failed = None
        try:
            with contextlib.redirect_stderr(captured):
                try:
                    with self._open(mode) as f:
                        yield f
                        f.flush()
                except DataFileError:
                    raise
                except (OSError, RuntimeError) as exc:
                    failed = (f"{self.path}: cannot write the run file ({exc}); the last "
                              "checkpoint is kept: free space, then continue with --resume")
                    _note_broken(self.path)
                    sys.unraisablehook = _quiet_failed_writes(sys.unraisablehook)
                if failed:
                    gc.collect()
        finally:
            if failed is None and captured.getvalue():
                sys.stderr.write(captured.getvalue())
        if failed:
            raise WriteError(failed) from None

    def ensure_room(self, arrays, what: str) -> None:
        """Refuse, with the one-line WriteError of a failed write, a write that cannot fit:
        its arrays' bytes (uncompressed, an upper bound) plus 64 kB of HDF5 metadata
        against the disk's free space and the file-size limit (``ulimit -f``). HDF5 2.0
        crashes (a segmentation fault, nothing on stderr) when such a write fails inside
        its flush, so the check comes before it; a disk filled by another process between
        the check and the write is not covered."""
        import resource
        import shutil

        need = sum(int(np.asarray(a).nbytes) for a in arrays) + 65536
        size = self.path.stat().st_size if self.path.exists() else 0
        room = shutil.disk_usage(self.path.parent).free
        why = "free on its disk"
        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        if soft != resource.RLIM_INFINITY and soft - size < room:
            room, why = max(soft - size, 0), "left under the file-size limit (ulimit -f)"
        if need > room:
            raise WriteError(f"{self.path}: cannot write {what} (about {need / 1e6:.2g} MB, "
                             f"{room / 1e6:.2g} MB {why}); the last checkpoint is kept: free "
                             "space, then continue with --resume")

    def sync(self) -> None:
        """Flush run.h5 to the disk (before a checkpoint that counts its rows)."""
        from .checkpoint import fsync_path

        try:
            fsync_path(self.path)
        except OSError as exc:
            raise WriteError(f"{self.path}: cannot sync the run file ({exc})") from None

    def repair(self) -> str | None:
        """Make a run file that a crash left shorter than its header says readable again
        (pad it to the stored length; the rows past the checkpoint are dropped afterwards
        by :meth:`truncate`). Returns a note of what was done, or None."""
        try:
            with h5py.File(self.path, "r", locking=False):
                return None
        except OSError as exc:
            m = re.search(r"eof = (\d+).*stored_eof = (\d+)", str(exc))
            if not m or int(m.group(2)) <= int(m.group(1)):
                raise DataFileError(f"{self.path}: unreadable run file ({exc})") from None
            eof, stored = int(m.group(1)), int(m.group(2))
        os.truncate(self.path, stored)
        with h5py.File(self.path, "r", locking=False):
            pass
        return (f"{self.path.name} was {stored - eof} bytes shorter than its header says "
                f"(an interrupted write); padded to {stored} bytes")

    # --- creation -------------------------------------------------------------------
    def create(self, attrs: dict, x_surface, x, z, window: float, interval: float,
               fields: bool = True, compress: bool = False):
        """A new file with the root attributes and empty extendable datasets (without
        ``/fields`` when ``fields`` is false: a run of snapshots only); ``compress``: the
        extendable datasets compressed (a finished run's layout, see ``_APPENDING``)."""
        kw = _COMPRESS if compress else _APPENDING
        target = 65536 if compress else _APPEND_CHUNK
        with self._writing("w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["version"] = VERSION
            for k, v in attrs.items():
                f.attrs[k] = v
            f.create_group("snapshots")
            if fields:
                self._create_fields(f, x_surface, x, z, window, interval, kw, target)
            st = f.create_group("static")
            self._particle_datasets(st, extendable=True, n=0, kw=kw, target=target)
            st.create_dataset("time_removed", shape=(0,), maxshape=(None,),
                              chunks=(target,), dtype="f8", **kw)
            fd = f.create_group("feed")
            fd.attrs["description"] = (
                "feed accounting at every sample: target and inserted solid volume (m^3)")
            for name in ("t", "target_volume", "inserted_volume", "count"):
                fd.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(4096,),
                                  dtype="i8" if name == "count" else "f8", **kw)

    @staticmethod
    def _create_fields(f, x_surface, x, z, window: float, interval: float | None,
                       kw: dict, target: int):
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
                              chunks=_chunks((0, *row), target), dtype="f8", **kw)
        _name_dimensions(fl)


    @staticmethod
    def _particle_datasets(grp, extendable: bool, n: int, data: dict | None = None,
                           kw: dict | None = None, target: int = 65536):
        spec = {"ids": ((), "i8"), "radius": ((), "f8"), "frozen": ((), "u1")}
        spec.update({k: ((3,), "f8") for k in _PARTICLE_VECS})
        filters = _COMPRESS if kw is None else kw
        for name, (row, dtype) in spec.items():
            kw = dict(dtype=dtype, **filters)
            if extendable:
                grp.create_dataset(name, shape=(n, *row), maxshape=(None, *row),
                                   chunks=_chunks((n, *row), target), **kw)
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
        self.ensure_room([v for d in (fields, static, feed) if d for v in d.values()],
                         "the rows to append")
        with self._writing() as f:
            for grp, data in (("fields", fields), ("static", static), ("feed", feed)):
                if not data:
                    continue
                for k, v in data.items():
                    self._append(f[grp][k], v)
            f.flush()

    def write_snapshot(self, index: int, time: float, step: int, particles: dict,
                       contacts: dict | None = None):
        """``/snapshots/NNNNNN`` with attrs time (s) and step, datasets ids, radius,
        position, velocity, angular_velocity, frozen; with ``contacts`` (the engine's
        particle-particle contact forces) the subgroup ``contacts`` with ids_a, ids_b
        (ids_a < ids_b) and force (P,3) (N, on a from b)."""
        self.ensure_room([*particles.values(), *(contacts or {}).values()],
                         f"snapshot {index}")
        with self._writing() as f:
            name = f"{index:06d}"
            snaps = f["snapshots"]
            if name in snaps:
                del snaps[name]
            g = snaps.create_group(name)
            g.attrs["time"] = float(time)
            g.attrs["step"] = int(step)
            self._particle_datasets(g, extendable=False, n=0, data=particles)
            if contacts is not None:
                c = g.create_group("contacts")
                c.attrs["description"] = ("particle-particle contact forces of the step: "
                                          "force (N) on ids_a from ids_b, ids_a < ids_b")
                c.create_dataset("ids_a", data=np.asarray(contacts["ids_a"], np.int64),
                                 **_COMPRESS)
                c.create_dataset("ids_b", data=np.asarray(contacts["ids_b"], np.int64),
                                 **_COMPRESS)
                c.create_dataset("force", data=np.asarray(contacts["force"], np.float64)
                                 .reshape(-1, 3), **_COMPRESS)
            f.flush()

    # --- resume ---------------------------------------------------------------------
    def counters(self) -> dict[str, int]:
        """Rows held now: fields, static, feed, snapshots."""
        with self._open("r") as f:
            def rows(key):
                return int(f[key].shape[0]) if key in f else 0

            return {"fields": rows("fields/t"), "static": rows("static/ids"),
                    "feed": rows("feed/t"), "snapshots": len(f["snapshots"])}

    def appends_compressed(self) -> bool:
        """Whether the extendable datasets are compressed (a compacted file, or one
        written before appends were left uncompressed)."""
        with self._open("r") as f:
            ds = f.get("feed/t")
            return ds is not None and ds.compression is not None

    def compact(self) -> None:
        """Rewrite the finished run's file with every dataset compressed (the same rows
        and snapshots; renamed into place, so a kill leaves the uncompressed one)."""
        self.rewrite(self.counters(), compress=True)

    def expand(self) -> None:
        """Rewrite a compacted file with its extendable datasets uncompressed again, before
        a finished run is extended (see ``_APPENDING``)."""
        self.rewrite(self.counters(), compress=False)

    def rewrite(self, counters: dict[str, int], compress: bool = False) -> None:
        """Copy the rows a checkpoint counts (``counters``) into a new run.h5 and rename it
        into place: the repair of a file whose end was lost (objects written after the
        checkpoint may be broken; only what the checkpoint counts is read), and with
        ``compress`` the compaction of a finished run."""
        from .atomic import atomic_path

        keep = int(counters["snapshots"])
        try:
            with atomic_path(self.path, suffix=".h5.tmp") as tmp, \
                    h5py.File(self.path, "r", locking=False) as src:
                fl = src.get("fields")
                new = RunStoreWriter(tmp)
                axes = [fl[k][()] if fl is not None else [] for k in ("x_surface", "x", "z")]
                new.create(dict(src.attrs), *axes,
                           fl.attrs.get("window", 0.0) if fl is not None else 0.0,
                           fl.attrs.get("sample_interval") if fl is not None else None,
                           fields=fl is not None, compress=compress)
                rows = {}
                for grp, key, names in (
                        ("fields", "fields", ("t", "surface_height", "velocity_x",
                                              "packing_fraction")),
                        ("static", "static", (*_RECORD_KEYS, "time_removed")),
                        ("feed", "feed", ("t", "target_volume", "inserted_volume",
                                          "count"))):
                    if grp in src:
                        n = int(counters[key])
                        rows[grp] = {k: src[grp][k][:n] for k in names}
                new.append(**rows)
                with h5py.File(tmp, "a") as dst:
                    for key in sorted(src["snapshots"])[:keep]:
                        src.copy(src["snapshots"][key], dst["snapshots"], name=key)
                    for name, obj in src.items():
                        if name not in dst and isinstance(obj, h5py.Group):
                            dst.create_group(name).attrs.update(obj.attrs)
        except (OSError, KeyError, RuntimeError, ValueError) as exc:
            raise DataFileError(f"{self.path}: cannot repair the run file ({exc})") from None

    def truncate(self, counters: dict[str, int]) -> str | None:
        """Drop everything written after a checkpoint that recorded ``counters``. When
        what was written after it is broken (a write that failed half-way), the file is
        rewritten with the counted rows instead; returns a note then, else None."""
        try:
            return self._truncate(counters)
        except (KeyError, RuntimeError, DataFileError) as exc:
            if "fewer rows than the checkpoint" in str(exc):
                raise
            self.rewrite(counters)
            return (f"{self.path.name} held broken objects past the checkpoint ({exc}); "
                    "rewrote it with the rows of the checkpoint")

    def _truncate(self, counters: dict[str, int]) -> str | None:
        """Drop the rows past ``counters``; returns a note of what was dropped, or None."""
        dropped = []
        with self._writing() as f:
            for grp, key in (("fields", "fields"), ("static", "static"), ("feed", "feed")):
                if grp not in f:
                    continue
                n = int(counters[key])
                extra = 0
                for ds in f[grp].values():
                    if isinstance(ds, h5py.Dataset) and ds.maxshape[0] is None:
                        if ds.shape[0] < n:
                            raise DataFileError(
                                f"{self.path}: /{grp} holds fewer rows than the checkpoint "
                                "expects; the run file does not belong to this checkpoint")
                        extra = max(extra, ds.shape[0] - n)
                        ds.resize(n, axis=0)
                if extra:
                    dropped.append(f"{extra} /{grp} rows")
            snaps = f["snapshots"]
            late = [name for name in snaps if int(name) >= int(counters["snapshots"])]
            for name in late:
                del snaps[name]
            if late:
                dropped.append(f"{len(late)} snapshot(s)")
        if not dropped:
            return None
        return (f"dropped what {self.path.name} held past the checkpoint ("
                + ", ".join(dropped) + ")")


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
