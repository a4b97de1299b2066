"""Fits: flux-slope (OLS both ways, Deming), front law, mean slopes, the table."""

import math

import numpy as np
import pytest

from heapflow.analysis.fits import (
    PAPER,
    fit_all,
    fit_flux_slope,
    fit_front,
    mean_slopes,
    print_table,
    wedge_constant,
)
from heapflow.analysis.synthetic import SyntheticHeap, similarity_fields

HEAP = SyntheticHeap()
T = np.arange(-0.5, 8.0, 0.05)


def _noisy(seed, sq=0.0, ss=0.0):
    ds = similarity_fields(HEAP, T)
    rng = np.random.default_rng(seed)
    ds["flux"] = ds.flux + rng.normal(0, sq, ds.flux.shape) if sq else ds.flux
    ds["slope"] = ds.slope + rng.normal(0, ss, ds.slope.shape) if ss else ds.slope
    return ds


def _inside(v, ci):
    return ci[0] <= v <= ci[1]


def test_flux_slope_recovers_A_B_within_ci_noise_in_q():
    ds = _noisy(1, sq=2e-4)  # 2 cm^2/s of noise on the local flux
    fs = fit_flux_slope(ds)
    m = fs["methods"]["ols_q_on_slope"]
    assert _inside(HEAP.A, m["A_ci"]) and _inside(HEAP.B, m["B_ci"])
    assert m["A_ci"][1] - m["A_ci"][0] < 0.05 * HEAP.A
    # with an exact slope the error-variance ratio is large: Deming -> OLS of q on slope
    d = fit_flux_slope(ds, deming_ratio=1e6)["methods"]["deming"]
    assert _inside(HEAP.A, d["A_ci"]) and _inside(HEAP.B, d["B_ci"])


def test_errors_in_both_variables_bias_ols_and_deming_corrects_it():
    sq, ss = 2e-4, 0.02
    ds = _noisy(2, sq=sq, ss=ss)
    fs = fit_flux_slope(ds, deming_ratio=sq**2 / ss**2)
    A_q, A_s = fs["methods"]["ols_q_on_slope"]["A"], fs["methods"]["ols_slope_on_q"]["A"]
    dem = fs["methods"]["deming"]
    # OLS of q on a noisy slope is attenuated, the inverse regression overshoots
    assert A_q < HEAP.A * 0.95 and A_s > HEAP.A * 1.0
    assert A_q < dem["A"] < A_s
    assert _inside(HEAP.A, dem["A_ci"]) and _inside(HEAP.B, dem["B_ci"])
    # the ratio estimated from frame-to-frame noise is close to the true one
    est = fit_flux_slope(ds)
    assert est["deming_ratio"] == pytest.approx(sq**2 / ss**2, rel=0.3)
    assert est["methods"]["deming"]["A"] == pytest.approx(HEAP.A, rel=0.03)
    assert abs(est["r"]) < 0.99


def test_bootstrap_intervals_cover():
    ds = _noisy(3, sq=2e-4)
    m = fit_flux_slope(ds, ci="bootstrap", n_boot=40)["methods"]["ols_q_on_slope"]
    assert m["A_ci"][0] < HEAP.A < m["A_ci"][1]


@pytest.mark.parametrize("n_true", [0.5, 0.4])
def test_front_fit_recovers_C_and_exponent(n_true):
    rng = np.random.default_rng(4)
    t = np.linspace(0.05, 3.0, 60)
    C = 0.117
    xf = np.sqrt(C) * t**n_true * (1 + rng.normal(0, 0.01, t.size))
    xf = np.concatenate([xf, [0.69, 0.69]])  # at the wall: left out
    tt = np.concatenate([t, [3.5, 4.0]])
    ff = fit_front(tt, xf, 0.69)
    assert ff["n"] == 60
    assert _inside(n_true, ff["exponent"]["ci"])
    if n_true == 0.5:
        assert _inside(C, ff["C"]["ci"])
    else:
        assert not _inside(0.5, ff["exponent"]["ci"])


def test_mean_slopes_definitions():
    import xarray as xr

    t = np.linspace(-3, 10, 131)
    # preparation drifts to the q1 steady state (28 deg) in the first half of t < 0
    a = np.where(t <= 0, np.where(t < -1.5, 27.0, 28.0),
                 np.where(t < 4, 28 + 0.5 * t, 30 + 0.02 * (t - 4)))
    xf = np.where(t > 0, np.minimum(np.sqrt(0.119 * np.clip(t, 0, None)), 0.69), np.nan)
    ds = xr.Dataset({"mean_slope": ("t", a), "x_front": ("t", xf)},
                    coords={"t": t, "x": np.linspace(0.005, 0.685, 69)},
                    attrs={"width": 0.69})
    ms = mean_slopes(ds)
    assert ms["a_1"] == pytest.approx(28.0)
    tw = t[np.flatnonzero(xf >= 0.69 - 0.005)[0]]
    assert ms["t_wall"] == tw
    assert ms["a_w"] == pytest.approx(np.interp(tw, t, a))
    late = t >= 10 - 1.3
    assert ms["a_2"] == pytest.approx(a[late].mean())


