"""End to end: a synthetic heap with a known surface -> rendered movie with camera blur,
uneven lighting and noise -> ``heapflow surface`` -> h(x, t), the front and C, compared
with the known surface and with the particle-based analysis of the same run."""

import json
import math

import imageio.v3 as iio
import numpy as np
import pytest
import xarray as xr

from heapflow.cli import main
from heapflow.video.front import derive_surface_fields, propagation_constant
from heapflow.video.render import CameraEffects, View, render_frame, render_run
from heapflow.video.surface import SurfaceFinder
from heapflow.video.synthetic import SyntheticHeap, write_synthetic_run

HEAP = SyntheticHeap()  # W = 0.3 m, T = 6 mm, d = 2 mm, q1 = 11 -> q2 = 17 cm^2/s
T_CHANGE = 1.0  # simulation time of the feed change in run.h5
CAMERA = CameraEffects(blur=1.0, lighting=0.3, noise=0.03)


@pytest.fixture(scope="module")
def movie(tmp_path_factory):
    d = tmp_path_factory.mktemp("video")
    times = np.round(np.arange(-0.5, 3.0 + 1e-9, 0.05), 10)  # 20 snapshots per second
    write_synthetic_run(d / "run", HEAP, times, t_change=T_CHANGE, seed=4)
    a = render_run(d / "run", d / "a.mp4", scale=0.0007, effects=CAMERA, seed=1)
    b = render_run(d / "run", d / "b.mp4", scale=0.0007, effects=CAMERA, seed=2,
                   t_start=-0.3, t_end=2.0, z_max=(a.origin[1] + 0.5) * 0.0007)
    assert b.origin == pytest.approx(a.origin) and b.frame_size == a.frame_size
    return d, a, b


def _known(ds):
    """The known surface on the video's grid, with the same derived quantities."""
    k = ds.copy()
    k["surface_height"] = (("t", "x"), HEAP.bin_average(ds.x.values, ds.t.values))
    return derive_surface_fields(k[["surface_height"]], HEAP.q1, HEAP.width, HEAP.diameter)


def _rms(a):
    return float(np.sqrt(np.nanmean(np.square(a))))


def test_render_writes_calibration_and_a_heap_through_glass(movie):
    d, a, _ = movie
    assert a.fps == pytest.approx(20.0) and a.n_frames == 71
    assert a.t0_video == pytest.approx(0.5)
    side = json.loads((d / "a.mp4.json").read_text())
    assert side["scale"] == pytest.approx(0.0007) and len(side["roi"]) == 4
    view = View(0.0007, -0.01, HEAP.width + 0.01, -0.01, 0.2)
    p = HEAP.particles(1.0, np.random.default_rng(0))
    img = render_frame(p["position"], p["radius"], view, HEAP.width, HEAP.gap,
                       ids=p["ids"])
    c, r = view.to_pixel(0.15, HEAP.surface_height(0.15, 1.0))
    c, r = int(round(float(c))), int(round(float(r)))
    above, below = img[: r - 8, c].mean(), img[r + 4 : r + 40, c].mean()
    assert above < 0.06 and below > 0.35  # dark background, lit grains
    # on the clean frame the surface is within a third of a pixel of the known one
    c0, c1 = int(0.02 / view.scale), int((HEAP.width - 0.01) / view.scale)  # ROI: no walls
    rows = SurfaceFinder().find((img[:, c0:c1].mean(axis=2) * 255).astype(np.uint8))
    cols = np.arange(c0, c1)
    xs, zs = (cols + 0.5) * view.scale + view.x_min, view.z_max - (rows + 0.5) * view.scale
    inside = (xs > 0.01) & (xs < HEAP.width - 0.01)
    err = zs[inside] - HEAP.surface_height(xs[inside], 1.0)
    assert abs(np.nanmedian(err)) < 0.35 * view.scale
    # colour by speed: the flowing layer and the static bed differ in hue
    rgb = render_frame(p["position"], p["radius"], view, HEAP.width, HEAP.gap, ids=p["ids"],
                       velocity=p["velocity"], color_by="speed", speed_max=0.3)
    top, deep = rgb[r + 2, c], rgb[r + 60, c]
    assert np.argmax(top) != np.argmax(deep) or abs(top[0] - deep[0]) > 0.2


