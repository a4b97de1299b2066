"""Shared pieces of the workflows: the packaged configs and shipped runs, the quick demo's
cases, the failure type, the plausibility warnings and small formatting helpers."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import HeapflowError

#: The packaged config of ``heapflow demo`` (a copy of examples/heap_medium.toml).
DEFAULT_CONFIG = "demo_slow_to_fast.toml"

#: The sampled fields of a real 30 cm DEM transition shipped for ``heapflow demo --quick``
#: (heapflow/data/heap_medium: run.h5 and config.toml; data/heap_medium/SOURCE.md says
#: how they were made).
SHIPPED_RUN = "heap_medium"
#: The tiny heap of the quick demo's live DEM check (a few seconds of wall time).
LIVE_CHECK_CONFIG = "live_check.toml"

#: Ranges of the fitted values that the 30 cm heap gives (docs/heap.md, "Heap width",
#: the runs of examples/heap_medium.toml and their fits, widened to allow for analysis
#: settings): the quick demo checks its numbers against them. (low, high, unit).
HEAP_30CM_RANGES = {
    "a_1": (26.5, 29.5, "deg"), "a_w": (28.0, 31.0, "deg"), "a_2": (28.0, 31.0, "deg"),
    "A": (0.01, 0.08, "m^2/s"), "B": (-0.05, -0.005, "m^2/s"),
    "C": (0.05, 0.15, "m^2/s"), "exponent": (0.4, 0.85, "1"),
}


class RunFailed(HeapflowError):
    """A run or an analysis that ran but failed (exit status 1)."""

    exit_status = 1


#: Units of the RMS differences measured - model (:func:`model_rms_line`).
_RMS_UNITS = {"q_dev": "m^2/s", "h_dev": "m", "mean_slope": "deg"}


def packaged_config(name: str = DEFAULT_CONFIG) -> Path:
    """Path of a config shipped inside the package (``heapflow/data``)."""
    return Path(str(resources.files("heapflow") / "data" / name))


def model_rms_line(rms: dict, label: str = "") -> str:
    """"RMS measured - model[ (label)]: q_dev = .. m^2/s, h_dev = .. m, mean_slope = ..
    deg" from the ``model_rms`` record of a fit."""
    head = f"RMS measured - model ({label}): " if label else "RMS measured - model: "
    return head + ", ".join(f"{k} = {rms[k]:.3g} {u}" for k, u in _RMS_UNITS.items()
                            if k in rms)


def _compress(ds) -> None:
    for v in ds.data_vars:
        ds[v].encoding.update(zlib=True, complevel=4)



@dataclass(frozen=True)
class QuickCase:
    """A shipped run that ``heapflow demo --quick --case NAME`` analyses: its folder in
    heapflow/data (run.h5 with the sampled fields, config.toml, SOURCE.md), how the table
    and the summary name it, how it was made, and the ranges its fitted values must lie
    in ((low, high, unit) per fit key)."""

    folder: str
    title: str
    summary: str
    made_by: str
    ranges: dict


#: The shipped runs of the quick demo (``--case``); ``medium`` is the default.
QUICK_CASES = {
    "medium": QuickCase(
        SHIPPED_RUN, "the shipped 30 cm DEM run (heapflow/data/heap_medium)",
        "the shipped 30 cm run (W = 0.30 m, 11 -> 35 cm^2/s, DEM, seed 1",
        "a 6064 s DEM run made by 'heapflow simulate examples/heap_medium.toml'",
        HEAP_30CM_RANGES),
}


def shipped_run(case: str = "medium") -> Path:
    """The folder of a shipped run (:data:`QUICK_CASES`; default the 30 cm run,
    ``heapflow/data/heap_medium``)."""
    return packaged_config(QUICK_CASES[case].folder)


def warn_implausible(cfg, warn: Callable[[str], Any]) -> None:
    """Send :func:`heapflow.heap.config.heap_config_warnings` of ``cfg`` to ``warn``."""
    from ..heap.config import heap_config_warnings

    for line in heap_config_warnings(cfg):
        warn(f"heapflow: warning: {line}")


def _stderr(line: str) -> None:
    import sys

    print(line, file=sys.stderr)
