"""Video surface finder throughput on 1920x1080 frames, streamed, with peak memory.

A synthetic heap (W = 0.65 m, d = 2 mm) is rendered at 1920x1080 with camera blur, uneven
lighting and noise; its distinct frames are cycled into an H.264 movie of ``--seconds``
at 60 frames/s. Each method then streams the whole movie in a fresh process (so that the
peak resident memory is its own) and reports frames per second and peak RSS:

* ``decode``: PyAV decoding to grey frames only (the floor every method pays);
* ``heapflow``: :class:`heapflow.video.fields.track_surface` with the numba kernels
  (strip histograms, Otsu, first transition) and the 5 mm binning - what
  ``heapflow surface`` runs;
* ``numpy``: the same method in plain numpy (``strip_histograms_numpy``,
  ``first_transition_numpy``), the peer;
* ``kernel-only`` rows time the finder on one in-memory frame (no decoding).

Run:  flock /tmp/heapflow-bench.lock python benchmarks/bench_video.py [--seconds 30]
Real time is 60 frames/s; a long movie (e.g. --seconds 180) shows the memory is bounded.
``--accuracy`` instead measures h, x_f and C from rendered synthetic heaps against the
known surface and the particle analysis (packing and optical surfaces), for three camera
qualities; with ``--rundir RUNDIR`` also on a DEM run, against the optical (projected)
particle surface, the like-for-like one, and the packing surface.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

FPS = 60


def make_movie(workdir: Path, seconds: float, distinct: int = 30) -> tuple[Path, dict]:
    from heapflow.video.render import (
        CameraEffects,
        View,
        camera_effects,
        render_frame,
        write_frames,
    )
    from heapflow.video.synthetic import SyntheticHeap

    heap = SyntheticHeap(width=0.65, gap=0.006, q1=11e-4, q2=26e-4, h_end=0.005)
    scale = (heap.width + 0.02) / 1920
    view = View(scale, -0.01, heap.width + 0.01, -0.01, -0.01 + 1080 * scale)
    assert (view.width_px, view.height_px) == (1920, 1080)
    rng = np.random.default_rng(0)
    fx = CameraEffects(blur=1.0, lighting=0.3, noise=0.01)
    frames = []
    for k in range(distinct):
        p = heap.particles(k / FPS, rng)
        img = render_frame(p["position"], p["radius"], view, heap.width, heap.gap,
                           ids=p["ids"])
        frames.append(camera_effects(img, fx, rng))
    n = int(round(seconds * FPS))
    path = workdir / f"heap_{seconds:g}s.mp4"
    gen = (frames[i % distinct] for i in range(n))
    write_frames(path, gen, FPS, (1920, 1080), crf=23)
    c0, r_bottom = view.to_pixel(0.0, 0.0)
    c1, _ = view.to_pixel(heap.width, 0.0)
    cal = {"scale": scale, "origin": list(view.origin),
           "roi": [int(np.ceil(c0 + 0.5)), 0, int(np.floor(c1 + 0.5)),
                   int(np.floor(r_bottom + 0.5))], "frames": n}
    return path, cal


def _status(key: str) -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def rss_mb() -> float:
    """Peak resident memory of this process (MB): VmHWM, which (unlike ru_maxrss) does not
    inherit the parent's peak across fork + exec."""
    v = _status("VmHWM")
    return v if v == v else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def current_rss_mb() -> float:
    """Resident memory now (MB)."""
    return _status("VmRSS")


