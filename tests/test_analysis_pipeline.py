"""Run directory -> fields: sampled fields, particle snapshots, LAMMPS dumps, ensembles,
and clear errors for directories that lack what the analysis needs."""

import shutil

import numpy as np
import pytest

from heapflow.analysis.fits import fit_all
from heapflow.analysis.front import front_position
from heapflow.analysis.pipeline import analyze_run, analyze_runs
from heapflow.analysis.synthetic import SyntheticHeap, write_synthetic_run
from heapflow.errors import DataFileError, HeapflowError
from heapflow.io.dump import write_dump
from heapflow.io.runstore import open_run

# a reduced heap: W = 0.3 m, C scaled so that the front reaches the wall at the same time
HEAP = SyntheticHeap(W=0.3, C=0.117 * (0.3 / 0.69) ** 2, h_wall=0.03)
T = np.arange(-0.5, 7.0, 0.05)


@pytest.fixture(scope="module")
def fields_run(tmp_path_factory):
    return write_synthetic_run(tmp_path_factory.mktemp("runs") / "fields", HEAP, T,
                               feed_zone_width=0.02)


@pytest.fixture(scope="module")
def particle_run(tmp_path_factory):
    heap = SyntheticHeap(W=0.2, C=0.117 * (0.2 / 0.69) ** 2, h_wall=0.02)
    ts = [-0.1, 0.0, 0.4, 0.8]
    return heap, write_synthetic_run(tmp_path_factory.mktemp("runs") / "particles", heap, ts,
                                     fields=False, snapshot_times=ts, feed_zone_width=0.02)


