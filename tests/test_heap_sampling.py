"""On-the-fly fields: volumetric binning (exact sphere slabs), packing fraction, volume-weighted
velocity, surface height, window averages, static-bed classification, steady-state check."""

import math

import numpy as np
import pytest

from heapflow.heap.prepare import packed_heap
from heapflow.heap.sampling import FieldSampler, Grid, surface_from_profile
from heapflow.heap.skipping import classify_static_bed
from heapflow.heap.steady import check_steady_state


def test_binning_conserves_volume_and_splits_a_sphere_exactly():
    g = Grid(0.02, 0.02, 0.01, 0.002)
    r = 1e-3
    # centre 0.4 mm above a bin edge at z = 10 mm, in the middle of an x bin
    pos = np.array([[0.005, 0.006, 0.0104]])
    vol, _ = g.bin(pos, np.array([r]))
    v = 4 / 3 * math.pi * r**3
    assert vol.sum() == pytest.approx(v, rel=1e-12)
    # the part below z = 10 mm is a spherical cap of height r - 0.4 mm
    hcap = r - 0.4e-3
    cap = math.pi * hcap**2 * (3 * r - hcap) / 3
    assert vol[0, 4] == pytest.approx(cap, rel=1e-12)
    assert vol[0, 5] == pytest.approx(v - cap, rel=1e-12)


def test_packing_fraction_and_velocity_of_a_packed_bed():
    rng = np.random.default_rng(1)
    W, T = 0.1, 0.012
    pos, rad = packed_heap(W, T, 2e-3, 0.1, angle_deg=1e-6, base_height=0.03, rng=rng)
    fs = FieldSampler(W, 0.06, T, 0.58, 0.01, 0.002, 0.005, 2e-3)
    vel = np.zeros_like(pos)
    vel[:, 0] = 0.3 + 0.1 * pos[:, 2] / 0.03  # u grows linearly with height
    for _ in range(3):
        fs.sample(pos, vel, rad)
    h, u, phi = fs.close_window()
    vtot = (4 / 3 * math.pi * rad**3).sum()
    assert (phi.sum() * 3 * fs.grid.dx * fs.grid.dz * T) / 3 == pytest.approx(vtot, rel=1e-10)
    inner = phi[1:-1, 3:10]  # away from the walls and the top
    # FCC at spacing a = d_max: 0.74 <d^3>/a^3 within the 6 lattice planes, which fill
    # 6 * 0.816 a of the gap T
    a = 2.2e-3
    fcc = 0.74 * np.mean((2 * rad) ** 3) / a**3 * 6 * math.sqrt(2 / 3) * a / T
    assert inner.mean() == pytest.approx(fcc, rel=0.03)
    # u is the volume-weighted mean in each bin: close to the linear profile at bin centres
    z = fs.grid.z[3:10]
    assert np.allclose(u[1:-1, 3:10], 0.3 + 0.1 * z / 0.03, atol=0.005)
    # the surface of the flat bed is at its top, within a particle radius
    assert np.all(np.abs(h - 0.03) < 1.5e-3)
    assert fs.n_samples == 0  # the window was reset


def test_surface_of_a_sloped_heap_and_the_falling_stream_ignored():
    rng = np.random.default_rng(2)
    W, T = 0.1, 0.012
    pos, rad = packed_heap(W, T, 2e-3, 0.1, angle_deg=25, base_height=0.01, rng=rng)
    # a dilute falling stream above the left end
    k = 40
    stream = np.column_stack([rng.uniform(0.002, 0.018, k), rng.uniform(0.002, 0.01, k),
                              rng.uniform(0.06, 0.2, k)])
    pos = np.concatenate([pos, stream])
    rad = np.concatenate([rad, np.full(k, 1e-3)])
    fs = FieldSampler(W, 0.25, T, 0.58, 0.01, 0.002, 0.005, 2e-3)
    h = fs.surface_height(pos, rad)
    x = fs.sgrid.x
    expected = 0.01 + (W - x) * math.tan(math.radians(25))
    assert np.all(np.abs(h - expected) < 2.2e-3)


def test_surface_from_profile_interpolates():
    z = (np.arange(10) + 0.5) * 1e-3
    phi = np.array([[0.6, 0.6, 0.6, 0.6, 0.4, 0.2, 0.0, 0.3, 0.0, 0.0]])
    h = surface_from_profile(phi, z, 0.29)
    # highest dense pair is bins 2-3 (the lone 0.3 at bin 7 is rejected); the surface lies
    # between the centres of bins 4 (0.4) and 5 (0.2), where phi crosses 0.29
    assert h[0] == pytest.approx(z[4] + (0.4 - 0.29) / 0.2 * 1e-3)
    assert np.isnan(surface_from_profile(np.zeros((1, 10)), z, 0.29)[0])


def test_static_bed_classification():
    x_bins = np.array([0.0025, 0.0075])
    surface = np.array([0.05, 0.05])
    pos = np.array([[0.005, 0.006, z] for z in (0.045, 0.02, 0.02, 0.005, 0.042)])
    vel = np.zeros((5, 3))
    vel[2, 0] = 0.1  # deep but moving
    om = np.zeros((5, 3))
    rad = np.full(5, 1e-3)
    frozen = np.array([False, False, False, True, True])
    fr, rel, rem = classify_static_bed(pos, vel, om, rad, frozen, x_bins, surface,
                                       freeze_depth=0.02, remove_depth=0.04, rest_speed=0.01)
    assert fr.tolist() == [False, True, False, False, False]
    assert rem.tolist() == [False, False, False, True, False]
    assert rel.tolist() == [False, False, False, False, True]  # 8 mm deep < 0.02/2
    # below force_depth a moving particle is frozen too (it must not fall into a hole)
    vel[3, 0] = 0.1
    fr, _, _ = classify_static_bed(pos, vel, om, rad, np.zeros(5, bool), x_bins, surface,
                                   freeze_depth=0.02, remove_depth=0.04, rest_speed=0.01,
                                   force_depth=0.036)
    assert fr.tolist() == [False, True, False, True, False]


def test_steady_state_check():
    t = np.linspace(-0.3, 0, 7)
    x = (np.arange(20) + 0.5) * 0.005
    q1, W = 11e-4, 0.1
    h0 = 0.01 + (W - x) * 0.5
    h = h0[None, :] + (q1 / W) * t[:, None]
    rec = check_steady_state(t, x, h, q1, W, 0.02)
    assert rec["ok"] and rec["relative_error"] < 1e-9
    # a rise that is not uniform along x fails even if the mean is right
    tilt = (q1 / W) * (1 + 0.4 * (x - x.mean()) / (x.max() - x.mean()))
    rec = check_steady_state(t, x, h0[None, :] + tilt[None, :] * t[:, None], q1, W, 0.02)
    assert not rec["ok"] and rec["max_segment_error"] > 0.1
    rec = check_steady_state(t, x, h0[None, :] + 0.8 * (q1 / W) * t[:, None], q1, W, 0.02)
    assert not rec["ok"]
