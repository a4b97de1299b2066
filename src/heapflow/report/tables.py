"""Plain-text tables and JSON of a fit, for the terminal and for scripts.

:func:`fit_table` puts the fitted A, B, C, front exponents and mean angles beside the
paper's values in at most 80 columns: short method labels, a footnote per label, and a
flag (``!``) with the reason on every value that is physically meaningless (a negative
C from Eq. 2, A < 0, a front constant that could not be measured). :func:`fit_json`
gives the same numbers with their units, ``{"C": {"value": ..., "unit": "m^2/s"}}``.
"""

from __future__ import annotations

import math

#: Table rows: (fit key, label, unit, paper key, method label).
_ROWS = (
    ("A", "A", "m^2/s", "A", None),
    ("B", "B", "m^2/s", "B", None),
    ("C", "C", "m^2/s", "C", "front"),
    ("C_tip", "C, wedge tip", "m^2/s", "C", "tip"),
    ("C_eq2", "C, Eq. 2", "m^2/s", "C", "Eq. 2"),
    ("exponent", "n", "", "exponent", "front"),
    ("exponent_tip", "n, wedge tip", "", "exponent", "tip"),
    ("a_1", "alpha_1", "deg", "a_1", "before 0"),
    ("a_w", "alpha_w", "deg", "a_w", "at wall"),
    ("a_2", "alpha_2", "deg", None, "last 10%"),
)

#: Footnotes of the method labels.
METHOD_NOTES = {
    "Deming": "Deming fit of q = -A dh/dx + B (errors in both)",
    "OLS q|s": "least squares of q on dh/dx",
    "OLS s|q": "least squares of dh/dx on q",
    "front": "fit of the d/2 front, x_f = sqrt(C t) and x_f = k t^n",
    "tip": "the wedge tip, x_f + (d/2)/(tan alpha_w - tan alpha_1)",
    "Eq. 2": "C = 2 (q2 - q1) / (tan alpha_w - tan alpha_1), measured angles",
    "before 0": "mean angle over the steady q1 state before t = 0",
    "at wall": "mean angle within +-0.05 s of the front reaching the endwall",
    "last 10%": "mean angle over the last 10 % of the record",
}

_FLUX_METHODS = {"deming": "Deming", "ols_q_on_slope": "OLS q|s", "ols_slope_on_q": "OLS s|q"}

#: Units of the fit's bare numbers in :func:`fit_json`.
_BARE_UNITS = {"q1": "m^2/s", "q2": "m^2/s", "width": "m"}


def _finite(v) -> bool:
    return isinstance(v, int | float) and math.isfinite(v)


def _num(v, unit: str) -> str:
    if not _finite(v):
        return "n/a"
    return f"{v:.2f}" if unit == "deg" else f"{v:.3g}"


def meaningless(key: str, entry: dict, fit: dict) -> str | None:
    """Why the fitted ``fit[key]`` has no physical meaning, or None."""
    v = entry.get("value")
    if not _finite(v):
        why = entry.get("method") or "not measured"
        return f"not measured: {why}" if not why.startswith("not") else why
    if key == "C_eq2" and v <= 0:
        return ("meaningless: Eq. 2 needs alpha_w > alpha_1 for q2 > q1 (a wedge steeper "
                "than the q1 heap); here the measured angles give C < 0")
    if key in ("C", "C_tip") and v <= 0:
        return "meaningless: a front constant must be positive"
    if key == "A" and v <= 0:
        return ("meaningless: A <= 0, the local flux does not grow with the local slope "
                "(the flow runs through the heap to the endwall: heap too short)")
    return None


