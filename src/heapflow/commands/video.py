"""``heapflow surface`` (heap surface from experiment videos) and ``heapflow render``
(movies of simulated heaps as seen through the glass front wall)."""

from __future__ import annotations

from pathlib import Path

import typer


def _t0_option(text: str | None):
    """--t0: None, "auto" or a list of times (s)."""
    from ..units import parse_option

    if text is None or text.strip().lower() == "auto":
        return text if text is None else "auto"
    return [parse_option(p.strip(), "time", "--t0") for p in text.split(",") if p.strip()]


def check_video_inputs(inputs: list[Path]) -> None:
    """Refuse, naming the real cause, inputs that are heapflow's own files rather than
    videos or image folders: a netCDF fields file or a run directory."""
    from ..errors import ConfigError
    from ..io.rundir import RUN_FILE

    for p in inputs:
        p = Path(p)
        if p.suffix.lower() in (".nc", ".nc4", ".netcdf"):
            raise ConfigError(f"{p}: a netCDF fields file, not a video or an image folder "
                              f"('heapflow fit {p}' and 'heapflow figures {p}' read it)")
        if p.suffix.lower() in (".h5", ".hdf5") or (p.is_dir() and (p / RUN_FILE).is_file()):
            raise ConfigError(f"{p}: a heapflow run, not a video or an image folder "
                              "('heapflow analyze' measures its surface; 'heapflow render' "
                              "makes a movie of it for this command)")


def register(app: typer.Typer) -> None:
    _register_surface(app)
    _register_render(app)


def _register_surface(app: typer.Typer) -> None:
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
        quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
        old_progress: bool = typer.Option(False, "--progress", hidden=True),
    ):
        """Heap surface h(x, t) from videos through the glass front wall: Otsu threshold,
        first background-to-particle transition per pixel column (sub-pixel), 5 mm bins,
        0.1 s windows, experiments aligned on the feed change and averaged."""
        from ..units import parse_option
        from ..video import calibration as cal

        check_video_inputs(inputs)
        from ..video.pipeline import CameraSetup, SurfaceSettings, surface_from_videos

        settings = SurfaceSettings(
            polarity=polarity, run_length=run_length, bin_statistic=bin_statistic,
            bin_width=parse_option(bin_width, "length", "--bin-width"),
            window=parse_option(window, "time", "--window"))
        camera = CameraSetup(
            scale=parse_option(scale, "scale", "--scale"),
            points=cal.parse_points(points, "--points") if points is not None else None,
            distance=parse_option(distance, "length", "--distance"),
            origin=cal.parse_point(origin, "--origin") if origin is not None else None,
            tilt=tilt,
            level=cal.parse_points(level, "--level") if level is not None else None,
            roi=cal.ROI.parse(roi) if roi is not None else None, fps=fps)
        res = surface_from_videos(
            inputs, output, camera=camera, calibration=calibration, t0=_t0_option(t0),
            width=parse_option(width, "length", "--width"),
            q1=parse_option(q1, "flux", "--q1"), q2=parse_option(q2, "flux", "--q2"),
            diameter=parse_option(diameter, "length", "--diameter"),
            feed_zone_width=parse_option(feed_zone_width, "length", "--feed-zone-width"),
            settings=settings, progress=not quiet)
        for line in res.summaries:
            typer.echo(line)
        if any(v is not None for v in res.t0_video):
            typer.echo("feed change at video time " + ", ".join(
                f"{v:.3f} s" for v in res.t0_video if v is not None))
        if isinstance(res.C, dict):
            lo, hi = res.C["ci"]
            typer.echo(f"C = {res.C['value']:.4g} m^2/s (95% CI {lo:.4g} .. {hi:.4g})")
        elif res.C:
            typer.echo(f"C: {res.C}")
        ds = res.dataset
        typer.echo(f"wrote {output}: {ds.sizes['t']} times x {ds.sizes['x']} x-bins from "
                   f"{res.n_inputs} input(s)")


def _register_render(app: typer.Typer) -> None:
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
        quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
        old_progress: bool = typer.Option(False, "--progress", hidden=True),
    ):
        """Draw the simulated heap as seen through the front wall (shaded discs on a dark
        background) and write a movie; the calibration goes to OUTPUT.json."""
        from ..units import parse_option
        from ..video.pipeline import render_movie
        from ..video.render import CameraEffects, sidecar_path

        info = render_movie(
            rundir, output, scale=parse_option(scale, "scale", "--scale"),
            width_px=width_px, fps=fps, t_start=parse_option(t_start, "time", "--t-start"),
            t_end=parse_option(t_end, "time", "--t-end"),
            z_max=parse_option(z_max, "length", "--z-max"), color_by=color_by,
            speed_max=parse_option(speed_max, "velocity", "--speed-max"),
            effects=CameraEffects(blur=blur, lighting=lighting, noise=noise), crf=crf,
            seed=seed, progress=not quiet)
        w, h = info.frame_size
        typer.echo(
            f"wrote {output}: {info.n_frames} frames {w}x{h} at {info.fps:g} fps, "
            f"{info.scale * 1e3:.4g} mm/px; origin {info.origin[0]:.2f},{info.origin[1]:.2f}; "
            f"feed change at video time {info.t0_video:.4g} s; calibration in "
            f"{sidecar_path(output)}"
        )
