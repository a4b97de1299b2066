import pytest

from heapflow.config import FeedConfig, GeometrySection, Section, load, validate
from heapflow.errors import ConfigError


class Demo(Section):
    geometry: GeometrySection = GeometrySection()
    feed: FeedConfig


def test_units_are_parsed_and_defaults_filled(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text(
        '[geometry]\nwidth = "20 cm"\n[feed]\nkind = "step"\nq1 = "11 cm^2/s"\n'
        'q2 = 0.0035\nramp = "200 ms"\n'
    )
    cfg = load(Demo, p)
    assert cfg.geometry.width == pytest.approx(0.2)
    assert cfg.geometry.gap == pytest.approx(0.012)
    assert cfg.feed.q1 == pytest.approx(11e-4)
    assert cfg.feed.ramp == pytest.approx(0.2)
    sched = cfg.feed.build()
    assert sched.rate(10.0) == pytest.approx(35e-4)


@pytest.mark.parametrize(
    "body,pattern",
    [
        ('[feed]\nkind="step"\nq1=1\nq2=2\nbogus=3\n', r"feed\.bogus: unknown key"),
        ('[feed]\nkind="step"\nq1="3 m"\nq2=2\n', r"feed\.q1: .*not a flux"),
        ('[feed]\nkind="step"\nq2=2\n', r"feed\.q1: missing"),
        ('[geometry]\nwidth=-1\n[feed]\nkind="constant"\nrate=1\n', r"geometry\.width"),
        ('[feed]\nkind="nope"\n', r"feed"),
    ],
)
def test_errors_are_one_line_and_name_the_key(tmp_path, body, pattern):
    p = tmp_path / "c.toml"
    p.write_text(body)
    with pytest.raises(ConfigError, match=pattern) as info:
        load(Demo, p)
    assert "\n" not in str(info.value)
    assert str(p) in str(info.value)


def test_malformed_toml_names_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[feed\n")
    with pytest.raises(ConfigError, match="broken.toml: not valid TOML"):
        load(Demo, p)


def test_feed_zone_must_fit():
    with pytest.raises(ConfigError, match="feed_zone_width"):
        validate(Demo, {"geometry": {"width": 0.1, "feed_zone_width": 0.2},
                        "feed": {"kind": "constant", "rate": 1e-3}})


def test_atomic_write_leaves_readable_file_and_no_temp_on_error(tmp_path):
    import os
    import stat

    from heapflow.io.atomic import atomic_path, atomic_write_text

    target = tmp_path / "out.txt"
    atomic_write_text(target, "good")
    mode = stat.S_IMODE(os.stat(target).st_mode)
    assert mode & stat.S_IRGRP or mode & stat.S_IROTH
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert target.read_text() == "good"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]
