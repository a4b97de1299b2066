"""The study's outputs: DIR/study.nc (per-transition and pooled results with units and
provenance), DIR/study_results.json, the 80-column tables, and the figures: the
collapse (tan alpha against q, coloured by run type: the paper's Fig. 3 inset) and a
grid of q~/q~2 and h~ profiles against the moving-front model with the pooled A, B."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .analysis import METHODS, QUANTITIES, SUBSETS

_COLOURS = {"steady": "tab:grey", "increasing": "tab:red", "decreasing": "tab:blue"}


def _num(v: float, unit: str = "") -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v:.2f}" if unit == "deg" else f"{v:.3g}"


def study_table(result: dict) -> list[str]:
    """Lines of at most 80 columns: per transition the ensemble's angles, C, exponent,
    t_wall and the model's RMS (value +- spread over seeds), then the pooled fits."""
    lines = ["per transition (ensemble over seeds; +- the seeds' standard deviation)",
             f"{'transition':<14}{'n':>2} {'alpha_1':>12} {'alpha_w':>12} {'alpha_2':>12}"
             f" {'t_wall s':>9} {'exp.':>5}"]
    for r in result["transitions"]:
        def pm(k, unit="", r=r):
            v, sd = r[k]["value"], r[k]["sd"]
            s = _num(v, unit)
            return s + (f"+-{_num(sd, unit)}" if sd is not None and math.isfinite(sd) else "")
        lines.append(f"{r['name']:<14}{len(r['runs']):>2} {pm('a_1', 'deg'):>12} "
                     f"{pm('a_w', 'deg'):>12} {pm('a_2', 'deg'):>12} "
                     f"{_num(r['t_wall']['value']):>9} {_num(r['exponent']['value']):>5}")
    lines.append(f"{'transition':<14} {'C m^2/s':>10} {'C Eq.2':>10} {'RMS q~/q~2':>11} "
                 f"{'RMS h~ mm':>10} {'RMS slope':>10}")
    for r in result["transitions"]:
        rms = r.get("model_rms") or {}

        def g(k, scale=1.0, rms=rms):
            e = rms.get(k)
            return _num(e["value"] * scale) if e else "-"
        note = "" if rms or r["kind"] != "transition" else " *"
        lines.append(f"{r['name']:<14} {_num(r['C']['value']):>10} "
                     f"{_num(r['C_eq2']['value']):>10} {g('q_dev_over_dq2'):>11} "
                     f"{g('h_dev', 1e3):>10} {g('mean_slope'):>10}{note}")
    if any(not r.get("model_rms") and r["kind"] == "transition"
           for r in result["transitions"]):
        lines.append("* no model: " + "; ".join(
            f"{r['name']}: {r.get('model_error') or 'n/a'}" for r in result["transitions"]
            if not r.get("model_rms") and r["kind"] == "transition"))
    p = result["pooled"]
    lines.append(f"pooled flux-slope fit q = A tan(alpha) + B (reported: {p['method']})")
    lines.append(f"{'subset':<11}{'method':<15}{'A m^2/s':>9} {'95 % CI':>19} "
                 f"{'B m^2/s':>9} {'points':>7} {'runs':>4}")
    for sub in SUBSETS:
        s = p["subsets"].get(sub)
        if not s:
            continue
        if "error" in s:
            lines.append(f"{sub:<11}{s['error'][:69]}")
            continue
        for name in METHODS:
            m = s["methods"][name]
            ci = f"[{_num(m['A_ci'][0])}, {_num(m['A_ci'][1])}]"
            lines.append(f"{sub:<11}{name:<15}{_num(m['A']):>9} {ci:>19} "
                         f"{_num(m['B']):>9} {s['n_points']:>7} {s['runs']:>4}")
    import textwrap

    return [w for ln in lines for w in (textwrap.wrap(ln, 80, subsequent_indent="    ")
                                        if len(ln) > 80 else [ln])]


