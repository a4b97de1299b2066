"""Contact history carried across a list build (dem.kernels.history_rows and
carry_history): each new pair gets exactly the old history of the pair with the same ids,
or zeros, whether the ids are compact or sparse."""

import numpy as np
import pytest

from heapflow.dem import Material, Simulation, State, box_walls
from heapflow.dem import kernels as K
from heapflow.dem.state import MAX_ID


def _grouped_keys(rng, ids, count):
    """``count`` distinct pair keys over ``ids`` (lower id first), grouped by first id as a
    pair list lays them out: the first particles in a random order, partner ids
    increasing within each."""
    pairs = set()
    while len(pairs) < count:
        a, b = sorted(rng.choice(ids, 2, replace=False))
        pairs.add((int(a), int(b)))
    by_a = {}
    for a, b in sorted(pairs):
        by_a.setdefault(a, []).append(b)
    firsts = list(by_a)
    rng.shuffle(firsts)
    return np.array([(a << 32) | b for a in firsts for b in by_a[a]], dtype=np.int64)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("sorted_old", [False, True])
@pytest.mark.parametrize("spacing", [1, 30_000_000])  # compact ids (table), sparse (sort)
def test_carry_matches_a_dictionary_of_the_old_pairs(seed, sorted_old, spacing):
    """Against a dict keyed by ids: old pairs in list order and in sorted order (a
    checkpoint's pending history); old pairs of particles that are gone (ids not live)
    must not be found."""
    rng = np.random.default_rng(seed)
    all_ids = np.arange(60, dtype=np.int64) * spacing + 7
    assert all_ids.max() <= MAX_ID
    live = rng.permutation(all_ids[:40])  # rows in any order; the last 20 ids are gone
    old = _grouped_keys(rng, all_ids, 300)
    if sorted_old:
        old = np.sort(old)
    old_hist = rng.normal(size=(old.size, 4))
    ref = {int(k): h for k, h in zip(old, old_hist, strict=True)}
    # the new list: pairs among the live particles, some of them old pairs
    new = _grouped_keys(rng, live, 200)
    kept = [k for k in old if (k >> 32) in set(live) and (k & 0xFFFFFFFF) in set(live)]
    new = np.unique(np.concatenate([new, np.array(kept[:80], dtype=np.int64)]))
    row_of = {int(i): r for r, i in enumerate(live)}
    pair_a = np.array([row_of[int(k >> 32)] for k in new], dtype=np.int64)
    row_lo, row_hi = K.history_rows(old, live)
    hist = np.full((new.size, 4), np.nan)
    K.carry_history(new.size, pair_a, new, hist, old, old_hist, row_lo, row_hi)
    found = 0
    for k, h in zip(new, hist, strict=True):
        if int(k) in ref:
            np.testing.assert_array_equal(h, ref[int(k)])
            found += 1
        else:
            np.testing.assert_array_equal(h, 0.0)
    assert found >= 40


def test_touching_history_keeps_list_order_and_active_history_sorts():
    keys = np.array([(5 << 32) | 7, (5 << 32) | 9, (2 << 32) | 3, (2 << 32) | 8], np.int64)
    hist = np.array([[0, 0, 0, 0], [1, 0, 0, 2e-6], [0, 0, 0, 1e-6], [3, 0, 0, 0.0]])
    k, h = K.touching_history(4, keys, hist)
    np.testing.assert_array_equal(k, keys[1:])
    np.testing.assert_array_equal(h, hist[1:])
    k, h = K.active_history(4, keys, hist)
    np.testing.assert_array_equal(k, np.sort(keys[1:]))
    np.testing.assert_array_equal(h, hist[[2, 3, 1]])


def test_sparse_ids_give_the_same_settling_run_as_compact_ids():
    """The same spheres with ids 0..N-1 and with ids spread up to ~2^31 (the same order)
    settle identically through list builds with touching contacts: history is carried
    whatever the id range."""
    rng = np.random.default_rng(3)
    g = np.mgrid[0:4, 0:3, 0:5].reshape(3, -1).T * 2.05e-3 + 1.1e-3
    rad = 1e-3 * (1 + 0.03 * rng.uniform(-1, 1, len(g)))
    vel = rng.normal(0, 0.3, (len(g), 3))
    runs = []
    for ids in (np.arange(len(g)), np.arange(len(g)) * 30_000_000 + 5):
        st = State.from_arrays(g.copy(), rad, density=2500.0, velocity=vel, ids=ids)
        sim = Simulation(st, Material(), box_walls([0, 0, 0], [9e-3, 7e-3, 2e-2]))
        sim.run(3000)
        assert sim.n_builds > 3
        runs.append(sim.state.position[np.argsort(sim.state.ids)].copy())
        assert len(sim._touching_pairs()[0]) > 0
    np.testing.assert_array_equal(runs[0], runs[1])
