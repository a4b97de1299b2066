"""Contact history carried across a list build (dem.kernels.carry_history): each new pair
gets exactly the old history of the pair with the same ids, or zeros."""

import numpy as np
import pytest

from heapflow.dem import kernels as K


def _random_lists(rng, n_ids, npairs):
    """Old and new pair keys grouped by first id, as a pair list lays them out (the rows
    of the first particles in a random order, partner ids increasing in each row)."""
    def rows(count):
        pairs = set()
        while len(pairs) < count:
            a, b = sorted(rng.choice(n_ids, 2, replace=False))
            pairs.add((int(a), int(b)))
        by_a = {}
        for a, b in sorted(pairs):
            by_a.setdefault(a, []).append(b)
        firsts = list(by_a)
        rng.shuffle(firsts)
        return np.array([(a << 32) | b for a in firsts for b in by_a[a]], dtype=np.int64)
    return rows(npairs), rows(npairs)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("sorted_old", [False, True])
def test_carry_matches_a_dictionary_of_the_old_pairs(seed, sorted_old):
    """Against a dict keyed by ids: in list order and in sorted order (a checkpoint's
    pending history), with old first ids beyond the current ones (removed particles)."""
    rng = np.random.default_rng(seed)
    n_ids = 60
    old, new = _random_lists(rng, n_ids, 300)
    new = np.concatenate([new, old[rng.choice(old.size, 100, replace=False)]])
    new = np.unique(new)  # keys stay grouped by first id when sorted
    if sorted_old:
        old = np.sort(old)
    old_hist = rng.normal(size=(old.size, 4))
    size = 40  # first ids >= 40 are gone: their pairs must not be found
    lo, hi = K.history_groups(old, size)
    hist = np.full((new.size, 4), np.nan)
    K.carry_history(new.size, new, hist, old, old_hist, lo, hi)
    ref = {int(k): h for k, h in zip(old, old_hist, strict=True)}
    found = 0
    for k, h in zip(new, hist, strict=True):
        if (int(k) >> 32) < size and int(k) in ref:
            np.testing.assert_array_equal(h, ref[int(k)])
            found += 1
        else:
            np.testing.assert_array_equal(h, 0.0)
    assert found > 20


def test_touching_history_keeps_list_order_and_active_history_sorts():
    keys = np.array([(5 << 32) | 7, (5 << 32) | 9, (2 << 32) | 3, (2 << 32) | 8], np.int64)
    hist = np.array([[0, 0, 0, 0], [1, 0, 0, 2e-6], [0, 0, 0, 1e-6], [3, 0, 0, 0.0]])
    k, h = K.touching_history(4, keys, hist)
    np.testing.assert_array_equal(k, keys[1:])
    np.testing.assert_array_equal(h, hist[1:])
    k, h = K.active_history(4, keys, hist)
    np.testing.assert_array_equal(k, np.sort(keys[1:]))
    np.testing.assert_array_equal(h, hist[[2, 3, 1]])
