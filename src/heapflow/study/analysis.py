"""The study's pooled analysis.

* Per run (every transition and steady continuation): the fields of ``heapflow analyze``
  (``DIR/analysis/runs/NAME.nc``) and the fit of ``heapflow fit``.
* Per transition: the ensemble over seeds (``heapflow analyze RUN RUN ...``,
  ``DIR/analysis/NAME.nc``) and its fit, with alpha_1, alpha_w, alpha_2, C (measured and
  Eq. 2), the front exponent and t_wall, each with its spread over the seeds' own fits.
* Pooled: the flux-slope relation q = A tan(alpha) + B (tan alpha = -dh/dx) fitted with
  every regression ``heapflow fit`` offers to all local points of all runs (each run's
  points are those its own fit uses), and the same split by run type (steady,
  transient) and by the direction of the change (increasing q: q2 > q1, decreasing:
  q2 < q1; the hysteresis); the moving-front model of every transition with the pooled
  A, B and its RMS against the transition's ensemble.

Fields are recomputed only when their run's run.h5 digest, the analysis options or
heapflow's source (:func:`heapflow.study.state.code_digest`) changed; everything after
them only when one of their digests changed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import HeapflowError
from .state import code_digest, json_digest

#: The quantities of a transition's row: key of the fit, label, unit.
QUANTITIES = [("a_1", "alpha_1", "deg"), ("a_w", "alpha_w", "deg"), ("a_2", "alpha_2", "deg"),
              ("C", "C", "m^2/s"), ("C_eq2", "C (Eq. 2)", "m^2/s"),
              ("exponent", "front exponent", "1"), ("t_wall", "t_wall", "s")]
#: The pooled subsets and which runs they hold.
SUBSETS = ("all", "steady", "transient", "increasing", "decreasing")
METHODS = ("deming", "ols_q_on_slope", "ols_slope_on_q")
RMS_UNITS = {"q_dev": "m^2/s", "h_dev": "m", "mean_slope": "deg"}


def _subsets(run) -> list[str]:
    out = ["all", "steady" if run.kind == "steady" else "transient"]
    if run.kind == "transition":
        out.append("increasing" if run.q2 > run.q1 else "decreasing")
    return out


def _value(fit: dict | None, key: str) -> float:
    v = ((fit or {}).get(key) or {}).get("value")
    return float(v) if v is not None and math.isfinite(float(v)) else math.nan


def _fit(ds, opts) -> tuple[dict | None, str | None]:
    from ..analysis.fits import fit_all

    try:
        return fit_all(ds, confidence=opts.confidence, method=opts.method, ci=opts.ci), None
    except HeapflowError as exc:
        return None, str(exc).splitlines()[0]


def run_fields(plan, outdir: Path, state, echo) -> dict:
    """The fields of every run (name -> Dataset), from the cache where the run's digest
    and the options are those it was made from."""
    from ..analysis.pipeline import analyze_runs
    from ..io.netcdf import read_fields, write_fields

    a = plan.study.analysis
    opts = {"window": a.window, "surface": a.surface, "rates": a.rates}
    code = code_digest()
    out = {}
    for r in plan.runs:
        if r.kind == "prepare":
            continue
        key = json_digest({"run": state.runs[r.name]["run_digest"], "options": opts,
                           "code": code})
        path = outdir / "analysis" / "runs" / f"{r.name}.nc"
        rec = state.analysis.get(r.name, {})
        if rec.get("digest") == key and path.is_file():
            out[r.name] = read_fields(path)
            continue
        echo(f"analyze {r.name}")
        ds = analyze_runs([outdir / "runs" / r.name], progress=False, **opts)
        write_fields(ds, path)
        state.analysis[r.name] = {"digest": key, "file": str(path.relative_to(outdir))}
        state.save()
        out[r.name] = ds
    return out


def transition_results(plan, outdir: Path, state, fields: dict, echo) -> list[dict]:
    """Per transition (and steady rate): the ensemble over seeds, its fit and the spread
    of the seeds' own fits."""
    from ..analysis.pipeline import analyze_runs
    from ..io.netcdf import read_fields, write_fields

    a = plan.study.analysis
    rows = []
    for name in plan.transitions():
        members = [r for r in plan.runs if r.transition == name]
        key = json_digest([state.analysis[m.name]["digest"] for m in members])
        path = outdir / "analysis" / f"{name}.nc"
        rec = state.analysis.get(name, {})
        if len(members) == 1:
            ens = fields[members[0].name]
        elif rec.get("digest") == key and path.is_file():
            ens = read_fields(path)
        else:
            echo(f"ensemble {name} over {len(members)} seeds")
            ens = analyze_runs([outdir / "runs" / m.name for m in members], progress=False,
                               window=a.window, surface=a.surface, rates=a.rates)
        if len(members) > 1 and rec.get("digest") != key:
            write_fields(ens, path)
            state.analysis[name] = {"digest": key, "file": str(path.relative_to(outdir))}
            state.save()
        fit, err = _fit(ens, a)
        seeds = [_fit(fields[m.name], a)[0] for m in members]
        row: dict[str, Any] = {"name": name, "kind": members[0].kind, "q1": members[0].q1,
                               "q2": members[0].q2, "seeds": [m.seed for m in members],
                               "runs": [m.name for m in members], "fit_error": err}
        for k, _, unit in QUANTITIES:
            per = np.array([_value(s, k) for s in seeds])
            fin = per[np.isfinite(per)]
            row[k] = {"value": _value(fit, k), "unit": unit,
                      "sd": float(fin.std(ddof=1)) if fin.size > 1 else math.nan,
                      "n": int(fin.size)}
        rows.append({"row": row, "fields": ens, "fit": fit})
    return rows


