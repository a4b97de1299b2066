"""``heapflow surface`` (heap surface from experiment videos) and ``heapflow render``
(movies of simulated heaps as seen through the glass front wall)."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import typer


def _q(value: str | None, kind: str, key: str) -> float | None:
    if value is None:
        return None
    from ..units import parse_quantity

    return parse_quantity(value, kind, key=key)


@contextlib.contextmanager
def _progress_bar(enabled: bool, label: str, total: int | None):
    """Yield ``update(n)`` that moves a rich progress bar to ``n`` (or does nothing)."""
    if not enabled:
        yield lambda *a: None
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), transient=True) as bar:
        task = bar.add_task(label, total=total)

        def update(n, total_=None):
            bar.update(task, completed=n, total=total_ or total)

        yield update


def _read_calibration(path: Path) -> dict:
    from ..errors import DataFileError

    try:
        d = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise DataFileError(f"{path}: calibration file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataFileError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(d, dict) or "scale" not in d or "origin" not in d:
        raise DataFileError(f"{path}: a calibration needs 'scale' and 'origin'")
    return d


def register(app: typer.Typer) -> None:
    @app.command("surface")
    def surface_cmd(
        inputs: list[Path] = typer.Argument(..., help="Video file(s) or image folder(s); "
                                            "several: repeated experiments, averaged."),
        output: Path = typer.Option(..., "-o", "--output", help="netCDF fields file."),
        scale: str = typer.Option(None, help="Pixel size, e.g. '0.7mm/px'."),
        points: str = typer.Option(None, help="Two pixels COL1,ROW1,COL2,ROW2 a known "
                                   "--distance apart (instead of --scale)."),
        distance: str = typer.Option(None, help="Distance between --points, e.g. '650mm'."),
        origin: str = typer.Option(None, help="Pixel COL,ROW of x = 0, z = 0 (bottom of the "
                                   "left wall)."),
        tilt: float = typer.Option(None, help="Tilt of the camera (degrees, counter-"
                                   "clockwise): how a horizontal line appears."),
        level: str = typer.Option(None, help="Two pixels COL1,ROW1,COL2,ROW2 on a "
                                  "horizontal line (the bottom wall): sets the tilt."),
        roi: str = typer.Option(None, help="Region of interest COL0,ROW0,COL1,ROW1 (pixels, "
                                "half-open); exclude the feeder and the walls."),
        fps: float = typer.Option(None, help="Frames per second (default: the file's; 60 "
                                  "for image folders)."),
        t0: str = typer.Option(None, help="Video time of the feed change (s): one value, "
                               "one per input (comma-separated), or 'auto' (detected from "
                               "the surface rise). Default: t = video time."),
        calibration: Path = typer.Option(None, help="JSON calibration (as written by "
                                         "'heapflow render': scale, origin, fps, t0, ROI, "
                                         "W, q1, q2, d); options given here win."),
        width: str = typer.Option(None, help="Heap width W: x bins stop at the endwall."),
        q1: str = typer.Option(None, help="Feed rate before the change (e.g. '11 cm^2/s'): "
                               "with --width and --diameter, also writes h~, x_f, slopes."),
        q2: str = typer.Option(None, help="Feed rate after the change (recorded)."),
        diameter: str = typer.Option(None, help="Particle diameter d (front threshold d/2)."),
        feed_zone_width: str = typer.Option(None, "--feed-zone-width",
                                            help="Feed zone width (front scan starts there)."),
        polarity: str = typer.Option("auto", help="auto | bright (particles brighter than "
                                     "the background) | dark."),
        run_length: int = typer.Option(8, "--run-length", help="Pixels below a transition "
                                       "that must be mostly particles (about 3 grain "
                                       "diameters; skips flying grains and noise)."),
        bin_width: str = typer.Option("5mm", "--bin-width", help="Horizontal bin width."),
        bin_statistic: str = typer.Option("median", "--bin-statistic", help="median (robust "
                                          "to grains bouncing above the heap) | mean of "
                                          "the pixel columns in a bin."),
        window: str = typer.Option("0.1s", help="Time window of the averages."),
        progress: bool = typer.Option(True, "--progress/--quiet", help="Progress bar."),
    ):
        """Heap surface h(x, t) from videos through the glass front wall: Otsu threshold,
        first background-to-particle transition per pixel column (sub-pixel), 5 mm bins,
        0.1 s windows, experiments aligned on the feed change and averaged."""
        from ..errors import HeapflowError
        from ..io.netcdf import write_fields
        from ..video import calibration as cal
        from ..video.fields import (
            average_experiments,
            bin_time,
            detect_feed_change,
            surface_dataset,
            track_surface,
        )
        from ..video.frames import open_frames
        from ..video.surface import SurfaceFinder

        c = _read_calibration(calibration) if calibration is not None else {}
        if polarity not in ("auto", "bright", "dark"):
            raise HeapflowError(f"--polarity: auto, bright or dark, got {polarity!r}")
        if bin_statistic not in ("median", "mean"):
            raise HeapflowError(f"--bin-statistic: median or mean, got {bin_statistic!r}")
        if run_length < 1:
            raise HeapflowError(f"--run-length: must be at least 1, got {run_length}")
        bw = _q(bin_width, "length", "--bin-width")
        win = _q(window, "time", "--window")
        if not (bw and bw > 0) or not (win and win > 0):
            raise HeapflowError("--bin-width and --window must be positive")
        fps = fps if fps is not None else c.get("fps")
        W = _q(width, "length", "--width") if width is not None else c.get("width")
        t0s: list[float | str | None]
        t0_text = t0 if t0 is not None else (str(c["t0_video"]) if "t0_video" in c else None)
        if t0_text is None:
            if len(inputs) > 1:
                raise HeapflowError("--t0: several inputs must be aligned on the feed "
                                    "change: give --t0 values or --t0 auto")
            t0s = [None]
        elif t0_text.strip().lower() == "auto":
            t0s = ["auto"] * len(inputs)
        else:
            parts = [p for p in t0_text.split(",") if p.strip()]
            vals = [_q(p.strip(), "time", "--t0") for p in parts]
            if len(vals) == 1:
                vals = vals * len(inputs)
            if len(vals) != len(inputs):
                raise HeapflowError(f"--t0: {len(vals)} values for {len(inputs)} inputs")
            t0s = list(vals)

        runs, t0_found, summaries, attrs = [], [], [], {}
        for path, t0_i in zip(inputs, t0s, strict=True):
            src = open_frames(path, fps=fps)
            where = str(path)
            if scale is not None:
                s = cal.parse_scale(scale)
            elif points is not None:
                if distance is None:
                    raise HeapflowError("--points: give --distance too")
                p1, p2 = cal.parse_points(points, "--points")
                for p in (p1, p2):
                    cal.check_point(p, src.width, src.height, "--points", where)
                s = cal.scale_from_points(p1, p2, _q(distance, "length", "--distance"))
            elif "scale" in c:
                s = float(c["scale"])
            else:
                raise HeapflowError("--scale: give the pixel size (or --points and "
                                    "--distance, or --calibration)")
            if origin is not None:
                o = cal.parse_point(origin, "--origin")
            elif "origin" in c:
                o = tuple(float(v) for v in c["origin"])
            else:
                raise HeapflowError("--origin: give the pixel of x = 0, z = 0")
            if level is not None:
                a, b = cal.parse_points(level, "--level")
                for p in (a, b):
                    cal.check_point(p, src.width, src.height, "--level", where)
                th = cal.tilt_from_points(a, b)
            else:
                th = float(tilt) if tilt is not None else float(c.get("tilt", 0.0))
            calib = cal.Calibration(s, o, th).check(src.width, src.height, where)
            if roi is not None:
                src.set_roi(cal.ROI.parse(roi))
            elif "roi" in c:
                src.set_roi(cal.ROI(*(int(v) for v in c["roi"])))
            with _progress_bar(progress, f"surface {path.name}", src.n_frames) as update:
                track = track_surface(src, calib, SurfaceFinder(polarity=polarity,
                                                                run_length=run_length),
                                      bin_width=bw, x_max=W, progress=update,
                                      statistic=bin_statistic)
            if t0_i == "auto":
                t0_i = detect_feed_change(track)
            t0_found.append(t0_i)
            tc, h, n = bin_time(track, t0=t0_i or 0.0, window=win)
            if tc.size == 0:
                raise HeapflowError(f"{path}: shorter than one {win:g} s window")
            runs.append((tc, track.x, h, n))
            summaries.append(track.summary())
            attrs = {"scale": s, "origin_px": list(o), "tilt": th,
                     "roi": src.roi.text() if src.roi else "full frame", "fps": src.fps,
                     "polarity": polarity, "run_length": run_length,
                     "bin_statistic": bin_statistic}
        if len(runs) == 1:
            tc, x, h, n = runs[0]
            ds = surface_dataset(tc, x, h, frames=n)
        else:
            tc, x, mean, std, n = average_experiments([(r[0], r[1], r[2]) for r in runs],
                                                      window=win, bin_width=bw)
            ds = surface_dataset(tc, x, mean, std=std, n=n)
        ds.attrs.update(
            kind="measured", source="video", inputs=", ".join(str(p) for p in inputs),
            n_experiments=len(runs), bin_width=bw, window=win,
            t_change_video=", ".join("none" if v is None else f"{v:.4f}" for v in t0_found),
            time_origin="feed change" if t0_found[0] is not None else "video start",
            method="Otsu threshold + first background-to-particle transition per column, "
                   "sub-pixel; mean over bins and windows",
            **{k: (", ".join(map(str, v)) if isinstance(v, list) else v)
               for k, v in attrs.items()},
        )
        run_attrs = c.get("run_attrs", {}) if isinstance(c.get("run_attrs"), dict) else {}
        qq1 = _q(q1, "flux", "--q1") if q1 is not None else run_attrs.get("q1")
        qq2 = _q(q2, "flux", "--q2") if q2 is not None else run_attrs.get("q2")
        dd = _q(diameter, "length", "--diameter") if diameter is not None \
            else run_attrs.get("diameter")
        fz = _q(feed_zone_width, "length", "--feed-zone-width") \
            if feed_zone_width is not None else run_attrs.get("feed_zone_width", 0.0)
        derived = None
        if qq1 is not None or dd is not None:
            if qq1 is None or dd is None or W is None:
                raise HeapflowError("--q1: h~ and the front need --q1, --diameter and --width")
            if t0_found[0] is None:
                raise HeapflowError("--q1: h~ needs the feed change: give --t0")
            from ..video.front import derive_surface_fields, propagation_constant

            ds = derive_surface_fields(ds, qq1, W, dd, feed_zone_width=fz or 0.0, q2=qq2)
            try:
                derived = propagation_constant(ds)
            except HeapflowError as exc:
                derived = str(exc)
        if W is not None:
            ds.attrs["width"] = float(W)
        for v in ds.data_vars:
            ds[v].encoding.update(zlib=True, complevel=4)
        write_fields(ds, output)
        for line in summaries:
            typer.echo(line)
        if any(v is not None for v in t0_found):
            typer.echo("feed change at video time " + ", ".join(
                f"{v:.3f} s" for v in t0_found if v is not None))
        if isinstance(derived, dict):
            lo, hi = derived["ci"]
            typer.echo(f"C = {derived['value']:.4g} m^2/s (95% CI {lo:.4g} .. {hi:.4g})")
        elif derived:
            typer.echo(f"C: {derived}")
        typer.echo(f"wrote {output}: {ds.sizes['t']} times x {ds.sizes['x']} x-bins from "
                   f"{len(runs)} input(s)")

    @app.command("render")
    def render_cmd(
        rundir: Path = typer.Argument(..., help="Run directory (RUNDIR/run.h5)."),
        output: Path = typer.Option(..., "-o", "--output", help="heap.mp4 (.mkv, .avi), "
                                    "frame.png (one frame) or a folder (PNG sequence)."),
        scale: str = typer.Option("0.7mm/px", help="Pixel size, e.g. '0.7mm/px'."),
        width_px: int = typer.Option(None, "--width-px", help="Frame width in pixels "
                                     "(instead of --scale)."),
        fps: float = typer.Option(None, help="Frames per second (default: snapshot rate)."),
        t_start: str = typer.Option(None, "--t-start", help="First frame time (after the "
                                    "feed change)."),
        t_end: str = typer.Option(None, "--t-end", help="Last frame time."),
        z_max: str = typer.Option(None, "--z-max", help="Top of the view (default: the "
                                  "highest grain + 2 cm)."),
        color_by: str = typer.Option("none", "--color-by", help="none | speed."),
        speed_max: str = typer.Option(None, "--speed-max", help="Speed at the top of the "
                                      "colour scale (default: 99.5th percentile)."),
        blur: float = typer.Option(0.0, help="Camera blur (px)."),
        lighting: float = typer.Option(0.0, help="Uneven lighting, fractional fall-off."),
        noise: float = typer.Option(0.0, help="Sensor noise (fraction of full scale)."),
        crf: int = typer.Option(18, help="H.264 quality (0 lossless .. 51 worst)."),
        seed: int = typer.Option(0, help="Seed of the camera noise."),
        progress: bool = typer.Option(True, "--progress/--quiet", help="Progress bar."),
    ):
        """Draw the simulated heap as seen through the front wall (shaded discs on a dark
        background) and write a movie; the calibration goes to OUTPUT.json."""
        from ..errors import HeapflowError
        from ..video.calibration import parse_scale
        from ..video.render import CameraEffects, render_run, sidecar_path

        if color_by not in ("none", "speed"):
            raise HeapflowError(f"--color-by: none or speed, got {color_by!r}")
        if blur < 0 or lighting < 0 or noise < 0 or not 0 <= lighting < 1:
            raise HeapflowError("--blur, --noise must be >= 0 and --lighting in [0, 1)")
        if not 0 <= crf <= 51:
            raise HeapflowError(f"--crf: 0..51, got {crf}")
        with _progress_bar(progress, f"render {output.name}", None) as update:
            info = render_run(
                rundir, output, scale=None if width_px else parse_scale(scale),
                width_px=width_px, fps=fps, t_start=_q(t_start, "time", "--t-start"),
                t_end=_q(t_end, "time", "--t-end"), z_max=_q(z_max, "length", "--z-max"),
                color_by=None if color_by == "none" else color_by,
                speed_max=_q(speed_max, "velocity", "--speed-max"),
                effects=CameraEffects(blur=blur, lighting=lighting, noise=noise), crf=crf,
                seed=seed, progress=update,
            )
        w, h = info.frame_size
        typer.echo(
            f"wrote {output}: {info.n_frames} frames {w}x{h} at {info.fps:g} fps, "
            f"{info.scale * 1e3:.4g} mm/px; origin {info.origin[0]:.2f},{info.origin[1]:.2f}; "
            f"feed change at video time {info.t0_video:.4g} s; calibration in "
            f"{sidecar_path(output)}"
        )
