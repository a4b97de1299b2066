"""The READ side of a run directory's ``run.h5`` (layout in docs/contracts.md).

The bounded-heap run (:mod:`heapflow.heap`) writes the file; analysis, video and the LAMMPS
import read it through :class:`RunFile`. Every problem with the file (not there, not
HDF5, truncated, wrong ``format``/``version``, a group or dataset missing, arrays of
inconsistent shape) raises :class:`heapflow.errors.DataFileError` with one line naming the
file and what is missing.

    with open_run("runs/demo") as run:
        run.width, run.gap, run.phi_bar
        for snap in run.iter_snapshots():      # snapshot + /static = the whole heap
            snap.time, snap.position, snap.velocity, snap.radius
        fields = run.read_fields()               # the sampled fields, or None
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataFileError
from .rundir import RunDir

FORMAT = "heapflow-run"
SUPPORTED_VERSIONS = (1,)
REQUIRED_ATTRS = ("format", "version", "width", "gap", "phi_bar")
SNAPSHOT_DATASETS = ("ids", "radius", "position", "velocity")
FIELD_DATASETS = (
    "t", "x_surface", "surface_height", "x", "z", "velocity_x", "packing_fraction",
)


@dataclass
class Snapshot:
    """Particles at one instant (SI): ``time`` (s), ``step``, ``ids (N)``, ``radius (N)``
    (m), ``position (N,3)`` (m), ``velocity (N,3)`` (m/s), ``frozen (N)`` bool, and
    ``static (N)`` bool marking particles taken from ``/static``."""

    time: float
    step: int
    ids: np.ndarray
    radius: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    frozen: np.ndarray
    static: np.ndarray
    #: The contact forces of the snapshot's step where the run stored them: ``ids_a``,
    #: ``ids_b`` (ids_a < ids_b), ``force (P,3)`` (N, on a from b); else None.
    contacts: dict | None = None

    @property
    def n(self) -> int:
        return int(self.ids.size)


@dataclass
class SampledFields:
    """The fields sampled during the run (``/fields``), SI units.

    ``surface_height (nt, nxs)`` on ``x_surface`` (5 mm bins); ``velocity_x`` and
    ``packing_fraction`` ``(nt, nx, nz)`` on ``x`` x ``z`` (10 mm x 2 mm bins); each
    averaged over ``window`` seconds (None if the file does not say).
    """

    t: np.ndarray
    x_surface: np.ndarray
    surface_height: np.ndarray
    x: np.ndarray
    z: np.ndarray
    velocity_x: np.ndarray
    packing_fraction: np.ndarray
    window: float | None = None


def run_file_path(path: str | Path) -> Path:
    """``RUNDIR/run.h5`` for a run directory, or the path itself for a file."""
    path = Path(path)
    return RunDir(path).run_file if path.is_dir() else path


def read_run_config(rundir: str | Path) -> dict:
    """The resolved ``config.toml`` of a run directory as a dict ({} if there is none)."""
    rundir = Path(rundir)
    if not rundir.is_dir():
        rundir = rundir.parent
    path = RunDir(rundir).config
    if not path.is_file():
        return {}
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DataFileError(f"{path}: not valid TOML ({exc})") from None


def _open_read(path, tries: int = 5, pause: float = 0.2):
    """run.h5 opened for reading (with h5py's default shared lock, which the writer, taking
    none, never waits for; the same flags as a user's own ``h5py.File`` in the same
    process); a file caught in the middle of one of the writer's appends is tried again a
    few times."""
    import time

    import h5py

    for k in range(tries):
        try:
            return h5py.File(path, "r")
        except OSError:
            if k == tries - 1:
                raise
            time.sleep(pause)


class RunFile:
    """A ``run.h5`` opened read-only and checked against the contract."""

    def __init__(self, path: str | Path):

        self.path = run_file_path(path)
        if not self.path.is_file():
            raise DataFileError(f"{self.path}: run file not found")
        try:
            self._h5 = _open_read(self.path)
        except OSError as exc:
            reason = str(exc).split("(")[-1].rstrip(")") if "(" in str(exc) else str(exc)
            raise DataFileError(
                f"{self.path}: not a readable HDF5 file (truncated or corrupt: {reason})"
            ) from None
        try:
            self._validate()
        except BaseException:
            self._h5.close()
            raise

    # -- context manager ---------------------------------------------------------------
    def __enter__(self) -> RunFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        try:
            self._h5.close()
        except Exception:  # pragma: no cover - closing a broken file
            pass

    # -- checks ------------------------------------------------------------------------
    def _err(self, msg: str) -> DataFileError:
        return DataFileError(f"{self.path}: {msg}")

    def _validate(self) -> None:
        a = self._h5.attrs
        try:
            missing = [k for k in REQUIRED_ATTRS if k not in a]
        except OSError as exc:
            raise self._err(f"unreadable attributes (truncated or corrupt: {exc})") from None
        if missing:
            raise self._err(f"missing file attribute(s) {', '.join(missing)}")
        fmt = a["format"]
        fmt = fmt.decode() if isinstance(fmt, bytes) else str(fmt)
        if fmt != FORMAT:
            raise self._err(f"format is {fmt!r}, expected {FORMAT!r}")
        if int(a["version"]) not in SUPPORTED_VERSIONS:
            raise self._err(
                f"unsupported version {int(a['version'])} (this heapflow reads "
                f"{', '.join(map(str, SUPPORTED_VERSIONS))})"
            )
        if "snapshots" not in self._h5 and "fields" not in self._h5:
            raise self._err("no /fields and no /snapshots group: nothing to analyze")

    # -- attributes --------------------------------------------------------------------
    def _attr(self, name: str, default=None) -> float | None:
        a = self._h5.attrs
        return float(a[name]) if name in a else default

    @property
    def width(self) -> float:
        """W, heap width (m)."""
        return self._attr("width")

    @property
    def gap(self) -> float:
        """T, gap between front and back walls (m)."""
        return self._attr("gap")

    @property
    def phi_bar(self) -> float:
        """Nominal mean packing fraction of the heap (the feed uses q T phi_bar)."""
        return self._attr("phi_bar")

    @property
    def t_change(self) -> float:
        """Time of the feed change (s); 0 when the file does not say."""
        return self._attr("t_change", 0.0)

    @property
    def attrs(self) -> dict:
        out = {}
        for k, v in self._h5.attrs.items():
            if isinstance(v, bytes):
                v = v.decode()
            elif isinstance(v, np.generic):
                v = v.item()
            out[k] = v
        return out

    # -- snapshots ---------------------------------------------------------------------
    @property
    def has_snapshots(self) -> bool:
        return "snapshots" in self._h5 and len(self._h5["snapshots"]) > 0

    def snapshot_keys(self) -> list[str]:
        """Names of the snapshot groups in time order."""
        if "snapshots" not in self._h5:
            return []
        grp = self._h5["snapshots"]
        keys = list(grp.keys())
        try:
            times = [float(grp[k].attrs["time"]) for k in keys]
        except KeyError:
            bad = next(k for k in keys if "time" not in grp[k].attrs)
            raise self._err(f"/snapshots/{bad}: missing attribute 'time'") from None
        except OSError as exc:
            raise self._err(f"/snapshots: unreadable (truncated or corrupt: {exc})") from None
        return [k for _, k in sorted(zip(times, keys, strict=True))]

    @property
    def n_snapshots(self) -> int:
        return len(self.snapshot_keys())

    def snapshot_times(self) -> np.ndarray:
        grp = self._h5["snapshots"] if "snapshots" in self._h5 else {}
        return np.array([float(grp[k].attrs["time"]) for k in self.snapshot_keys()])

    def _read_group(self, name: str, datasets: tuple[str, ...], optional=()) -> dict:
        grp = self._h5[name]
        out = {}
        for d in datasets + tuple(optional):
            if d not in grp:
                if d in optional:
                    continue
                raise self._err(f"{name}: missing dataset '{d}'")
            try:
                out[d] = grp[d][()]
            except OSError as exc:
                raise self._err(f"{name}/{d}: unreadable (truncated or corrupt: {exc})") \
                    from None
        n = out["ids"].shape[0]
        for d, v in out.items():
            want = (n, 3) if d in ("position", "velocity", "angular_velocity") else (n,)
            if v.shape != want:
                raise self._err(f"{name}/{d}: shape {v.shape}, expected {want}")
        return out

    def _static(self, time: float) -> dict | None:
        if "static" not in self._h5:
            return None
        d = self._read_group(
            "/static", SNAPSHOT_DATASETS + ("time_removed",), optional=("frozen",)
        )
        keep = d["time_removed"] <= time
        return {k: v[keep] for k, v in d.items()}

    def snapshot(self, key: str | int, include_static: bool = True) -> Snapshot:
        """One snapshot (by group name or index in time order); with ``include_static``
        the particles moved to ``/static`` before its time are appended (velocity as
        stored, normally zero), so that the result is the whole heap."""
        if isinstance(key, int | np.integer):
            keys = self.snapshot_keys()
            if not -len(keys) <= key < len(keys):
                raise self._err(f"snapshot index {key} out of range ({len(keys)} snapshots)")
            key = keys[key]
        name = f"/snapshots/{key}"
        if name not in self._h5:
            raise self._err(f"no snapshot {name}")
        grp = self._h5[name]
        if "time" not in grp.attrs:
            raise self._err(f"{name}: missing attribute 'time'")
        time = float(grp.attrs["time"])
        step = int(grp.attrs.get("step", -1))
        d = self._read_group(name, SNAPSHOT_DATASETS, optional=("frozen",))
        n = d["ids"].shape[0]
        frozen = d.get("frozen", np.zeros(n, np.uint8)).astype(bool)
        static = np.zeros(n, bool)
        parts = [d]
        if include_static:
            s = self._static(time)
            if s is not None and s["ids"].size:
                parts.append(s)
                ns = s["ids"].shape[0]
                frozen = np.concatenate([frozen, s.get("frozen", np.ones(ns)).astype(bool)])
                static = np.concatenate([static, np.ones(ns, bool)])
        cat = {k: np.concatenate([p[k] for p in parts]) for k in SNAPSHOT_DATASETS}
        contacts = None
        if "contacts" in grp:
            try:
                c = grp["contacts"]
                contacts = {"ids_a": c["ids_a"][()].astype(np.int64),
                            "ids_b": c["ids_b"][()].astype(np.int64),
                            "force": c["force"][()].astype(np.float64).reshape(-1, 3)}
            except (KeyError, OSError) as exc:
                raise self._err(f"{name}/contacts: unreadable ({exc})") from None
        return Snapshot(
            time=time, step=step, ids=cat["ids"].astype(np.int64),
            radius=cat["radius"].astype(np.float64),
            position=cat["position"].astype(np.float64),
            velocity=cat["velocity"].astype(np.float64), frozen=frozen, static=static,
            contacts=contacts,
        )

    def iter_snapshots(
        self, include_static: bool = True, t_min: float = -np.inf, t_max: float = np.inf
    ) -> Iterator[Snapshot]:
        """Snapshots in time order with ``t_min <= time <= t_max``."""
        for key, t in zip(self.snapshot_keys(), self.snapshot_times(), strict=True):
            if t_min <= t <= t_max:
                yield self.snapshot(key, include_static=include_static)

    # -- sampled fields ----------------------------------------------------------------
    @property
    def has_fields(self) -> bool:
        return "fields" in self._h5

    def read_fields(self) -> SampledFields | None:
        """The sampled ``/fields`` (checked for shape), or None when the run has none."""
        if "fields" not in self._h5:
            return None
        grp = self._h5["fields"]
        missing = [d for d in FIELD_DATASETS if d not in grp]
        if missing:
            raise self._err(f"/fields: missing dataset(s) {', '.join(missing)}")
        try:
            d = {k: np.asarray(grp[k][()], dtype=np.float64) for k in FIELD_DATASETS}
        except OSError as exc:
            raise self._err(f"/fields: unreadable (truncated or corrupt: {exc})") from None
        nt, nxs, nx, nz = d["t"].size, d["x_surface"].size, d["x"].size, d["z"].size
        want = {
            "surface_height": (nt, nxs), "velocity_x": (nt, nx, nz),
            "packing_fraction": (nt, nx, nz),
        }
        for k, shape in want.items():
            if d[k].shape != shape:
                raise self._err(f"/fields/{k}: shape {d[k].shape}, expected {shape}")
        if nt == 0:
            raise self._err("/fields: no samples (t is empty)")
        if np.any(~np.isfinite(d["t"])) or np.any(np.diff(d["t"]) <= 0):
            raise self._err("/fields/t: times must be finite and strictly increasing")
        window = float(grp.attrs["window"]) if "window" in grp.attrs else None
        return SampledFields(window=window, **d)


def open_run(path: str | Path) -> RunFile:
    """Open ``RUNDIR/run.h5`` (or a ``.h5`` path) for reading; see :class:`RunFile`."""
    return RunFile(path)
