"""Measurement on other people's data (issue 16): LAMMPS dumps of any name in any order,
the reference state before the change, the stream's impact zone, the front fit's window
and its spread, the time-averaged flux, the steady check on a fields file."""

import gzip
import shutil

import numpy as np
import pytest

from heapflow.analysis.base import Frame, require_increasing
from heapflow.analysis.dumpset import DumpSeries, resolve_inputs
from heapflow.analysis.fields import ParticleFields, RunInfo, apply_fit_range, build_fields
from heapflow.analysis.fits import (
    fit_all,
    fit_front,
    front_window_spread,
    impact_zone_end,
    mean_slopes,
)
from heapflow.analysis.pipeline import analyze_runs
from heapflow.analysis.synthetic import (
    SyntheticHeap,
    dump_frames,
    sampled_bins,
    write_synthetic_run,
)
from heapflow.cli import main
from heapflow.errors import DataFileError, HeapflowError
from heapflow.io.dump import read_dump, write_dump

HEAP = SyntheticHeap(W=0.1, q1=11e-4, q2=35e-4, C=0.02, h_wall=0.008)
#: dumps every 0.025 s with t = 0 between two of them; W, T, q1, q2 given as options
TIMES = np.round(np.arange(-0.2125, 0.40, 0.025), 6)
OPTS = dict(width=HEAP.W, gap=0.004, q1=HEAP.q1, q2=HEAP.q2, feed_zone_width=0.02,
            diameter=0.002, phi_bar=0.58)


@pytest.fixture(scope="module")
def frames():
    return dump_frames(HEAP, TIMES, seed=1)


def _write(folder, frames, name, gz=False):
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for fr in frames:
        p = folder / name(fr["timestep"])
        write_dump(p, [fr])
        if gz:
            with open(p, "rb") as src, gzip.open(p.with_name(p.name + ".gz"), "wb") as dst:
                shutil.copyfileobj(src, dst)
            p.unlink()
            p = p.with_name(p.name + ".gz")
        paths.append(p)
    return paths


def _same(a, b):
    for v in ("surface_height", "flux", "h_dev", "x_front", "mean_slope", "velocity_x"):
        assert np.array_equal(a[v].values, b[v].values, equal_nan=True), v
    assert np.array_equal(a.t.values, b.t.values)


def test_dumps_of_any_name_give_identical_fields(frames, tmp_path):
    """d.STEP.gz, unpadded dump.STEP (text order != time order), *.lammpstrj in a folder
    of any name, a glob and loose files in shuffled order: the frames are ordered by the
    time read from each file, and the fields are the same array for array."""
    ref_dir = tmp_path / "padded"
    _write(ref_dir, frames, lambda s: f"dump.{s:010d}.lammpstrj")
    ref = analyze_runs([ref_dir], **OPTS)
    assert np.all(np.diff(ref.t.values) > 0)
    unpadded = _write(tmp_path / "whatever", frames, lambda s: f"dump.{s}")
    names = sorted(p.name for p in unpadded)
    steps = [int(n.split(".")[1]) for n in names]
    assert steps != sorted(steps)  # name order is not time order: the case that broke
    _write(tmp_path / "dgz", frames, lambda s: f"d.{s}", gz=True)
    variants = [[tmp_path / "whatever"], [tmp_path / "dgz"],
                [str(tmp_path / "dgz" / "d.*.gz")],
                list(np.random.default_rng(0).permutation([str(p) for p in unpadded]))]
    for paths in variants:
        runs = resolve_inputs(paths)
        assert len(runs) == 1 and len(runs[0].dumps) == len(frames)
        ds = analyze_runs(paths, **OPTS)
        _same(ds, ref)
        assert "ordered by ITEM: TIME" in ds.attrs["frames"] and ds.attrs["frame_gaps"] == 0


