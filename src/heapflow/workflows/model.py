"""``heapflow model``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .common import _stderr

# --- heapflow model ------------------------------------------------------------------

#: Sections of a DEM run config that the continuum model does not read.
_HEAP_SECTIONS = {"particles", "contact", "run", "preparation", "sampling", "static_bed",
                  "feeder"}


@dataclass
class ModelRun:
    """A continuum model run: the ``dataset`` and its ``summary`` {C (m^2/s), t_wall (s),
    final_mean_slope (deg)}, None where not defined."""

    dataset: Any
    summary: dict


def _merge_overrides(data: dict, flags: dict) -> dict:
    """Put override values (numbers or strings with units) into the config dict."""
    geometry = dict(data.get("geometry", {}))
    feed = dict(data.get("feed", {}))
    model = dict(data.get("model", {}))
    if flags.get("width") is not None:
        geometry["width"] = flags["width"]
    if flags.get("q1") is not None or flags.get("q2") is not None:
        if feed.get("kind", "step") != "step":
            feed = {}
        feed["kind"] = "step"
        for k in ("q1", "q2"):
            if flags.get(k) is not None:
                feed[k] = flags[k]
    for key in ("alpha1", "alpha_w", "A", "B", "nx", "variant", "times"):
        if flags.get(key) is not None:
            model[key] = flags[key]
    if flags.get("fit_beyond_feed_zone"):
        model["slope_fit"] = "beyond-feed-zone"
    out = dict(data)
    if geometry:
        out["geometry"] = geometry
    if feed:
        out["feed"] = feed
    out["model"] = model
    return out


def model_summary(ds) -> dict:
    """{C (m^2/s), t_wall (s), final_mean_slope (deg)} of a model Dataset; None where not
    finite."""

    def num(v):
        v = float(v)
        return v if math.isfinite(v) else None

    return {
        "C": num(ds.attrs.get("C", float("nan"))),
        "t_wall": num(ds.attrs.get("t_wall", float("nan"))),
        "final_mean_slope": num(ds.mean_slope.values[-1]),
    }


def _model_warnings(cfg, overrides: dict) -> None:
    """Plausible-range warnings of a model run: W and the feed rates, named by the option
    when one set them."""
    from ..heap.config import plausibility_warnings

    feed = cfg.feed
    rates = [(k, getattr(feed, k)) for k in ("q1", "q2", "rate", "rate_a", "rate_b")
             if isinstance(getattr(feed, k, None), float)]
    lines = plausibility_warnings(width=("--width" if overrides.get("width") is not None
                                         else "geometry.width", cfg.geometry.width))
    for k, q in rates:
        key = f"--{k}" if overrides.get(k) is not None else f"feed.{k}"
        lines += plausibility_warnings(flux=(key, q))
    for line in lines:
        _stderr(f"heapflow: warning: {line}")


def run_model(config=None, overrides: dict | None = None, output=None,
              plot=None) -> ModelRun:
    """Run a continuum model of a feed-rate transition (moving-front, Fickian or
    nonlinear) from ``config`` (TOML with [geometry], [feed], [model]; a DEM run config
    serves too) and/or ``overrides``: q1, q2 (m^2/s), width (m), alpha1, alpha_w (deg),
    A, B (m^2/s), times (s, a list), nx, variant, fit_beyond_feed_zone, numbers or strings
    with units; overrides win. Everything is validated before anything is computed or
    written. Writes netCDF to ``output`` (.nc) and a Fig. 3-style PNG to ``plot`` (.png)
    when given. Returns a :class:`ModelRun`."""
    from ..config import read_toml, validate
    from ..errors import ConfigError
    from ..model.config import ModelRunConfig, run_config

    config = Path(config) if config is not None else None
    data = read_toml(config) if config is not None else {}
    if config is not None and _HEAP_SECTIONS & set(data):
        # a DEM run config (heapflow simulate) serves the model too: validate it as one,
        # then keep the sections the model reads
        from ..heap.config import HeapRunConfig

        validate(HeapRunConfig, data, source=str(config))
        data = {k: v for k, v in data.items() if k not in _HEAP_SECTIONS}
    data = _merge_overrides(data, overrides or {})
    if "feed" not in data:
        raise ConfigError("feed: give a config file with [feed] or --q1 and --q2")
    source = str(config) if config is not None else "command line"
    cfg = validate(ModelRunConfig, data, source=source)
    _model_warnings(cfg, overrides or {})
    for path, suffix in ((output, ".nc"), (plot, ".png")):
        if path is not None and Path(path).suffix.lower() != suffix:
            raise ConfigError(f"{path}: expected a {suffix} file name")
    from ..io.atomic import check_output_path

    for path in (output, plot):
        if path is not None:
            check_output_path(path)
    ds = run_config(cfg, base_dir=config.parent if config is not None else None)
    png = None
    if plot is not None:
        from ..report.model_figures import figure_png_bytes

        png = figure_png_bytes(ds)
    if output is not None:
        from ..io.netcdf import write_fields

        write_fields(ds, output)
    if png is not None:
        from ..io.atomic import atomic_write_bytes

        atomic_write_bytes(plot, png)
    return ModelRun(ds, model_summary(ds))
