"""LAMMPS dumps from anywhere as one time series: finding them, ordering, checking.

``heapflow analyze PATH...`` takes run directories, dump files, globs and folders. A
dump is recognised by its content (the first line is ``ITEM: TIMESTEP``, ``ITEM: TIME`` or
``ITEM: UNITS``), not by its name, so that ``d.*.gz``, ``dump.*``, ``*.lammpstrj`` and
``run.dump`` are all found. The frames of all files of one run are ordered by the time
read from each frame: ``ITEM: TIME`` when every frame has one, else the TIMESTEP (file
names and their zero padding play no part). Two frames at the same time are refused,
intervals much longer than the usual one are reported as gaps, and a time axis that does
not increase is an error wherever it turns up (:func:`heapflow.analysis.base.require_increasing`).
"""

from __future__ import annotations

import glob as _glob
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataFileError, HeapflowError
from ..io.dump import (
    DamagedFrame,
    FrameHeader,
    iter_dump,
    looks_like_dump,
    scan_dump,
    unit_scales,
)
from ..io.rundir import CONFIG_FILE, LOG_FILE, RUN_FILE, RunDir
from .base import Frame, FrameSource

#: Files of a run directory that are never dumps.
_NOT_DUMPS = {RUN_FILE, CONFIG_FILE, LOG_FILE, "log.lammps"}
#: An interval this many times the median one is a gap.
GAP_FACTOR = 1.5


@dataclass
class RunInput:
    """One run among the inputs of ``heapflow analyze``: a run directory (``kind =
    "store"``: its run.h5) or a set of dump files (``kind = "dumps"``); ``config_dir`` is
    where its config.toml is looked for, ``label`` how the output names it."""

    kind: str
    path: Path
    dumps: list[Path] = field(default_factory=list)
    config_dir: Path | None = None
    label: str = ""


def _is_glob(text: str) -> bool:
    return any(c in text for c in "*?[")


def dumps_in(folder: Path) -> list[Path]:
    """The dump files directly in ``folder`` (by content, any name), then, if there are
    none, those in ``folder/lammps`` (a heapflow LAMMPS run). Sorted by name (the frames
    are ordered by time later)."""
    for d in (folder, folder / "lammps"):
        if d.is_dir():
            found = sorted(p for p in d.iterdir()
                           if p.name not in _NOT_DUMPS and looks_like_dump(p))
            if found:
                return found
    return []


def _config_dir(folder: Path) -> Path:
    """Where the config of dumps in ``folder`` lives: the folder, else its parent when
    that is a heapflow run directory (dumps in RUNDIR/lammps)."""
    if RunDir(folder).config.is_file():
        return folder
    parent = folder.parent
    if RunDir(parent).config.is_file() and RunDir(parent).run_file.is_file():
        return parent
    return folder


def resolve_inputs(paths: Sequence[str | Path], source: str = "auto") -> list[RunInput]:
    """Group ``paths`` into runs. A directory with run.h5 is a run directory (with
    ``source="dumps"``: its dumps, in it or in ``lammps/``); any other directory is one
    run of the dumps in it; dump files and globs given loose together make one run. A
    path that is none of these is a one-line error."""
    runs: list[RunInput] = []
    loose: list[Path] = []
    for raw in paths:
        text = str(raw)
        p = Path(text)
        if p.is_dir():
            if RunDir(p).run_file.is_file() and source != "dumps":
                runs.append(RunInput("store", p, config_dir=p, label=str(p)))
                continue
            found = dumps_in(p)
            if not found:
                raise DataFileError(f"{p}: no run.h5 and no LAMMPS dump files (files "
                                    "starting 'ITEM: TIMESTEP') in this folder")
            runs.append(RunInput("dumps", p, found, _config_dir(found[0].parent), str(p)))
        elif p.is_file():
            if p.name == RUN_FILE:
                runs.append(RunInput("store", p.parent, config_dir=p.parent,
                                     label=str(p.parent)))
            elif looks_like_dump(p):
                loose.append(p)
            else:
                raise DataFileError(f"{p}: not a LAMMPS dump (its first line is not "
                                    "'ITEM: TIMESTEP') and not a run directory")
        elif _is_glob(text):
            hits = sorted(Path(h) for h in _glob.glob(text) if Path(h).is_file())
            dumps = [h for h in hits if looks_like_dump(h)]
            if not dumps:
                raise DataFileError(f"{text}: matches {len(hits)} file(s), none of them a "
                                    "LAMMPS dump")
            loose.extend(dumps)
        else:
            raise DataFileError(f"{p}: no such file or directory")
    if loose:
        uniq = sorted(set(loose))
        folder = uniq[0].parent
        runs.append(RunInput("dumps", folder, uniq, _config_dir(folder),
                             f"{len(uniq)} dump file(s) in {folder}"))
    return runs