def test_duplicates_are_refused_and_gaps_reported(frames, tmp_path):
    paths = _write(tmp_path / "dup", frames[:6], lambda s: f"dump.{s}")
    shutil.copy(paths[2], tmp_path / "dup" / "copy.of.frame")
    with pytest.raises(DataFileError, match=r"duplicate frames: timestep \d+ .*copy.of.frame"):
        DumpSeries(sorted((tmp_path / "dup").iterdir()))
    gap = _write(tmp_path / "gap", frames[:3] + frames[5:8], lambda s: f"d.{s}")
    ser = DumpSeries(gap)
    assert len(ser.gaps) == 1 and ser.gaps[0]["missing"] == 2
    assert "1 gap(s), about 2 frame(s) missing" in ser.summary()
    assert [f.time for f in ser] == sorted(fr["time"] for fr in frames[:3] + frames[5:8])


def test_every_dump_custom_column_set_reads_the_same(frames, tmp_path):
    """id type x y z vx vy vz radius; with diameter beside or instead of radius; scaled
    xs ys zs; unwrapped xu yu zu; and frames without ITEM: TIME (ordered by TIMESTEP)."""
    fr = dict(frames[3])
    box = fr["box"]
    fr["diameter"] = 2 * fr["radius"]
    for k, c in enumerate("xyz"):
        fr[c + "s"] = (fr[c] - box[k, 0]) / (box[k, 1] - box[k, 0])
        fr[c + "u"] = fr[c]
    sets = {
        "plain": ("id", "type", "x", "y", "z", "vx", "vy", "vz", "radius"),
        "both": ("id", "type", "x", "y", "z", "vx", "vy", "vz", "radius", "diameter"),
        "diameter": ("id", "type", "x", "y", "z", "vx", "vy", "vz", "diameter"),
        "scaled": ("id", "type", "xs", "ys", "zs", "vx", "vy", "vz", "radius"),
        "unwrapped": ("id", "type", "xu", "yu", "zu", "vx", "vy", "vz", "diameter"),
    }
    for name, cols in sets.items():
        got = read_dump(write_dump(tmp_path / f"{name}.dump", [fr], columns=cols))[0]
        np.testing.assert_allclose(got.position, np.column_stack([fr["x"], fr["y"], fr["z"]]),
                                   rtol=0, atol=1e-15, err_msg=name)
        np.testing.assert_array_equal(got["radius"], fr["radius"], err_msg=name)
        np.testing.assert_array_equal(got["vx"], fr["vx"], err_msg=name)
    no_time = [{k: v for k, v in f.items() if k != "time"} for f in frames[:4]]
    paths = _write(tmp_path / "steps", no_time[::-1], lambda s: f"dump.{s}")
    with pytest.raises(HeapflowError, match="no 'ITEM: TIME'; give the time step"):
        DumpSeries(paths)
    ser = DumpSeries(paths, dt=1e-5)
    assert ser.time_source.startswith("TIMESTEP")
    np.testing.assert_allclose([f.time for f in ser], TIMES[:4] - TIMES[0], atol=1e-12)


