"""Single-contact checks of the LAMMPS contact mapping: binary and wall collisions.

:func:`collide` runs one head-on collision in LAMMPS with exactly the ``pair_coeff`` and
``fix wall/gran`` commands the heap deck uses (:mod:`.lammps_contact`), and measures the
restitution e (ratio of normal relative speeds after and before) and the contact duration
t_c (from the zero crossings of the overlap, interpolated linearly between steps). Used
by the tests and ``docs/lammps.md``.
"""

from __future__ import annotations

import numpy as np

from .lammps_contact import ContactCoefficients
from .lammps_env import new_lammps


def collide(coeffs: ContactCoefficients, d1: float, d2: float | None, speed: float,
            dt: float, density: float, n_steps: int | None = None) -> dict:  # fmt: skip
    """Head-on collision of spheres of diameters ``d1`` and ``d2`` (m) approaching at a
    relative ``speed`` (m/s) along x, or of ``d1`` with a wall (``d2`` None), no gravity.

    Returns {"e": restitution, "t_c": contact time (s)} measured in LAMMPS with time step
    ``dt`` (s).
    """
    cl = coeffs.classes
    lmp = new_lammps()
    try:
        c1 = int(cl.classify(d1)) + 1
        box = 0.02
        cmds = [
            "units si", "atom_style sphere", "atom_modify map array", "boundary f f f",
            "newton off", "comm_modify vel yes",
            f"region box block {-box} {box} {-box} {box} {-box} {box} units box",
            f"create_box {cl.n} box",
        ]
        gap0 = 0.25 * d1
        if d2 is None:
            # wall at x = 0; the sphere starts a little off it, moving towards it
            x1 = 0.5 * d1 + gap0
            cmds += [f"create_atoms {c1} single {x1} 0 0 units box",
                     f"set atom 1 diameter {d1} density {density} vx {-speed}"]
        else:
            c2 = int(cl.classify(d2)) + 1
            x1 = -(0.5 * d1 + 0.5 * gap0)
            x2 = 0.5 * d2 + 0.5 * gap0
            cmds += [f"create_atoms {c1} single {x1} 0 0 units box",
                     f"create_atoms {c2} single {x2} 0 0 units box",
                     f"set atom 1 diameter {d1} density {density} vx {0.5 * speed}",
                     f"set atom 2 diameter {d2} density {density} vx {-0.5 * speed}"]
        cmds += ["pair_style granular", *coeffs.pair_coeff_lines(), "neighbor 0.001 bin",
                 "neigh_modify delay 0 every 1 check yes", "fix integ all nve/sphere",
                 f"timestep {dt}"]
        if d2 is None:
            for k in range(cl.n):
                cmds += [f"group c{k + 1} type {k + 1}",
                         f"fix w{k + 1} c{k + 1} wall/gran {coeffs.wall_model(k)} xplane 0.0 NULL"]
        for c in cmds:
            lmp.command(c)
        t_free = gap0 / speed
        if n_steps is None:
            n_steps = int(np.ceil((2 * t_free + 3e-3) / dt))  # up to t_c = 3 ms
        overlap = np.empty(n_steps + 1)
        vrel = np.empty(n_steps + 1)

        def measure(k):
            x = lmp.numpy.extract_atom("x")
            v = lmp.numpy.extract_atom("v")
            r = lmp.numpy.extract_atom("radius")
            if d2 is None:
                overlap[k] = r[0] - x[0, 0]
                vrel[k] = -v[0, 0]  # approach speed towards the wall > 0
            else:
                ids = lmp.numpy.extract_atom("id")
                o = np.argsort(ids[:2])
                xa, xb = x[o[0], 0], x[o[1], 0]
                overlap[k] = r[o[0]] + r[o[1]] - (xb - xa)
                vrel[k] = v[o[0], 0] - v[o[1], 0]

        lmp.command("run 0 post no")
        measure(0)
        for k in range(1, n_steps + 1):
            lmp.command("run 1 pre no post no")
            measure(k)
    finally:
        lmp.close()
    inside = overlap > 0
    if not inside.any():
        raise RuntimeError("collide: the particles never touched")
    i0 = int(np.argmax(inside))
    after = np.flatnonzero(~inside[i0:])
    if after.size == 0:
        raise RuntimeError("collide: the contact did not end; raise n_steps")
    i1 = i0 + int(after[0])

    def crossing(k):  # zero of the overlap between steps k-1 and k
        a, b = overlap[k - 1], overlap[k]
        return (k - 1 + a / (a - b)) * dt

    t_c = crossing(i1) - crossing(i0)
    e = -vrel[-1] / vrel[0]
    return {"e": float(e), "t_c": float(t_c)}
