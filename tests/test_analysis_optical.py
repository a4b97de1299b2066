"""The optical (projected) surface: known packings, grains in flight, the gap projection,
and the ``surface="optical"`` option of the analysis pipeline."""

import math

import numpy as np
import pytest

from heapflow.analysis.optical import (
    coverage_profile,
    mask_feed_zone,
    optical_surface_height,
    projected_cover,
    sub_column_tops,
)
from heapflow.errors import DataFileError, HeapflowError

R = 1.25e-3  # 2.5 mm discs: two per 5 mm column
EDGES = np.arange(0.0, 0.050 + 1e-12, 0.005)


def _row(z, x0=R, spacing=2 * R, x_max=0.05):
    x = np.arange(x0, x_max, spacing)
    return x, np.full(x.size, z)


def _hex(layers, r=R, x_max=0.05):
    """A triangular packing of touching discs on the floor (rows 2r apart in x, offset by r,
    sqrt(3) r apart in z); returns x, z and the top row's centre height."""
    xs, zs = [], []
    for j in range(layers):
        x, z = _row(r + j * math.sqrt(3) * r, x0=r + (j % 2) * r, spacing=2 * r,
                    x_max=x_max)
        xs.append(x)
        zs.append(z)
    return np.concatenate(xs), np.concatenate(zs), r + (layers - 1) * math.sqrt(3) * r


def test_single_layer_of_touching_discs():
    # over a row of touching discs (centres at z = r) the height covered over half the
    # width is z = r + r sqrt(1 - 1/4): the chord of a disc is half its diameter there
    x, z = _row(R)
    h = optical_surface_height(x, z, np.full(x.size, R), EDGES)
    assert h == pytest.approx(np.full(EDGES.size - 1, R * (1 + math.sqrt(3) / 2)), abs=2e-5)
    # the plain coverage profile: full at the centres' height, empty above the top
    c, zc = coverage_profile(x, z, np.full(x.size, R), EDGES)
    assert np.all(c[:, np.argmin(abs(zc - R))] == 1.0)
    assert np.all(c[:, zc > 2 * R + 1e-4] == 0.0)
    # above the centres the coverage falls through 1/2 at the crossing height
    zx = R * (1 + math.sqrt(3) / 2)
    up = zc > R
    assert np.all(c[:, up & (zc < zx)] >= 0.5) and np.all(c[:, up & (zc > zx)] < 0.5)


@pytest.mark.parametrize("layers", [3, 6])
def test_triangular_packing_top_row(layers):
    x, z, ztop = _hex(layers)
    h = optical_surface_height(x, z, np.full(x.size, R), EDGES)
    # the top row sets the surface, as for a single row; rows below are hidden (the end
    # columns, where an offset row has half a disc missing at the wall, aside)
    assert np.max(abs(h[1:-1] - (ztop + R * math.sqrt(3) / 2))) < 0.05e-3


def test_grains_in_flight_are_not_the_surface_but_a_thick_layer_is():
    x, z, ztop = _hex(4)
    r = np.full(x.size, R)
    base = optical_surface_height(x, z, r, EDGES)
    # a pair of touching grains side by side over most of a column, 4 mm above the heap
    fx = np.array([0.0225, 0.0250]) - 0.0
    fz = np.full(2, ztop + R + 4e-3 + R)
    h = optical_surface_height(np.r_[x, fx], np.r_[z, fz], np.r_[r, R, R], EDGES)
    assert h == pytest.approx(base, abs=1e-9)
    # without the persistence test the pair covers more than half of column 4 (20-25 mm)
    hn = optical_surface_height(np.r_[x, fx], np.r_[z, fz], np.r_[r, R, R], EDGES,
                                persistence=0.0)
    assert hn[4] > base[4] + 4e-3
    # a dense layer 3 rows thick on top of the heap is the heap: the surface rises
    x2, z2, top2 = _hex(7)
    h2 = optical_surface_height(x2, z2, np.full(x2.size, R), EDGES)
    assert np.all(h2 > base + 3 * math.sqrt(3) * R - 1e-4)


def test_projection_is_the_union_over_the_gap():
    # two half-filled rows at different depths across the gap (every other disc, shifted
    # by one diameter): the camera sees them as one row of touching discs
    xa, za = _row(R, x0=R, spacing=4 * R)
    xb, zb = _row(R, x0=3 * R, spacing=4 * R)
    x, z = np.r_[xa, xb], np.r_[za, zb]
    h = optical_surface_height(x, z, np.full(x.size, R), EDGES)
    assert h == pytest.approx(np.full(EDGES.size - 1, R * (1 + math.sqrt(3) / 2)), abs=2e-5)
    # one half-filled row alone covers half the width exactly at most heights: a single
    # disc's chord is never wider than the 2.5 mm it owns; its median top is lower
    ha = optical_surface_height(xa, za, np.full(xa.size, R), EDGES)
    assert np.all(ha <= h + 1e-9)