def test_sampled_fields_give_the_known_flux_surface_and_front(fields_run):
    ds = analyze_run(fields_run)
    assert ds.attrs["q1"] == HEAP.q1 and ds.attrs["diameter"] == 0.002
    # measured below h; h on the 10 mm bins is interpolated from the 5 mm columns, so a
    # bin straddling the true surface can count as "below" by a hair
    assert ds.attrs["phi_bar"] == pytest.approx(0.58, abs=1e-6)
    x, t = ds.x.values, ds.t.values
    q, h, qd, hd = HEAP.fields(x, t)
    np.testing.assert_allclose(ds.flux.values, q, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(ds.q_dev.values, qd, atol=1e-7 * q.max())
    # h on the flux bins is interpolated linearly from the 5 mm columns: an error of
    # h'' (2.5 mm)^2 / 2, about 1e-5 m where the early wedge is most curved
    np.testing.assert_allclose(ds.surface_height.values, h, atol=2e-5)
    np.testing.assert_allclose(ds.h_dev.values, hd, atol=2e-5)
    xs = ds.x_surface.values
    _, hds = HEAP.deviations(xs, t)
    expect = front_position(hds, xs, 0.001, HEAP.W, x_start=0.02)  # from the feed zone
    expect[t <= 0] = np.nan
    np.testing.assert_allclose(ds.x_front.values, expect, atol=1e-6)
    for var, unit in (("flux", "m^2/s"), ("mean_slope", "degree"), ("x_front", "m")):
        assert ds[var].attrs["units"] == unit
    fit = fit_all(ds)
    # the exact flux-slope relation of the fixture is recovered closely
    assert fit["A"]["value"] == pytest.approx(HEAP.A, rel=0.01)
    assert fit["B"]["value"] == pytest.approx(HEAP.B, rel=0.01)
    assert fit["a_1"]["value"] < fit["a_w"]["value"] < fit["a_2"]["value"]


def test_particle_snapshots_surface_within_half_a_diameter(particle_run):
    heap, rundir = particle_run
    ds = analyze_run(rundir, window=None)
    assert ds.sizes["t"] == 4
    xs, t = ds.x_surface.values, ds.t.values
    _, hs, _, _ = heap.fields(xs, t)
    err = ds.surface_height_fine.values - hs
    assert np.nanmax(np.abs(err)) < 0.001  # d/2
    assert abs(np.nanmean(err)) < 0.1e-3
    q, _, _, _ = heap.fields(ds.x.values, t)
    rel = (ds.flux.values - q) / q.max()
    assert np.abs(rel).max() < 0.05 and abs(rel.mean()) < 0.01
    assert ds.attrs["phi_bar"] == pytest.approx(0.58, abs=0.01)


def test_lammps_dumps_give_the_same_fields_as_snapshots(particle_run, tmp_path):
    _, rundir = particle_run
    frames = []
    with open_run(rundir) as run:
        for s in run.iter_snapshots():
            frames.append({"timestep": int(round(s.time * 1e4)) + 10000, "time": s.time,
                           "box": [[0, 0.2], [0, 0.012], [0, 0.3]], "id": s.ids,
                           "x": s.position[:, 0], "y": s.position[:, 1],
                           "z": s.position[:, 2], "vx": s.velocity[:, 0],
                           "vy": s.velocity[:, 1], "vz": s.velocity[:, 2],
                           "radius": s.radius})
    ddir = tmp_path / "lammps"
    ddir.mkdir()
    shutil.copy(rundir / "config.toml", ddir / "config.toml")
    write_dump(ddir / "heap.dump", frames[:2])
    write_dump(ddir / "heap2.dump", frames[2:])
    a = analyze_run(rundir, window=None)
    b = analyze_run(ddir, window=None)
    assert "LAMMPS dumps: 2 file(s)" in b.attrs["source"]
    for var in ("surface_height", "flux", "packing_fraction", "slope"):
        np.testing.assert_allclose(b[var].values, a[var].values, rtol=1e-12, atol=1e-15)
    # without ITEM: TIME the time step is needed
    for fr in frames:
        fr["time"] = None
    write_dump(ddir / "heap.dump", frames[:2])
    write_dump(ddir / "heap2.dump", frames[2:])
    with pytest.raises(HeapflowError, match="give the time step"):
        analyze_run(ddir, window=None)
    c = analyze_run(ddir, window=None, dt=1e-4, t_change=1.0)
    np.testing.assert_allclose(c.t.values, a.t.values, atol=1e-9)


def test_ensemble_average_over_seeds(tmp_path):
    dirs = [write_synthetic_run(tmp_path / f"seed{i}", HEAP, T[::2], noise=(0.5e-3, 0.0), seed=i,
                                feed_zone_width=0.02) for i in range(3)]
    one = analyze_run(dirs[0], phi_bar=0.58)
    ens = analyze_runs(dirs, phi_bar=0.58)
    assert ens.attrs["n_runs"] == 3
    singles = [analyze_run(d).surface_height_fine.values for d in dirs]
    np.testing.assert_allclose(ens.surface_height_fine.values, np.mean(singles, axis=0),
                               atol=1e-12)
    _, h, _, _ = HEAP.fields(one.x.values, one.t.values)
    e1 = np.std(one.surface_height.values - h)
    e3 = np.std(ens.surface_height.values - h)
    assert e3 < 0.75 * e1  # noise averages down (1/sqrt(3) ideally)
    np.testing.assert_allclose(ens.flux.values, one.flux.values, rtol=1e-9, atol=1e-12)


def test_errors_name_the_directory_and_what_is_missing(tmp_path, fields_run):
    with pytest.raises(DataFileError, match="run directory not found"):
        analyze_run(tmp_path / "nope")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataFileError, match=r"run.h5: run file not found \(and no LAMMPS"):
        analyze_run(empty)
    noconf = tmp_path / "noconf"
    noconf.mkdir()
    shutil.copy(fields_run / "run.h5", noconf / "run.h5")
    with pytest.raises(DataFileError, match=r"cannot tell q1, q2.*--q1"):
        analyze_run(noconf)
    ds = analyze_run(noconf, q1=HEAP.q1, q2=HEAP.q2)
    assert ds.attrs["q2"] == HEAP.q2
    with pytest.raises(DataFileError, match="no /snapshots"):
        analyze_run(fields_run, source="snapshots")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "x.dump").write_text("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n1\n"
                                "ITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n0 1\n"
                                "ITEM: ATOMS id x y z\n1 0.1 0.2 0.3\n")
    with pytest.raises(DataFileError, match=r"x.dump: line 9: .*missing column\(s\) vx"):
        analyze_run(bad, width=0.2, gap=0.012, q1=1e-3, q2=2e-3)