def _rows(fit: dict, paper: dict) -> tuple[list[tuple], list[str]]:
    rows, flags = [], []

    def add(label, unit, entry, pkey, how, key):
        ci = entry.get("ci")
        ci_s = (f"[{_num(ci[0], unit)}, {_num(ci[1], unit)}]"
                if ci and all(_finite(c) for c in ci) else "")
        why = meaningless(key, entry, fit)
        mark = ""
        if why is not None:
            flags.append(f"{label}: {why}")
            mark = f"!{len(flags)}"
        p = paper.get(pkey) if pkey else None
        name = f"{label} ({unit})" if unit else label
        rows.append((name, _num(entry.get("value"), unit), ci_s,
                     _num(p, unit) if p is not None else "", how or "", mark))

    fs = fit.get("flux_slope") or {}
    chosen = (fit.get("A") or {}).get("method")
    for key, label, unit, pkey, how in _ROWS:
        if key not in fit:
            continue
        if key in ("A", "B"):
            how = _FLUX_METHODS.get(chosen or "", chosen or "")
        add(label, unit, fit[key] or {}, pkey, how, key)
        if key == "B":  # the other flux-slope estimates of A, after the chosen one's B
            for name, m in fs.get("methods", {}).items():
                if name != chosen:
                    add("A", "m^2/s", {"value": m["A"], "ci": m.get("A_ci")}, "A",
                        _FLUX_METHODS.get(name, name), "A")
    return rows, flags


def fit_table(fit: dict, title: str | None = None, width: int = 80,
              paper: dict | None = None) -> str:
    """The fit beside the paper's values as text lines of at most ``width`` columns."""
    import textwrap

    from ..analysis.fits import PAPER

    paper = PAPER if paper is None else paper
    rows, flags = _rows(fit, paper)
    conf = int(round(100 * (fit.get("flux_slope") or {}).get("confidence", 0.95)))
    head = ("quantity", "measured", f"{conf} % CI", "paper", "method", "")
    cols = list(zip(head, *rows, strict=True))
    widths = [max(len(c) for c in col) for col in cols]
    lines = []
    if title:
        lines += textwrap.wrap(title, width)

    def fmt(r):
        cells = [r[0].ljust(widths[0]), r[1].rjust(widths[1]), r[2].ljust(widths[2]),
                 r[3].rjust(widths[3]), r[4].ljust(widths[4]), r[5]]
        return "  ".join(cells).rstrip()

    lines.append(fmt(head))
    lines.append("-" * min(width, len(fmt(head)) + 4))
    lines += [fmt(r) for r in rows]
    used = sorted({r[4] for r in rows if r[4] in METHOD_NOTES})
    notes = [f"{k}: {METHOD_NOTES[k]}" for k in used]
    fs = fit.get("flux_slope") or {}
    if fs.get("n"):
        notes.append(f"flux-slope points: {fs['n']}, correlation r = {fs['r']:.3f}")
    rs = fit.get("run_settings") or {}
    if "time_step" in rs:
        tc = f" = t_c/{rs['time_step_tc']:.4g}" if "time_step_tc" in rs else ""
        notes.append(f"run: dt = {rs['time_step'] * 1e6:.4g} us{tc}; "
                     f"{rs.get('preparation', 'preparation not recorded')}")
    notes.append("paper: Xiao et al., Fig. 3 (DEM, W = 0.69 m, 11 -> 35 cm^2/s); "
                 "its C is Eq. 2 with its angles")
    for n in notes:
        lines += textwrap.wrap(n, width, subsequent_indent="    ")
    for k, f in enumerate(flags, 1):
        lines += textwrap.wrap(f"!{k} {f}", width, subsequent_indent="    ")
    return "\n".join(lines)


def with_units(value, unit: str) -> dict:
    """``{"value": value, "unit": unit}`` (NaN and inf become null)."""
    v = float(value) if value is not None else None
    return {"value": v if v is not None and math.isfinite(v) else None, "unit": unit}


def fit_json(fit: dict) -> dict:
    """The fit as strict JSON where every number carries its unit: the entries that have
    a "value" keep their own "unit"; bare numbers (q1, q2, width) become
    ``{"value", "unit"}``. Meaningless values get a "flag" with the reason."""
    from ..io.jsonable import jsonable

    out = {}
    for key, entry in fit.items():
        if key in _BARE_UNITS and _finite(entry):
            out[key] = with_units(entry, _BARE_UNITS[key])
        elif isinstance(entry, dict) and "value" in entry:
            e = dict(entry)
            e.setdefault("unit", "1")
            why = meaningless(key, entry, fit)
            if why is not None:
                e["flag"] = why
            out[key] = e
        else:
            out[key] = entry
    return jsonable(out)
