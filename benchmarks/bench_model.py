"""Benchmarks of the continuum models (see BENCHMARKS.md, "Continuum models").

1. The paper's Fig. 3 case end to end (``heapflow.model.solve``, moving-front variant,
   default settings): wall time after import and the error against the exact solution
   (closed form before the front reaches the wall, Fourier series after).
2. Time-to-accuracy against py-pde on the same equation: dq~/dt = A d2q~/dx2 on [0, W],
   q~(0) = q~2, q~(W) = 0, from the similarity profile (Eq. 6) at t_w to t = 6.5 s and
   9.8 s. Each solver runs a small sweep of its resolution settings; the cheapest setting
   whose error in q~/q~2 is below 1e-4 wins. py-pde's compiled (numba) back end recompiles
   on every ``solve`` call, so its numpy back end is timed too.

Run (timings must not overlap with other benchmarks):

    flock /tmp/heapflow-bench.lock python benchmarks/bench_model.py [--quick]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
import warnings

import numpy as np

from heapflow.model import similarity_cumulative_flux, similarity_flux, solve
from heapflow.model.diffusion import diffuse_fixed_ends
from heapflow.model.grid import Grid
from heapflow.model.series import dirichlet_series, sine_coefficients
from heapflow.model.wedge import wall_arrival_time, wedge_constant

W, A, B, Q1, Q2, A1, AW = 0.69, 0.028, -0.015, 11e-4, 35e-4, 27.9, 29.7
DQ = Q2 - Q1
C = wedge_constant(Q1, Q2, A1, AW)
TW = wall_arrival_time(W, C)
H_SCALE = W * (math.tan(math.radians(AW)) - math.tan(math.radians(A1)))
TIMES = np.array([0.25, 0.75, 2.0, 3.8, 6.5, 9.8])
LATE = np.array([6.5, 9.8])
COEFFS = sine_coefficients(lambda x: similarity_flux(x, TW, DQ, A, C), W, DQ, 200)
TARGET = 1e-4


def timed(fn, repeats: int) -> tuple[float, object]:
    """Median wall time of ``repeats`` calls (s) and the last result."""
    out, ts = None, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def fig3_error(ds) -> tuple[float, float]:
    g = Grid(W, ds.sizes["x"])
    cum_w = similarity_cumulative_flux(g.nodes, TW, DQ, A, C)
    eq = eh = 0.0
    for j, t in enumerate(ds.t.values):
        if t <= TW:
            q = similarity_flux(g.nodes, t, DQ, A, C)
            cum = similarity_cumulative_flux(g.nodes, t, DQ, A, C)
        else:
            q, dcum = dirichlet_series(g.nodes, t - TW, W, A, DQ, COEFFS)
            cum = cum_w + dcum
        eq = max(eq, np.abs(ds.q_dev.values[j] - g.centre_values(q)).max() / DQ)
        eh = max(eh, np.abs(ds.h_dev.values[j] - g.bin_means_from_cum(cum)).max() / H_SCALE)
    return eq, eh


def late_error(x, profiles) -> float:
    return max(
        np.abs(p - dirichlet_series(x, t - TW, W, A, DQ, COEFFS)[0]).max() / DQ
        for p, t in zip(profiles, LATE, strict=True)
    )


def heapflow_after_arrival(nx: int, dt: float, dt_first: float = 1e-4, growth: float = 0.05):
    g = Grid(W, nx)
    y = g.nodes

    def run():
        q0 = similarity_flux(y, TW, DQ, A, C)
        q0[0], q0[-1] = DQ, 0.0
        cum0 = similarity_cumulative_flux(y, TW, DQ, A, C)
        r = diffuse_fixed_ends(q0, cum0, g.node_spacing, A, TW, LATE, dt_max=dt,
                               dt_first=dt_first, growth=growth)
        return g.centre_values(r.out_q)

    return run, g.centres


def pypde_after_arrival(n: int, solver: str, **kw):
    import pde

    grid = pde.CartesianGrid([[0.0, W]], n)
    x = grid.axes_coords[0]
    eq = pde.DiffusionPDE(diffusivity=A, bc={"x-": {"value": DQ}, "x+": {"value": 0.0}})

    def run():
        state = pde.ScalarField(grid, similarity_flux(x, TW, DQ, A, C))
        out = []
        t0 = TW
        for t in LATE:
            state = eq.solve(state, t_range=(t0, t), solver=solver, tracker=None, **kw)
            out.append(state.data.copy())
            t0 = t
        return np.array(out)

    return run, x


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer repeats and settings")
    args = ap.parse_args()
    reps = 3 if args.quick else 15

    # 1. Fig. 3 end to end
    kw = dict(width=W, feed=(Q1, Q2), alpha1=A1, alpha_w=AW, A=A, B=B, times=TIMES)
    solve("moving-front", **kw)  # warm-up (first calls of scipy/xarray paths)
    t_fig3, ds = timed(lambda: solve("moving-front", **kw), reps)
    eq, eh = fig3_error(ds)
    print("## Fig. 3 case, heapflow.model.solve('moving-front'), defaults (nx = 138)")
    print(f"wall time (median of {reps}): {1e3 * t_fig3:.1f} ms; max error q~/q~2 = {eq:.1e}, "
          f"h~/(W dtan) = {eh:.1e}")
    for variant in ("fickian", "nonlinear"):
        t_v, _ = timed(lambda v=variant: solve(v, **kw), max(3, reps // 5))
        print(f"  {variant}: {1e3 * t_v:.1f} ms")

    # 2. time-to-accuracy on the after-arrival problem
    rows = []
    # (nx, dt_max, dt_first, growth): the defaults grade the steps from 1e-4 s (needed for
    # the Fickian model's discontinuous start); the smooth after-arrival start needs less
    hf_settings = [(nx, dt, 1e-4, 0.05) for nx in (17, 35, 69, 138) for dt in (0.2, 0.05)]
    hf_settings += [(nx, dt, 1e-2, 0.5) for nx in (17, 35, 69) for dt in (0.4, 0.2, 0.1)]
    if args.quick:
        hf_settings = [(69, 0.1, 1e-4, 0.05), (35, 0.2, 1e-2, 0.5)]
    for nx, dt, dt0, gr in hf_settings:
        run, x = heapflow_after_arrival(nx, dt, dt0, gr)
        run()
        t, prof = timed(run, reps)
        rows.append(("heapflow CN", f"nx={nx}, dt_max={dt}, dt_first={dt0}, growth={gr}", t,
                     late_error(x, prof)))
    pp_settings = [
        (69, "scipy", dict(method="BDF", rtol=1e-8, atol=1e-12, backend="numpy")),
        (138, "scipy", dict(method="BDF", rtol=1e-8, atol=1e-12, backend="numpy")),
        (69, "scipy", dict(method="BDF", rtol=1e-6, atol=1e-10, backend="numpy")),
        (35, "scipy", dict(method="BDF", rtol=1e-5, atol=1e-9, backend="numpy")),
        (35, "scipy", dict(method="LSODA", rtol=1e-5, atol=1e-9, backend="numpy")),
        (69, "crank-nicolson", dict(dt=0.01, backend="numpy")),
        (69, "crank-nicolson", dict(dt=0.002, backend="numpy")),
        (69, "euler", dict(dt=1.6e-3, backend="numpy")),
        (69, "euler", dict(dt=1.6e-3, backend="numba")),
    ]
    if args.quick:
        pp_settings = pp_settings[:1] + pp_settings[5:6]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for n, solver, skw in pp_settings:
            run, x = pypde_after_arrival(n, solver, **skw)
            try:
                run()  # warm-up: numba compilation, caches
                t, prof = timed(run, 1 if solver != "scipy" else 3)
                err = late_error(x, prof)
            except Exception as exc:  # py-pde's implicit solvers can fail to converge
                t, err = math.nan, math.nan
                print(f"  py-pde {solver} N={n} failed: {exc}")
            desc = ", ".join(f"{k}={v}" for k, v in skw.items())
            rows.append((f"py-pde {solver}", f"N={n}, {desc}", t, err))
    print()
    print("## Time to accuracy, after-arrival problem (q~ at 6.5 s and 9.8 s)")
    print("| solver | settings | wall time (ms) | max error q~/q~2 |")
    print("|---|---|---|---|")
    for name, desc, t, err in rows:
        print(f"| {name} | {desc} | {1e3 * t:.2f} | {err:.1e} |")
    best = {}
    for name, _, t, err in rows:
        fam = "heapflow" if name.startswith("heapflow") else "py-pde"
        if err < TARGET and math.isfinite(t):
            best[fam] = min(best.get(fam, math.inf), t)
    if len(best) == 2:
        print(f"\ncheapest to reach {TARGET:g}: heapflow {1e3 * best['heapflow']:.2f} ms, "
              f"py-pde {1e3 * best['py-pde']:.1f} ms, ratio py-pde / heapflow = "
              f"{best['py-pde'] / best['heapflow']:.0f}")


if __name__ == "__main__":
    main()