def test_surface_from_video_matches_known_surface_front_and_C(movie, tmp_path):
    d, a, _ = movie
    out = tmp_path / "a.nc"
    rc = main(["surface", str(d / "a.mp4"), "--calibration", str(d / "a.mp4.json"),
               "--q1", "11 cm^2/s", "--q2", "17 cm^2/s", "--diameter", "2mm", "-o",
               str(out), "--quiet"])
    assert rc == 0
    ds = xr.open_dataset(out).load()
    assert ds.surface_height.dims == ("t", "x") and ds.x.attrs["units"] == "m"
    assert ds.attrs["scale"] == pytest.approx(0.0007)
    np.testing.assert_allclose(np.diff(ds.t.values), 0.1, atol=1e-9)
    k = _known(ds)
    err = ds.surface_height.values - k.surface_height.values
    assert np.isfinite(err).mean() > 0.97
    assert _rms(err) < 1e-3  # the requirement: 1 mm RMS at 0.7 mm/px
    # the front, by the paper's definition, on both
    xf, xk = ds.x_front.values, k.x_front.values
    both = np.isfinite(xf) & np.isfinite(xk) & (xk < HEAP.width)
    assert both.sum() >= 15
    assert _rms(xf[both] - xk[both]) < 0.01
    cv, ck = propagation_constant(ds), propagation_constant(k)
    half = math.hypot(cv["ci"][1] - cv["value"], ck["ci"][1] - ck["value"])
    assert abs(cv["value"] - ck["value"]) < half


def test_video_agrees_with_particle_analysis_of_the_same_run(movie, tmp_path):
    from heapflow.analysis.pipeline import analyze_run

    d, _, _ = movie
    rc = main(["surface", str(d / "a.mp4"), "--calibration", str(d / "a.mp4.json"), "-o",
               str(tmp_path / "a.nc"), "--quiet"])
    assert rc == 0
    video = xr.open_dataset(tmp_path / "a.nc").load()
    # q1, q2, d come from run.h5 through the render's calibration file
    assert video.attrs["q1"] == pytest.approx(HEAP.q1) and "x_front" in video
    parts = analyze_run(d / "run", source="snapshots", window=0.1, q1=HEAP.q1, q2=HEAP.q2,
                        diameter=HEAP.diameter)
    t = parts.t.values
    if np.nanmin(t) > 0.0:  # snapshot times not yet shifted by t_change in the analysis
        t = t - T_CHANGE
    hp = parts.surface_height_fine.values
    hv = video.surface_height.interp(t=t).interp(x=parts.x_surface.values).values
    assert np.isfinite(hv - hp).mean() > 0.9
    assert _rms(hv - hp) < 1e-3
    # like for like: the optical surface of the particles (what the camera sees through
    # the front wall, heapflow.analysis.optical) against the video
    opt = analyze_run(d / "run", source="snapshots", window=0.1, q1=HEAP.q1, q2=HEAP.q2,
                      diameter=HEAP.diameter, surface="optical")
    ho = opt.surface_height_fine.values
    assert np.isfinite(hv - ho).mean() > 0.9
    assert _rms(hv - ho) < 0.5e-3
    assert abs(np.nanmean(hv - ho)) < 0.3e-3
    # the front and C of the video against those of the optical particle surface
    from heapflow.analysis.fits import fit_front

    fit = {}
    for key, ds, tt in (("video", video, video.t.values), ("particles", opt, t)):
        fit[key] = fit_front(tt, ds.x_front.values, HEAP.width)["C"]
    cv, cp = fit["video"], fit["particles"]
    half = math.hypot(cv["ci"][1] - cv["value"], cp["ci"][1] - cp["value"])
    assert abs(cv["value"] - cp["value"]) < half


