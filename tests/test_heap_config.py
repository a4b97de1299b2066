"""The heap scene's configuration: paper defaults, units, one-line errors before any work."""

import math

import pytest

from heapflow.errors import ConfigError
from heapflow.heap import HeapRunConfig, heap_config_from_dict, resolve_config, run_heap
from heapflow.heap.config import load_heap_config, stream_fraction


def test_defaults_are_the_papers_dem():
    cfg = HeapRunConfig()
    assert cfg.geometry.width == pytest.approx(0.69)
    assert cfg.geometry.gap == pytest.approx(0.012)
    assert cfg.particles.diameter == pytest.approx(2e-3)
    assert cfg.particles.d_min == pytest.approx(1.8e-3)
    assert cfg.particles.d_max == pytest.approx(2.2e-3)
    assert cfg.particles.density == pytest.approx(2500.0)
    assert cfg.contact.collision_time == pytest.approx(1e-4)
    assert cfg.contact.restitution == pytest.approx(0.8)
    assert cfg.contact.friction == pytest.approx(0.4)
    assert cfg.contact.wall_friction == pytest.approx(0.4)
    assert cfg.contact.tangential_stiffness_ratio == pytest.approx(2 / 7)
    assert cfg.dt == pytest.approx(1e-4 / 40)
    assert cfg.feeder.phi_bar == pytest.approx(0.58)
    assert cfg.feeder.drop_height == pytest.approx(0.20)
    s = cfg.sampling
    assert (s.dx, s.dz, s.surface_bin, s.window) == pytest.approx((0.01, 0.002, 0.005, 0.05))
    sched = cfg.schedule()
    assert sched.rate(-1.0) == pytest.approx(11e-4)
    assert sched.rate(1.0) == pytest.approx(35e-4)


def test_units_and_model_table_in_one_file(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text(
        '[geometry]\nwidth = "15 cm"\n[feed]\nkind = "constant"\nrate = "20 cm^2/s"\n'
        '[contact]\ncollision_time = "0.1 ms"\n[run]\ncheckpoint_interval = "5 min"\n'
        '[model]\nA = "0.028 m^2/s"\n'
    )
    cfg = load_heap_config(p)
    assert cfg.geometry.width == pytest.approx(0.15)
    assert cfg.run.checkpoint_interval == pytest.approx(300.0)
    assert cfg.feed.rate == pytest.approx(20e-4)
    assert cfg.model is not None


def test_resolved_config_fills_derived_values():
    cfg = resolve_config({"geometry": {"width": 0.1, "feed_zone_width": 0.02}})
    assert cfg.run.dt == pytest.approx(2.5e-6)
    assert cfg.geometry.height > cfg.feeder.drop_height
    assert cfg.static_bed.remove_depth == pytest.approx(0.02 + 4 * 2.2e-3)
    # insertions often enough that the target grows by < half the smallest particle
    n = cfg.feeder.interval_steps
    growth = n * cfg.dt * 35e-4 * 0.012 * 0.58
    assert growth <= 0.5 * math.pi / 6 * (1.8e-3) ** 3
    assert resolve_config(cfg) == cfg  # idempotent


@pytest.mark.parametrize(
    "data,pattern",
    [
        ({"particles": {"bogus": 1}}, r"particles\.bogus: unknown key"),
        ({"particles": {"diameter": -0.002}}, r"particles\.diameter"),
        ({"geometry": {"gap": 0}}, r"geometry\.gap"),
        ({"geometry": {"width": 0.1, "feed_zone_width": 0.2}}, r"feed_zone_width"),
        ({"run": {"dt": 2e-5}}, r"run\.dt: .*collision_time/10"),
        ({"sampling": {"window": "-1 s"}}, r"sampling\.window"),
        ({"feed": {"kind": "constant", "rate": "200 cm^2/s"}},
         r"feed: the rate 200 cm\^2/s cannot be inserted without overlap"),
        ({"geometry": {"gap": 0.002}}, r"geometry\.gap: .*narrower"),
    ],
)
def test_bad_input_is_one_line_naming_the_key(data, pattern):
    with pytest.raises(ConfigError, match=pattern) as info:
        heap_config_from_dict(data)
    assert "\n" not in str(info.value)


def test_impossible_rate_limit_is_consistent():
    cfg = HeapRunConfig()
    # the refusal threshold is where the falling stream reaches the allowed fraction
    frac = stream_fraction(cfg, 69e-4)
    assert 0 < frac < cfg.feeder.max_stream_fraction  # the paper's largest rate fits
    assert stream_fraction(cfg, 2 * 69e-4) == pytest.approx(2 * frac)


def test_bad_config_writes_nothing(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[run]\ndt = "1e-4 s"\n')
    out = tmp_path / "run"
    with pytest.raises(ConfigError, match="run.dt"):
        run_heap(p, out, progress=False)
    assert not out.exists()


def test_existing_rundir_is_refused(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "run.h5").write_bytes(b"x")
    with pytest.raises(ConfigError, match="--resume .* --overwrite"):
        run_heap({"geometry": {"width": 0.1, "feed_zone_width": 0.02}}, out, progress=False)
    (out / "notes.txt").write_text("mine")
    other = tmp_path / "home"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    with pytest.raises(ConfigError, match="does not look like a run directory"):
        run_heap({"geometry": {"width": 0.1, "feed_zone_width": 0.02}}, other,
                 progress=False, overwrite=True)
    assert (other / "thesis.tex").read_text() == "precious"