def test_cover_marks_cell_centres_inside_discs_with_their_tops():
    xc = np.array([0.0, 0.5e-3, 0.99e-3, 1.01e-3])
    cov = projected_cover([0.0], [2e-3], [1e-3], xc, 0.25e-3, 16)
    zc = 0.25e-3 * (np.arange(16) + 0.5)
    inside = (xc[:, None] ** 2 + (zc[None, :] - 2e-3) ** 2) < (1e-3) ** 2
    assert np.array_equal(cov > 0, inside)
    tops = sub_column_tops(cov, 0.25e-3, persistence=0.0)
    expect = 2e-3 + np.sqrt(np.clip(1e-6 - xc**2, 0, None))
    ok = inside.any(axis=1)
    assert tops[ok] == pytest.approx(expect[ok], abs=1e-12)
    assert np.isnan(tops[~ok]).all()


def test_mask_feed_zone():
    xs = np.arange(0.0025, 0.05, 0.005)
    h = mask_feed_zone(np.ones((2, xs.size)), xs, 0.02)
    assert np.isnan(h[:, :4]).all() and np.isfinite(h[:, 4:]).all()


@pytest.fixture(scope="module")
def synthetic_run(tmp_path_factory):
    from heapflow.video.synthetic import SyntheticHeap, write_synthetic_run

    heap = SyntheticHeap(width=0.1, h_end=0.01)
    d = tmp_path_factory.mktemp("optical") / "run"
    write_synthetic_run(d, heap, np.array([-0.1, 0.0, 0.1, 0.2]), seed=3)
    return heap, d


def test_pipeline_optical_surface_on_a_synthetic_heap(synthetic_run, tmp_path):
    from heapflow.analysis.pipeline import analyze_run
    from heapflow.cli import main

    heap, d = synthetic_run
    kw = dict(source="snapshots", window=0.1, feed_zone_width=0.02)
    p = analyze_run(d, **kw)
    o = analyze_run(d, surface="optical", **kw)
    assert o.attrs["surface"] == "optical" and p.attrs["surface"] == "packing"
    assert "surface_height_packing" in o and "surface_height_packing" not in p
    np.testing.assert_allclose(o.surface_height_packing.values, p.surface_height_fine.values)
    # phi_bar is measured below the packing surface either way: the flux is unchanged
    assert o.attrs["phi_bar"] == pytest.approx(p.attrs["phi_bar"])
    np.testing.assert_allclose(o.flux.values, p.flux.values)
    xs = o.x_surface.values
    fz = xs + 0.0025 <= 0.02
    assert np.isnan(o.surface_height_fine.values[:, fz]).all()
    assert np.isnan(o.surface_height.values[:, o.x.values < 0.02]).all()
    # this heap is dense up to its surface: both definitions find the known surface
    known = heap.bin_average(xs[~fz], o.t.values)
    ho = o.surface_height_fine.values[:, ~fz]
    assert np.sqrt(np.mean((ho - known) ** 2)) < 0.5e-3
    # the command-line option
    out = tmp_path / "o.nc"
    assert main(["analyze", str(d), "-o", str(out), "--source", "snapshots", "--window",
                 "0.1", "--feed-zone-width", "2cm", "--surface", "optical", "--quiet"]) == 0
    import xarray as xr

    with xr.open_dataset(out) as f:
        np.testing.assert_allclose(f.surface_height_fine.values, o.surface_height_fine.values)


def test_optical_surface_needs_particles(synthetic_run):
    from heapflow.analysis.pipeline import analyze_run

    _, d = synthetic_run
    with pytest.raises(DataFileError, match="optical surface needs particles"):
        analyze_run(d, source="fields", surface="optical")
    with pytest.raises(HeapflowError, match="surface: must be one of"):
        analyze_run(d, surface="visible")


def test_ensemble_of_optical_fields_keeps_the_packing_surface(synthetic_run):
    from heapflow.analysis.pipeline import analyze_run, analyze_runs

    _, d = synthetic_run
    kw = dict(source="snapshots", window=0.1, feed_zone_width=0.02, surface="optical")
    one = analyze_run(d, **kw)
    ens = analyze_runs([d, d], **kw)
    assert ens.attrs["n_runs"] == 2 and ens.attrs["surface"] == "optical"
    np.testing.assert_allclose(ens.surface_height_packing.values,
                               one.surface_height_packing.values)
    assert ens.attrs["phi_bar"] == pytest.approx(one.attrs["phi_bar"])
