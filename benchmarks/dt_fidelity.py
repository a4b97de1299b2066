"""What the time step costs at the contact level (issue 25, part 1): the validation
suite's single-contact checks rerun at dt = t_c/40, t_c/30, t_c/20 and t_c/15.

Per dt: the normal restitution of a head-on pair (equal spheres) and of a wall impact
(target e = 0.8), the contact duration (target t_c), the oblique wall impact's rebound
velocities and spin against an independent fine integration of the same contact law
(worst error over 5-80 deg, in units of V and V/R), the rolling and sliding
accelerations on an incline against (5/7) g sin(theta) and g (sin(theta) - mu_w
cos(theta)), the energy drift of an elastic frictionless gas over 2000 t_c, and the
settled mean height of a small poured bed (4 seeds) against the t_c/40 bed's. The
helpers are the tests' own (tests/test_dem_*.py), so the numbers are the ones the suite
asserts at t_c/40.

    python benchmarks/dt_fidelity.py [--json OUT.json]

Prints a Markdown table (docs/dem.md, "The time step as a fidelity choice").
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from heapflow.dem import Material, PlaneWall, Simulation, State, box_walls  # noqa: E402
from test_dem_collisions import head_on, wall_impact  # noqa: E402
from test_dem_conservation import gas  # noqa: E402
from test_dem_oblique import ANGLES, R, V, engine_impact, reference_impact  # noqa: E402

T_C = 1e-4
G = 9.81
MU_W = 0.4
DIVS = (40, 30, 20, 15)
#: Seeds of the poured bed (its settled height is chaotic: the seed spread is the scale).
BED_SEEDS = (4, 5, 6, 7)


def incline(theta_deg: float, div: int) -> float:
    """Down-slope acceleration (m/s^2) of a sphere on an incline at dt = t_c/div (the
    incline test's protocol: released at rest, fitted over 20-40 ms)."""
    th = math.radians(theta_deg)
    st = State.from_arrays([[0, 0, R]], R, density=2500.0)
    sim = Simulation(st, Material(friction_wall=MU_W), [PlaneWall([0, 0, 0], [0, 0, 1])],
                     gravity=(G * math.sin(th), 0.0, -G * math.cos(th)), dt=T_C / div)
    sim.run_for(0.02)
    t, v = [], []
    n = max(1, round(0.0005 / sim.dt))
    for _ in range(40):
        sim.run(n)
        t.append(sim.time)
        v.append(sim.state.velocity[0, 0])
    return float(np.polyfit(t, v, 1)[0])


def gas_drift(div: int, n_tc: int = 2000) -> float:
    """Worst |E/E0 - 1| of the elastic frictionless gas of the conservation test."""
    mat = Material(restitution=1.0, friction=0.0, friction_wall=0.0)
    st = gas(5, 3.0e-3, 1e-3, seed=1, v_rms=0.5, material=mat).state
    sim = Simulation(st, mat, box_walls([0, 0, 0], [15e-3] * 3), gravity=(0, 0, 0),
                     dt=T_C / div)
    e0 = sim.energy()["total"]
    steps = round(n_tc * div)
    worst = 0.0
    for _ in range(50):
        sim.run(steps // 50)
        worst = max(worst, abs(sim.energy()["total"] / e0 - 1))
    return worst


def poured_bed(div: int, seed: int = 4) -> float:
    """Mean particle height (m) of 300 spheres (d = 2 mm +- 10 %, e = 0.8, mu = 0.4)
    dropped into a 2 cm x 1.2 cm box, after 0.3 s of settling."""
    rng = np.random.default_rng(seed)
    n_side = (6, 4, 13)
    g = (np.mgrid[0:n_side[0], 0:n_side[1], 0:n_side[2]].reshape(3, -1).T + 0.5) * 3.2e-3
    g = g[:300] + np.array([0.0, 0.0, 1e-3])
    rad = 1e-3 * (1 + 0.1 * rng.uniform(-1, 1, len(g)))
    st = State.from_arrays(g, rad, density=2500.0,
                           velocity=rng.normal(0, 0.05, (len(g), 3)))
    walls = box_walls([0, 0, 0], [0.0192, 0.0128, 0.1])
    sim = Simulation(st, Material(restitution=0.8, friction=0.4, friction_wall=0.4), walls,
                     dt=T_C / div)
    sim.run_for(0.3)
    return float(np.mean(sim.state.position[:, 2]))


def measure(div: int) -> dict:
    e_pp, tc_pp = head_on(1e-3, 1e-3, div)
    e_w, tc_w = wall_impact(1e-3, div)
    worst = np.zeros(3)
    for deg in ANGLES:
        th = math.radians(deg)
        ref = np.array(reference_impact(th, 40_000))
        got = np.array(engine_impact(th, div))
        worst = np.maximum(worst, np.abs(got - ref) / np.array([V, V, V / R]))
    roll = incline(15.0, div) / (5.0 / 7.0 * G * math.sin(math.radians(15.0))) - 1
    th = math.radians(60.0)
    slide = incline(60.0, div) / (G * (math.sin(th) - MU_W * math.cos(th))) - 1
    return {"div": div, "e_pair": e_pp, "e_wall": e_w, "tc_pair": tc_pp / T_C,
            "tc_wall": tc_w / T_C, "oblique_vt": worst[0], "oblique_vn": worst[1],
            "oblique_spin": worst[2], "roll": roll, "slide": slide,
            "gas_drift": gas_drift(div),
            "bed_z": [poured_bed(div, seed) for seed in BED_SEEDS]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="also write the rows here")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = [measure(d) for d in DIVS]
    z40 = float(np.mean(rows[0]["bed_z"]))
    print("| dt | e pair (0.8) | e wall (0.8) | t_contact / t_c, pair; wall | oblique worst "
          "error: v_t, v_n (V), spin (V/R) | incline: rolling; sliding (rel.) | gas energy "
          "drift, 2000 t_c | poured bed: mean height vs t_c/40 |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| t_c/{r['div']} | {r['e_pair']:.4f} | {r['e_wall']:.4f} | "
              f"{r['tc_pair']:.4f}; {r['tc_wall']:.4f} | {r['oblique_vt']:.2e}, "
              f"{r['oblique_vn']:.2e}, {r['oblique_spin']:.2e} | {r['roll']:+.1e}; "
              f"{r['slide']:+.1e} | {r['gas_drift']:.1e} | "
              f"{(np.mean(r['bed_z']) - z40) * 1e6:+.1f} um (seed s.d. "
              f"{np.std(r['bed_z'], ddof=1) * 1e6:.1f} um) |")
    print(f"wall time {time.perf_counter() - t0:.1f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
