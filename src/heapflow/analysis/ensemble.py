"""Comparing two sets of runs (two engines, two codes, two feed schedules) seed by seed.

Each set is a list of measured figures, one per run (seed): for instance the rows
``{"A": ..., "B": ..., "C": ..., "a_1": ...}`` that :func:`heapflow.analysis.fits.fit_all`
gives. For every quantity the two sets' means and run-to-run standard deviations are set
side by side, and the difference of the means is judged against that spread:

* ``ratio``: |mean_a - mean_b| over the pooled run-to-run standard deviation (how many
  "seeds' worth" of scatter the two sets are apart);
* ``p``: the two-sided p-value of Welch's t-test (``scipy.stats.ttest_ind_from_stats``
  with ``equal_var=False``): the chance of a difference at least this large between two sets of
  this size and scatter drawn from one distribution;
* ``agree``: ``p >= alpha`` (default 0.05): the difference is not distinguishable from the
  run-to-run spread with these many runs.

With two or three runs a set, the test has little power: a difference of one or two
standard deviations passes. ``ratio`` says how close the means are in that unit, whatever
the verdict. Runs of both sets that share a seed (the same prepared heap) are treated as
independent: the preparation (seconds of feeding at q1) decorrelates them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from scipy import stats


def _finite(rows: Iterable[Mapping[str, float]], key: str) -> np.ndarray:
    v = np.array([float(r.get(key, math.nan)) for r in rows], dtype=float)
    return v[np.isfinite(v)]


def compare_sets(rows_a: Sequence[Mapping[str, float]], rows_b: Sequence[Mapping[str, float]],
                 keys: Sequence[str], alpha: float = 0.05) -> dict[str, dict]:
    """Per quantity in ``keys``: ``mean_a``, ``sd_a``, ``n_a``, ``mean_b``, ``sd_b``,
    ``n_b``, ``diff`` (mean_a - mean_b), ``pooled_sd``, ``ratio``, ``p`` and ``agree``
    (see the module docstring). Non-finite values (a fit that found nothing) are left out;
    with fewer than two finite runs in either set the spread, ``ratio``, ``p`` and
    ``agree`` are NaN / None."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha: must be in (0, 1), got {alpha}")
    out: dict[str, dict] = {}
    for key in keys:
        a, b = _finite(rows_a, key), _finite(rows_b, key)
        row: dict = {
            "n_a": int(a.size), "n_b": int(b.size),
            "mean_a": float(a.mean()) if a.size else math.nan,
            "mean_b": float(b.mean()) if b.size else math.nan,
            "sd_a": float(a.std(ddof=1)) if a.size > 1 else math.nan,
            "sd_b": float(b.std(ddof=1)) if b.size > 1 else math.nan,
        }
        row["diff"] = row["mean_a"] - row["mean_b"]
        if a.size > 1 and b.size > 1:
            pooled = math.sqrt(((a.size - 1) * row["sd_a"] ** 2 + (b.size - 1) * row["sd_b"] ** 2)
                               / (a.size + b.size - 2))
            # scatter at the rounding level of the values counts as none
            scale = max(float(np.abs(a).max()), float(np.abs(b).max()))
            scatter = pooled > 1e-12 * scale
            row["pooled_sd"] = pooled
            if scatter:
                row["ratio"] = abs(row["diff"]) / pooled
                row["p"] = float(stats.ttest_ind_from_stats(
                    row["mean_a"], row["sd_a"], a.size, row["mean_b"], row["sd_b"], b.size,
                    equal_var=False).pvalue)
            else:  # both sets without scatter: equal means agree, others do not
                same = abs(row["diff"]) <= 1e-12 * scale
                row["ratio"] = 0.0 if same else math.inf
                row["p"] = 1.0 if same else 0.0
            row["agree"] = bool(row["p"] >= alpha)
        else:
            row.update(pooled_sd=math.nan, ratio=math.nan, p=math.nan, agree=None)
        out[key] = row
    return out


__all__ = ["compare_sets"]
