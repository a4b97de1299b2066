"""The main job end to end (``heapflow demo``) on a tiny heap: run, measure, fit, figures."""

import json

import tomli_w

from conftest import tiny_heap_config
from heapflow.cli import main
from heapflow.heap.config import load_heap_config
from heapflow.workflows import packaged_config

TINY = tiny_heap_config(run={"seed": 3}, preparation={"duration": 0.06})


def test_demo_runs_seeds_measures_fits_and_draws(tmp_path, capsys):
    conf = tmp_path / "tiny.toml"
    conf.write_bytes(tomli_w.dumps(TINY).encode())
    out = tmp_path / "demo"
    assert main(["demo", str(conf), "-o", str(out), "--seeds", "2"]) == 0
    text = capsys.readouterr().out
    assert "paper" in text and "alpha_1" in text
    assert (out / "run_seed3" / "run.h5").is_file() and (out / "run_seed4" / "run.h5").is_file()
    fit = json.loads((out / "fit.json").read_text())
    assert fit["runs"] == [str(out / "run_seed3"), str(out / "run_seed4")]
    for key in ("A", "B", "C", "exponent", "a_1", "a_w", "a_2"):
        assert key in fit
    # the measured initial angle is a real number in a physical range
    assert 10.0 < fit["a_1"]["value"] < 45.0
    assert fit["q2"] > fit["q1"] > 0
    assert (out / "fields.nc").is_file()
    assert (out / "figures" / "wedge.png").stat().st_size > 10_000
    # a second call on the same folder is refused, and leaves it as it was
    before = sorted(p.name for p in out.iterdir())
    assert main(["demo", str(conf), "-o", str(out)]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == before


def test_demo_bad_config_is_one_line_and_writes_nothing(tmp_path, capsys):
    conf = tmp_path / "bad.toml"
    conf.write_bytes(tomli_w.dumps({**TINY, "geometry": {"width": -1.0}}).encode())
    out = tmp_path / "demo"
    assert main(["demo", str(conf), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "geometry.width" in err
    assert not out.exists()


def test_packaged_demo_configs_are_the_examples():
    from pathlib import Path

    examples = Path(__file__).resolve().parents[1] / "examples"
    for name, example in (("demo_slow_to_fast.toml", "heap_medium.toml"),
                          ("demo_fast_to_slow.toml", "heap_medium_fast_to_slow.toml"),
                          ("demo_quick.toml", "heap_small.toml")):
        assert packaged_config(name).read_text() == (examples / example).read_text(), name


def test_packaged_demo_configs_are_valid():
    for name in ("demo_slow_to_fast.toml", "demo_fast_to_slow.toml", "demo_quick.toml"):
        cfg = load_heap_config(packaged_config(name))
        q1, q2 = cfg.feed.q1, cfg.feed.q2
        assert {round(q1 * 1e4), round(q2 * 1e4)} == {11, 35}
    assert load_heap_config(packaged_config("demo_slow_to_fast.toml")).feed.q2 > \
        load_heap_config(packaged_config("demo_slow_to_fast.toml")).feed.q1
