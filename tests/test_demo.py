"""The main job end to end (``heapflow demo``) on a tiny heap: run, measure, fit, figures."""

import json

import pytest
import tomli_w

from conftest import tiny_heap_config
from heapflow.cli import main
from heapflow.heap.config import load_heap_config
from heapflow.workflows import packaged_config

TINY = tiny_heap_config(run={"seed": 3}, preparation={"duration": 0.06})


@pytest.mark.slow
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
                          ("demo_fast_to_slow.toml", "heap_medium_fast_to_slow.toml")):
        assert packaged_config(name).read_text() == (examples / example).read_text(), name


def test_packaged_demo_configs_are_valid():
    for name in ("demo_slow_to_fast.toml", "demo_fast_to_slow.toml", "live_check.toml"):
        cfg = load_heap_config(packaged_config(name))
        q1, q2 = cfg.feed.q1, cfg.feed.q2
        assert {round(q1 * 1e4), round(q2 * 1e4)} == {11, 35}
    assert load_heap_config(packaged_config("demo_slow_to_fast.toml")).feed.q2 > \
        load_heap_config(packaged_config("demo_slow_to_fast.toml")).feed.q1


def test_the_live_check_is_the_tiny_test_heap():
    from conftest import TINY_HEAP
    from heapflow.heap.config import heap_config_from_dict

    live = load_heap_config(packaged_config("live_check.toml"))
    tiny = heap_config_from_dict(tiny_heap_config(run={"seed": 3, "threads": None}))
    assert live.model_dump() == tiny.model_dump()
    assert TINY_HEAP["geometry"]["width"] == live.geometry.width


def test_the_shipped_run_is_the_real_30cm_run_of_the_tests():
    from pathlib import Path

    from heapflow.workflows import shipped_run

    data = Path(__file__).parent / "data" / "heap_medium"
    for name in ("run.h5", "config.toml"):
        assert (shipped_run() / name).read_bytes() == (data / name).read_bytes(), name
    assert "heapflow simulate examples/heap_medium.toml" in (
        shipped_run() / "SOURCE.md").read_text()


@pytest.mark.slow
def test_quick_demo_shows_the_papers_numbers_from_the_shipped_run(tmp_path, capsys):
    from heapflow.workflows import HEAP_30CM_RANGES

    out = tmp_path / "quick"
    assert main(["demo", "--quick", "-o", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    fit = json.loads((out / "fit.json").read_text())
    for key, (lo, hi, _) in HEAP_30CM_RANGES.items():  # all present, all in range
        assert lo <= fit[key]["value"] <= hi, key
    assert fit["A"]["value"] > 0 and fit["C"]["value"] > 0
    # the live check ran the engine here and fed what the schedule asked for
    live = fit["live_check"]
    assert live["particles"] > 800 and 0.95 <= live["volume_ratio"] <= 1.05
    assert (out / "live_check" / "run.h5").is_file()
    # the summary says where the numbers come from; the table fits 80 columns
    assert "comes from the shipped run" in " ".join(text.split())
    table = text[text.index("quantity"):text.index("RMS measured")]
    assert max(len(line) for line in table.splitlines()) <= 80
    for name in ("wedge.png", "transition.png"):
        assert (out / "figures" / name).stat().st_size > 20_000
    assert (out / "model.nc").is_file()


def test_quick_demo_refuses_a_config_seeds_or_resume(tmp_path, capsys):
    assert main(["demo", "--quick", "--seeds", "2", "-o", str(tmp_path / "q")]) == 2
    assert "--quick" in capsys.readouterr().err
    assert not (tmp_path / "q").exists()


def test_dry_run_prints_the_plan_and_writes_nothing(tmp_path, capsys, monkeypatch):
    from heapflow import workflows

    monkeypatch.setattr(workflows.plans, "calibrate", lambda threads=None, n=2000: 1e7)
    monkeypatch.chdir(tmp_path)
    assert main(["demo", "--dry-run"]) == 0
    text = capsys.readouterr().out
    for stage in ("build + relax", "q1", "transition"):
        assert stage in text
    assert "estimated wall time" in text and "particles" in text
    assert main(["simulate", str(packaged_config("demo_slow_to_fast.toml")), "--dry-run"]) == 0
    plan = capsys.readouterr().out
    assert plan.splitlines()[1:] == text.splitlines()[1:]
    assert list(tmp_path.iterdir()) == []


def test_plan_counts_particles_like_the_real_30cm_run():
    """The plan's particle counts against the run that made the shipped data (docs/heap.md:
    40 179 built, 62 972 at the end, 14 418 live at the end)."""
    from heapflow.workflows import plan_run

    plan = plan_run(load_heap_config(packaged_config("demo_slow_to_fast.toml")), rate=1e7)
    assert 0.9 < plan["particles_built"] / 40179 < 1.15
    assert 0.9 < plan["particles_end"] / 62972 < 1.15
    assert 0.8 < plan["live_end"] / 14418 < 1.3
    assert plan["wall_s"] == pytest.approx(plan["particle_steps"] / 1e7)