def worker(mode: str, video: str, cal: dict) -> dict:
    from heapflow.video.calibration import ROI, Calibration
    from heapflow.video.fields import track_surface
    from heapflow.video.frames import open_frames
    from heapflow.video.surface import (
        SurfaceFinder,
        first_transition_numpy,
        otsu_threshold,
        strip_histograms_numpy,
    )

    class NumpyFinder(SurfaceFinder):
        def find(self, img):
            hist = strip_histograms_numpy(img, self.strip_width, self.hist_step)
            _, eta, lo, hi = otsu_threshold(hist)
            if eta[-1] < self.eta_min:
                return None
            level = 0.5 * (lo + hi)
            ok = (eta[:-1] >= self.eta_min) & (lo[:-1] < level[-1]) & (hi[:-1] > level[-1])
            strip = np.where(ok, level[:-1], level[-1])
            weak = 0.5 * (strip + np.where(ok, lo[:-1], lo[-1]))
            cols = img.shape[1]
            return first_transition_numpy(
                img, np.repeat(strip, self.strip_width)[:cols], self.run_length,
                weak=np.repeat(weak, self.strip_width)[:cols], fill=self.fill)

    src = open_frames(video, roi=ROI(*cal["roi"]))
    calib = Calibration(cal["scale"], tuple(cal["origin"]))
    # warm up (numba compile or load from cache) on one frame, outside the timing
    first = next(g for _, g in open_frames(video, roi=ROI(*cal["roi"])) if g is not None)
    SurfaceFinder().find(first)
    base = current_rss_mb()
    samples = [base]

    def sample(n):
        if n % 60 == 0:
            samples.append(current_rss_mb())

    t0 = time.perf_counter()
    if mode == "decode":
        n = 0
        for n, _ in enumerate(src, start=1):
            sample(n)
        valid = float("nan")
    else:
        finder = SurfaceFinder() if mode == "heapflow" else NumpyFinder()
        track = track_surface(src, calib, finder, progress=sample)
        n = track.n_frames
        valid = float(np.isfinite(track.height).mean())
    dt = time.perf_counter() - t0
    return {"mode": mode, "frames": n, "seconds": dt, "fps": n / dt,
            "streaming_rss_mb": max(samples), "rss_before_mb": base,
            "peak_rss_mb": rss_mb(), "valid_bins": valid}


def kernel_only(cal: dict, video: str, repeat: int = 20) -> dict:
    from heapflow.video.calibration import ROI
    from heapflow.video.frames import open_frames
    from heapflow.video.surface import SurfaceFinder, first_transition_numpy

    img = next(g for _, g in open_frames(video, roi=ROI(*cal["roi"])) if g is not None)
    img = np.ascontiguousarray(img)
    f = SurfaceFinder()
    f.find(img)
    th = f.thresholds(img)

    def best(fn):
        ts = []
        for _ in range(repeat):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        return float(np.median(ts))

    return {
        "shape": list(img.shape),
        "heapflow_ms": 1e3 * best(lambda: f.find(img)),
        "numpy_transition_ms": 1e3 * best(
            lambda: first_transition_numpy(img, th[0], 8, weak=th[1])),
        "numba_transition_ms": 1e3 * best(
            lambda: __import__("heapflow.video.surface", fromlist=["x"]).first_transition(
                img, th[0], 8, weak=th[1])),
    }


