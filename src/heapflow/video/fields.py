"""From frames to the field ``surface_height (t, x)``: binning, alignment, averaging.

Following the paper's experiments, the surface found in every pixel column is averaged
over 5 mm wide horizontal bins (edges at multiples of the bin width from x = 0; the median
of the columns by default, robust to a grain bouncing above the heap) in each
frame, then over 0.1 s windows of frames centred on multiples of the window from the feed
change (so t = 0 is a window centre and h(x, 0) is measured), then over repeated
experiments aligned on their feed change. A bin of one frame needs at least half of its
pixel columns to have a surface; a window needs at least half of its frames; otherwise
it is NaN. Missing frames are never filled in.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import HeapflowError
from .calibration import ROI, Calibration
from .frames import FrameSource
from .surface import SurfaceFinder

#: The paper's averaging: 5 mm bins, 0.1 s (6 frames at 60 frames/s).
BIN_WIDTH = 0.005
WINDOW = 0.1


@dataclass
class SurfaceTrack:
    """The surface of one video, per frame, binned in x.

    ``x`` bin centres (m); ``height (n_frames, nx)`` surface height h (m), NaN where the
    frame is missing, has no surface, or the bin has too few columns; ``missing`` frames
    absent from the file; ``no_surface`` frames read but without a detectable surface.
    """

    source: str
    fps: float
    x: np.ndarray
    height: np.ndarray
    missing: list[int] = field(default_factory=list)
    no_surface: list[int] = field(default_factory=list)
    bin_width: float = BIN_WIDTH

    @property
    def n_frames(self) -> int:
        return self.height.shape[0]

    @property
    def times(self) -> np.ndarray:
        """Video time of every frame, index / fps (s)."""
        return np.arange(self.n_frames) / self.fps

    def summary(self) -> str:
        """One line: frames read, missing and without a surface (with the first few)."""
        parts = [f"{self.source}: {self.n_frames} frames"]
        for name, lst in (("missing", self.missing), ("without a surface", self.no_surface)):
            if lst:
                shown = ", ".join(str(i) for i in lst[:8]) + (", ..." if len(lst) > 8 else "")
                parts.append(f"{len(lst)} {name} (frame {shown})")
        return "; ".join(parts)


def x_bins(calibration: Calibration, roi: ROI, bin_width: float = BIN_WIDTH,
           x_max: float | None = None) -> np.ndarray:
    """Centres (m) of the bins ``[k w, (k+1) w)`` (w = ``bin_width``) that the region of
    interest covers, from x = 0 (and up to ``x_max``, e.g. the endwall W)."""
    cols = np.array([roi.col0 - 0.5, roi.col1 - 0.5, roi.col0 - 0.5, roi.col1 - 0.5])
    rows = np.array([roi.row0 - 0.5, roi.row0 - 0.5, roi.row1 - 0.5, roi.row1 - 0.5])
    xs, _ = calibration.to_heap(cols, rows)
    lo, hi = max(float(xs.min()), 0.0), float(xs.max())
    if x_max is not None:
        hi = min(hi, float(x_max))
    k0 = math.floor(lo / bin_width + 1e-9)
    k1 = math.ceil(hi / bin_width - 1e-9)
    if k1 <= k0:
        raise HeapflowError(
            f"roi: {roi.text()} covers no {bin_width * 1e3:g} mm bin with 0 <= x"
            + (f" <= {x_max:g} m" if x_max is not None else "")
        )
    return (np.arange(k0, k1) + 0.5) * bin_width


def bin_columns(rows, cols, calibration: Calibration, x_centres, bin_width: float,
                min_count: int, statistic: str = "median") -> np.ndarray:
    """Surface height z (m) per x bin of one frame from the sub-pixel surface ``rows`` of
    pixel columns ``cols`` (full-image coordinates): the ``"median"`` (default; a grain
    bouncing just above the heap in a few columns does not move it) or the ``"mean"`` of
    the columns in the bin. Bins with fewer than ``min_count`` columns with a surface are
    NaN."""
    ok = np.isfinite(rows)
    x, z = calibration.to_heap(cols[ok], rows[ok])
    k0 = int(round(x_centres[0] / bin_width - 0.5))
    idx = np.floor(x / bin_width).astype(np.int64) - k0
    nx = x_centres.size
    inside = (idx >= 0) & (idx < nx)
    idx, z = idx[inside], z[inside]
    counts = np.bincount(idx, minlength=nx)
    enough = counts >= max(1, min_count)
    if statistic == "mean":
        sums = np.bincount(idx, weights=z, minlength=nx)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(enough, sums / counts, np.nan)
    if statistic != "median":
        raise HeapflowError(f"bin statistic: median or mean, got {statistic!r}")
    from scipy import ndimage

    out = np.full(nx, np.nan)
    bins = np.flatnonzero(enough)
    if bins.size:
        out[bins] = ndimage.median(z, labels=idx, index=bins)
    return out


def track_surface(source: FrameSource, calibration: Calibration,
                  finder: SurfaceFinder | None = None, bin_width: float = BIN_WIDTH,
                  x_max: float | None = None,
                  progress: Callable[[int], None] | None = None,
                  statistic: str = "median") -> SurfaceTrack:
    """Stream the frames of ``source`` and find the surface in each, binned in x
    (``statistic`` of the columns in each bin: median or mean, see :func:`bin_columns`).

    ``progress(n)`` is called after every frame with the number of frames handled.
    Raises :class:`HeapflowError` if no frame has a surface.
    """
    finder = finder or SurfaceFinder()
    calibration.check(source.width, source.height, str(source.path))
    roi = source.roi or ROI.full(source.width, source.height)
    xc = x_bins(calibration, roi, bin_width, x_max)
    cols = np.arange(roi.col0, roi.col1, dtype=float)
    min_count = max(1, int(math.ceil(0.5 * bin_width / calibration.scale)))
    heights: list[np.ndarray] = []
    no_surface: list[int] = []
    nan_row = np.full(xc.size, np.nan)
    for n, (index, gray) in enumerate(source, start=1):
        if gray is None:
            heights.append(nan_row)
        else:
            rows = finder.find(gray)
            if rows is None:
                no_surface.append(index)
                heights.append(nan_row)
            else:
                heights.append(bin_columns(rows + roi.row0, cols, calibration, xc, bin_width,
                                           min_count, statistic))
        if progress is not None:
            progress(n)
    if not heights:
        raise HeapflowError(f"{source.path}: no frames")
    height = np.vstack(heights)
    if not np.isfinite(height).any():
        first = no_surface[0] if no_surface else 0
        raise HeapflowError(
            f"{source.path}: no frame has a detectable surface (first: frame {first}); "
            "check the ROI, the polarity and the lighting"
        )
    return SurfaceTrack(str(source.path), source.fps, xc, height, list(source.missing),
                        no_surface, bin_width)


def bin_time(track: SurfaceTrack, t0: float = 0.0, window: float = WINDOW,
             min_fraction: float = 0.5):
    """Average ``track`` over time windows of ``window`` seconds centred on
    ``t = k * window`` with t = video time - ``t0`` (t0: the feed change in video time).

    Returns ``(t, height, frames)``: window centres (s), mean height (nt, nx) in m and the
    number of frames averaged (nt, nx). Windows the video only partly covers are dropped;
    a value needs at least ``min_fraction`` of the window's frames.
    """
    if not window > 0:
        raise HeapflowError(f"window: must be positive, got {window}")
    t = track.times - t0
    k = np.floor(t / window + 0.5 + 1e-9).astype(np.int64)
    kmin, kmax = int(k.min()), int(k.max())
    nk = kmax - kmin + 1
    kk = k - kmin
    per_window = np.bincount(kk, minlength=nk)
    nominal = max(1, int(round(window * track.fps)))
    h = track.height
    ok = np.isfinite(h)
    nx = h.shape[1]
    flat = (kk[:, None] * nx + np.arange(nx)[None, :])
    counts = np.bincount(flat[ok], minlength=nk * nx).reshape(nk, nx)
    sums = np.bincount(flat[ok], weights=h[ok], minlength=nk * nx).reshape(nk, nx)
    need = max(1, int(math.ceil(min_fraction * nominal)))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(counts >= need, sums / counts, np.nan)
    full = per_window >= nominal
    tc = (np.arange(kmin, kmax + 1) * window)[full]
    return tc, mean[full], counts[full]


def detect_feed_change(track: SurfaceTrack, upstream: float = 0.15,
                       margin: float = 0.2) -> float:
    """The feed-change time t0 (video time, s) detected from the surface rise.

    The upstream surface (the first ``upstream`` fraction of the bins, next to the feeder
    at x = 0) rises at a constant rate before the change; afterwards the wedge adds a
    part growing as sqrt(t - t0) (Eq. 2: area (q2 - q1) t over a wedge whose height at
    the feed zone grows as sqrt(C t)) and a linear part. The fit
    ``h = a + b t + K sqrt(t - t0)_+ + L (t - t0)_+`` is linear in a, b, K, L for each
    trial t0; t0 minimises the residual, first on a grid of about 0.05 s, then frame by
    frame. ``margin``: seconds at each end of the video not tried.
    """
    h = track.height
    nx = h.shape[1]
    cover = np.isfinite(h).mean(axis=0)
    cols = np.nonzero(cover > 0.5)[0]
    if cols.size == 0:
        raise HeapflowError(f"{track.source}: too few frames with a surface to find t0")
    cols = cols[: max(1, int(math.ceil(upstream * nx)))]
    with np.errstate(invalid="ignore"), _quiet_nanmean():
        y = np.nanmean(h[:, cols], axis=1)
    t = track.times
    ok = np.isfinite(y)
    t, y = t[ok], y[ok]
    if t.size < 20:
        raise HeapflowError(f"{track.source}: too few frames with a surface to find t0")
    scale = max(float(np.ptp(t)), 1e-9)
    lo, hi = t[0] + margin, t[-1] - margin
    if hi <= lo:
        raise HeapflowError(f"{track.source}: the video is too short to find the feed change")

    def sse(tc):
        s = np.clip(t - tc, 0.0, None) / scale
        a = np.column_stack([np.ones_like(t), (t - t[0]) / scale, np.sqrt(s), s])
        coef, *_ = np.linalg.lstsq(a, y, rcond=None)
        r = y - a @ coef
        return float(r @ r)

    step = max(0.05, 1.0 / track.fps)
    grid = np.arange(lo, hi, step)
    errs = np.array([sse(tc) for tc in grid])
    best = float(grid[int(np.argmin(errs))])
    fine = np.arange(max(lo, best - step), min(hi, best + step) + 1e-12, 1.0 / track.fps)
    if fine.size:
        ferr = np.array([sse(tc) for tc in fine])
        best = float(fine[int(np.argmin(ferr))])
        best_err = float(ferr.min())
    else:
        best_err = float(errs.min())
    a0 = np.column_stack([np.ones_like(t), (t - t[0]) / scale])
    c0, *_ = np.linalg.lstsq(a0, y, rcond=None)
    r0 = y - a0 @ c0
    if best_err > 0.5 * float(r0 @ r0):
        raise HeapflowError(
            f"{track.source}: no feed change found: the upstream surface rises at a steady "
            "rate; give the feed-change time with --t0"
        )
    return best


def average_experiments(runs: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
                        window: float = WINDOW, bin_width: float = BIN_WIDTH):
    """Average repeated experiments ``[(t, x, height), ...]`` that share the window and
    bin grids (t aligned on each feed change).

    Returns ``(t, x, mean, std, n)`` on the union of the grids: the mean and the sample
    standard deviation over the experiments that have a value (std NaN below two) and how
    many they are.
    """
    tkeys = [np.rint(t / window).astype(np.int64) for t, _, _ in runs]
    xkeys = [np.rint(x / bin_width - 0.5).astype(np.int64) for _, x, _ in runs]
    tk = np.unique(np.concatenate(tkeys))
    xk = np.unique(np.concatenate(xkeys))
    stack = np.full((len(runs), tk.size, xk.size), np.nan)
    for i, (_, _, h) in enumerate(runs):
        it = np.searchsorted(tk, tkeys[i])
        ix = np.searchsorted(xk, xkeys[i])
        stack[i][np.ix_(it, ix)] = h
    n = np.isfinite(stack).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"), _quiet_nanmean():
        mean = np.nanmean(stack, axis=0)
        std = np.where(n >= 2, np.nanstd(stack, axis=0, ddof=1), np.nan) if len(runs) > 1 \
            else np.full(mean.shape, np.nan)
    return tk * window, (xk + 0.5) * bin_width, mean, std, n


def surface_dataset(t, x, height, attrs: dict | None = None, frames=None, std=None, n=None):
    """The xarray Dataset with ``surface_height (t, x)`` in m and coordinates ``x``, ``t``
    (SI), named as the DEM fields (docs/contracts.md)."""
    import xarray as xr

    data = {
        "surface_height": (("t", "x"), np.asarray(height, dtype=float),
                           {"units": "m", "long_name": "free-surface height h(x, t)",
                            "source": "video"}),
    }
    if frames is not None:
        data["frames_used"] = (("t", "x"), np.asarray(frames, dtype=np.int32),
                               {"units": "1", "long_name": "frames averaged per value"})
    if std is not None:
        data["surface_height_std"] = (
            ("t", "x"), np.asarray(std, dtype=float),
            {"units": "m", "long_name": "standard deviation of h over the experiments"})
    if n is not None:
        data["n_experiments"] = (("t", "x"), np.asarray(n, dtype=np.int32),
                                 {"units": "1", "long_name": "experiments averaged"})
    ds = xr.Dataset(
        data,
        coords={
            "t": ("t", np.asarray(t, dtype=float),
                  {"units": "s", "long_name": "time since the feed change"}),
            "x": ("x", np.asarray(x, dtype=float),
                  {"units": "m", "long_name": "bin centre, from the left wall"}),
        },
    )
    ds.attrs.update(attrs or {})
    return ds


class _quiet_nanmean:
    """Silence numpy's 'Mean of empty slice' warnings (all-NaN slices are expected)."""

    def __enter__(self):
        import warnings

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", category=RuntimeWarning)

    def __exit__(self, *exc):
        return self._w.__exit__(*exc)