def test_paper_wedge_constant():
    C = 2 * (35e-4 - 11e-4) / (math.tan(math.radians(29.7)) - math.tan(math.radians(27.9)))
    assert PAPER["C"] == pytest.approx(C)
    assert wedge_constant(35e-4, 11e-4, 29.7, 27.9) == pytest.approx(C)  # fast-to-slow
    assert 0.10 < C < 0.13  # x_f = sqrt(C t) reaches W = 0.69 m near t = 3.8 s (Fig. 3)


def test_fit_all_and_table(capsys):
    ds = _noisy(5, sq=1e-4)
    ds["mean_slope"] = ("t", np.where(ds.t <= 0, 28.0, 29.0))
    ds.attrs["feed_zone_width"] = 0.03
    fit = fit_all(ds)
    assert fit["A"]["method"] == "deming" and _inside(HEAP.A, fit["A"]["ci"])
    assert set(fit) >= {"A", "B", "C", "exponent", "a_1", "a_w", "a_2", "C_eq2", "flux_slope"}
    # the exact front of the similarity fields: C recovered closely, exponent 1/2
    assert fit["C"]["value"] == pytest.approx(HEAP.C, rel=1e-6)
    assert fit["exponent"]["value"] == pytest.approx(0.5, abs=1e-6)
    from rich.console import Console

    print_table(fit, console=Console(width=140, force_terminal=False))
    out = capsys.readouterr().out
    assert "0.028" in out and "27.90" in out and "Deming" in out


def test_deming_limits_are_the_two_ols_lines():
    ds = _noisy(6, ss=0.01)  # noise in the slope only
    # steady part: q does not change between frames, the estimated ratio is 0 and Deming
    # is exactly the regression of the slope on q
    st = fit_flux_slope(ds, t_max=0.0)["methods"]
    assert st["deming"]["A"] == pytest.approx(st["ols_slope_on_q"]["A"], rel=1e-12)
    # whole record: the signal's own frame-to-frame change makes the ratio small, not 0
    m = fit_flux_slope(ds)["methods"]
    assert m["deming"]["A"] == pytest.approx(m["ols_slope_on_q"]["A"], rel=2e-3)
    assert _inside(HEAP.A, m["deming"]["A_ci"])
    assert m["ols_q_on_slope"]["A"] < 0.98 * HEAP.A  # attenuated
    big = fit_flux_slope(ds, deming_ratio=1e9)["methods"]
    assert big["deming"]["A"] == pytest.approx(big["ols_q_on_slope"]["A"], rel=1e-12)


def test_impact_zone_is_left_out_of_the_flux_slope_fit():
    """A heap flattened just beyond the feed zone (where the stream lands) follows the
    relation only downstream of its steepest point: the default fit starts there and
    recovers A, B; fitting through the flattened zone does not."""
    from heapflow.analysis.fits import flux_slope_points, impact_zone_end

    ds = similarity_fields(HEAP, T)
    x = ds.x.values
    x0 = float(ds.attrs.get("feed_zone_width", 0.0))
    assert impact_zone_end(ds) == pytest.approx(x[x > x0][0])  # the relation everywhere
    # flatten the zone up to 12 cm: its slope is a third of the relation's
    zone = x < 0.12
    flat = ds.copy()
    flat["slope"] = ds.slope.where(~zone, ds.slope / 3)
    end = impact_zone_end(flat)
    assert 0.12 <= end <= 0.14
    fs = fit_flux_slope(flat)
    assert fs["x_range"][0] == pytest.approx(end)
    assert fs["methods"]["ols_q_on_slope"]["A"] == pytest.approx(HEAP.A, rel=0.02)
    assert fs["methods"]["ols_q_on_slope"]["B"] == pytest.approx(HEAP.B, rel=0.05)
    through = fit_flux_slope(flat, x_min=None)
    assert abs(through["methods"]["ols_q_on_slope"]["A"] - HEAP.A) > 0.2 * HEAP.A
    s, _, _, _, _ = flux_slope_points(flat)
    assert s.size < flux_slope_points(flat, x_min=None)[0].size