def dump_units(headers: Sequence[FrameHeader], given: str | None) -> tuple[str, str]:
    """(style, where it came from) of a set of frames: their ``ITEM: UNITS`` (all the
    same), or ``given`` (``--units``) for frames without it, or si. A ``given`` style
    that contradicts the files' is a one-line error."""
    said = {h.units for h in headers if h.units is not None}
    if len(said) > 1:
        raise DataFileError(f"the dumps say different units ({', '.join(sorted(said))}); "
                            "analyse them separately")
    if said:
        style = said.pop()
        if given is not None and given.strip().lower() != style:
            raise DataFileError(f"--units {given}: the dumps say ITEM: UNITS {style}; leave "
                                "--units out")
        return style, "ITEM: UNITS"
    if given is not None:
        unit_scales(given)  # a known style, or one line
        return given.strip().lower(), "--units"
    return "si", "no ITEM: UNITS and no --units: si assumed"


def frame_times(headers: Sequence[FrameHeader], dt: float | None) -> tuple[np.ndarray, str]:
    """Times (s, on the run's clock) of the frames and how they were found: their
    ``ITEM: TIME`` when every frame has one, else timestep * ``dt``."""
    if headers and all(h.time is not None for h in headers):
        return np.array([h.time for h in headers], float), "ITEM: TIME"
    if dt is None:
        h = next(h for h in headers if h.time is None)
        raise HeapflowError(f"{h.path}: timestep {h.timestep} has no 'ITEM: TIME'; give the "
                            "time step (--dt) to turn timesteps into times")
    return np.array([h.timestep * dt for h in headers], float), f"TIMESTEP x dt ({dt:g} s)"


def frame_gaps(t: np.ndarray, factor: float = GAP_FACTOR) -> list[dict]:
    """Intervals between consecutive (sorted) frame times longer than ``factor`` times
    the median interval: ``{"t_before", "t_after", "missing"}`` (missing: frames the
    usual interval would have put there)."""
    if t.size < 3:
        return []
    d = np.diff(t)
    typical = float(np.median(d))
    out = []
    for i in np.flatnonzero(d > factor * typical):
        out.append({"t_before": float(t[i]), "t_after": float(t[i + 1]),
                    "missing": int(round(d[i] / typical)) - 1})
    return out