def test_a_time_axis_that_does_not_increase_is_a_one_line_error(frames, tmp_path, capsys):
    with pytest.raises(HeapflowError, match=r"repeats at t = 0.1 s"):
        require_increasing([0.0, 0.1, 0.1], "x")
    with pytest.raises(HeapflowError, match="goes back"):
        require_increasing([0.0, 0.2, 0.1], "x")
    pf = ParticleFields([Frame.from_columns(t, np.array([[0.05, 0.002, 0.001]]), np.zeros(1),
                                            np.full(1, 0.001)) for t in (0.0, 0.02, 0.01)],
                        0.1, 0.004)
    with pytest.raises(HeapflowError, match="particle frames: the time axis goes back"):
        pf.run()
    ds = analyze_runs([_write(tmp_path / "ok", frames[:12], lambda s: f"d.{s}")[0].parent],
                      **OPTS)
    bad = ds.assign_coords(t=ds.t.values[::-1].copy())
    with pytest.raises(HeapflowError, match="the time axis goes back"):
        fit_all(bad)
    nc = tmp_path / "bad.nc"
    bad.to_netcdf(nc)
    capsys.readouterr()
    assert main(["fit", str(nc)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("heapflow: error:") and err.count("\n") == 1 and "goes back" in err


def test_reference_state_never_mixes_in_a_post_change_frame(tmp_path):
    """t = 0 between two frames (-0.025 and +0.025 s): the reference h(x, 0) is the mean of
    the surfaces of the last 0.5 s before the change carried along the q1 rise, so h~ is the
    fixture's exactly, at the first frame after the change too. Interpolating to t = 0
    (the old way) mixes half of that frame into the reference."""
    t = np.round(np.arange(-0.525, 0.6, 0.05), 6)
    heap = SyntheticHeap(W=0.3, C=0.05, h_wall=0.03)
    d = write_synthetic_run(tmp_path / "run", heap, t)
    ds = analyze_runs([d])
    assert ds.attrs["reference_t_last"] == pytest.approx(-0.025)
    assert ds.attrs["reference_frames"] == 10  # t = -0.475 .. -0.025: the last 0.5 s
    xs = ds.x_surface.values
    _, _, _, hd = heap.fields(xs, t)
    first = int(np.flatnonzero(t > 0)[0])
    true = np.interp(ds.x.values, xs, hd[first])
    np.testing.assert_allclose(ds.h_dev.values[first], true, atol=1e-9)
    assert np.abs(ds.h_dev.values[t < 0]).max() < 1e-9
    # the old interpolation to t = 0 halves the first frame's deviation (here by 0.5 mm)
    h = ds.surface_height.values
    old = h[first] - 0.5 * (h[first - 1] + h[first]) - heap.q1 / heap.W * 0.025
    np.testing.assert_allclose(old, 0.5 * true, atol=1e-9)
    assert np.abs(true).max() > 1e-3


def _impact_zone_fields(x_iz=0.07, tan_zone=0.25, tan_heap=0.55):
    """A steady q1 heap (W = 0.3 m, feed zone 3 cm) whose surface is flattened by the
    stream's impact between the feed zone and ``x_iz``; beyond it a gently concave surface
    (slope falling from ``tan_heap`` by 2 % to the endwall), rising at q1 / W."""
    W, x0, q1 = 0.3, 0.03, 11e-4
    xs = 0.005 * (np.arange(60) + 0.5)
    xb = 0.01 * (np.arange(30) + 0.5)

    def tan(x):
        return np.where(x < x_iz, tan_zone, tan_heap * (1 - 0.02 * (x - x_iz) / (W - x_iz)))

    fine = np.linspace(0, W, 3001)
    prof = -np.concatenate([[0.0], np.cumsum(0.5 * (tan(fine[1:]) + tan(fine[:-1]))
                                             * np.diff(fine))])
    prof += 0.03 - prof[-1]
    t = np.round(np.arange(-0.5, 0.51, 0.05), 6)
    hs = np.interp(xs, fine, prof)[None, :] + q1 / W * t[:, None]
    hb = np.interp(xb, fine, prof)[None, :] + q1 / W * t[:, None]
    ze = 0.002 * np.arange(int(hb.max() / 0.002) + 6)
    phi, u = sampled_bins(hb, q1 * (1 - xb / W) * np.ones_like(hb), ze, 0.58, 0.58, 0.006)
    info = RunInfo(width=W, gap=0.012, q1=q1, q2=q1, feed_zone_width=x0, diameter=0.002)
    ds = build_fields(t, xb, 0.5 * (ze[1:] + ze[:-1]), u, phi, xs, hs, info, phi_bar=0.58)
    return ds, fine, prof, x_iz


def test_impact_zone_is_found_and_left_out_of_every_angle(tmp_path, capsys):
    ds, fine, prof, x_iz = _impact_zone_fields()
    xi = float(ds.attrs["impact_zone_end"])
    assert xi == impact_zone_end(ds)
    # the steepest 5 cm slope window lies wholly beyond the flattened zone
    assert x_iz <= xi <= x_iz + 0.025 + 0.01
    assert ds.attrs["fit_x_min"] == xi and ds.attrs["fit_x_max"] == pytest.approx(0.3)

    def angle(lo, hi):
        sel = (fine >= lo) & (fine <= hi)
        return float(np.degrees(np.arctan(-np.polyfit(fine[sel], prof[sel], 1)[0])))

    fit = fit_all(ds)
    heap_angle = angle(xi, 0.3)
    assert fit["a_1"]["value"] == pytest.approx(heap_angle, abs=0.05)
    assert fit["a_2"]["value"] == pytest.approx(heap_angle, abs=0.05)
    assert heap_angle - angle(0.03, 0.3) > 0.4  # what including the zone would cost
    assert fit["fit_range"]["x_min"] == xi and "impact zone" in fit["fit_range"]["method"]
    assert fit["flux_slope"]["x_range"][0] >= xi - 1e-9
    # an explicit range overrides the impact zone, in analyze and in fit
    by_hand = apply_fit_range(ds.copy(), (0.03, 0.3))
    assert by_hand.attrs["fit_range_source"].startswith("given")
    assert mean_slopes(by_hand)["a_1"] == pytest.approx(angle(0.03, 0.3), abs=0.05)
    assert fit_all(ds, fit_range=(0.1, 0.2))["a_1"]["value"] == pytest.approx(
        angle(0.1, 0.2), abs=0.05)
    nc = tmp_path / "iz.nc"
    ds.to_netcdf(nc)
    capsys.readouterr()
    assert main(["fit", str(nc)]) == 0
    out = capsys.readouterr().out
    assert all(len(line) <= 80 for line in out.splitlines())
    words = " ".join(out.split())  # the notes are wrapped to 80 columns
    assert f"impact zone of the stream up to {100 * xi:.3g} cm" in words
    assert main(["fit", str(nc), "--fit-range", "10 cm:30 cm"]) == 0
    assert "over x = 10..30 cm (given (--fit-range)" in " ".join(capsys.readouterr().out.split())


def test_front_fit_window_and_its_spread():
    """An exact sqrt front gives the same C and n = 1/2 in every window; a front that runs
    ahead inside the impact zone (early points) biases a fit over all points but not the
    default window; noise gives a spread that brackets the chosen window's values."""
    W, C, x_iz = 0.3, 0.02, 0.06
    t = np.linspace(0.01, 4.0, 120)
    xf = np.sqrt(C * t)
    xf = np.where(xf < W, xf, W)
    sp = front_window_spread(t, xf, W, x_iz)
    assert sp["n_windows"] == 9
    assert sp["C"][1] - sp["C"][0] < 1e-9 * C
    assert abs(sp["exponent"][0] - 0.5) < 1e-6 and abs(sp["exponent"][1] - 0.5) < 1e-6
    early = np.where(xf < x_iz, 0.7 * xf, xf)  # early fronts held back inside the zone
    f_all = fit_front(t, early, W)
    f_win = fit_front(t, early, W, x_min=x_iz)
    assert abs(f_all["exponent"]["value"] - 0.5) > 0.03
    assert f_win["exponent"]["value"] == pytest.approx(0.5, abs=1e-6)
    assert f_win["x_window"] == [x_iz, W] and f_win["x_range"][0] >= x_iz
    noisy = xf + np.random.default_rng(2).normal(0, 0.003, xf.size)
    sp = front_window_spread(t, noisy, W, x_iz)
    one = fit_front(t, noisy, W, x_min=x_iz)
    assert sp["C"][0] <= one["C"]["value"] <= sp["C"][1] and sp["C"][1] > sp["C"][0]
    assert sp["exponent"][1] - sp["exponent"][0] > 0
    assert sp["exponent"][0] <= one["exponent"]["value"] <= sp["exponent"][1]


def test_fit_stores_the_window_and_the_time_origin(tmp_path):
    heap = SyntheticHeap(W=0.3, C=0.05, h_wall=0.03)
    d = write_synthetic_run(tmp_path / "run", heap, np.round(np.arange(-0.5, 3.0, 0.05), 6))
    fit = fit_all(analyze_runs([d], feed_delay=0.04))
    f = fit["front"]
    assert f["x_window"][0] == fit["fit_range"]["x_min"] and f["t_origin"] == 0.04
    assert f["spread"]["n_windows"] > 1
    lo, hi = f["spread"]["C"]
    assert lo <= fit["C"]["value"] <= hi
    assert fit["time_origin"]["value"] == 0.04
    assert "given (--feed-delay)" in fit["time_origin"]["method"]
    nodelay = analyze_runs([d])  # a synthetic run has no [feeder]: 0, with a note
    assert nodelay.attrs["feed_delay"] == 0.0
    assert "unknown, taken as 0" in nodelay.attrs["feed_delay_source"]


def test_flux_is_averaged_over_the_window_frames(tmp_path):
    """Frames every 0.01 s, window 0.05 s: each window's q is the mean of its frames'
    instantaneous q (u and phi averaged before q is formed) and is less noisy; frames
    every 0.05 s: q is instantaneous, and the output says so."""
    heap = SyntheticHeap(W=0.06, q1=11e-4, q2=11e-4, C=0.02, h_wall=0.006)
    t = np.round(np.arange(-0.2, 0.0, 0.01) + 0.005, 6)
    fr = dump_frames(heap, t, seed=3, velocity_noise=0.02)
    folder = tmp_path / "dense"
    _write(folder, fr, lambda s: f"dump.{s}")
    opts = dict(OPTS, width=heap.W, feed_zone_width=0.01)
    avg = analyze_runs([folder], window=0.05, **opts)
    inst = analyze_runs([folder], window=None, **opts)
    assert avg.attrs["frames_per_window"] == 5
    assert "averaged over the frames of each 0.05 s window" in avg.attrs["flux_time_average"]
    assert "not time-averaged" in inst.attrs["flux_time_average"]
    key = np.floor(inst.t.values / 0.05 + 1e-9)
    for k, tk in zip(np.unique(key), avg.t.values, strict=True):
        sel = key == k
        assert np.mean(inst.t.values[sel]) == pytest.approx(tk)
        np.testing.assert_allclose(avg.flux.values[list(avg.t.values).index(tk)],
                                   inst.flux.values[sel].mean(axis=0), rtol=1e-9, atol=1e-15)
    assert np.nanstd(avg.flux.values, axis=0).mean() < 0.7 * np.nanstd(inst.flux.values,
                                                                        axis=0).mean()
    sparse = tmp_path / "sparse"
    _write(sparse, fr[::5], lambda s: f"dump.{s}")
    one = analyze_runs([sparse], window=0.05, **opts)
    assert one.attrs["frames_per_window"] == 1
    assert "not time-averaged: the frames are no denser" in one.attrs["flux_time_average"]


def test_cli_reads_a_glob_and_steady_reads_a_fields_file(frames, tmp_path, capsys):
    _write(tmp_path / "x", frames, lambda s: f"d.{s}", gz=True)
    nc = tmp_path / "f.nc"
    args = ["analyze", str(tmp_path / "x" / "d.*"), "-o", str(nc), "--quiet", "--width",
            "10 cm", "--gap", "4 mm", "--q1", "11 cm^2/s", "--q2", "35 cm^2/s",
            "--feed-zone-width", "2 cm", "--phi-bar", "0.58"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert all(len(line) <= 80 for line in out.splitlines()[1:])  # the notes after "wrote"
    out = " ".join(out.split())
    assert f"frames: {len(frames)} frame(s) from {len(frames)} file(s)" in out
    assert "feed delay: 0 s, unknown, taken as 0" in out
    assert main(["steady", str(nc)]) in (0, 1)
    out = capsys.readouterr().out
    assert "per third (upstream, middle, endwall):" in out
    assert "rise velocity per third (mm/s, upstream to endwall):" in out


def _in_units(frames, style):
    """The frames as LAMMPS writes them in unit style ``style``."""
    from heapflow.io.dump import UNIT_STYLES

    L, T = UNIT_STYLES[style]
    out = []
    for fr in frames:
        g = dict(fr)
        for k in ("x", "y", "z", "radius"):
            g[k] = fr[k] / L
        for k in ("vx", "vy", "vz"):
            g[k] = fr[k] * T / L
        g["box"] = fr["box"] / L
        g["time"] = fr["time"] / T
        out.append(g)
    return out


def test_dumps_in_other_lammps_units_give_the_si_numbers(frames, tmp_path, capsys):
    """units cgs and micro, said by ITEM: UNITS or by --units, give the numbers of the SI
    dumps; cgs without either stops in one line naming the unit problem before binning
    (it used to report a packing fraction of 38 and angles near -85 deg)."""
    ref_dir = tmp_path / "si"
    _write(ref_dir, frames, lambda s: f"dump.{s}")
    ref = analyze_runs([ref_dir], **OPTS)
    for style in ("cgs", "micro"):
        said = tmp_path / f"{style}_said"
        said.mkdir()
        for fr in _in_units(frames, style):
            write_dump(said / f"dump.{fr['timestep']}", [fr], units=style)
        bare = tmp_path / f"{style}_bare"
        _write(bare, _in_units(frames, style), lambda s: f"dump.{s}")
        for ds in (analyze_runs([said], **OPTS), analyze_runs([bare], units=style, **OPTS)):
            np.testing.assert_allclose(ds.t.values, ref.t.values, rtol=1e-12, atol=1e-12)
            for v in ("surface_height", "flux", "velocity_x", "mean_slope"):
                np.testing.assert_allclose(ds[v].values, ref[v].values, rtol=1e-9,
                                           atol=1e-12, equal_nan=True, err_msg=v)
        with pytest.raises(DataFileError, match=r"positions span x = .*outside the heap.*"
                                                r"other units than si.*--units"):
            analyze_runs([bare], **OPTS)
        with pytest.raises(DataFileError, match=f"the dumps say ITEM: UNITS {style}"):
            analyze_runs([said], units="si", **OPTS)
    rc = main(["analyze", str(tmp_path / "cgs_bare"), "-o", str(tmp_path / "f.nc"),
               "--width", "0.1", "--gap", "0.004", "--q1", "11 cm^2/s", "--q2", "35 cm^2/s",
               "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--units" in err[0], err
    assert not (tmp_path / "f.nc").exists()
    with pytest.raises(DataFileError, match="units lj have no physical scale"):
        analyze_runs([tmp_path / "cgs_bare"], units="lj", **OPTS)


def _mirrored(frames, width):
    out = []
    for fr in frames:
        g = dict(fr)
        g["x"] = width - fr["x"]
        g["vx"] = -fr["vx"]
        out.append(g)
    return out


def test_a_heap_fed_at_the_right_wall_is_found_and_gives_the_same_numbers(frames, tmp_path,
                                                                          capsys):
    """The same heap fed at x = W (x -> W - x, vx -> -vx): the feed side is found from
    the data and said, and the fields are those of the heap fed at x = 0 (it used to
    give negative angles and fluxes without a word); --feed-side overrides."""
    ref_dir = tmp_path / "left"
    _write(ref_dir, frames, lambda s: f"dump.{s}")
    ref = analyze_runs([ref_dir], **OPTS)
    assert ref.attrs["feed_side"] == "left"
    right = tmp_path / "right"
    _write(right, _mirrored(frames, HEAP.W), lambda s: f"dump.{s}")
    ds = analyze_runs([right], **OPTS)
    assert ds.attrs["feed_side"] == "right" and "higher at x = W" in ds.attrs["feed_side_source"]
    assert "mirrored" in ds.attrs["feed_side_source"]
    for v in ("surface_height", "flux", "velocity_x", "mean_slope", "x_front"):
        np.testing.assert_allclose(ds[v].values, ref[v].values, rtol=1e-9, atol=1e-12,
                                   equal_nan=True, err_msg=v)
    assert np.nanmean(ds["mean_slope"].values) == pytest.approx(
        np.nanmean(ref["mean_slope"].values))
    forced = analyze_runs([right], feed_side="left", **OPTS)  # taken at its word
    assert forced.attrs["feed_side"] == "left"
    assert not np.allclose(forced["flux"].values, ref["flux"].values, equal_nan=True)
    with pytest.raises(HeapflowError, match="--feed-side: must be auto, left or right"):
        analyze_runs([right], feed_side="up", **OPTS)
    assert main(["analyze", str(right), "-o", str(tmp_path / "f.nc"), "--width", "0.1",
                 "--gap", "0.004", "--q1", "11 cm^2/s", "--q2", "35 cm^2/s", "--quiet"]) == 0
    assert "feed side: right, from the data" in " ".join(capsys.readouterr().out.split())


def test_the_coarse_grained_fields_of_a_heap_fed_at_the_right_wall(frames, tmp_path):
    """--cg finds the feed side as the bins do and mirrors the frames: the CG fields of
    the heap fed at x = W are those of the heap fed at x = 0; our own runs refuse
    --feed-side right."""
    from heapflow.analysis.cg import analyze_run_cg

    ref_dir, right = tmp_path / "left", tmp_path / "right"
    _write(ref_dir, frames, lambda s: f"dump.{s}")
    _write(right, _mirrored(frames, HEAP.W), lambda s: f"dump.{s}")
    ref = analyze_run_cg(ref_dir, "gauss", 0.004, **OPTS)
    ds = analyze_run_cg(right, "gauss", 0.004, **OPTS)
    assert ref.attrs["feed_side"] == "left" and ds.attrs["feed_side"] == "right"
    for v in ("packing_fraction", "velocity_x", "surface_height", "flux", "mean_slope"):
        np.testing.assert_allclose(ds[v].values, ref[v].values, rtol=1e-9, atol=1e-12,
                                   equal_nan=True, err_msg=v)
    ours = tmp_path / "ours"
    ours.mkdir()
    (ours / "run.h5").write_bytes(b"")  # refused before it is read
    with pytest.raises(HeapflowError, match="heapflow's own runs are fed at x = 0"):
        analyze_run_cg(ours, "gauss", feed_side="right")


def test_the_falling_feed_stream_is_kept_out_of_the_surface():
    """A bed 2 cm deep with a dense falling column above x < 2 cm: with the particles'
    vertical speed known (snapshots, dumps with vz) the column falls at 2 m/s and is not
    surface; the bed under it is. Without vz the column counts (nothing to tell it by)."""
    from heapflow.analysis.fields import FALLING_SPEED

    rng = np.random.default_rng(3)
    r = 1e-3
    bed = np.array([[x, y, z] for x in np.arange(r, 0.1, 2 * r) for y in (0.001, 0.003, 0.005)
                    for z in np.arange(r, 0.02, 2 * r)])
    column = np.array([[x, y, z] for x in np.arange(r, 0.02, 2 * r) for y in (0.001, 0.003, 0.005)
                       for z in np.arange(0.05, 0.15, 2 * r)])
    pos = np.vstack([bed, column]) + rng.uniform(-1e-5, 1e-5, (len(bed) + len(column), 3))
    vz = np.concatenate([np.zeros(len(bed)), np.full(len(column), -2.0)])
    assert 2.0 > FALLING_SPEED

    def surface(velocity_z):
        frames = [Frame.from_columns(t, pos, np.zeros(len(pos)), np.full(len(pos), r),
                                     velocity_z=velocity_z) for t in (0.0, 0.01)]
        res = ParticleFields(frames, 0.1, 0.006, window=0.02).run().results
        return res.x_surface, res.surface_height[0]

    xs, h = surface(vz)
    under = xs < 0.018
    assert np.all(np.abs(h[under] - 0.02) < 0.004), h[under]
    xs, h_none = surface(None)
    assert np.all(h_none[under] > 0.1), h_none[under]  # the column counted
    assert np.allclose(h[~under], h_none[~under])  # elsewhere nothing changes
