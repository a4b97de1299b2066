"""The single-frame surface finder: Otsu, first transition, sub-pixel edge, robustness."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from heapflow.video.surface import (
    SurfaceFinder,
    detect_polarity,
    first_transition,
    first_transition_numpy,
    otsu_threshold,
    strip_histograms,
    strip_histograms_numpy,
    to_intensity,
)


def _brute_otsu(hist):
    levels = np.arange(hist.size)
    best, best_k = -1.0, 0
    for k in range(hist.size - 1):
        w0, w1 = hist[: k + 1].sum(), hist[k + 1 :].sum()
        if w0 == 0 or w1 == 0:
            continue
        m0 = (hist[: k + 1] * levels[: k + 1]).sum() / w0
        m1 = (hist[k + 1 :] * levels[k + 1 :]).sum() / w1
        sb = w0 * w1 * (m0 - m1) ** 2
        if sb > best:
            best, best_k = sb, k
    return best_k


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_otsu_matches_brute_force_search(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(rng.uniform(10, 90), rng.uniform(2, 15), rng.integers(50, 500))
    b = rng.normal(rng.uniform(120, 240), rng.uniform(2, 25), rng.integers(50, 500))
    vals = np.clip(np.rint(np.concatenate([a, b])), 0, 255).astype(int)
    hist = np.bincount(vals, minlength=256)
    k, eta, lo, hi = otsu_threshold(hist)
    kb = _brute_otsu(hist)
    # ties between equal between-class variances may pick either level of a flat gap
    sb = lambda kk: (hist[: kk + 1].sum() * hist[kk + 1 :].sum()  # noqa: E731
                     * (vals[vals <= kk].mean() - vals[vals > kk].mean()) ** 2)
    assert sb(int(k)) == pytest.approx(sb(kb), rel=1e-9)
    assert 0.0 < eta <= 1.0
    assert lo == pytest.approx(vals[vals <= k].mean())
    assert hi == pytest.approx(vals[vals > k].mean())


def test_otsu_effectiveness_separates_bimodal_from_flat():
    bimodal = np.zeros(256)
    bimodal[20], bimodal[200] = 500, 500
    flat = np.ones(256)
    k, eta, *_ = otsu_threshold(np.vstack([bimodal, flat]))
    assert 20 <= k[0] < 200 and eta[0] == pytest.approx(1.0)
    assert eta[1] < 0.8  # a uniform histogram: eta = 0.75


def test_strip_histograms_kernel_matches_numpy():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (37, 150), dtype=np.uint8)
    for step in (1, 2, 3):
        np.testing.assert_array_equal(strip_histograms(img, 32, step),
                                      strip_histograms_numpy(img, 32, step))
    assert strip_histograms(img, 32, 1)[-1].sum() == img.size


def _edge_image(edge_rows, n_rows=60, lo=20.0, hi=200.0, blur=1.0):
    """Columns dark above ``edge_rows`` (sub-pixel) and bright below, as an area-sampled
    step blurred by a Gaussian of ``blur`` px: the exact half-level point is the edge."""
    from scipy.special import erf

    r = np.arange(n_rows)[:, None]
    e = np.asarray(edge_rows)[None, :]
    # pixel r covers [r - 1/2, r + 1/2]; fraction of it below the edge, blurred
    if blur > 0:
        s = blur * np.sqrt(2.0)
        cdf = lambda u: 0.5 * (1 + erf(u / s))  # noqa: E731
        frac = 0.5 * (cdf(r + 0.5 - e) + cdf(r - 0.5 - e))
    else:
        frac = np.clip(r + 0.5 - e, 0, 1)
    return np.rint(lo + (hi - lo) * frac).astype(np.uint8)


def test_first_transition_finds_subpixel_edge():
    edges = np.linspace(10.0, 40.0, 97)
    img = _edge_image(edges, blur=1.0)
    f = SurfaceFinder(polarity="bright")
    rows = f.find(img)
    # Otsu's level lies midway between the two intensities: the edge to ~0.1 px
    assert np.max(np.abs(rows - edges)) < 0.15
    th = f.thresholds(img)
    np.testing.assert_allclose(first_transition_numpy(img, th[0], 8, weak=th[1]), rows,
                               atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 10), st.sampled_from([0.3, 0.6, 1.0]))
def test_transition_kernel_matches_numpy_reference(seed, run_length, fill):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (40, 70), dtype=np.uint8)
    img[rng.integers(0, 40, 70), np.arange(70)] = 255  # some runs start anywhere
    thr = rng.uniform(60, 200, 70)
    weak = thr - rng.uniform(0, 60, 70)
    a = first_transition(img, thr, run_length, weak=weak, fill=fill)
    b = first_transition_numpy(img, thr, run_length, weak=weak, fill=fill)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(a[np.isfinite(a)], b[np.isfinite(b)], rtol=0, atol=1e-12)


def test_flying_grain_and_noise_are_skipped():
    edges = np.full(80, 35.3)
    img = _edge_image(edges, blur=0.7).astype(int)
    img[12:15, 30:33] = 210  # a 3-px grain in the air
    img[5, 50] = 250  # a hot pixel
    rows = SurfaceFinder(polarity="bright", run_length=8).find(img.astype(np.uint8))
    assert np.max(np.abs(rows - 35.3)) < 0.15
    # a run of 3 px takes the grain for the surface: the persistence test matters
    rows2 = SurfaceFinder(polarity="bright", run_length=3).find(img.astype(np.uint8))
    assert np.nanmin(rows2[30:33]) < 16


def test_columns_without_surface_are_nan_and_top_particles_rejected():
    img = _edge_image(np.full(64, 30.0), blur=0.0)
    img[:, :10] = 200  # particles up to the top: surface above the ROI
    img[:, 54:] = 20  # no particles at all
    rows = SurfaceFinder(polarity="bright").find(img)
    assert np.isnan(rows[:10]).all() and np.isnan(rows[54:]).all()
    assert np.allclose(rows[10:54], 30.0, atol=0.6)


def test_uniform_or_noise_frame_has_no_surface():
    rng = np.random.default_rng(0)
    f = SurfaceFinder(polarity="bright")
    assert f.find(np.full((50, 80), 90, np.uint8)) is None
    noise = np.clip(rng.normal(100, 20, (50, 80)), 0, 255).astype(np.uint8)
    assert f.find(noise) is None


def test_dark_particles_and_auto_polarity():
    edges = np.linspace(20, 30, 64)
    bright = _edge_image(edges, blur=1.0)
    dark = 255 - bright  # backlit: dark grains on a bright background
    assert detect_polarity(bright) == "bright" and detect_polarity(dark) == "dark"
    rows = SurfaceFinder(polarity="auto").find(dark)
    assert np.max(np.abs(rows - edges)) < 0.15


def test_local_thresholds_follow_uneven_lighting():
    edges = np.full(256, 30.0)
    img = _edge_image(edges, lo=10, hi=200, blur=1.2).astype(float)
    light = np.linspace(1.0, 0.45, 256)[None, :]  # strong fall-off to the right
    img = np.rint(img * light + 25 * np.linspace(0, 1, 256)[None, :]).astype(np.uint8)
    f = SurfaceFinder(polarity="bright", strip_width=32)
    rows = f.find(img)
    assert np.max(np.abs(rows - 30.0)) < 0.2
    col_k = f.thresholds(img)[0]
    assert col_k[0] > col_k[-1] + 20  # the thresholds track the light


def test_to_intensity():
    rgb = np.zeros((2, 3, 3), np.uint8)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 255, 128, 0
    y = to_intensity(rgb)
    assert y.dtype == np.uint8 and y.shape == (2, 3)
    assert abs(int(y[0, 0]) - round(0.299 * 255 + 0.587 * 128)) <= 1
    assert to_intensity(np.full((2, 2), 65535, np.uint16))[0, 0] == 255
    assert to_intensity(np.full((2, 2), 0.5))[0, 0] == 128
    with pytest.raises(ValueError):
        to_intensity(np.zeros((2, 2, 2, 2)))


def test_top_grain_above_a_gap_is_the_surface():
    # the top layer: a grain, a dark gap to the grains below, dark rims between them
    col = np.array([10] * 20 + [200, 180, 10, 10, 200, 190, 45, 200, 200, 200] * 3, np.uint8)
    img = np.repeat(col[:, None], 40, axis=1)
    f = SurfaceFinder(polarity="bright")
    rows = f.find(img)
    level = f.thresholds(img)[0]
    np.testing.assert_allclose(rows, 19 + (level - 10) / 190.0)
    # a strictly contiguous run would drop the surface to the grains below the gap
    strict = first_transition(img, level, 4, fill=1.0)
    assert np.all(strict > 22)


def test_video_reference_state_never_takes_a_frame_after_the_change():
    """h(x, 0) of the video route is the mean of the frames of the last 0.5 s before the
    change (carried along the q1 rise), as for particles and dumps: a frame after t = 0
    does not move it, even when t = 0 falls between frames."""
    import xarray as xr

    from heapflow.video.front import derive_surface_fields

    x = np.linspace(0.005, 0.295, 30)
    t = np.array([-0.45, -0.25, -0.05, 0.15, 0.35])
    q1, width = 11e-4, 0.3
    base = 0.02 + 0.5 * (width - x)
    h = base[None, :] + (q1 / width) * t[:, None]
    h2 = h.copy()
    h2[3:] += 0.004  # a wedge after the change
    out = [derive_surface_fields(xr.Dataset({"surface_height": (("t", "x"), hh)},
                                            coords={"t": t, "x": x}), q1, width, 0.002)
           for hh in (h, h2)]
    for ds in out:
        assert ds.attrs["reference_frames"] == 3
        np.testing.assert_allclose(ds["h_dev"].values[:3], 0.0, atol=1e-12)
    np.testing.assert_allclose(out[1]["h_dev"].values[3:], 0.004, atol=1e-12)
