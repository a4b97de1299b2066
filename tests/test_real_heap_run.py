"""The measurement pipeline on a real DEM run (not a synthetic field).

tests/data/heap_medium/run.h5 holds the sampled fields (from t = -2 s on) of our engine's
run of examples/heap_medium.toml (W = 0.3 m, built at 27.5 deg, 5 s at q1, q 11 -> 35
cm^2/s at t = 0 with a 0.05 s ramp, 2.4 s after, seed 1; runs/heap_medium_c), trimmed by
tests/data/make_heap_medium_fields.py; the run itself takes over an hour on 2 cores, so
the test reads its output. What the paper reports for such a transition must come out of
it: the heap rises uniformly at q1/W before the change, the wedge front advances
downstream like sqrt(t), the flux deviation at the feed zone goes to q2 - q1, the wedge is
steeper than the q1 heap, and the local flux grows with the local slope (A > 0)."""

import json
from pathlib import Path

import numpy as np
import pytest

from heapflow.analysis.fits import fit_all
from heapflow.analysis.pipeline import analyze_run
from heapflow.cli import main

DATA = Path(__file__).parent / "data" / "heap_medium"


@pytest.fixture(scope="module")
def fields():
    return analyze_run(DATA)


@pytest.fixture(scope="module")
def fit(fields):
    return fit_all(fields)


def _front_inside(fields):
    t = fields.t.values
    xf = fields.x_front.values
    W = fields.attrs["width"]
    ok = (t > 0) & np.isfinite(xf) & (xf < W - 0.01)
    return t[ok], xf[ok]


def test_front_advances_downstream_to_the_endwall(fields):
    t, xf = _front_inside(fields)
    W = fields.attrs["width"]
    assert t.size >= 5, "the front should be inside the heap for several 0.05 s windows"
    # it crosses most of the heap while inside, and backward steps are at most a bin
    x0 = fields.attrs["feed_zone_width"]
    assert xf.max() - xf.min() > 0.5 * (W - x0)
    assert np.all(np.diff(xf) > -0.015)
    # then it reaches the endwall and stays there
    late = fields.x_front.values[fields.t.values > t.max()]
    assert late.size > 0 and np.all(late[np.isfinite(late)] >= W - 0.01)


def test_front_follows_sqrt_t(fit, fields):
    """The wedge's tip advances like sqrt(C (t - t0)). The paper's front (h~ = d/2) lags
    the tip by (d/2) / (tan alpha_w - tan alpha_1), ~3 cm here: on a 30 cm heap that lag
    makes the d/2 front grow faster than sqrt(t), never slower.

    Over the front-fit window (the fronts beyond the stream's impact zone, 9.5 cm here),
    x_tip^2 is a straight line in t (r^2 0.99) that starts at t0 = 0.21 s, 0.05 s (one
    sampling window) after the change reaches the heap (0.15 s); with the origin there the
    fitted power is 1/2 (0.47 [0.43, 0.52]). The free power with the origin pinned at the
    arrival itself is sensitive to it (0.60 [0.53, 0.67]: 0.05 s move the exponent by
    0.12), so it is held to a looser range."""
    from heapflow.analysis.fits import fit_front

    n = fit["exponent_tip"]
    assert 0.35 < n["value"] < 0.65, n
    sq = fit["front_tip_sqrt"]
    t_arrival = fields.attrs["feed_delay"]
    window = fields.attrs["window"]
    assert sq["r2"] > 0.98 and sq["n"] >= 8, sq
    assert 0.0 <= sq["t_origin"] - t_arrival <= 2 * window, sq
    W, lag = fit["width"], fit["front_tip_lag"]["value"]
    xf = fields.x_front.values
    tip = np.where(np.isfinite(xf) & (xf < W), xf + lag, np.nan)
    free = fit_front(fields.t.values, tip, W, t_origin=sq["t_origin"],
                     x_min=fit["fit_range"]["x_min"] + lag)
    assert free["exponent"]["ci"][0] < 0.5 < free["exponent"]["ci"][1], free["exponent"]
    assert fit["exponent"]["value"] > n["value"]
    for key in ("C", "C_tip"):
        assert fit[key]["value"] > 0 and fit[key]["ci"][0] > 0, key
    # the tip constant is of the paper's order (0.117 m^2/s at W = 0.69 m)
    assert 0.05 < fit["C_tip"]["value"] < 0.25
    assert 0.05 < sq["C"] < 0.25