def pooled_points(plan, fields: dict) -> dict[str, dict]:
    """Per subset: the (t, x) blocks of slope and flux of its runs, each run's block
    restricted to the points its own fit uses, stacked in time with a NaN row between
    runs (so that no frame-to-frame difference spans two runs)."""
    from ..analysis.fits import flux_slope_points

    blocks: dict[str, list] = {s: [] for s in SUBSETS}
    x = None
    for r in plan.runs:
        if r.kind == "prepare":
            continue
        ds = fields[r.name]
        if x is None:
            x = ds["x"].values
        elif ds.sizes["x"] != x.size or not np.allclose(ds["x"].values, x):
            raise HeapflowError(f"{r.name}: its x bins differ from the other runs'")
        _, _, _, _, (x0, x1) = flux_slope_points(ds)
        keep = (x >= x0 - 1e-9) & (x <= x1 + 1e-9)
        s = np.where(keep, ds["slope"].values, np.nan)
        q = np.where(keep, ds["flux"].values, np.nan)
        for sub in _subsets(r):
            blocks[sub].append((s, q))
    out = {}
    for sub, bl in blocks.items():
        if not bl:
            continue
        gap = np.full((1, x.size), np.nan)
        s = np.concatenate([a for b in bl for a in (b[0], gap)])
        q = np.concatenate([a for b in bl for a in (b[1], gap)])
        out[sub] = {"slope": s, "flux": q, "x": x, "runs": len(bl)}
    return out


def pooled_fits(points: dict, opts) -> dict:
    """:func:`heapflow.analysis.fits.fit_flux_slope` (every regression) of each subset's
    pooled points. Per subset: {n_points, runs, methods: {name: {A, A_ci, B, B_ci}}} or
    {error}."""
    import xarray as xr

    from ..analysis.fits import fit_flux_slope

    out = {}
    for sub, p in points.items():
        ds = xr.Dataset({"slope": (("t", "x"), p["slope"]), "flux": (("t", "x"), p["flux"])},
                        coords={"t": np.arange(p["slope"].shape[0], dtype=float),
                                "x": p["x"]}, attrs={"feed_zone_width": 0.0})
        try:
            fs = fit_flux_slope(ds, confidence=opts.confidence, ci=opts.ci,
                                include_feed_zone=True)
        except HeapflowError as exc:  # e.g. Deming (ODR) not converging: say so, count
            n = int(np.count_nonzero(np.isfinite(p["slope"]) & np.isfinite(p["flux"])))
            out[sub] = {"error": str(exc).splitlines()[0], "runs": p["runs"], "n_points": n}
            continue
        out[sub] = {"n_points": fs["n"], "r": fs["r"], "runs": p["runs"],
                    "deming_ratio": fs["deming_ratio"],
                    "methods": {k: {kk: m[kk] for kk in ("A", "A_ci", "B", "B_ci")}
                                for k, m in fs["methods"].items()}}
    return out


