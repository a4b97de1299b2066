"""``heapflow analyze``, ``fit`` and ``figures``."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import HeapflowError
from .common import _compress

# --- heapflow analyze, fit, figures --------------------------------------------------


def measure_runs(rundirs: Sequence, output=None, **options):
    """Measured fields of one or more run directories (several: the ensemble average over
    repeated runs): surface height, velocity, packing fraction, flux, slopes, h~, q~,
    front, mean slope (:func:`heapflow.analysis.pipeline.analyze_runs`, which documents
    the ``options``: source, window (s), dumps, dt (s), t_change (s), q1, q2 (m^2/s),
    width, gap, diameter, feed_zone_width (m), phi_bar, rates, surface, progress; and
    ``cg`` (gauss | lucy), ``cg_width`` (m): coarse-grained fields, several runs
    averaged, :func:`heapflow.analysis.cg.analyze_runs_cg`). Written compressed to the netCDF file
    ``output`` when given; returns the Dataset."""
    from ..analysis.pipeline import analyze_runs
    from ..io.netcdf import write_fields

    if options.get("dumps") and len(rundirs) > 1:
        raise HeapflowError("--dump: give one run directory with explicit dump files")
    cg, cg_width = options.pop("cg", None), options.pop("cg_width", None)
    if cg:  # coarse-grained fields (heapflow.analysis.cg) instead of the paper's bins
        from ..analysis.cg import analyze_runs_cg

        ds = analyze_runs_cg(list(rundirs), cg, cg_width, **options)
    else:
        ds = analyze_runs(list(rundirs), **options)
    _compress(ds)
    if output is not None:
        write_fields(ds, output)
    return ds


def _model_against(ds, fit: dict, model) -> Any:
    """The model Dataset to compare with: None, the moving-front model with the fitted
    constants (``model="auto"``), or the netCDF file ``model``."""
    from ..io.netcdf import read_fields

    if model is None:
        return None
    if model == "auto":
        from ..analysis.fits import predict_model

        return predict_model(ds, fit)
    return read_fields(Path(model))


def fit_fields(fields, output=None, *, method: str = "deming", confidence: float = 0.95,
               deming_ratio: float | None = None, include_feed_zone: bool = False,
               ci: str = "formal", model=None, fit_range=None) -> dict:
    """Fit q = -A dh/dx + B (``method``: deming | ols_q_on_slope | ols_slope_on_q; all are
    computed; ``deming_ratio``: var(q)/var(dh/dx) in (m^2/s)^2, default from the
    frame-to-frame noise), x_f = sqrt(C t), the front exponent and the mean slopes of the
    fields file ``fields``, with ``confidence`` intervals (``ci``: formal | bootstrap).
    ``model``: a model fields file, or "auto" (the moving-front model with the fitted A,
    B and the measured angles), to compare with: RMS of q~, h~, mean slope in
    ``fit["model_rms"]``. ``fit_range`` (m, m): the x range of the angle and flux-slope
    fits instead of the analysis's (the impact zone found in the data). Writes JSON
    (numbers with units, :func:`heapflow.report.tables.fit_json`) to ``output`` when
    given; returns the fit."""
    from ..analysis.fits import compare_with_model, fit_all
    from ..io.atomic import atomic_write_text
    from ..io.netcdf import read_fields
    from ..provenance import with_provenance

    ds = read_fields(fields, required=("surface_height", "h_dev", "x_front", "mean_slope"))
    fit = fit_all(ds, confidence=confidence, method=method, deming_ratio=deming_ratio,
                  include_feed_zone=include_feed_zone, ci=ci, fit_range=fit_range)
    from ..analysis.pipeline import incomplete_run_note

    note = incomplete_run_note(ds)
    if note:
        fit["incomplete_run"] = note
    mds = _model_against(ds, fit, model)
    if mds is not None:
        fit["model_rms"] = compare_with_model(ds, mds)
        fit["model_rms"]["model"] = ("moving-front (heapflow.model.solve)" if model == "auto"
                                     else str(model))
    if output is not None:
        from ..report.tables import fit_json

        atomic_write_text(output, json.dumps(with_provenance(fit_json(fit)), indent=2) + "\n")
    return fit


def make_figures_from(fields, outdir="figures", *, model=None,
                      method: str = "deming") -> list[Path]:
    """The paper's figures of the fields file ``fields`` in ``outdir``, PNG and PDF:
    Fig. 1/2-style (wedge) and Fig. 3-style (transition) panels (surface-only fields,
    e.g. from video: the wedge panels only), with the ``method`` flux-slope fit. ``model``:
    model fields (netCDF) to draw against the measurement, or "auto" (the moving-front
    model with the fitted A and the measured angles). Returns the written paths."""
    from ..analysis.fits import fit_all
    from ..io.netcdf import read_fields
    from ..report.figures import make_figures

    ds = read_fields(fields, required=("h_dev", "surface_height", "x_front", "mean_slope"))
    fit = fit_all(ds, method=method)
    return make_figures(ds, outdir, fit=fit, model=_model_against(ds, fit, model))