def accuracy(work: Path) -> list[dict]:
    """The surface, front and C from rendered movies of the synthetic heap (W = 0.3 m,
    d = 2 mm, 0.7 mm/px, 20 frames/s) against the known surface and against the
    particle-based analysis of the same run (``heapflow.analysis``)."""
    import xarray as xr

    from heapflow.analysis.fits import fit_front
    from heapflow.analysis.pipeline import analyze_run
    from heapflow.cli import main as cli
    from heapflow.video.front import derive_surface_fields
    from heapflow.video.render import CameraEffects, render_run
    from heapflow.video.synthetic import SyntheticHeap, write_synthetic_run

    heap = SyntheticHeap()
    times = np.round(np.arange(-0.5, 3.0 + 1e-9, 0.05), 10)
    write_synthetic_run(work / "run", heap, times, t_change=1.0, seed=4)
    parts = analyze_run(work / "run", source="snapshots", window=0.1, q1=heap.q1,
                        q2=heap.q2, diameter=heap.diameter)
    opt = analyze_run(work / "run", source="snapshots", window=0.1, q1=heap.q1,
                      q2=heap.q2, diameter=heap.diameter, surface="optical")
    tp = parts.t.values - (1.0 if np.nanmin(parts.t.values) > 0 else 0.0)
    out = []
    for name, fx in (("clean", CameraEffects()),
                     ("blur 1 px, lighting 0.3, noise 3 %", CameraEffects(1.0, 0.3, 0.03)),
                     ("blur 1.5 px, lighting 0.5, noise 6 %", CameraEffects(1.5, 0.5, 0.06))):
        mp4 = work / "m.mp4"
        render_run(work / "run", mp4, effects=fx, seed=1)
        cli(["surface", str(mp4), "--calibration", str(mp4) + ".json", "--q1", "11 cm^2/s",
             "--diameter", "2mm", "-o", str(work / "m.nc"), "--quiet"])
        ds = xr.open_dataset(work / "m.nc").load()
        known = ds[["surface_height"]].copy()
        known["surface_height"] = (("t", "x"), heap.bin_average(ds.x.values, ds.t.values))
        known = derive_surface_fields(known, heap.q1, heap.width, heap.diameter)
        e = ds.surface_height.values - known.surface_height.values
        hv = ds.surface_height.interp(t=tp).interp(x=parts.x_surface.values).values
        ep = hv - parts.surface_height_fine.values
        eo = hv - opt.surface_height_fine.values
        xf, xk = ds.x_front.values, known.x_front.values
        both = np.isfinite(xf) & np.isfinite(xk) & (xk < heap.width)
        cv = fit_front(ds.t.values, xf, heap.width)["C"]
        ck = fit_front(ds.t.values, xk, heap.width)["C"]
        out.append({"camera": name, "rms_known_mm": 1e3 * np.sqrt(np.nanmean(e**2)),
                    "bias_known_mm": 1e3 * np.nanmean(e),
                    "rms_particles_mm": 1e3 * np.sqrt(np.nanmean(ep**2)),
                    "rms_optical_mm": 1e3 * np.sqrt(np.nanmean(eo**2)),
                    "front_rms_mm": 1e3 * np.sqrt(np.mean((xf[both] - xk[both]) ** 2)),
                    "C_video": cv, "C_known": ck})
    return out


DEM_CAMERAS = (("blur 1 px, lighting 0.3, noise 3 %", (1.0, 0.3, 0.03)),
               ("blur 1.5 px, lighting 0.5, noise 6 %", (1.5, 0.5, 0.06)))