def study_dataset(result: dict):
    """The results as an xarray Dataset: per transition (dim ``transition``) each
    quantity, its spread over seeds and the model's RMS; pooled (dims ``subset``,
    ``method``) A, B, their CIs and the point counts; units in every variable's
    attributes."""
    import xarray as xr

    rows = result["transitions"]
    names = [r["name"] for r in rows]
    data = {"q1": ("transition", [r["q1"] for r in rows], {"units": "m^2/s"}),
            "q2": ("transition", [r["q2"] for r in rows], {"units": "m^2/s"}),
            "n_seeds": ("transition", [len(r["runs"]) for r in rows], {"units": "1"})}
    for k, label, unit in QUANTITIES:
        data[k] = ("transition", [r[k]["value"] for r in rows],
                   {"units": unit, "long_name": f"{label}, ensemble over seeds"})
        data[f"{k}_sd"] = ("transition", [r[k]["sd"] for r in rows],
                           {"units": unit, "long_name": f"{label}, spread over seeds"})
    for k, unit in (("q_dev", "m^2/s"), ("h_dev", "m"), ("mean_slope", "deg")):
        data[f"model_rms_{k}"] = ("transition", [
            ((r.get("model_rms") or {}).get(k) or {}).get("value", math.nan) for r in rows],
            {"units": unit, "long_name": f"RMS measured - moving-front model (pooled A, B), "
                                         f"{k}"})
    subs = [s for s in SUBSETS if "methods" in result["pooled"]["subsets"].get(s, {})]
    pooled = result["pooled"]["subsets"]

    def grid(key, idx=None):
        return [[(pooled[s]["methods"][m][key] if idx is None
                  else pooled[s]["methods"][m][key][idx]) for m in METHODS] for s in subs]

    for k in ("A", "B"):
        data[k] = (("subset", "method"), grid(k), {"units": "m^2/s", "long_name": (
            f"{k} of the pooled flux-slope fit q = A tan(alpha) + B")})
        data[f"{k}_ci_low"] = (("subset", "method"), grid(f"{k}_ci", 0), {"units": "m^2/s"})
        data[f"{k}_ci_high"] = (("subset", "method"), grid(f"{k}_ci", 1), {"units": "m^2/s"})
    data["n_points"] = ("subset", [pooled[s]["n_points"] for s in subs], {"units": "1"})
    ds = xr.Dataset({k: xr.Variable(*v) for k, v in data.items()},
                    coords={"transition": names, "subset": subs, "method": list(METHODS)})
    ds.attrs["reported_method"] = result["pooled"]["method"]
    ds.attrs["description"] = ("heapflow study: per-transition ensembles and the pooled "
                               "flux-slope relation (docs/study.md)")
    return ds


def collapse_figure(points: dict, result: dict, stem: Path) -> list[Path]:
    """tan(alpha) = -dh/dx against q, every local point of every run, coloured by run
    type, with the pooled line(s)."""
    import matplotlib.pyplot as plt

    from ..report.figures import save_figure
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    for sub in ("steady", "increasing", "decreasing"):
        p = points.get(sub)
        if p is None:
            continue
        s, q = p["slope"].ravel(), p["flux"].ravel()
        ok = np.isfinite(s) & np.isfinite(q)
        ax.plot(q[ok] * 1e4, -s[ok], ".", ms=2, alpha=0.35, color=_COLOURS[sub],
                label=f"{sub} ({ok.sum()} points)", rasterized=True)
    m = (result["pooled"]["subsets"].get("all") or {}).get("methods", {}).get(
        result["pooled"]["method"])
    if m:
        qq = np.linspace(*ax.get_xlim(), 50) * 1e-4
        ax.plot(qq * 1e4, (qq - m["B"]) / m["A"], "k-", lw=1.5,
                label=f"pooled: A = {m['A']:.3g}, B = {m['B']:.3g} m$^2$/s")
    ax.set_xlabel("local flux q (cm$^2$/s)")
    ax.set_ylabel(r"local slope tan $\alpha$ = $-\partial h/\partial x$")
    ax.legend(fontsize=7, markerscale=4, loc="best")
    ax.set_title("flux-slope collapse over all runs", fontsize=9)
    paths = save_figure(fig, stem)
    plt.close(fig)
    return paths


