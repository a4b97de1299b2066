"""Strict JSON from the package's result dictionaries."""

from __future__ import annotations

import math


def jsonable(obj):
    """NaN and inf become null, numpy scalars floats: strict JSON."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, str):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
