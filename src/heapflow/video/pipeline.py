"""Workflows of the video pipeline: the heap surface from experiment videos
(:func:`surface_from_videos`, behind ``heapflow surface``) and movies of simulated heaps
(:func:`render_movie`, behind ``heapflow render``).

    from heapflow.video.pipeline import CameraSetup, surface_from_videos

    res = surface_from_videos(["a.mp4", "b.mp4"], "ab.nc",
                              camera=CameraSetup(scale=7e-4, origin=(41.0, 690.0)),
                              t0="auto", width=0.69, q1=11e-4, diameter=2e-3)
    res.dataset.surface_height      # h(t, x) (m), t = 0 at the feed change

Every quantity is SI (m, s, m^2/s; m/px for the pixel size), angles in degrees, pixels
as (column, row) with the row counted down from the top of the image. Errors are one-line
:class:`~heapflow.errors.HeapflowError` messages that name the ``heapflow surface`` /
``heapflow render`` option at fault (``--scale``, ``--t0``, ...).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import DataFileError, HeapflowError
from ..progress import progress_bar

Point = tuple[float, float]

#: The progress bar's columns: frames handled / frames in the input.
_FRAME_COLUMNS = [("frames", "{:>11}")]


@dataclass(frozen=True)
class CameraSetup:
    """How the pixels of every input map to the heap; any field left None comes from the
    calibration file (:func:`read_calibration`), else its default.

    - ``scale``: pixel size (m/px); or ``points`` (two pixels) a known ``distance`` (m)
      apart.
    - ``origin``: the pixel of x = 0, z = 0 (bottom of the left wall).
    - ``tilt``: camera tilt (degrees, counter-clockwise), default 0; or ``level``: two
      pixels on a horizontal line (the bottom wall).
    - ``roi``: the region of interest (``calibration.ROI``), default the full frame.
    - ``fps``: frames per second (default: the file's; 60 for image folders).
    """

    scale: float | None = None
    points: tuple[Point, Point] | None = None
    distance: float | None = None
    origin: Point | None = None
    tilt: float | None = None
    level: tuple[Point, Point] | None = None
    roi: object | None = None
    fps: float | None = None


@dataclass(frozen=True)
class SurfaceSettings:
    """Surface detection and averaging: ``polarity`` (auto | bright: particles brighter
    than the background | dark), ``run_length`` (pixels below a transition that must be
    mostly particles), ``bin_width`` (m) of the x bins, ``bin_statistic`` (median | mean
    of the pixel columns in a bin), ``window`` (s) of the time averages."""

    polarity: str = "auto"
    run_length: int = 8
    bin_width: float = 5e-3
    bin_statistic: str = "median"
    window: float = 0.1

    def __post_init__(self):
        if self.polarity not in ("auto", "bright", "dark"):
            raise HeapflowError(f"--polarity: auto, bright or dark, got {self.polarity!r}")
        if self.bin_statistic not in ("median", "mean"):
            raise HeapflowError(
                f"--bin-statistic: median or mean, got {self.bin_statistic!r}")
        if self.run_length < 1:
            raise HeapflowError(f"--run-length: must be at least 1, got {self.run_length}")
        if not (self.bin_width and self.bin_width > 0) or not (self.window and self.window > 0):
            raise HeapflowError("--bin-width and --window must be positive")


@dataclass
class SurfaceResult:
    """What :func:`surface_from_videos` made: the fields ``dataset`` (also written to
    ``output`` when given), one summary line per input, the feed-change video times
    ``t0_video`` (s; None where not aligned) and ``C``: the propagation constant
    ({"value", "ci"} in m^2/s), the reason it could not be fitted (str), or None when
    h~ and the front were not derived."""

    dataset: object
    output: Path | None
    summaries: list[str] = field(default_factory=list)
    t0_video: list[float | None] = field(default_factory=list)
    C: dict | str | None = None

    @property
    def n_inputs(self) -> int:
        return len(self.summaries)


def read_calibration(path) -> dict:
    """Read a JSON calibration (as written by :func:`heapflow.video.render.render_run`:
    ``scale``, ``origin``, ``fps``, ``t0_video``, ``roi``, ``width``, ``run_attrs``)."""
    try:
        d = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise DataFileError(f"{path}: calibration file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataFileError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(d, dict) or "scale" not in d or "origin" not in d:
        raise DataFileError(f"{path}: a calibration needs 'scale' and 'origin'")
    return d


def _t0_list(t0, n: int, c: dict) -> list:
    """One feed-change video time (s), "auto" or None per input."""
    if t0 is None and "t0_video" in c:
        t0 = float(c["t0_video"])
    if t0 is None:
        if n > 1:
            raise HeapflowError("--t0: several inputs must be aligned on the feed "
                                "change: give --t0 values or --t0 auto")
        return [None]
    if isinstance(t0, str):
        if t0.strip().lower() != "auto":
            raise HeapflowError(f"--t0: a time (s), a list of times or 'auto', got {t0!r}")
        return ["auto"] * n
    vals = [float(t0)] if isinstance(t0, int | float) else list(t0)
    if len(vals) == 1:
        vals = vals * n
    if len(vals) != n:
        raise HeapflowError(f"--t0: {len(vals)} values for {n} inputs")
    return vals


def _calibrate(src, camera: CameraSetup, c: dict, where: str):
    """The Calibration of one input (and its ROI set on ``src``)."""
    from . import calibration as cal

    if camera.scale is not None:
        s = float(camera.scale)
    elif camera.points is not None:
        if camera.distance is None:
            raise HeapflowError("--points: give --distance too")
        for p in camera.points:
            cal.check_point(p, src.width, src.height, "--points", where)
        s = cal.scale_from_points(*camera.points, camera.distance)
    elif "scale" in c:
        s = float(c["scale"])
    else:
        raise HeapflowError("--scale: give the pixel size (or --points and "
                            "--distance, or --calibration)")
    if camera.origin is not None:
        o = tuple(float(v) for v in camera.origin)
    elif "origin" in c:
        o = tuple(float(v) for v in c["origin"])
    else:
        raise HeapflowError("--origin: give the pixel of x = 0, z = 0")
    if camera.level is not None:
        for p in camera.level:
            cal.check_point(p, src.width, src.height, "--level", where)
        th = cal.tilt_from_points(*camera.level)
    else:
        th = float(camera.tilt) if camera.tilt is not None else float(c.get("tilt", 0.0))
    calib = cal.Calibration(s, o, th).check(src.width, src.height, where)
    if camera.roi is not None:
        src.set_roi(camera.roi)
    elif "roi" in c:
        src.set_roi(cal.ROI(*(int(v) for v in c["roi"])))
    return calib


def _track_one(path: Path, t0_i, camera: CameraSetup, c: dict, settings: SurfaceSettings,
               width: float | None, progress: bool) -> dict:
    """Track the surface of one input and bin it in time."""
    from .fields import bin_time, detect_feed_change, track_surface
    from .frames import open_frames
    from .surface import SurfaceFinder

    fps = camera.fps if camera.fps is not None else c.get("fps")
    src = open_frames(path, fps=fps)
    calib = _calibrate(src, camera, c, str(path))
    n_frames = src.n_frames
    finder = SurfaceFinder(polarity=settings.polarity, run_length=settings.run_length)
    with progress_bar(progress, f"surface {path.name}", _FRAME_COLUMNS,
                      transient=True) as update:

        def frames_done(n):
            update(n, n_frames, frames=f"{n}/{n_frames if n_frames else '?'}")

        track = track_surface(src, calib, finder, bin_width=settings.bin_width, x_max=width,
                              progress=frames_done, statistic=settings.bin_statistic)
    if t0_i == "auto":
        t0_i = detect_feed_change(track)
    tc, h, n = bin_time(track, t0=t0_i or 0.0, window=settings.window)
    if tc.size == 0:
        raise HeapflowError(f"{path}: shorter than one {settings.window:g} s window")
    attrs = {"scale": calib.scale, "origin_px": list(calib.origin), "tilt": calib.tilt,
             "roi": src.roi.text() if src.roi else "full frame", "fps": src.fps,
             "polarity": settings.polarity, "run_length": settings.run_length,
             "bin_statistic": settings.bin_statistic}
    return {"run": (tc, track.x, h, n), "t0": t0_i, "summary": track.summary(),
            "attrs": attrs}


def _combine(tracked: list[dict], videos: Sequence[Path], settings: SurfaceSettings):
    """One Dataset of h(t, x): the single input's, or the mean over the experiments."""
    from .fields import average_experiments, surface_dataset

    runs = [r["run"] for r in tracked]
    if len(runs) == 1:
        tc, x, h, n = runs[0]
        ds = surface_dataset(tc, x, h, frames=n)
    else:
        tc, x, mean, std, n = average_experiments([(r[0], r[1], r[2]) for r in runs],
                                                  window=settings.window,
                                                  bin_width=settings.bin_width)
        ds = surface_dataset(tc, x, mean, std=std, n=n)
    t0_found = [r["t0"] for r in tracked]
    ds.attrs.update(
        kind="measured", source="video", inputs=", ".join(str(p) for p in videos),
        n_experiments=len(runs), bin_width=settings.bin_width, window=settings.window,
        t_change_video=", ".join("none" if v is None else f"{v:.4f}" for v in t0_found),
        time_origin="feed change" if t0_found[0] is not None else "video start",
        method="Otsu threshold + first background-to-particle transition per column, "
               "sub-pixel; mean over bins and windows",
        **{k: (", ".join(map(str, v)) if isinstance(v, list) else v)
           for k, v in tracked[-1]["attrs"].items()},
    )
    return ds


def _derive(ds, c: dict, t0_first, width, q1, q2, diameter, feed_zone_width):
    """h~, q~, the front and C when q1, d and W are known. Returns (ds, C)."""
    run_attrs = c.get("run_attrs", {}) if isinstance(c.get("run_attrs"), dict) else {}
    q1 = q1 if q1 is not None else run_attrs.get("q1")
    q2 = q2 if q2 is not None else run_attrs.get("q2")
    diameter = diameter if diameter is not None else run_attrs.get("diameter")
    if feed_zone_width is None:
        feed_zone_width = run_attrs.get("feed_zone_width", 0.0)
    derived = None
    if q1 is not None or diameter is not None:
        if q1 is None or diameter is None or width is None:
            raise HeapflowError("--q1: h~ and the front need --q1, --diameter and --width")
        if t0_first is None:
            raise HeapflowError("--q1: h~ needs the feed change: give --t0")
        from .front import derive_surface_fields, propagation_constant

        ds = derive_surface_fields(ds, q1, width, diameter,
                                   feed_zone_width=feed_zone_width or 0.0, q2=q2)
        try:
            derived = propagation_constant(ds)
        except HeapflowError as exc:
            derived = str(exc)
    if width is not None:
        ds.attrs["width"] = float(width)
    return ds, derived


def surface_from_videos(videos: Sequence, output=None, *, camera: CameraSetup | None = None,
                        calibration=None, t0=None, width: float | None = None,
                        q1: float | None = None, q2: float | None = None,
                        diameter: float | None = None, feed_zone_width: float | None = None,
                        settings: SurfaceSettings | None = None,
                        progress: bool = False) -> SurfaceResult:
    """The heap surface h(x, t) from videos (or image folders) through the glass front
    wall: Otsu threshold, first background-to-particle transition per pixel column
    (sub-pixel), ``settings.bin_width`` (5 mm) x bins, ``settings.window`` (0.1 s) time
    windows; several inputs are repeated experiments, aligned on the feed change and
    averaged.

    ``camera`` (:class:`CameraSetup`) maps pixels to metres; what it leaves None comes
    from ``calibration`` (a JSON file path or its dict, see :func:`read_calibration`).
    ``t0``: the video time (s) of the feed change, one value or one per input, or
    ``"auto"`` (detected from the surface rise); default the calibration's, else t = video
    time. ``width`` W (m) stops the x bins at the endwall. With the feed rates ``q1``
    (``q2`` recorded) in m^2/s, the particle diameter ``diameter`` (m; front threshold
    d/2), W and the feed zone width (m), also h~, x_f, the slopes and C (defaults: the
    calibration's ``run_attrs``). Writes netCDF to ``output`` when given; ``progress``
    shows a progress bar per input. Returns a :class:`SurfaceResult`.
    """
    from ..io.netcdf import write_fields

    videos = [Path(v) for v in videos]
    if not videos:
        raise HeapflowError("surface: give at least one video or image folder")
    if calibration is None:
        c = {}
    else:
        c = dict(calibration) if isinstance(calibration, dict) else read_calibration(calibration)
    camera = camera or CameraSetup()
    settings = settings or SurfaceSettings()
    width = width if width is not None else c.get("width")
    t0s = _t0_list(t0, len(videos), c)
    tracked = [_track_one(path, t0_i, camera, c, settings, width, progress)
               for path, t0_i in zip(videos, t0s, strict=True)]
    ds = _combine(tracked, videos, settings)
    ds, derived = _derive(ds, c, tracked[0]["t0"], width, q1, q2, diameter, feed_zone_width)
    for v in ds.data_vars:
        ds[v].encoding.update(zlib=True, complevel=4)
    if output is not None:
        output = Path(output)
        write_fields(ds, output)
    return SurfaceResult(ds, output, [r["summary"] for r in tracked],
                         [r["t0"] for r in tracked], derived)


def render_movie(rundir, output, *, scale: float | None = 7e-4, width_px: int | None = None,
                 fps: float | None = None, t_start: float | None = None,
                 t_end: float | None = None, z_max: float | None = None,
                 color_by: str | None = None, speed_max: float | None = None,
                 effects=None, crf: int = 18, seed: int = 0, progress: bool = False):
    """Draw the simulated heap of ``RUNDIR/run.h5`` as seen through the front wall
    (shaded discs on a dark background) and write a movie, one PNG or a PNG folder to
    ``output``, with the calibration in ``OUTPUT.json``
    (:func:`heapflow.video.render.render_run`). ``scale`` (m/px) or ``width_px`` sets the
    resolution, ``fps`` the frame rate (default: the snapshot rate), ``t_start``,
    ``t_end`` (s, after the feed change) the span, ``z_max`` (m) the top of the view,
    ``color_by`` None | "none" | "speed" (with ``speed_max`` in m/s at the top of the
    scale), ``effects`` the camera's blur, lighting and noise
    (:class:`~heapflow.video.render.CameraEffects`), ``crf`` the H.264 quality (0..51),
    ``seed`` the camera noise. Returns the :class:`~heapflow.video.render.RenderInfo`."""
    from .render import CameraEffects, render_run

    if color_by == "none":
        color_by = None
    if color_by not in (None, "speed"):
        raise HeapflowError(f"--color-by: none or speed, got {color_by!r}")
    effects = effects or CameraEffects()
    if effects.blur < 0 or effects.noise < 0 or not 0 <= effects.lighting < 1:
        raise HeapflowError("--blur, --noise must be >= 0 and --lighting in [0, 1)")
    if not 0 <= crf <= 51:
        raise HeapflowError(f"--crf: 0..51, got {crf}")
    output = Path(output)
    with progress_bar(progress, f"render {output.name}", _FRAME_COLUMNS,
                      transient=True) as update:

        def frames_done(n, total):
            update(n, total, frames=f"{n}/{total}")

        return render_run(rundir, output, scale=None if width_px else scale,
                          width_px=width_px, fps=fps, t_start=t_start, t_end=t_end,
                          z_max=z_max, color_by=color_by, speed_max=speed_max,
                          effects=effects, crf=crf, seed=seed, progress=frames_done)