def profiles_figure(trans: list[dict], stem: Path, n_times: int = 4) -> list[Path]:
    """Per transition (columns): q~/q~2 (top) and h~ / (W (tan alpha_w - tan alpha_1))
    (bottom) at a few times after the change, measured (lines with dots) against the
    moving-front model with the pooled A, B (dashed)."""
    import matplotlib.pyplot as plt

    from ..analysis.fits import transition_rates
    from ..report.figures import save_figure

    cols = [t for t in trans if t["row"]["kind"] == "transition"]
    fig, axes = plt.subplots(2, max(len(cols), 1), figsize=(3.2 * max(len(cols), 1), 5.2),
                             squeeze=False)
    for j, t in enumerate(cols):
        ds, model, row = t["fields"], t.get("model"), t["row"]
        q1, q2 = transition_rates(ds)
        a1, aw = row["a_1"]["value"], row["a_w"]["value"]
        hs = ds.attrs["width"] * (math.tan(math.radians(aw)) - math.tan(math.radians(a1))) \
            if math.isfinite(a1) and math.isfinite(aw) else float("nan")
        if not math.isfinite(hs):  # alpha_w unknown (the front never reached W): h~ in mm
            hs = 1e-3
            axes[1, j].set_title("h~ in mm (alpha_w unknown)", fontsize=8)
        tt = ds["t"].values
        pick = tt[tt > 0]
        times = pick[np.linspace(0, pick.size - 1, min(n_times, pick.size)).round().astype(int)] \
            if pick.size else []
        x = ds["x"].values
        for k, ti in enumerate(times):
            c = plt.cm.viridis(k / max(len(times) - 1, 1))
            meas = ds.sel(t=ti)
            axes[0, j].plot(x, meas["q_dev"].values / (q2 - q1), ".-", color=c, ms=3,
                            label=f"t = {ti:.3g} s")
            axes[1, j].plot(x, meas["h_dev"].values / hs, ".-", color=c, ms=3)
            if model is not None and model["t"].values.min() <= ti <= model["t"].values.max():
                mm = model.interp(t=ti)
                axes[0, j].plot(model["x"].values, mm["q_dev"].values / (q2 - q1), "--",
                                color=c)
                axes[1, j].plot(model["x"].values, mm["h_dev"].values / hs, "--", color=c)
        axes[0, j].set_title(f"{row['q1'] * 1e4:.3g} -> {row['q2'] * 1e4:.3g} cm$^2$/s"
                             + ("" if model is not None else " (no model)"), fontsize=9)
        axes[1, j].set_xlabel("x (m)")
        axes[0, j].legend(fontsize=6)
    axes[0, 0].set_ylabel(r"$\tilde q / \tilde q_2$ (dots: DEM, dashed: model)")
    axes[1, 0].set_ylabel(r"$\tilde h$ / (W (tan $\alpha_w$ - tan $\alpha_1$))")
    paths = save_figure(fig, stem)
    plt.close(fig)
    return paths


def write_outputs(result: dict, trans: list[dict], points: dict, outdir: Path) -> list[Path]:
    """study.nc, study_results.json and the figures (each written atomically)."""
    from ..io.atomic import atomic_write_text
    from ..io.netcdf import write_fields
    from ..provenance import provenance
    from ..workflows import jsonable

    prov = provenance()
    write_fields(study_dataset(result), outdir / "study.nc", prov)
    paths = [outdir / "study.nc"]
    paths += collapse_figure(points, result, outdir / "figures" / "collapse")
    paths += profiles_figure(trans, outdir / "figures" / "profiles")
    atomic_write_text(outdir / "study_results.json",
                      json.dumps(jsonable(dict(result, provenance=prov)), indent=1) + "\n")
    return paths