class DumpSeries(FrameSource):
    """The frames of a set of dump files in time order (see the module docstring).

    ``dt``: the time step for frames without ``ITEM: TIME``; ``t_change`` (s) is
    subtracted from every time so that t = 0 is the feed change. Raises DataFileError on
    two frames at the same time (naming both files). ``times`` (run clock), ``interval``
    (the median interval, s), ``gaps`` (:func:`frame_gaps`) and ``time_source`` describe
    the series; :meth:`summary` says it in one line."""

    def __init__(self, paths: Sequence[str | Path], dt: float | None = None,
                 t_change: float = 0.0, units: str | None = None):
        self.paths = [Path(p) for p in paths]
        if not self.paths:
            raise DataFileError("no LAMMPS dump files given")
        self.t_change = float(t_change)
        #: frames that are not whole (a crashed run's cut last frame, a garbled one), left
        #: out; :meth:`damage_note` says which, :meth:`check_damage` refuses the harmful
        self.damaged: list[DamagedFrame] = []
        headers = [h for p in self.paths for h in scan_dump(p, damaged=self.damaged)]
        self._file_steps: dict = {}  # file -> the timesteps of its whole frames, in order
        for h in headers:
            self._file_steps.setdefault(h.path, []).append(h.timestep)
        if not headers:
            d = self.damaged[0]
            raise DataFileError(f"{d.path}: line {d.line}: no whole frame in "
                                f"{len(self.paths)} dump file(s) (first: {d.what})")
        self.units, self.units_source = dump_units(headers, units)
        self.length_scale, self.time_scale = unit_scales(self.units)
        t, self.time_source = frame_times(headers, dt)
        if self.time_source == "ITEM: TIME":
            t = t * self.time_scale
        self.mirror_width: float | None = None  # set: x -> W - x, vx -> -vx (feed at W)
        key = t if self.time_source == "ITEM: TIME" else np.array([h.timestep
                                                                  for h in headers])
        order = np.argsort(key, kind="stable")
        ks = key[order]
        same = np.flatnonzero(np.diff(ks) == 0)
        if same.size:
            a, b = headers[order[same[0]]], headers[order[same[0] + 1]]
            raise DataFileError(
                f"duplicate frames: timestep {a.timestep} (t = {t[order[same[0]]]:g} s) is "
                f"in {a.path} (frame {a.index + 1}) and in {b.path} (frame {b.index + 1}); "
                "remove one copy")
        self.headers = [headers[i] for i in order]
        self.times = t[order]
        self._dt = dt
        self.type_counts: dict[int, int] = {}  # atom types of the last frame read
        self.interval = float(np.median(np.diff(self.times))) if t.size > 1 else float("nan")
        self.gaps = frame_gaps(self.times)

    def __len__(self) -> int:
        return len(self.headers)

    def summary(self) -> str:
        """One line: files, frames, time range, interval, gaps."""
        s = (f"{len(self)} frame(s) from {len(self.paths)} file(s), ordered by "
             f"{self.time_source}, t = {self.times[0] - self.t_change:.4g} .. "
             f"{self.times[-1] - self.t_change:.4g} s")
        if np.isfinite(self.interval):
            s += f", every {self.interval:.3g} s"
        if self.gaps:
            missing = sum(g["missing"] for g in self.gaps)
            first = self.gaps[0]
            s += (f"; {len(self.gaps)} gap(s), about {missing} frame(s) missing (first "
                  f"after t = {first['t_before'] - self.t_change:.4g} s)")
        else:
            s += "; no gaps"
        return s

    def _damage_times(self) -> list[tuple[DamagedFrame, float, float]]:
        """Each damaged frame with the earliest and latest time (run clock, s) it can have
        had: its own (ITEM: TIME, or TIMESTEP x dt) when its header was readable, else
        between the whole frames of its file around it."""
        by_file: dict = {}
        for h, t in zip(self.headers, self.times, strict=True):
            by_file.setdefault(h.path, {})[h.index] = float(t)
        out = []
        for d in self.damaged:
            own = None
            if self.time_source == "ITEM: TIME" and d.time is not None:
                own = d.time * self.time_scale
            elif self.time_source != "ITEM: TIME" and d.timestep is not None:
                own = d.timestep * float(self._dt)
            if own is not None:
                out.append((d, own, own))
                continue
            known = by_file.get(d.path, {})
            lo = known.get(d.after - 1, -np.inf)
            hi = known.get(d.after, np.inf)
            out.append((d, lo, hi))
        return out

    def damage_note(self) -> str | None:
        """One warning line naming every damaged frame (file, line, timestep, what) and
        where the record ends; None when every frame is whole."""
        if not self.damaged:
            return None
        end = float(self.times[-1])
        parts = []
        for d, lo, hi in self._damage_times():
            when = (f"t = {lo - self.t_change:.4g} s" if lo == hi else
                    "after the last whole frame" if lo >= end else
                    f"between t = {lo - self.t_change:.4g} and {hi - self.t_change:.4g} s")
            step = "" if d.timestep is None else f"timestep {d.timestep}, "
            parts.append(f"{d.path} line {d.line} ({step}{when}: {d.what})")
        shown = parts[:5] + ([f"and {len(parts) - 5} more"] if len(parts) > 5 else [])
        at_end = sum(1 for _, lo, _ in self._damage_times() if lo >= end)
        tail = (f"; the record ends at t = {end - self.t_change:.4g} s (a crashed run's cut "
                "last frame)" if at_end else "")
        return (f"warning: {len(parts)} damaged dump frame(s) left out, every whole frame "
                f"used: {'; '.join(shown)}{tail}")

    def check_damage(self, t_from: float) -> None:
        """Refuse (one line naming it) a damaged frame in the middle of the record, with
        whole frames after it, that may lie at or after ``t_from`` (s, from the feed
        change): inside the reference window and the record after the change, which the
        fits need. A cut last frame only ends the record."""
        end = float(self.times[-1])
        for d, lo, hi in self._damage_times():
            if lo >= end or hi - self.t_change < t_from:
                continue
            step = "" if d.timestep is None else f"timestep {d.timestep}, "
            when = (f"t = {lo - self.t_change:.4g} s" if lo == hi else
                    f"between t = {lo - self.t_change:.4g} and {hi - self.t_change:.4g} s")
            raise DataFileError(
                f"{d.path}: line {d.line}: a damaged frame in the middle of the record "
                f"({step}{when}: {d.what}) lies inside the windows the fits need (t >= "
                f"{t_from:.4g} s: the reference window and the record after the change); "
                "repair the frame or remove it from the file (it is then a gap)")

    def __iter__(self) -> Iterator[Frame]:
        cur, it, pos = None, None, 0
        for h, t in zip(self.headers, self.times, strict=True):
            if h.path != cur or h.index < pos:
                cur, it, pos = h.path, iter_dump(h.path, damaged=[]), 0
                steps = self._file_steps[h.path]
            while pos <= h.index:
                fr = next(it, None)
                if fr is None or fr.timestep != steps[pos]:
                    # reading the frame found a cut line that the header scan cannot see
                    raise DataFileError(
                        f"{h.path}: frame {pos + 1} (timestep {steps[pos]}) has a cut atom "
                        "line in the middle; remove or repair that frame")
                pos += 1
            L, T = self.length_scale, self.time_scale
            xyz, vel = fr.position * L, fr.velocity * (L / T)  # missing vy, vz: zero
            if self.mirror_width is not None:
                xyz[:, 0] = self.mirror_width - xyz[:, 0]
                vel[:, 0] = -vel[:, 0]
            self.last_box = fr.box * L  # the box (its bounding box, when tilted), m
            self.last_mean_volume = float(np.mean(4.0 / 3.0 * np.pi * (fr["radius"] * L) ** 3)
                                          ) if fr.n else float("nan")
            types = fr.columns.get("type")
            if types is not None:
                kinds, counts = np.unique(types, return_counts=True)
                self.type_counts = {int(k): int(c) for k, c in zip(kinds, counts, strict=True)}
            yield Frame(time=float(t) - self.t_change, position=xyz, velocity=vel,
                        radius=fr["radius"] * L, ids=fr.columns.get("id"), type=types,
                        step=int(fr.timestep), has_velocity_z="vz" in fr,
                        has_velocity_y="vy" in fr)

    def types_note(self) -> str | None:
        """One line when the frames hold several atom types: they are pooled into one set
        of fields; the types and their counts in the last frame read. None otherwise."""
        if len(self.type_counts) < 2:
            return None
        counts = ", ".join(f"type {k}: {c}" for k, c in sorted(self.type_counts.items()))
        return (f"atom types: {len(self.type_counts)} types pooled into one set of fields "
                f"(no per-type fields; last frame: {counts})")

    def detect_feed_side(self, width: float, frames: int = 5) -> tuple[str, str]:
        """("left" or "right", why) of the wall the heap is fed at, from the data: the
        heap (and the stream falling onto it) stands higher at the feed wall. Compares the
        highest particles within 0.2 W of each wall over the first ``frames`` frames."""
        near_left, near_right = [], []
        for k, fr in enumerate(self):
            if k >= frames:
                break
            x, top = fr.position[:, 0], fr.position[:, 2] + fr.radius
            for sel, out in ((x < 0.2 * width, near_left), (x > 0.8 * width, near_right)):
                if sel.any():
                    out.append(float(np.percentile(top[sel], 95)))
        if not near_left or not near_right:
            return "left", "the data do not tell (no particles near one of the walls)"
        hl, hr = float(np.mean(near_left)), float(np.mean(near_right))
        side = "left" if hl >= hr else "right"
        wall = "0" if side == "left" else "W"
        return side, (f"from the data: the heap stands higher at x = {wall} "
                      f"({max(hl, hr) * 100:.3g} cm against {min(hl, hr) * 100:.3g} cm near the "
                      "other wall)")

    def check_box(self, width: float, gap: float | None = None) -> None:
        """Stop with one line, before any large allocation, when the first frame's
        positions do not fit the heap (x in 0..W, y in 0..T, z below max(3 W, 1 m), each
        with 5 % to spare): the likely cause is a dump in other units."""
        fr = next(iter(self))
        if fr.position.shape[0] == 0:
            return
        lo, hi = fr.position.min(axis=0), fr.position.max(axis=0)
        limits = [("x", 0, width), ("y", 1, gap), ("z", 2, max(3.0 * width, 1.0))]
        for name, k, size in limits:
            if size is None or not np.isfinite(size):
                continue
            if lo[k] < -0.05 * size or hi[k] > 1.05 * size:
                got = f"{lo[k]:.4g}..{hi[k]:.4g} m"
                raise DataFileError(
                    f"{self.headers[0].path}: positions span {name} = {got}, outside the "
                    f"heap ({name} within 0..{size:.4g} m); the dump is probably in other "
                    f"units than {self.units} ({self.units_source}): give --units with "
                    "LAMMPS's style name (si, cgs, micro, nano, metal, real)")