def test_model_prediction_with_fitted_constants(fields_run):
    """heapflow.model through predict_model, with the fitted A and alpha_1 and an alpha_w
    that makes Eq. 2 give the fixture's C: q~ of the fixture's Eq. 6 (same equation,
    independent code) agrees to a few percent of q~2 before the front reaches the wall."""
    import math

    from heapflow.analysis.fits import compare_with_model, predict_model

    ds = analyze_run(fields_run)
    fit = fit_all(ds)
    a1 = fit["a_1"]["value"]
    dq = HEAP.q2 - HEAP.q1
    aw = math.degrees(math.atan(math.tan(math.radians(a1)) + 2 * dq / HEAP.C))
    model = predict_model(ds, {**fit, "a_w": {"value": aw}})
    assert model.sizes["x"] == ds.sizes["x"]
    np.testing.assert_allclose(model.x.values, ds.x.values, atol=1e-12)
    # (the bulk rates carry phi_bar, measured to ~1e-8 here)
    assert model.attrs["C"] == pytest.approx(HEAP.C, rel=1e-6)
    early = ds.sel(t=slice(0.0, 0.8 * HEAP.t_wall))
    rms = compare_with_model(early, model)
    assert rms["q_dev"] < 0.03 * dq
    assert set(rms) == {"q_dev", "h_dev", "mean_slope"}


def test_bulk_rates_when_the_heap_packs_looser_than_nominal(tmp_path):
    """Fed at q T phi_nominal of solid, a heap packed at phi_p < phi_nominal rises at the
    bulk rate q phi_nominal / phi_p: with rates='bulk' h~ and q~ vanish in the q1 steady
    state; with the nominal rates h~ drifts and q~ is offset."""
    phi_p, nominal = 0.55, 0.58
    k = nominal / phi_p
    steady = SyntheticHeap(W=0.3, q1=11e-4 * k, q2=11e-4 * k, C=0.02, h_wall=0.03)
    d = write_synthetic_run(tmp_path / "loose", steady, np.arange(-0.5, 2.0, 0.1),
                            phi_p=phi_p, phi_bar_nominal=nominal, feed_rates=(11e-4, 11e-4))
    bulk = analyze_run(d)
    assert bulk.attrs["phi_bar"] == pytest.approx(phi_p, abs=1e-6)
    assert bulk.attrs["q1_bulk"] == pytest.approx(11e-4 * k, rel=1e-6)
    assert np.abs(bulk.h_dev.values).max() < 2e-5
    assert np.abs(bulk.q_dev.values).max() < 1e-7
    nom = analyze_run(d, rates="nominal")
    # (v_r,bulk - v_r1) (t - t_ref): the reference h(x, 0) is the mean of the surfaces of
    # the last 0.5 s before the change carried forward at v_r1, i.e. h~ averages to zero
    # over those frames, whose mean time is t_ref
    t = nom.t.values
    t_ref = t[(t <= 0) & (t >= -0.5 - 1e-9)].mean()
    drift = (k - 1) * 11e-4 / 0.3 * (float(t[-1]) - t_ref)
    assert nom.h_dev.values[-1].mean() == pytest.approx(drift, rel=0.01)
    assert np.abs(nom.q_dev.values).max() > 0.04 * 11e-4


def test_time_axis_starts_at_the_feed_change(fields_run, tmp_path):
    import h5py

    d = tmp_path / "late"
    d.mkdir()
    shutil.copy(fields_run / "config.toml", d / "config.toml")
    shutil.copy(fields_run / "run.h5", d / "run.h5")
    with h5py.File(d / "run.h5", "a") as f:
        f.attrs["t_change"] = 0.5
        f["fields/t"][...] = f["fields/t"][...] + 0.5
    a, b = analyze_run(fields_run), analyze_run(d)
    np.testing.assert_allclose(b.t.values, a.t.values, atol=1e-12)
    np.testing.assert_allclose(b.h_dev.values, a.h_dev.values, atol=1e-12)
