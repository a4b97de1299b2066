"""The packed heap built on a measured steady surface (``preparation.surface``)."""

import numpy as np
import pytest

from heapflow.errors import ConfigError
from heapflow.heap.prepare import packed_heap, steady_profile


def test_shipped_profile_is_the_30cm_run_s_steady_surface():
    x, h = steady_profile("shipped", 0.3)
    assert x.min() < 0.005 and x.max() > 0.295
    # the flattened impact zone just beyond the 3 cm feed zone, ~28 deg further on
    slope = -np.gradient(h, x)
    far = (x > 0.1) & (x < 0.28)
    assert 26.5 < np.degrees(np.arctan(np.mean(slope[far]))) < 29.5
    near = (x > 0.03) & (x < 0.045)
    assert np.degrees(np.arctan(np.mean(slope[near]))) < 20.0


def test_packed_heap_follows_a_profile(tmp_path):
    width = 0.1
    x = np.linspace(0.0, width, 21)
    h = 0.02 + 0.03 * (1.0 - x / width) ** 2  # a curved surface
    path = tmp_path / "surface.csv"
    np.savetxt(path, np.column_stack([x, h]), delimiter=",", header="x_m,h_m")
    px, ph = steady_profile(str(path), width)
    rng = np.random.default_rng(3)
    pos, rad = packed_heap(width, 0.006, 2e-3, 0.1, 28.0, 0.004, rng, profile=(px, ph))
    for x0 in (0.01, 0.05, 0.09):
        col = np.abs(pos[:, 0] - x0) < 1.5e-3
        top = float((pos[col, 2] + rad[col]).max())
        want = 0.004 + float(np.interp(x0, x, h) - h[-1])
        assert abs(top - want) < 2.2e-3, (x0, top, want)


def test_bad_profiles_name_the_key(tmp_path):
    with pytest.raises(ConfigError, match="preparation.surface: no such file"):
        steady_profile(str(tmp_path / "missing.csv"), 0.3)
    with pytest.raises(ConfigError, match="preparation.surface: the profile spans W = 0.3"):
        steady_profile("shipped", 0.2)
    bad = tmp_path / "bad.csv"
    bad.write_text("0.0,0.1\n0.05,0.2\n0.02,0.1\n")
    with pytest.raises(ConfigError, match="must increase"):
        steady_profile(str(bad), 0.05)


def test_compaction_none_fills_the_lattice_to_the_plane_and_random_higher():
    """``preparation.compaction``: ``none`` fills the lattice to h(x) itself, ``random``
    to h(x) / c with c = phi_lattice / phi_bar (the sink of a full collapse)."""
    from heapflow.heap.config import heap_config_from_dict
    from heapflow.heap.feeding import packed_initial_heap
    from heapflow.heap.prepare import lattice_fraction

    base = {"geometry": {"width": "0.1 m", "gap": "6 mm"},
            "preparation": {"angle": "28 deg", "base_height": "4 mm"}}
    tops = {}
    for mode in ("none", "random"):
        cfg = heap_config_from_dict({**base, "preparation": {**base["preparation"],
                                                              "compaction": mode}})
        pos, rad = packed_initial_heap(cfg, np.random.default_rng(1))
        col = np.abs(pos[:, 0] - 0.05) < 1.5e-3
        tops[mode] = float((pos[col, 2] + rad[col]).max())
    plane = 0.004 + 0.05 * np.tan(np.radians(28.0))
    assert abs(tops["none"] - plane) < 2.2e-3
    c = lattice_fraction(0.006, 2e-3, 0.1) / 0.58
    assert abs(tops["random"] - plane / c) < 2.2e-3
    assert tops["random"] - tops["none"] > 2e-3
    with pytest.raises(ConfigError, match="preparation.compaction"):
        heap_config_from_dict({"preparation": {"compaction": "loose"}})