# --- fix ave/chunk files as the field source ------------------------------------------


def _block_times(series: DumpSeries, steps: np.ndarray) -> np.ndarray:
    """Times (s, run clock) of chunk blocks at ``steps``: the dumps' clock (ITEM: TIME
    against TIMESTEP, interpolated), or timestep x dt; NaN outside the dumps' steps."""
    if series.time_source != "ITEM: TIME":
        return steps * float(series._dt)
    ts = np.array([h.timestep for h in series.headers], float)
    order = np.argsort(ts, kind="stable")
    t = np.interp(steps, ts[order], series.times[order])
    return np.where((steps >= ts.min()) & (steps <= ts.max()), t, np.nan)


def chunk_windows(series: DumpSeries, cf) -> tuple[np.ndarray, float, float]:
    """(block end times from the feed change (s), block interval (s), window origin (s))
    of a :class:`heapflow.io.ave_chunk.ChunkFile` on the dumps' clock. Binning the dumps
    in windows of the interval counted from the origin puts in each window the frames of
    one block, (t_end - interval, t_end]."""
    t_end = _block_times(series, cf.timesteps.astype(float)) - series.t_change
    ok = np.isfinite(t_end)
    if ok.sum() < 1:
        raise DataFileError(f"{cf.path}: no block lies within the dumps' timesteps "
                            f"({series.headers[0].timestep}..{series.headers[-1].timestep})")
    te = t_end[ok]
    interval = float(np.median(np.diff(te))) if te.size > 1 else float(series.interval)
    half = 0.5 * min(series.interval if np.isfinite(series.interval) else interval,
                     interval)
    origin = float(te[0] - interval * np.floor(te[0] / interval) + half)
    return t_end, interval, origin


