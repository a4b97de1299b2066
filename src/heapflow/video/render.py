"""Movies of simulated heaps as the camera sees them through the glass front wall y = T.

Each particle is drawn as a shaded disc (a sphere lit from the upper left front: ambient +
Lambert + a Blinn-Phong highlight), in the order of its distance from the glass (the
farthest first, so that nearer grains hide those behind them), with anti-aliased edges
(the coverage of a pixel by the disc, ``r - distance + 1/2`` clipped to [0, 1]). Grains
farther from the glass are dimmer, as through the real apparatus. The background is dark;
the side walls and the bottom are drawn in grey outside the heap (x < 0, x > W, z < 0).
Optionally grains are coloured by speed |v|.

:func:`camera_effects` adds what a real camera adds (blur, uneven lighting with a glare
band, sensor noise); it is the test bed of the surface finder.

Frames are written to mp4 (H.264, via imageio-ffmpeg), to a PNG sequence or, for a single
frame, to one PNG; a JSON file next to the output records the calibration (scale, origin,
frame rate, feed-change time in video time, the heap's region of interest) that
``heapflow surface`` can read back with ``--calibration``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numba
import numpy as np

from ..errors import HeapflowError
from ..io.atomic import atomic_path, atomic_write_text

BACKGROUND = (0.035, 0.038, 0.048)
WALL = (0.30, 0.31, 0.33)
GLASS_BEAD = (0.80, 0.81, 0.83)
LIGHT = (-0.35, 0.55, 0.76)  # (x, z, towards the camera), normalised in the kernel


@dataclass(frozen=True)
class View:
    """The heap window ``[x_min, x_max] x [z_min, z_max]`` (m) seen at ``scale`` (m/px).
    Pixel (col, row) has its centre at x = x_min + (col + 1/2) s, z = z_max - (row + 1/2) s;
    the frame size is rounded up to even numbers (H.264 needs them)."""

    scale: float
    x_min: float
    x_max: float
    z_min: float
    z_max: float

    @property
    def width_px(self) -> int:
        n = int(math.ceil((self.x_max - self.x_min) / self.scale - 1e-9))
        return n + (n % 2)

    @property
    def height_px(self) -> int:
        n = int(math.ceil((self.z_max - self.z_min) / self.scale - 1e-9))
        return n + (n % 2)

    @property
    def origin(self) -> tuple[float, float]:
        """Pixel (col, row) of x = 0, z = 0."""
        return (-self.x_min / self.scale - 0.5, self.z_max / self.scale - 0.5)

    def to_pixel(self, x, z):
        return (np.asarray(x) - self.x_min) / self.scale - 0.5, \
            (self.z_max - np.asarray(z)) / self.scale - 0.5


@dataclass(frozen=True)
class CameraEffects:
    """What a camera adds: Gaussian ``blur`` (px, standard deviation), uneven ``lighting``
    (fractional fall-off of a vignette and a left-to-right gradient, plus a faint glare band
    from the glass), sensor ``noise`` (standard deviation, fraction of full scale)."""

    blur: float = 0.0
    lighting: float = 0.0
    noise: float = 0.0

    @property
    def active(self) -> bool:
        return self.blur > 0 or self.lighting > 0 or self.noise > 0


@numba.njit(cache=True, nogil=True)
def _splat(img, pc, pr, rp, colour, light, ambient, diffuse, specular, shininess):
    """Paint discs ``n = 0..N-1`` in order onto ``img (H, W, 3)`` (float32, in place):
    centre (pc, pr) in pixels, radius rp in pixels, base colour (N, 3)."""
    n_rows, n_cols, _ = img.shape
    lx, lz, ly = light[0], light[1], light[2]
    hx, hz, hy = lx, lz, ly + 1.0  # Blinn half vector with the view direction (0, 0, 1)
    hn = math.sqrt(hx * hx + hz * hz + hy * hy)
    hx, hz, hy = hx / hn, hz / hn, hy / hn
    for n in range(pc.shape[0]):
        r = rp[n]
        c0 = max(int(math.floor(pc[n] - r - 1.0)), 0)
        c1 = min(int(math.ceil(pc[n] + r + 1.0)), n_cols - 1)
        r0 = max(int(math.floor(pr[n] - r - 1.0)), 0)
        r1 = min(int(math.ceil(pr[n] + r + 1.0)), n_rows - 1)
        for i in range(r0, r1 + 1):
            dy = i - pr[n]
            for j in range(c0, c1 + 1):
                dx = j - pc[n]
                d = math.sqrt(dx * dx + dy * dy)
                a = r - d + 0.5
                if a <= 0.0:
                    continue
                if a > 1.0:
                    a = 1.0
                nx = dx / r
                nz = -dy / r
                q = nx * nx + nz * nz
                if q > 1.0:
                    s = 1.0 / math.sqrt(q)
                    nx *= s
                    nz *= s
                    q = 1.0
                ny = math.sqrt(1.0 - q)
                lam = nx * lx + nz * lz + ny * ly
                if lam < 0.0:
                    lam = 0.0
                nh = nx * hx + nz * hz + ny * hy
                spec = specular * nh**shininess if nh > 0.0 else 0.0
                shade = ambient + diffuse * lam
                for ch in range(3):
                    v = colour[n, ch] * shade + spec
                    img[i, j, ch] = img[i, j, ch] * (1.0 - a) + v * a


def particle_colours(ids, y, gap, speed=None, speed_max=None, colormap="inferno"):
    """Base colour (N, 3) of every grain: glass beads with a small per-grain variation
    (from the id, so it is the same in every frame), dimmer away from the glass at y = T;
    with ``speed`` (m/s), the colour of |v| / ``speed_max`` in a matplotlib colormap."""
    ids = np.asarray(ids, dtype=np.int64)
    h = ((ids * 2654435761) % 4096) / 4096.0
    if speed is None:
        base = np.asarray(GLASS_BEAD, dtype=np.float32)[None, :] * (0.92 + 0.16 * h)[:, None]
    else:
        import matplotlib

        cmap = matplotlib.colormaps[colormap]
        vmax = speed_max if speed_max and speed_max > 0 else 1.0
        u = np.clip(np.asarray(speed) / vmax, 0.0, 1.0)
        base = cmap(0.15 + 0.85 * u)[:, :3] * (0.95 + 0.1 * h)[:, None]
    depth = np.clip(np.asarray(y) / gap, 0.0, 1.0) if gap > 0 else np.ones(len(ids))
    return (base * (0.55 + 0.45 * depth)[:, None]).astype(np.float32)


def render_frame(position, radius, view: View, width: float, gap: float, ids=None,
                 velocity=None, color_by: str | None = None, speed_max: float | None = None,
                 walls: bool = True) -> np.ndarray:
    """One frame (H, W, 3) float32 in [0, 1] of the particles ``position (N, 3)``,
    ``radius (N)`` (m) seen through the front wall at y = ``gap`` (T) of a heap of
    ``width`` W. ``color_by="speed"`` colours grains by |velocity|."""
    pos = np.asarray(position, dtype=float)
    rad = np.asarray(radius, dtype=float)
    n = rad.size
    ids = np.arange(n) if ids is None else np.asarray(ids)
    img = np.empty((view.height_px, view.width_px, 3), np.float32)
    img[:] = np.asarray(BACKGROUND, np.float32)
    if walls:
        _draw_walls(img, view, width)
    if n == 0:
        return img
    speed = None
    if color_by == "speed":
        if velocity is None:
            raise HeapflowError("render: colour by speed needs particle velocities")
        speed = np.linalg.norm(np.asarray(velocity, dtype=float), axis=1)
    elif color_by not in (None, "none"):
        raise HeapflowError(f"render: unknown colouring {color_by!r} (use speed or none)")
    pc, pr = view.to_pixel(pos[:, 0], pos[:, 2])
    rp = rad / view.scale
    margin = rp + 2
    vis = (pc > -margin) & (pc < view.width_px + margin) & (pr > -margin) & \
        (pr < view.height_px + margin)
    order = np.nonzero(vis)[0]
    order = order[np.argsort(pos[order, 1], kind="stable")]  # far (small y) first
    col = particle_colours(ids[order], pos[order, 1], gap,
                           None if speed is None else speed[order], speed_max)
    light = np.asarray(LIGHT, dtype=np.float64)
    light /= np.linalg.norm(light)
    _splat(img, pc[order].astype(np.float64), pr[order].astype(np.float64),
           rp[order].astype(np.float64), col, light, 0.18, 0.95, 0.55, 24.0)
    return img


def _draw_walls(img, view: View, width: float) -> None:
    c_left, r_bottom = view.to_pixel(0.0, 0.0)
    c_right, _ = view.to_pixel(width, 0.0)
    wall = np.asarray(WALL, np.float32)
    cl = int(math.floor(c_left + 0.5))
    cr = int(math.ceil(c_right + 0.5))
    rb = int(math.ceil(r_bottom + 0.5))
    if cl > 0:
        img[:, :cl] = wall
    if cr < img.shape[1]:
        img[:, max(cr, 0):] = wall
    if rb < img.shape[0]:
        img[max(rb, 0):, :] = wall * 0.8


def camera_effects(img, effects: CameraEffects, rng: np.random.Generator) -> np.ndarray:
    """Apply blur, uneven lighting and noise to a float frame (H, W, 3) in [0, 1] and return
    it as uint8."""
    out = np.asarray(img, dtype=np.float32)
    if effects.blur > 0:
        from scipy.ndimage import gaussian_filter

        out = gaussian_filter(out, sigma=(effects.blur, effects.blur, 0), mode="nearest")
    if effects.lighting > 0:
        hgt, wid = out.shape[:2]
        rr = (np.arange(hgt, dtype=np.float32)[:, None] / hgt - 0.45)
        cc = (np.arange(wid, dtype=np.float32)[None, :] / wid - 0.5)
        vignette = 1.0 - effects.lighting * (rr**2 + cc**2) / 0.5
        gradient = 1.0 - 0.5 * effects.lighting * (cc + 0.5)
        band = (cc * wid - 0.8 * rr * hgt) / (0.08 * wid)
        glare = 0.08 * effects.lighting * np.exp(-(band**2))
        out = out * (vignette * gradient)[..., None] + glare[..., None]
    if effects.noise > 0:
        noise = rng.standard_normal(out.shape, dtype=np.float32)
        noise *= np.float32(effects.noise)
        out = out + noise
    out *= np.float32(255.0)
    np.clip(out, 0.0, 255.0, out=out)
    return np.rint(out).astype(np.uint8)


def to_uint8(img) -> np.ndarray:
    return np.clip(np.rint(np.asarray(img) * 255.0), 0, 255).astype(np.uint8)


# --- movies of a run -----------------------------------------------------------------


@dataclass
class RenderInfo:
    """The calibration of a rendered movie (written as JSON next to it)."""

    source: str
    scale: float
    origin: tuple[float, float]
    fps: float
    n_frames: int
    frame_size: tuple[int, int]
    t_first: float
    t0_video: float
    width: float
    gap: float
    roi: tuple[int, int, int, int]
    snapshot_times: list[float]
    run_attrs: dict = field(default_factory=dict)
    """q1, q2 (m^2/s), diameter, feed_zone_width (m) from run.h5, where it has them."""

    def write(self, path: Path) -> Path:
        atomic_write_text(path, json.dumps(asdict(self), indent=1) + "\n")
        return path


def sidecar_path(out: Path) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".json") if out.suffix else out / "calibration.json"


def heap_roi(view: View, width: float, x_start: float = 0.0) -> tuple[int, int, int, int]:
    """Pixel ROI (col0, row0, col1, row1) of the inside of the heap: ``x_start`` < x < W
    (``x_start``: the feed zone's width, to keep the falling feed stream out), z > 0."""
    c_left, r_bottom = view.to_pixel(max(x_start, 0.0), 0.0)
    c_right, _ = view.to_pixel(width, 0.0)
    return (int(math.ceil(c_left + 0.5)), 0, int(math.floor(c_right + 0.5)),
            int(math.floor(r_bottom + 0.5)))


def render_run(rundir, out, *, scale: float | None = 0.0007, width_px: int | None = None,
               fps: float | None = None, t_start: float | None = None,
               t_end: float | None = None, z_max: float | None = None,
               color_by: str | None = None, speed_max: float | None = None,
               effects: CameraEffects | None = None, crf: int = 18, seed: int = 0,
               progress: Callable[[int, int], None] | None = None) -> RenderInfo:
    """Render the snapshots of ``RUNDIR/run.h5`` to ``out`` (``.mp4``/``.mkv``/``.avi``:
    a movie; ``.png``: the first frame only; a folder: a PNG sequence).

    Times are those of the run minus its feed-change time ``t_change`` (t = 0 at the
    change); frames are taken every 1/``fps`` s from ``t_start`` to ``t_end``, each
    showing the nearest snapshot (``fps`` defaults to the snapshot rate). ``scale`` (m/px)
    or ``width_px`` sets the resolution. Returns the calibration, also written as JSON.
    """
    from ..io.runstore import open_run

    out = Path(out)
    effects = effects or CameraEffects()
    rng = np.random.default_rng(seed)
    with open_run(rundir) as run:
        keys = run.snapshot_keys()
        if not keys:
            raise HeapflowError(f"{rundir}: run.h5 holds no particle snapshots")
        times = np.asarray(run.snapshot_times(), dtype=float) - run.t_change
        width, gap = run.width, run.gap
        if fps is None:
            dt = float(np.median(np.diff(times))) if times.size > 1 else 0.1
            fps = 1.0 / dt if dt > 0 else 10.0
        if not fps > 0:
            raise HeapflowError(f"render: fps must be positive, got {fps}")
        t_a = times[0] if t_start is None else float(t_start)
        t_b = times[-1] if t_end is None else float(t_end)
        if t_b < t_a or t_a > times[-1] + 0.5 / fps or t_b < times[0] - 0.5 / fps:
            raise HeapflowError(
                f"render: time range {t_a:g}..{t_b:g} s holds no snapshot "
                f"(run: {times[0]:g}..{times[-1]:g} s after the feed change)"
            )
        n_frames = int(math.floor((t_b - t_a) * fps + 1e-6)) + 1
        frame_t = t_a + np.arange(n_frames) / fps
        pick = np.clip(np.searchsorted(times, frame_t), 0, times.size - 1)
        prev = np.clip(pick - 1, 0, times.size - 1)
        pick = np.where(np.abs(times[prev] - frame_t) <= np.abs(times[pick] - frame_t),
                        prev, pick)
        if out.suffix.lower() == ".png":
            n_frames, frame_t, pick = 1, frame_t[:1], pick[:1]
        last = run.snapshot(keys[int(pick[-1])])
        top = z_max
        if top is None:
            top = float(np.max(last.position[:, 2] + last.radius)) + 0.02 if last.n else 0.1
        margin = 0.01
        if width_px is not None:
            if width_px < 16:
                raise HeapflowError(f"render: width must be at least 16 px, got {width_px}")
            scale = (width + 2 * margin) / width_px
        if not (scale and scale > 0):
            raise HeapflowError(f"render: scale must be positive, got {scale}")
        view = View(scale, -margin, width + margin, -margin, top)
        if view.width_px * view.height_px > 40_000_000:
            raise HeapflowError(
                f"render: {view.width_px}x{view.height_px} px frames are too large; "
                "choose a coarser --scale"
            )
        if speed_max is None and color_by == "speed":
            s = np.linalg.norm(last.velocity, axis=1)
            speed_max = float(np.percentile(s, 99.5)) if s.size and s.max() > 0 else 1.0
        info = RenderInfo(
            source=str(Path(rundir)), scale=float(view.scale), origin=view.origin,
            fps=float(fps), n_frames=n_frames, frame_size=(view.width_px, view.height_px),
            t_first=float(frame_t[0]), t0_video=float(-frame_t[0]), width=float(width),
            gap=float(gap), roi=heap_roi(view, width, float(run.attrs.get("feed_zone_width",
                                                                           0.0) or 0.0)),
            snapshot_times=[float(v) for v in times[pick]],
            run_attrs={k: float(v) for k, v in run.attrs.items()
                       if k in ("q1", "q2", "diameter", "feed_zone_width")
                       and isinstance(v, int | float)},
        )
        cache: dict[int, object] = {}

        def frames():
            for k, p in enumerate(pick):
                p = int(p)
                if p not in cache:
                    cache.clear()
                    cache[p] = run.snapshot(keys[p])
                s = cache[p]
                img = render_frame(s.position, s.radius, view, width, gap, ids=s.ids,
                                   velocity=s.velocity, color_by=color_by,
                                   speed_max=speed_max)
                frame = camera_effects(img, effects, rng) if effects.active else to_uint8(img)
                yield frame
                if progress is not None:
                    progress(k + 1, n_frames)

        write_frames(out, frames(), fps, (view.width_px, view.height_px), crf=crf)
    info.write(sidecar_path(out))
    return info


def write_frames(out: Path, frames, fps: float, size: tuple[int, int], crf: int = 18) -> None:
    """Write uint8 RGB frames to a movie (by suffix), one PNG, or a folder of PNGs, never
    leaving a half-written file behind."""
    import imageio.v3 as iio

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix == ".png":
        with atomic_path(out, suffix=".png") as tmp:
            iio.imwrite(tmp, next(iter(frames)))
        return
    if suffix == "":
        out.mkdir(parents=True, exist_ok=True)
        for k, f in enumerate(frames):
            with atomic_path(out / f"frame_{k:06d}.png", suffix=".png") as tmp:
                iio.imwrite(tmp, f)
        return
    if suffix not in (".mp4", ".mkv", ".avi", ".mov"):
        raise HeapflowError(f"{out}: unknown output type (use .mp4, .mkv, .avi, .png or a folder)")
    import imageio_ffmpeg

    with atomic_path(out, suffix=suffix) as tmp:
        w = imageio_ffmpeg.write_frames(
            str(tmp), size, fps=fps, codec="libx264", pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p", quality=None, macro_block_size=2,
            output_params=["-crf", str(int(crf)), "-preset", "veryfast"]
            + (["-movflags", "+faststart"] if suffix in (".mp4", ".mov") else []),
        )
        w.send(None)
        try:
            for f in frames:
                w.send(np.ascontiguousarray(f).tobytes())
        finally:
            w.close()