def test_front_fit_from_the_arrival_of_the_change():
    """x_f = sqrt(C (t - t0)): with t0 given the fit recovers C and n = 1/2; from t = 0 it
    sees a faster, steeper law."""
    t = np.arange(0.05, 1.0, 0.05)
    t0, C, W = 0.15, 0.08, 0.3
    xf = np.where(t > t0, np.sqrt(C * np.clip(t - t0, 0, None)), np.nan)
    f = fit_front(t, xf, W, t_origin=t0)
    assert f["C"]["value"] == pytest.approx(C, rel=1e-6)
    assert f["exponent"]["value"] == pytest.approx(0.5, abs=1e-6)
    assert fit_front(t, xf, W)["exponent"]["value"] > 0.6


def test_feed_arrival_delay_from_the_config():
    from heapflow.analysis.pipeline import feed_arrival_delay

    cfg = {"feed": {"kind": "step", "ramp": 0.05},
           "feeder": {"drop_height": 0.2, "slab_thickness": 0.01, "insertion_speed": 1.0}}
    g, H, v0 = 9.81, 0.205, 1.0
    assert feed_arrival_delay(cfg) == pytest.approx(0.025 + (math.sqrt(v0**2 + 2 * g * H)
                                                             - v0) / g)
    cfg["feeder"] = {"drop_height": "20 cm", "slab_thickness": "1 cm",
                     "insertion_speed": "1 m/s"}
    assert feed_arrival_delay(cfg) == pytest.approx(0.1515, abs=1e-3)
    assert feed_arrival_delay({"feed": {"kind": "step", "ramp": 0.05}}) == 0.0


@pytest.mark.parametrize("x_zone", [0.06, 0.085, 0.12])
def test_impact_zone_ends_where_the_local_angle_reaches_the_downstream_plateau(x_zone):
    """A zone set by hand: inside it the angle is low and not monotone (9, 18, 11, 25 deg),
    beyond it a 28 deg plateau with +-0.6 deg noise and a noise maximum of 29.5 deg far
    downstream of the zone. The zone ends at x_zone to the bin; the steepest-slope rule
    would land on the noise maximum."""
    from heapflow.analysis.fits import impact_zone

    ds = similarity_fields(HEAP, T)
    x = ds.x.values
    x0 = float(ds.attrs.get("feed_zone_width", 0.0))
    rng = np.random.default_rng(5)
    angle = 28.0 + rng.uniform(-0.6, 0.6, x.size)
    noise_max = int(np.searchsorted(x, x_zone + 0.06))
    angle[noise_max] = 29.5
    zone = np.flatnonzero((x > x0) & (x < x_zone))
    inside = np.resize([9.0, 18.0, 11.0, 14.0], zone.size)
    inside[-1] = 25.0  # the zone's last bin, near the plateau but not on it
    angle[zone] = inside
    slope = -np.tan(np.radians(angle))[None, :] * np.ones((ds.sizes["t"], 1))
    ds["slope"] = (("t", "x"), slope)
    z = impact_zone(ds)
    assert z["plateau"] == pytest.approx(28.0, abs=0.3)
    assert z["tolerance"] < 2.0
    first_on = x[x >= x_zone][0]
    assert z["end"] == pytest.approx(first_on)
    assert np.argmax(np.where(x > x0, angle, -np.inf)) == noise_max  # what "steepest" picks
    assert np.allclose(z["angle"], angle, atol=1e-9)


def test_angle_windows_average_the_frames_around_the_arrival_and_before_the_change():
    """alpha_w is the mean of alpha_bar over the frames within +-0.05 s of the front's
    arrival (three frames at 0.05 s sampling), not one interpolated value; alpha_1 the
    mean over the last 0.5 s before the change; the footer names both windows."""
    from heapflow.analysis.fits import fit_notes, mean_slopes

    t = np.round(np.arange(-1.0, 8.0, 0.05), 6)
    ds = similarity_fields(HEAP, t)
    rng = np.random.default_rng(2)
    angle = 28.0 + rng.normal(0.0, 0.3, t.size)
    ds["mean_slope"] = (("t",), angle)
    ms = mean_slopes(ds)
    tw = ms["t_wall"]
    assert np.isfinite(tw)
    near = np.abs(t - tw) <= 0.05 + 1e-9
    assert near.sum() >= 2
    assert ms["a_w"] == pytest.approx(angle[near].mean(), rel=1e-12)
    assert ms["a_w"] != pytest.approx(float(np.interp(tw, t, angle)), rel=1e-6)
    before = (t >= -0.5) & (t <= 0)
    assert ms["a_1"] == pytest.approx(angle[before].mean(), rel=1e-12)
    assert ms["windows"]["a_1"] == [-0.5, 0.0] and ms["windows"]["a_1_frames"] == 11
    fit = fit_all(ds)
    assert fit["a_w"]["frames"] == near.sum()
    notes = " ".join(fit_notes(fit))
    assert "angle windows: alpha_1 t = -0.5..0 s (11 frames)" in " ".join(notes.split())