def fields_from_chunks(series: DumpSeries, chunks: dict, info, density: float | None,
                       progress: bool = False, **build_kw):
    """The measured fields with u and phi from a LAMMPS ``fix ave/chunk`` file (bin/2d in x
    and z; ``chunks``: ``{"path", "ave", "norm"}``, :func:`heapflow.io.ave_chunk
    .read_ave_chunk`) and the surface from the dumps, binned over the blocks' own
    intervals. phi is ``density/mass`` x L_y / (rho_p T) (L_y the box's y length, from
    the dumps; rho_p ``density``) or, without a density, ``density/number`` x L_y x the
    mean grain volume / T. ``build_kw``: :func:`heapflow.analysis.fields.build_fields`."""
    from ..io.ave_chunk import MASS_UNITS, read_ave_chunk
    from .fields import ParticleFields, build_fields

    cf = read_ave_chunk(chunks["path"], chunks.get("ave", "one"), chunks.get("norm", "all"))
    if "vx" not in cf.values:
        raise DataFileError(f"{cf.path}: no vx column (found: {' '.join(cf.columns)}); "
                            "average vx with fix ave/chunk")
    t_end, interval, origin = chunk_windows(series, cf)
    pf = ParticleFields(series, info.width, info.gap, window=interval, t_origin=origin,
                        progress=progress)
    pf.run()
    r = pf.results
    wkey = np.floor((r.t - origin) / interval + 1e-9).astype(np.int64)
    bkey = np.floor((np.nan_to_num(t_end, nan=-1e300) - origin) / interval + 1e-9)
    pairs = [(int(np.flatnonzero(wkey == k)[0]), b) for b, k in enumerate(bkey)
             if np.isfinite(t_end[b]) and (wkey == k).any()]
    if not pairs:
        raise DataFileError(f"{cf.path}: no block has dump frames in its interval")
    wi, bi = (np.array(v) for v in zip(*pairs, strict=True))
    L, T = series.length_scale, series.time_scale
    x, z = cf.coord1 * L, cf.coord2 * L
    keep_x = (x > 0) & (x < info.width)
    keep_z = z > 0
    u = cf.mean_value("vx")[bi] * (L / T)
    ly = float(series.last_box[1, 1] - series.last_box[1, 0])
    if "density/mass" in cf.values and density:
        if series.units not in MASS_UNITS:
            raise DataFileError(f"{cf.path}: density/mass in units {series.units} has no "
                                "grain mass; average density/number instead")
        rho = cf.values["density/mass"][bi] * MASS_UNITS[series.units] / L**3
        phi = rho * ly / (density * info.gap)
        how = f"density/mass x L_y / (rho_p T), rho_p = {density:g} kg/m^3"
    elif "density/number" in cf.values:
        phi = cf.values["density/number"][bi] / L**3 * ly * series.last_mean_volume / info.gap
        how = "density/number x L_y x the mean grain volume of the dumps / T"
    else:
        raise DataFileError(f"{cf.path}: no density/mass (with a particle density in the "
                            f"config) nor density/number column (found: "
                            f"{' '.join(cf.columns)})")
    u, phi = u[:, keep_x][:, :, keep_z], phi[:, keep_x][:, :, keep_z]
    ds = build_fields(r.t[wi], x[keep_x], z[keep_z], u, phi, r.x_surface,
                      r.surface_height[wi], info, **build_kw)
    fpw = r.frames_per_window[wi]
    left = int(np.isfinite(t_end).sum()) - bi.size
    ds.attrs.update(
        phi_bulk=r.phi_bulk, window=interval, frames_per_window=int(np.median(fpw)),
        chunk_file=str(cf.path), chunk_ave=cf.ave, chunk_norm=cf.norm, chunk_phi=how,
        chunk_box_y=ly,
        flux_time_average=(
            f"u and phi from LAMMPS fix ave/chunk ({cf.path}: {bi.size} blocks every "
            f"{interval:.4g} s, ave {cf.ave}, norm {cf.norm}"
            + (f"; {left} block(s) without dump frames left out" if left else "")
            + f"; phi = {how}); the surface from the dumps binned over the same intervals "
            f"(median {int(np.median(fpw))} frame(s))"))
    if cf.damaged:
        ds.attrs["chunk_damage"] = "warning: " + "; ".join(cf.damaged)
    return ds