def dem_comparison(rundir: Path, work: Path, camera=(1.0, 0.3, 0.03)) -> dict:
    """Video surface of a DEM run (rendered at 0.7 mm/px with ``camera`` = blur (px),
    lighting, noise) against the particle analysis of the same snapshots, beyond the feed zone:

    * the optical surface (``analyze_run(..., surface="optical")``: the projected coverage
      of the grains' discs, union over the gap, falls to 1/2; the like-for-like surface);
    * the packing surface (the default: phi falls to phi_bulk / 2, 5 mm columns);
    * on the 10 mm x 2 mm bins, the heights where phi falls to 0.2 and 0.1 phi_bulk;

    and h~, x_f and C from the video against those from the optical particle surface."""
    import xarray as xr

    from heapflow.analysis.fits import fit_front
    from heapflow.analysis.pipeline import analyze_run
    from heapflow.analysis.surface import bulk_packing_fraction, surface_height
    from heapflow.cli import main as cli
    from heapflow.video.render import CameraEffects, render_run

    mp4 = work / "dem.mp4"
    render_run(rundir, mp4, effects=CameraEffects(*camera), seed=1)
    cli(["surface", str(mp4), "--calibration", str(mp4) + ".json", "-o",
         str(work / "dem.nc"), "--quiet"])
    v = xr.open_dataset(work / "dem.nc").load()
    p = analyze_run(rundir, source="snapshots", window=0.1, surface="optical")
    t = p.t.values
    x0 = float(p.attrs.get("feed_zone_width", 0.0))
    xs = p.x_surface.values
    beyond = xs - 0.5 * (xs[1] - xs[0]) >= x0 - 1e-9
    rows = []
    hv = v.surface_height.interp(t=t).interp(x=xs).values
    for name, hp in (
        ("optical (half the width covered by the visible heap, 5 mm columns)",
         p.surface_height_fine.values),
        ("packing, the default (phi falls to phi_bulk / 2, 5 mm columns)",
         p.surface_height_packing.values),
    ):
        d = (hv - hp)[:, beyond]
        rows.append({"particle surface": name, "d": d, "t_rms": _rms_t(d)})
    phi, z = p.packing_fraction.values, p.z.values
    pb = bulk_packing_fraction(phi)
    hv10 = v.surface_height.interp(t=t).interp(x=p.x.values).values
    for fr in (0.2, 0.1):
        d = (hv10 - surface_height(phi, z, pb, fraction=fr))[:, p.x.values >= x0]
        rows.append({"particle surface": f"phi falls to {fr:g} phi_bulk (10 mm x 2 mm bins)",
                     "d": d, "t_rms": _rms_t(d)})
    for r in rows:
        d = r.pop("d")
        r["bias_mm"] = 1e3 * float(np.nanmean(d))
        r["rms_mm"] = 1e3 * float(np.sqrt(np.nanmean(d**2)))
        r["n"] = int(np.isfinite(d).sum())
        r["t"] = [float(t[0]), float(t[-1])]
    out = {"rows": rows, "t": t.tolist()}
    if "h_dev" in v:
        hd = v.h_dev.interp(t=t).interp(x=p.x.values).values - p.h_dev.values
        hd = hd[:, p.x.values >= x0]
        out["h_dev_rms_mm"] = 1e3 * float(np.sqrt(np.nanmean(hd**2)))
        W = float(p.attrs["width"])
        xv = v.x_front.interp(t=t).values
        xp = p.x_front.values
        both = np.isfinite(xv) & np.isfinite(xp) & (t > 0)
        out["front"] = list(zip(t[both].tolist(), xv[both].tolist(), xp[both].tolist(),
                                strict=True))
        # both from the arrival of the change on the heap (the run's feed delay)
        t0 = float(p.attrs.get("feed_delay", 0.0))
        out["t_origin"] = t0
        for key, tt, xx in (("C_video", v.t.values, v.x_front.values),
                            ("C_particles", t, xp)):
            try:
                ff = fit_front(tt, xx, W, t_origin=t0)
                out[key] = ff["C"]
                out[key.replace("C_", "exponent_")] = ff["exponent"]
            except Exception as exc:  # too few fronts before the wall on a short run
                out[key] = {"error": str(exc)}
    return out