def test_flux_deviation_at_the_feed_zone_goes_to_q2_minus_q1(fields):
    """q~(0, t) -> q2 - q1 (the model's boundary condition): extrapolate q~ over the first
    5 cm beyond the feed zone to x = 0, averaged over the last 0.5 s."""
    x, t = fields.x.values, fields.t.values
    x0 = fields.attrs["feed_zone_width"]
    sel = (x > x0) & (x < x0 + 0.05)
    late = t > t.max() - 0.5
    qd = fields.q_dev.values[np.ix_(late, sel)].mean(axis=0)
    at0 = np.polyval(np.polyfit(x[sel], qd, 1), 0.0)
    dq = fields.attrs["q2_bulk"] - fields.attrs["q1_bulk"]
    assert at0 == pytest.approx(dq, rel=0.2)


def test_wedge_is_steeper_and_flux_grows_with_slope(fit):
    # slow-to-fast: the wedge angle exceeds the q1 angle (paper: 27.9 -> 29.7 deg)
    assert fit["a_w"]["value"] > fit["a_1"]["value"]
    assert fit["a_2"]["value"] > fit["a_1"]["value"]
    # q = -A dh/dx + B with A > 0, in every one of the three estimates
    for m in fit["flux_slope"]["methods"].values():
        assert m["A"] > 0 and m["A_ci"][0] > 0, m


def test_the_command_line_gives_the_same_numbers(fields, fit, tmp_path, capsys):
    nc = tmp_path / "fields.nc"
    assert main(["analyze", str(DATA), "-o", str(nc), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["fit", str(nc), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("A", "B", "C", "exponent", "C_tip", "exponent_tip", "a_1", "a_w", "a_2"):
        assert out[key]["value"] == pytest.approx(fit[key]["value"], rel=1e-9), key


def test_q1_stage_rose_uniformly_at_q1_over_w(capsys):
    # the steady-state check of the heap issue on the real q1 stage: over its last 2 s the
    # surface rose at q1/W everywhere between the feed zone and the endwall
    assert main(["steady", str(DATA), "--window", "2 s", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["ok"] and rec["v_expected"]["value"] == pytest.approx(11e-4 / 0.3)
    assert rec["v_expected"]["unit"] == "m/s"
    assert rec["relative_error"]["value"] < 0.05 and rec["max_segment_error"]["value"] < 0.1
    # over 1 s the avalanches that build the surface (3.7 mm of rise, about two grain
    # diameters) leave one third 20 % off: the check sees that, and says so
    assert main(["steady", str(DATA), "--window", "1 s", "--json"]) == 1
    rec = json.loads(capsys.readouterr().out)
    assert not rec["ok"] and rec["max_segment_error"]["value"] > 0.1


def test_the_time_step_and_the_preparation_are_recorded_and_printed(fields, fit, tmp_path):
    """run.h5 carries the run's resolved config (its dt and preparation); the fields and
    the fit keep them (also from run.h5 without its config.toml) and the fit's footer
    prints them."""
    import shutil

    import h5py

    from heapflow.analysis.fits import fit_notes

    with h5py.File(DATA / "run.h5", "r") as f:
        cfg = json.loads(str(f.attrs["config"]))
    assert fields.attrs["time_step"] == cfg["run"]["dt"] == pytest.approx(2.5e-6)
    assert fields.attrs["time_step_tc"] == pytest.approx(40.0)
    assert "a plane at 27.5 deg" in fields.attrs["preparation"]
    assert fit["run_settings"]["time_step_tc"] == pytest.approx(40.0)
    footer = " ".join(" ".join(fit_notes(fit)).split())
    assert "time step dt = 2.5 us = t_c/40" in footer
    assert "preparation: packed heap, a plane at 27.5 deg" in footer
    assert "then 5.0 s at q1" in footer
    shutil.copyfile(DATA / "run.h5", tmp_path / "run.h5")  # no config.toml beside it
    alone = analyze_run(tmp_path)
    assert alone.attrs["preparation"] == fields.attrs["preparation"]
    assert alone.attrs["time_step"] == fields.attrs["time_step"]
    from heapflow.report.tables import fit_table

    table = " ".join(fit_table(fit).split())
    assert "run: dt = 2.5 us = t_c/40; packed heap, a plane at 27.5 deg" in table