def model_rms(trans: list[dict], pooled: dict, opts) -> None:
    """The moving-front model of every transition with the pooled A, B (``opts.method``)
    and the measured angles, and its RMS against the ensemble (into each row)."""
    from ..analysis.fits import compare_with_model, predict_model

    m = (pooled.get("all") or {}).get("methods", {}).get(opts.method)
    for t in trans:
        row = t["row"]
        t["model"] = None
        if row["kind"] != "transition":
            continue
        if m is None or t["fit"] is None:
            row["model_error"] = "no pooled fit" if m is None else row["fit_error"]
            continue
        fit = dict(t["fit"], A={"value": m["A"]}, B={"value": m["B"]})
        try:
            model = predict_model(t["fields"], fit)
        except HeapflowError as exc:
            row["model_error"] = str(exc).splitlines()[0]
            continue
        t["model"] = model
        rms = compare_with_model(t["fields"], model)
        row["model_rms"] = {k: {"value": v, "unit": RMS_UNITS[k]} for k, v in rms.items()}
        dq = abs(row["q2"] - row["q1"])
        if "q_dev" in rms and dq > 0:
            row["model_rms"]["q_dev_over_dq2"] = {"value": rms["q_dev"] / dq, "unit": "1"}


def analyze_study(plan, outdir: Path, state, echo=print) -> dict:
    """Everything above, written to DIR/study.nc, DIR/study_results.json and
    DIR/figures/{collapse,profiles}.{png,pdf}; returns the result (``transitions``,
    ``pooled``). Skipped (the stored result returned) when no input changed."""
    from .report import study_table, write_outputs

    outdir = Path(outdir)
    fields = run_fields(plan, outdir, state, echo)
    a = plan.study.analysis
    key = json_digest({"fields": [state.analysis[r.name]["digest"] for r in plan.runs
                                  if r.kind != "prepare"],
                       "options": a.model_dump(mode="json"), "code": code_digest()})
    res_path = outdir / "study_results.json"
    rec = state.analysis.get("study", {})
    if rec.get("digest") == key and res_path.is_file() and (outdir / "study.nc").is_file():
        result = json.loads(res_path.read_text())
        echo("analysis: nothing changed since the last run (study_results.json)")
    else:
        trans = transition_results(plan, outdir, state, fields, echo)
        points = pooled_points(plan, fields)
        pooled = pooled_fits(points, a)
        model_rms(trans, pooled, a)
        result = {"transitions": [t["row"] for t in trans],
                  "pooled": {"method": a.method, "subsets": pooled}}
        write_outputs(result, trans, points, outdir)
        state.analysis["study"] = {"digest": key, "file": "study_results.json",
                                   "code": code_digest()}
        state.save()
    for line in study_table(result):
        echo(line)
    return result


def study_json(result: dict) -> dict:
    """The ``--json`` object: ``transitions`` (one object per transition, numbers with
    units) and ``pooled`` (the pooled fit's ``A``, ``B`` with CIs and units,
    ``n_points``, and every subset and method)."""
    from ..workflows import jsonable

    sub = result["pooled"]["subsets"].get("all", {})
    m = sub.get("methods", {}).get(result["pooled"]["method"])
    pooled = {"method": result["pooled"]["method"], "n_points": sub.get("n_points", 0),
              "A": ({"value": m["A"], "ci": m["A_ci"], "unit": "m^2/s"} if m else None),
              "B": ({"value": m["B"], "ci": m["B_ci"], "unit": "m^2/s"} if m else None),
              "subsets": result["pooled"]["subsets"]}
    trans = []
    for row in result["transitions"]:
        t = dict(row)
        t["q1"] = {"value": row["q1"], "unit": "m^2/s"}
        t["q2"] = {"value": row["q2"], "unit": "m^2/s"}
        trans.append(t)
    return jsonable({"transitions": trans, "pooled": pooled})