def _rms_t(d) -> list[float]:
    """RMS over x at every time (mm)."""
    with np.errstate(invalid="ignore"):
        return (1e3 * np.sqrt(np.nanmean(np.asarray(d) ** 2, axis=-1))).tolist()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="movie length (s at 60 fps)")
    ap.add_argument("--workdir", type=Path, default=None, help="keep the movie here")
    ap.add_argument("--methods", default="decode,heapflow,numpy",
                    help="comma-separated subset of decode, heapflow, numpy")
    ap.add_argument("--accuracy", action="store_true",
                    help="instead: accuracy of h, x_f and C on rendered synthetic heaps")
    ap.add_argument("--rundir", type=Path, default=None,
                    help="with --accuracy: also compare with the analysis of this DEM run")
    ap.add_argument("--dem-only", action="store_true",
                    help="with --accuracy --rundir: skip the synthetic heaps")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--video", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--cal", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(worker(a.worker, a.video, json.loads(a.cal))))
        return 0
    if a.accuracy:
        rows = []
        if not a.dem_only:
            with tempfile.TemporaryDirectory() as d:
                rows = accuracy(Path(d))
        print("| camera | h RMS vs known (mm) | h bias (mm) | h RMS vs particle analysis, "
              "packing (mm) | h RMS vs particle analysis, optical (mm) "
              "| x_f RMS (mm) | C video (m^2/s) | C known surface (m^2/s) |")
        print("|---|---|---|---|---|---|---|---|")
        for r in rows:
            cv, ck = r["C_video"], r["C_known"]
            print(f"| {r['camera']} | {r['rms_known_mm']:.2f} | {r['bias_known_mm']:+.2f} | "
                  f"{r['rms_particles_mm']:.2f} | {r['rms_optical_mm']:.2f} | "
                  f"{r['front_rms_mm']:.1f} | "
                  f"{cv['value']:.4f} [{cv['ci'][0]:.4f}, {cv['ci'][1]:.4f}] | "
                  f"{ck['value']:.4f} [{ck['ci'][0]:.4f}, {ck['ci'][1]:.4f}] |")
        for cam_name, cam in DEM_CAMERAS if a.rundir is not None else ():
            with tempfile.TemporaryDirectory() as d:
                res = dem_comparison(a.rundir, Path(d), cam)
            rows = res["rows"]
            print(f"\nDEM run {a.rundir} (t = {rows[0]['t'][0]:g} .. {rows[0]['t'][1]:g} s, "
                  f"beyond the feed zone), camera {cam_name}: video h minus particle h")
            print("| particle surface | bias (mm) | RMS (mm) | values |")
            print("|---|---|---|---|")
            for r in rows:
                print(f"| {r['particle surface']} | {r['bias_mm']:+.2f} | {r['rms_mm']:.2f} | "
                      f"{r['n']} |")
            ts = " ".join(f"{v:g}" for v in res["t"])
            for r in rows[:2]:
                print(f"RMS per time ({r['particle surface'].split(' ')[0].strip(',')}; "
                      f"t = {ts} s): "
                      + " ".join(f"{v:.2f}" for v in r["t_rms"]))
            if "h_dev_rms_mm" in res:
                print(f"h~ video - h~ optical particles: RMS {res['h_dev_rms_mm']:.2f} mm")
                print("x_f (t, video, particles) mm: " + "; ".join(
                    f"{tt:g}: {1e3 * a_:.1f}, {1e3 * b_:.1f}" for tt, a_, b_ in res["front"]))
                for key, name in (("C_video", "video"), ("C_particles", "optical particles")):
                    c = res[key]
                    print(f"C {name}: " + (c["error"] if "error" in c else
                          f"{c['value']:.4f} [{c['ci'][0]:.4f}, {c['ci'][1]:.4f}] m^2/s"))
                    e = res.get(key.replace("C_", "exponent_"))
                    if e:
                        print(f"  front exponent {name}: {e['value']:.3f} "
                              f"[{e['ci'][0]:.3f}, {e['ci'][1]:.3f}]")
                print(f"(t from the arrival of the change, {res.get('t_origin', 0):.3g} s "
                      "after the feed change)")
        return 0
    tmp = None
    if a.workdir is None:
        tmp = tempfile.TemporaryDirectory()
        work = Path(tmp.name)
    else:
        work = a.workdir
        work.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    video = work / f"heap_{a.seconds:g}s.mp4"
    if video.is_file() and (work / (video.name + ".json")).is_file():  # reuse the movie
        cal = json.loads((work / (video.name + ".json")).read_text())
    else:
        video, cal = make_movie(work, a.seconds)
        (work / (video.name + ".json")).write_text(json.dumps(cal))
    print(f"movie: {video.name}, {cal['frames']} frames 1920x1080 at {FPS} fps, "
          f"{video.stat().st_size / 1e6:.0f} MB, made in {time.perf_counter() - t:.0f} s; "
          f"ROI {cal['roi']}")
    rows = []
    for mode in a.methods.split(","):
        out = subprocess.run([sys.executable, __file__, "--worker", mode, "--video",
                              str(video), "--cal", json.dumps(cal)], capture_output=True,
                             text=True)
        if out.returncode != 0:
            raise SystemExit(f"worker {mode} failed: {out.stderr.strip()[-2000:]}")
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
    print("| method | frames | frames/s | x real time | RSS before (MB) | max RSS while "
          "streaming (MB) | process peak RSS (MB) | bins with a surface |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['mode']} | {r['frames']} | {r['fps']:.0f} | {r['fps'] / FPS:.2f} | "
              f"{r['rss_before_mb']:.0f} | {r['streaming_rss_mb']:.0f} | "
              f"{r['peak_rss_mb']:.0f} | {r['valid_bins']:.3f} |")
    k = kernel_only(cal, str(video))
    print(f"kernel only, one {k['shape'][1]}x{k['shape'][0]} ROI frame: heapflow finder "
          f"{k['heapflow_ms']:.1f} ms; first transition numba {k['numba_transition_ms']:.1f}"
          f" ms vs numpy {k['numpy_transition_ms']:.1f} ms")
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
