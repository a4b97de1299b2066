"""``heapflow model``: the README main job, the flag-only form, JSON, and bad input."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from heapflow.cli import main

ROOT = Path(__file__).resolve().parents[1]
FIG3 = ROOT / "examples" / "fig3.toml"
FLAGS = ["--q1", "11 cm^2/s", "--q2", "35 cm^2/s", "--width", "0.69 m", "--alpha-1", "27.9",
         "--alpha-w", "29.7 deg", "--flux-slope-a", "0.028 m^2/s", "--flux-slope-b", "-0.015"]
#: The same with the old spellings (hidden aliases for a release).
OLD_FLAGS = ["--q1", "11 cm^2/s", "--q2", "35 cm^2/s", "--width", "0.69 m", "--alpha1", "27.9",
             "--alpha-w", "29.7 deg", "--A", "0.028 m^2/s", "--B", "-0.015"]
UNITS = {"C": "m^2/s", "t_wall": "s", "final_mean_slope": "deg"}


def values(out: dict) -> dict:
    """The numbers of a model --json object, after checking that each carries its unit."""
    assert {k: v["unit"] for k, v in out.items()} == UNITS
    return {k: v["value"] for k, v in out.items()}


def test_readme_main_job_writes_netcdf_and_figure(tmp_path):
    nc, png = tmp_path / "out" / "fig3.nc", tmp_path / "out" / "fig3.png"
    assert main(["model", str(FIG3), "-o", str(nc), "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with xr.open_dataset(nc) as ds:
        assert list(ds.t.values) == [0.25, 0.75, 2.0, 3.8, 6.5, 9.8]
        assert ds.x.attrs["units"] == "m" and ds.t.attrs["units"] == "s"
        assert ds.q_dev.dims == ("t", "x") and ds.q_dev.attrs["units"] == "m^2/s"
        assert ds.h_dev.dims == ("t", "x") and ds.h_dev.attrs["units"] == "m"
        assert ds.x_front.dims == ("t",) and ds.x_front.attrs["units"] == "m"
        assert ds.mean_slope.dims == ("t",) and ds.mean_slope.attrs["units"] == "degree"
        assert ds.sizes["x"] == 138 and float(ds.x[-1]) < 0.69
        c = 2 * 24e-4 / (math.tan(math.radians(29.7)) - math.tan(math.radians(27.9)))
        assert ds.attrs["C"] == pytest.approx(c, rel=1e-12)
        assert ds.attrs["t_wall"] == pytest.approx(0.69**2 / c, rel=1e-12)
        for key, value in [("q1", 11e-4), ("q2", 35e-4), ("width", 0.69), ("alpha1", 27.9),
                           ("alpha_w", 29.7), ("A", 0.028), ("B", -0.015)]:
            assert ds.attrs[key] == pytest.approx(value, rel=1e-12), key
        assert ds.attrs["variant"] == "moving-front"
        assert json.loads(ds.attrs["feed"])["kind"] == "step"
        # q~ hits q~2 next to the feed and 0 ahead of the front
        assert float(ds.q_dev[0, 0]) == pytest.approx(24e-4, rel=0.05)
        assert float(ds.q_dev[0, -1]) == 0.0


def test_flag_form_and_json_match_the_config_form(tmp_path, capsys):
    nc = tmp_path / "flags.nc"
    assert main(["model", *FLAGS, "--times", "0.25,0.75,2.0,3.8,6.5,9.8", "--nx", "138",
                 "-o", str(nc), "--json"]) == 0
    cap = capsys.readouterr()
    summary = values(json.loads(cap.out))
    assert "final mean slope" in cap.err  # the human summary goes to stderr
    assert main(["model", str(FIG3), "--json"]) == 0
    from_config = values(json.loads(capsys.readouterr().out))
    assert summary == pytest.approx(from_config, rel=1e-12)
    assert main(["model", *OLD_FLAGS, "--times", "0.25,0.75,2.0,3.8,6.5,9.8", "--nx", "138",
                 "--json"]) == 0
    assert values(json.loads(capsys.readouterr().out)) == pytest.approx(summary, rel=1e-12)
    with xr.open_dataset(nc) as ds:
        assert summary["final_mean_slope"] == pytest.approx(float(ds.mean_slope[-1]))
        assert summary["t_wall"] == pytest.approx(ds.attrs["t_wall"])


def test_flags_override_the_config_and_pick_the_variant(tmp_path, capsys):
    assert main(["model", str(FIG3), "--variant", "fickian", "--times", "1,2", "--json"]) == 0
    fick = values(json.loads(capsys.readouterr().out))
    assert main(["model", str(FIG3), "--times", "1,2", "--json"]) == 0
    front = values(json.loads(capsys.readouterr().out))
    assert fick["C"] == pytest.approx(front["C"])
    assert fick["final_mean_slope"] != pytest.approx(front["final_mean_slope"], abs=1e-3)
    nc = tmp_path / "n.nc"
    assert main(["model", str(FIG3), "--variant", "nonlinear", "--times", "1", "-o",
                 str(nc)]) == 0
    with xr.open_dataset(nc) as ds:
        assert ds.attrs["variant"] == "nonlinear"
        assert ds.attrs["alpha1_steady"] == pytest.approx(
            math.degrees(math.atan((11e-4 / 2 + 0.015) / 0.028)))


def test_fast_to_slow_example_runs(tmp_path, capsys):
    ex = ROOT / "examples" / "fig3_fast_to_slow.toml"
    assert main(["model", str(ex), "--json"]) == 0
    out = values(json.loads(capsys.readouterr().out))
    assert out["C"] > 0
    assert out["final_mean_slope"] < 30.0  # the heap gets shallower


BAD = [
    (["--q1", "11 cm^2/s", "--q2", "11 cm^2/s"], "q1 equals q2"),
    (["--alpha-w", "27.9"], "tan\\(alpha_w\\) equals"),
    (["--alpha-w", "26.0"], "sign"),
    (["--width", "0"], "geometry.width"),
    (["--width", "-0.5 m"], "geometry.width"),
    (["--flux-slope-a", "0"], "model.A"),
    (["--flux-slope-a", "-0.028"], "model.A"),
    (["--times", "1,-2"], "model.times"),
    (["--q1", "11 furlong/s"], "feed.q1"),
    (["--flux-slope-a", "0.028 kg"], "model.A"),
    (["--variant", "wedge-ish"], "model.variant"),
]


@pytest.mark.parametrize("extra,pattern", BAD)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, extra, pattern):
    nc, png = tmp_path / "o.nc", tmp_path / "o.png"
    args = ["model", *FLAGS, *extra, "-o", str(nc), "--plot", str(png)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("heapflow: error:") and "\n" not in err
    import re

    assert re.search(pattern, err), err
    assert list(tmp_path.iterdir()) == []


def test_unknown_config_key_and_unit_are_errors(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    text = FIG3.read_text()
    cfg.write_text(text.replace('nx = 138', 'nx = 138\nresolution = 3'))
    assert main(["model", str(cfg), "-o", str(tmp_path / "x.nc")]) == 2
    assert "model.resolution: unknown key" in capsys.readouterr().err
    cfg.write_text(text.replace('A = "0.028 m^2/s"', 'A = "0.028 bogon^2/s"'))
    assert main(["model", str(cfg), "-o", str(tmp_path / "x.nc")]) == 2
    assert "model.A" in capsys.readouterr().err
    assert not (tmp_path / "x.nc").exists()


def test_a_failed_run_leaves_the_previous_output_intact(tmp_path):
    nc = tmp_path / "keep.nc"
    assert main(["model", *FLAGS, "--times", "1", "-o", str(nc)]) == 0
    before = nc.read_bytes()
    assert main(["model", *FLAGS, "--flux-slope-a", "0", "-o", str(nc)]) == 2
    assert nc.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.nc"]


def test_netcdf_round_trip_keeps_values(tmp_path):
    from heapflow.model import solve

    ds = solve("moving-front", width=0.69, feed=(11e-4, 35e-4), alpha1=27.9, alpha_w=29.7,
               A=0.028, times=[1.0, 5.0])
    nc = tmp_path / "r.nc"
    assert main(["model", *FLAGS, "--times", "1,5", "-o", str(nc)]) == 0
    with xr.open_dataset(nc) as back:
        np.testing.assert_allclose(back.h_dev.values, ds.h_dev.values, rtol=1e-12)
        np.testing.assert_allclose(back.mean_slope.values, ds.mean_slope.values, rtol=1e-12)


def test_nonlinear_config_with_a_table_law_and_periodic_feed(tmp_path):
    cfg = tmp_path / "periodic.toml"
    cfg.write_text(
        '[geometry]\nwidth = "69 cm"\n'
        '[feed]\nkind = "periodic"\nrate_a = "35 cm^2/s"\nrate_b = "11 cm^2/s"\n'
        'period = "4 s"\nduty = 0.5\nramp = "0.2 s"\n'
        '[model]\nvariant = "nonlinear"\ntimes = [1.0, 2.0, 4.0, 6.0]\nnx = 69\n'
        '[model.flux_law]\nkind = "table"\ntan_alpha = [0.50, 0.55, 0.60, 0.65]\n'
        'flux = ["-10 cm^2/s", "4 cm^2/s", "18 cm^2/s", "32 cm^2/s"]\n'
    )
    nc = tmp_path / "p.nc"
    assert main(["model", str(cfg), "-o", str(nc)]) == 0
    with xr.open_dataset(nc) as ds:
        assert ds.attrs["variant"] == "nonlinear"
        assert "table" in ds.attrs["flux_law"]
        assert json.loads(ds.attrs["feed"])["kind"] == "periodic"
        # the extra area is the extra feed: int (q - rate_b) dt
        from heapflow.feed import PeriodicFeed

        feed = PeriodicFeed(35e-4, 11e-4, period=4.0, duty=0.5, ramp=0.2)
        area = (ds.h_dev.sum("x") * 0.69 / 69).values
        fed = np.array([feed.volume(0.0, t) - 11e-4 * t for t in ds.t.values])
        assert area[1] > area[0] > 0
        assert area[2] > area[1]  # the ramp down starts at t = 2 s and lasts 0.2 s
        np.testing.assert_allclose(area, fed, rtol=1e-6)  # ramps: BDF, not exact
    bad = cfg.read_text().replace('"32 cm^2/s"', '"2 cm^2/s"')  # not increasing
    cfg.write_text(bad)
    assert main(["model", str(cfg), "-o", str(tmp_path / "q.nc")]) == 2
    assert not (tmp_path / "q.nc").exists()


def test_a_dem_run_config_serves_the_model_too(tmp_path, capsys):
    """One TOML for the DEM and the model: the heap sections are validated, then ignored."""
    from heapflow.cli import main

    conf = tmp_path / "heap.toml"
    conf.write_text(
        '[geometry]\nwidth = "10 cm"\nfeed_zone_width = "2 cm"\n'
        '[feed]\nkind = "step"\nq1 = "11 cm^2/s"\nq2 = "35 cm^2/s"\n'
        '[run]\nduration = "0.8 s"\n[particles]\ndiameter = "2 mm"\n'
        '[model]\nA = "0.028 m^2/s"\nalpha1 = 27.9\nalpha_w = 29.7\n'
    )
    assert main(["model", str(conf), "--json"]) == 0
    out = values(json.loads(capsys.readouterr().out))
    assert out["t_wall"] == pytest.approx(0.1**2 / out["C"])
    bad = tmp_path / "bad.toml"
    bad.write_text(conf.read_text().replace('diameter = "2 mm"', 'diameter = "2 kg"'))
    assert main(["model", str(bad), "--json"]) == 2
    assert "particles.diameter" in capsys.readouterr().err