def test_repeated_experiments_aligned_on_detected_feed_change(movie, tmp_path, capsys):
    d, a, b = movie
    out = tmp_path / "ab.nc"
    rc = main(["surface", str(d / "a.mp4"), str(d / "b.mp4"), "--scale", "0.7mm/px",
               "--origin", f"{a.origin[0]},{a.origin[1]}", "--roi",
               ",".join(map(str, a.roi)), "--t0", "auto", "-o", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    t0s = [float(v) for v in text.split("feed change at video time ")[1].split("\n")[0]
           .replace(" s", "").split(",")]
    assert t0s == pytest.approx([a.t0_video, b.t0_video], abs=0.051)
    ds = xr.open_dataset(out).load()
    assert int(ds.n_experiments.max()) == 2 and ds.attrs["n_experiments"] == 2
    err = ds.surface_height.values - HEAP.bin_average(ds.x.values, ds.t.values)
    assert _rms(err) < 1e-3
    # the spread between the two videos is the camera noise: well below a millimetre
    assert np.nanmedian(ds.surface_height_std.values) < 3e-4


def test_image_folder_with_a_dropped_frame(movie, tmp_path, capsys):
    d, a, _ = movie
    folder = tmp_path / "frames"
    f = render_run(d / "run", folder, effects=CAMERA, t_start=0.5, t_end=1.5, seed=3)
    assert (folder / "calibration.json").is_file()
    files = sorted(folder.glob("*.png"))
    assert len(files) == 21
    files[7].unlink()
    rc = main(["surface", str(folder), "--scale", "0.7mm/px", "--origin",
               f"{f.origin[0]},{f.origin[1]}", "--roi", ",".join(map(str, f.roi)),
               "--fps", "20", "--t0", "-0.5", "-o", str(tmp_path / "f.nc"), "--quiet"])
    assert rc == 0
    assert "1 missing (frame 7)" in capsys.readouterr().out
    ds = xr.open_dataset(tmp_path / "f.nc").load()
    np.testing.assert_allclose(ds.t.values[[0, -1]], [0.6, 1.5], atol=1e-9)
    err = ds.surface_height.values - HEAP.bin_average(ds.x.values, ds.t.values)
    assert _rms(err) < 1e-3
    assert iio.imread(files[0]).shape == (f.frame_size[1], f.frame_size[0], 3)


def test_bad_inputs_give_one_line_errors(movie, tmp_path, capsys):
    d, a, _ = movie
    base = ["surface", "--scale", "0.7mm/px", "--origin", f"{a.origin[0]},{a.origin[1]}",
            "-o", str(tmp_path / "x.nc"), "--quiet"]

    def err(*args):
        rc = main([base[0], *args, *base[1:]])
        lines = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(lines) == 1
        return lines[0]

    w, h = a.frame_size
    assert f"outside the {w}x{h} image of" in err(str(d / "a.mp4"), "--roi", f"0,0,{w + 5},{h}")
    cut = tmp_path / "cut.mp4"
    cut.write_bytes((d / "a.mp4").read_bytes()[: (d / "a.mp4").stat().st_size // 2])
    assert "cut.mp4: frame" in err(str(cut)) and "truncated" in err(str(cut))
    rc = main(["surface", str(d / "a.mp4"), "--scale", "0.7mm/px", "--origin", "9999,5",
               "-o", str(tmp_path / "x.nc"), "--quiet"])
    assert rc == 2 and "origin: 9999,5 is outside" in capsys.readouterr().err
    assert not (tmp_path / "x.nc").exists()  # nothing half-written
    rc = main(["surface", str(d / "a.mp4"), "--points", f"0,0,{w + 100},0", "--distance",
               "0.3m", "--origin", "5,5", "-o", str(tmp_path / "x.nc"), "--quiet"])
    assert rc == 2 and f"--points: point {w + 100},0 is outside" in capsys.readouterr().err
    rc = main(["render", str(tmp_path / "norun"), "-o", str(tmp_path / "n.mp4"), "--quiet"])
    assert rc == 2 and "run file not found" in capsys.readouterr().err


def test_surface_workflow_from_python(movie):
    from heapflow.errors import HeapflowError
    from heapflow.video.pipeline import CameraSetup, SurfaceSettings, surface_from_videos

    d, a, _ = movie
    res = surface_from_videos([d / "a.mp4"], calibration=d / "a.mp4.json",
                              camera=CameraSetup(tilt=0.0), q1=HEAP.q1, diameter=2e-3)
    assert res.output is None and res.n_inputs == 1 and isinstance(res.C, dict)
    assert res.t0_video == [pytest.approx(a.t0_video)]
    assert res.dataset.attrs["scale"] == pytest.approx(0.0007)
    with pytest.raises(HeapflowError, match="--polarity"):
        SurfaceSettings(polarity="grey")
    with pytest.raises(HeapflowError, match="--t0: 2 values for 1 inputs"):
        surface_from_videos([d / "a.mp4"], calibration=d / "a.mp4.json", t0=[0.1, 0.2])
