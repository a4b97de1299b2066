"""numba CPU kernels of the engine: integrator, pair forces, gather, cell and Verlet lists.

Each kernel is a loop over independent items (particles or pairs) calling the pure
functions of :mod:`heapflow.dem.contact`; no kernel uses atomics or a reduction whose
result depends on the thread count, so a run is bitwise identical for any number of
threads.

Determinism across neighbour-list rebuilds and particle re-sorting comes from canonical
orders that depend on particle ids only:

- a pair (a, b) is always stored with ``ids[a] < ids[b]`` and its force is evaluated with a
  as "i" (the same floating-point operations whatever the memory layout);
- a particle sums its contacts in increasing partner id (pairs where it is second, then
  pairs where it is first), then its walls in wall order, then gravity. Pairs in the
  Verlet list that are not touching contribute nothing, so the skin and the rebuild
  schedule do not change a single bit of the trajectory.

Time stepping (velocity Verlet with a velocity predictor for the dashpots):

    v(n+1/2) = v(n) + dt/2 a(n);  x(n+1) = x(n) + dt v(n+1/2)
    a(n+1)   = F(x(n+1), v*) / m,  v* = v(n+1/2) + dt/2 a(n)   (predicted v(n+1))
    v(n+1)   = v(n+1/2) + dt/2 a(n+1)

v* differs from v(n+1) by O(dt^2), so the scheme stays second order with velocity-dependent
forces (plain velocity Verlet, which feeds v(n+1/2) to the dashpot, is first order in the
restitution). The tangential history is advanced with the mid-step slip velocity.

Arguments travel in named groups (``collections.namedtuple``; numba passes them as typed
tuples, so a field read compiles to the same code as a separate argument):
:class:`Particles`, :class:`PairList`, :class:`WallSet`, :class:`ContactParams` and, for the
list builds, :class:`CellGrid`.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit, prange

from .contact import contact_step, effective_mass, wall_contact


def _drop_stale_cache() -> None:
    """numba's on-disk cache of these kernels is keyed on this file only; the contact law
    they inline lives in contact.py. Drop the cached kernels when contact.py changed."""
    import contextlib
    import glob
    import hashlib
    import os

    here = os.path.dirname(os.path.abspath(__file__))
    cache = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(here, "__pycache__")
    try:
        with open(os.path.join(here, "contact.py"), "rb") as f:
            digest = hashlib.sha256(f.read()).hexdigest()
        marker = os.path.join(cache, "heapflow-contact.sha256")
        old = None
        if os.path.exists(marker):
            with open(marker) as f:
                old = f.read().strip()
        if old != digest:
            for path in glob.glob(os.path.join(cache, "**", "kernels.*.nb[ic]"), recursive=True):
                with contextlib.suppress(OSError):
                    os.remove(path)
            os.makedirs(cache, exist_ok=True)
            with open(marker, "w") as f:
                f.write(digest)
    except OSError:
        pass


_drop_stale_cache()

# ---------------------------------------------------------------------------------------
# argument groups

#: The particles: ``n`` live rows of the (capacity, ...) arrays. pos, vel, omega, acc,
#: alpha (N,3) in m, m/s, rad/s, m/s^2, rad/s^2; radius, mass, inertia (N) in m, kg,
#: kg m^2; ids (N) int64; frozen (N) bool. Dynamics kernels update pos, vel, omega, acc and
#: alpha in place.
Particles = namedtuple(
    "Particles",
    ["n", "pos", "vel", "omega", "acc", "alpha", "radius", "mass", "inertia", "ids", "frozen"],
)

#: The Verlet list and its contact buffers: ``npairs`` pairs (pair_a, pair_b) with their
#: slots in the contact buffer sbuf (S,6), history hist (P,4), non-zero flags pflag (P)
#: uint8 and the per-particle segments seg_start (n+1) of sbuf; pos0 (N,3): positions at
#: the last build and disp2 (N): squared displacement since then (m^2, written each drift).
#: rec (N,17): each particle's pos, vel, omega, acc, alpha, radius and mass side by side
#: (columns REC_POS... below), a copy the kernels keep up to date so that a pair reads two
#: contiguous records instead of seven arrays (the same values, so the same bits).
PairList = namedtuple(
    "PairList",
    ["npairs", "pair_a", "pair_b", "slot_a", "slot_b", "hist", "sbuf", "pflag", "seg_start",
     "pos0", "disp2", "rec"],
)  # fmt: skip

#: Columns of PairList.rec.
REC_POS, REC_VEL, REC_OMEGA, REC_ACC, REC_ALPHA, REC_RADIUS, REC_MASS = 0, 3, 6, 9, 12, 15, 16
REC_WIDTH = 17

#: The planar walls: ``nwalls`` walls with a point, unit normal, velocity, bounds lo/hi
#: (W,3) and friction wmu (W); moving (W) uint8 marks the walls whose point advances by
#: wvel dt every step; particle-wall history whist (N,W,4) and contact bits wmask (N).
WallSet = namedtuple(
    "WallSet",
    ["nwalls", "whist", "wmask", "wpoint", "wnormal", "wvel", "wlo", "whi", "wmu", "moving"],
)

#: Contact law per unit effective mass: kfac = (pi^2 + ln^2 e)/t_c^2 (1/s^2) and
#: gfac = -2 ln(e)/t_c (1/s) between particles, kfac_w and gfac_w with walls; k_t/k_n and
#: gamma_t/gamma_n ratios; particle-particle friction mu (walls: WallSet.wmu).
ContactParams = namedtuple(
    "ContactParams", ["kfac", "gfac", "kfac_w", "gfac_w", "kt_ratio", "gt_ratio", "mu"]
)

#: A regular cell grid: origin lo (3) m, 1/cell size inv_cell (1/m), cells per axis dims
#: (3) int64; cell_of (n), cell_start (ncell+1), cell_items (n) as bin_particles writes them.
CellGrid = namedtuple(
    "CellGrid", ["lo", "inv_cell", "dims", "cell_of", "cell_start", "cell_items"]
)


# Field indices. Inside a prange loop the kernels take a group's arrays by constant index
# (P[P_POS]), never by attribute (P.pos): numba's parallel backend does not see an array
# read from a tuple by attribute as an alias of the argument and drops the writes to it
# (numba issues #5872, #7135, #10338); a constant index is a static getitem, which it tracks.
# Both compile to the same field extraction. Outside prange loops attributes are fine.
P_N, P_POS, P_VEL, P_OMEGA, P_ACC, P_ALPHA, P_RADIUS, P_MASS, P_INERTIA, P_IDS, P_FROZEN = (
    Particles._fields.index(f)
    for f in ("n", "pos", "vel", "omega", "acc", "alpha", "radius", "mass", "inertia", "ids",
              "frozen")
)  # fmt: skip
(L_NPAIRS, L_PAIR_A, L_PAIR_B, L_SLOT_A, L_SLOT_B, L_HIST, L_SBUF, L_PFLAG, L_SEG_START,
 L_POS0, L_DISP2, L_REC) = (
    PairList._fields.index(f)
    for f in ("npairs", "pair_a", "pair_b", "slot_a", "slot_b", "hist", "sbuf", "pflag",
              "seg_start", "pos0", "disp2", "rec")
)  # fmt: skip
W_NWALLS, W_WHIST, W_WMASK, W_WPOINT, W_WNORMAL, W_WVEL, W_WLO, W_WHI, W_WMU, W_MOVING = (
    WallSet._fields.index(f)
    for f in ("nwalls", "whist", "wmask", "wpoint", "wnormal", "wvel", "wlo", "whi", "wmu",
              "moving")
)  # fmt: skip
G_LO, G_INV_CELL, G_DIMS, G_CELL_OF, G_CELL_START, G_CELL_ITEMS = (
    CellGrid._fields.index(f)
    for f in ("lo", "inv_cell", "dims", "cell_of", "cell_start", "cell_items")
)  # fmt: skip

# ---------------------------------------------------------------------------------------
# integrator


@njit(cache=True, inline="always")
def _kick_drift_item(p, dt, P, L):
    """One item (p) of :func:`kick_drift`."""
    pos = P[P_POS]
    vel = P[P_VEL]
    omega = P[P_OMEGA]
    acc = P[P_ACC]
    alpha = P[P_ALPHA]
    pos0 = L[L_POS0]
    disp2 = L[L_DISP2]
    rec = L[L_REC]
    h = 0.5 * dt
    if P[P_FROZEN][p]:
        disp2[p] = 0.0
        return
    d2 = 0.0
    for c in range(3):
        v = vel[p, c] + h * acc[p, c]
        vel[p, c] = v
        x = pos[p, c] + dt * v
        pos[p, c] = x
        w = omega[p, c] + h * alpha[p, c]
        omega[p, c] = w
        rec[p, REC_POS + c] = x
        rec[p, REC_VEL + c] = v
        rec[p, REC_OMEGA + c] = w
        d = x - pos0[p, c]
        d2 += d * d
    disp2[p] = d2


@njit(cache=True, parallel=True, _nrt=False)
def kick_drift(dt, P, L):
    """First half kick and drift of velocity Verlet for the live particles of P (updated in
    place); writes L.disp2, the squared displacement since L.pos0 (the last build)."""
    for p in prange(P.n):
        _kick_drift_item(p, dt, P, L)


@njit(cache=True)
def max_value(a, n):
    """max(a[:n]) (0 for n = 0)."""
    m = 0.0
    for i in range(n):
        if a[i] > m:
            m = a[i]
    return m


@njit(cache=True, inline="always")
def _clear_pair(k, L, r2):
    """Pair k does not touch (and did not at the last sample), or r2 == 0: zero its slots
    (if they hold values) and, for coincident centres, its history."""
    if L[L_PFLAG][k]:
        sbuf = L[L_SBUF]
        sa = L[L_SLOT_A][k]
        sb = L[L_SLOT_B][k]
        for c in range(6):
            sbuf[sa, c] = 0.0
            sbuf[sb, c] = 0.0
        L[L_PFLAG][k] = 0
    if r2 == 0.0:
        for c in range(4):
            L[L_HIST][k, c] = 0.0


@njit(cache=True, inline="always")
def _pair_forces_item(k, dt, P, L, C):
    """One item (k) of :func:`pair_forces`."""
    rec = L[L_REC]
    hist = L[L_HIST]
    sbuf = L[L_SBUF]
    h = 0.5 * dt
    a = L[L_PAIR_A][k]
    b = L[L_PAIR_B][k]
    dx = rec[a, REC_POS] - rec[b, REC_POS]
    dy = rec[a, REC_POS + 1] - rec[b, REC_POS + 1]
    dz = rec[a, REC_POS + 2] - rec[b, REC_POS + 2]
    r2 = dx * dx + dy * dy + dz * dz
    ra = rec[a, REC_RADIUS]
    rb = rec[b, REC_RADIUS]
    rs = ra + rb
    dprev = hist[k, 3]
    if (r2 >= rs * rs and dprev <= 0.0) or r2 == 0.0:
        _clear_pair(k, L, r2)
        return
    r = np.sqrt(r2)
    nx = dx / r
    ny = dy / r
    nz = dz / r
    delta = rs - r
    # mid-step (u) and predicted end-of-step (v) relative velocities
    wx = ra * rec[a, REC_OMEGA] + rb * rec[b, REC_OMEGA]
    wy = ra * rec[a, REC_OMEGA + 1] + rb * rec[b, REC_OMEGA + 1]
    wz = ra * rec[a, REC_OMEGA + 2] + rb * rec[b, REC_OMEGA + 2]
    ux = rec[a, REC_VEL] - rec[b, REC_VEL] - (wy * nz - wz * ny)
    uy = rec[a, REC_VEL + 1] - rec[b, REC_VEL + 1] - (wz * nx - wx * nz)
    uz = rec[a, REC_VEL + 2] - rec[b, REC_VEL + 2] - (wx * ny - wy * nx)
    qx = ra * rec[a, REC_ALPHA] + rb * rec[b, REC_ALPHA]
    qy = ra * rec[a, REC_ALPHA + 1] + rb * rec[b, REC_ALPHA + 1]
    qz = ra * rec[a, REC_ALPHA + 2] + rb * rec[b, REC_ALPHA + 2]
    vx = ux + h * (rec[a, REC_ACC] - rec[b, REC_ACC] - (qy * nz - qz * ny))
    vy = uy + h * (rec[a, REC_ACC + 1] - rec[b, REC_ACC + 1] - (qz * nx - qx * nz))
    vz = uz + h * (rec[a, REC_ACC + 2] - rec[b, REC_ACC + 2] - (qx * ny - qy * nx))
    m_eff = effective_mass(rec[a, REC_MASS], rec[b, REC_MASS])
    kn = m_eff * C.kfac
    gn = m_eff * C.gfac
    fx, fy, fz, hx, hy, hz, dp = contact_step(
        (nx, ny, nz), delta, dprev, (vx, vy, vz), (ux, uy, uz),
        (hist[k, 0], hist[k, 1], hist[k, 2]),
        (kn, gn, C.kt_ratio * kn, C.gt_ratio * gn, C.mu), dt,
    )  # fmt: skip
    hist[k, 0] = hx
    hist[k, 1] = hy
    hist[k, 2] = hz
    hist[k, 3] = dp
    # c = n x F (the normal part drops out of the cross product)
    cx = ny * fz - nz * fy
    cy = nz * fx - nx * fz
    cz = nx * fy - ny * fx
    sa = L[L_SLOT_A][k]
    sb = L[L_SLOT_B][k]
    sbuf[sa, 0] = fx
    sbuf[sa, 1] = fy
    sbuf[sa, 2] = fz
    sbuf[sa, 3] = -ra * cx
    sbuf[sa, 4] = -ra * cy
    sbuf[sa, 5] = -ra * cz
    sbuf[sb, 0] = -fx
    sbuf[sb, 1] = -fy
    sbuf[sb, 2] = -fz
    sbuf[sb, 3] = -rb * cx
    sbuf[sb, 4] = -rb * cy
    sbuf[sb, 5] = -rb * cz
    L[L_PFLAG][k] = 1


@njit(cache=True, parallel=True, _nrt=False)
def pair_forces(dt, P, L, C):
    """Force of every listed pair (a, b), evaluated once, written into two slots of the
    per-particle contact buffer L.sbuf (S,6): row slot_a[k] gets (F, -r_a n x F) for a and
    row slot_b[k] gets (-F, -r_b n x F) for b (force in N, torque in N m). Every slot belongs
    to one pair and one particle, so no two threads write the same row. pflag[k] = 1 while
    the pair's slots hold non-zero values. Updates the history hist (P,4) = (xi (3), overlap
    at this sample); pairs that neither touch nor touched at the last sample are skipped.

    C.kfac and C.gfac give k_n and gamma_n per unit effective mass."""
    for k in prange(L.npairs):
        _pair_forces_item(k, dt, P, L, C)


@njit(cache=True, inline="always")
def _wall_contact(p, w, d, dt, P, W, C):
    """Force and torque on particle p from wall w, at signed distance d (m) of its centre
    from the plane (the caller checked that it touches or touched at the last sample);
    updates the particle-wall history W.whist[p, w]. Returns zeros (and clears the history)
    if the contact point is outside the wall's bounds or the centre is behind the wall."""
    pos = P[P_POS]
    whist = W[W_WHIST]
    wnormal = W[W_WNORMAL]
    ra = P[P_RADIUS][p]
    inside = d > -ra
    if inside:
        # the contact point must lie within the wall's bounds
        for c in range(3):
            xc = pos[p, c] - d * wnormal[w, c]
            if xc < W[W_WLO][w, c] or xc > W[W_WHI][w, c]:
                inside = False
    if not inside:
        for c in range(4):
            whist[p, w, c] = 0.0
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    vel, omega, acc, alpha, wvel = P[P_VEL], P[P_OMEGA], P[P_ACC], P[P_ALPHA], W[W_WVEL]
    fx, fy, fz, tx, ty, tz, hx, hy, hz, dp = wall_contact(
        (wnormal[w, 0], wnormal[w, 1], wnormal[w, 2]), d, ra, P[P_MASS][p],
        (vel[p, 0], vel[p, 1], vel[p, 2]), (omega[p, 0], omega[p, 1], omega[p, 2]),
        (acc[p, 0], acc[p, 1], acc[p, 2]), (alpha[p, 0], alpha[p, 1], alpha[p, 2]),
        (wvel[w, 0], wvel[w, 1], wvel[w, 2]),
        (whist[p, w, 0], whist[p, w, 1], whist[p, w, 2], whist[p, w, 3]),
        (C.kfac_w, C.gfac_w, C.kt_ratio, C.gt_ratio, W[W_WMU][w]), dt,
    )  # fmt: skip
    whist[p, w, 0] = hx
    whist[p, w, 1] = hy
    whist[p, w, 2] = hz
    whist[p, w, 3] = dp
    return fx, fy, fz, tx, ty, tz


@njit(cache=True, inline="always")
def _gather_kick_item(p, dt, gx, gy, gz, P, L, W, C):
    """The gather and second half kick of item (p) of :func:`gather_kick_drift`."""
    pos = P[P_POS]
    vel = P[P_VEL]
    omega = P[P_OMEGA]
    acc = P[P_ACC]
    alpha = P[P_ALPHA]
    sbuf = L[L_SBUF]
    seg_start = L[L_SEG_START]
    wpoint = W[W_WPOINT]
    wnormal = W[W_WNORMAL]
    rec = L[L_REC]
    h = 0.5 * dt
    if P[P_FROZEN][p]:
        for c in range(3):
            acc[p, c] = 0.0
            alpha[p, c] = 0.0
            rec[p, REC_ACC + c] = 0.0
            rec[p, REC_ALPHA + c] = 0.0
        return
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for s in range(seg_start[p], seg_start[p + 1]):
        fx += sbuf[s, 0]
        fy += sbuf[s, 1]
        fz += sbuf[s, 2]
        tx += sbuf[s, 3]
        ty += sbuf[s, 4]
        tz += sbuf[s, 5]
    ra = P[P_RADIUS][p]
    mask = W[W_WMASK][p]
    newmask = 0
    for w in range(W[W_NWALLS]):
        d = (
            (pos[p, 0] - wpoint[w, 0]) * wnormal[w, 0]
            + (pos[p, 1] - wpoint[w, 1]) * wnormal[w, 1]
            + (pos[p, 2] - wpoint[w, 2]) * wnormal[w, 2]
        )
        bit = np.int64(1) << w
        if d >= ra and (mask & bit) == 0:
            continue
        wfx, wfy, wfz, wtx, wty, wtz = _wall_contact(p, w, d, dt, P, W, C)
        if W[W_WHIST][p, w, 3] > 0.0:
            newmask |= bit
        fx += wfx
        fy += wfy
        fz += wfz
        tx += wtx
        ty += wty
        tz += wtz
    W[W_WMASK][p] = newmask
    m = P[P_MASS][p]
    ax = fx / m + gx
    ay = fy / m + gy
    az = fz / m + gz
    ii = P[P_INERTIA][p]
    bx = tx / ii
    by = ty / ii
    bz = tz / ii
    acc[p, 0] = ax
    acc[p, 1] = ay
    acc[p, 2] = az
    alpha[p, 0] = bx
    alpha[p, 1] = by
    alpha[p, 2] = bz
    rec[p, REC_ACC] = ax
    rec[p, REC_ACC + 1] = ay
    rec[p, REC_ACC + 2] = az
    rec[p, REC_ALPHA] = bx
    rec[p, REC_ALPHA + 1] = by
    rec[p, REC_ALPHA + 2] = bz
    vel[p, 0] += h * ax
    vel[p, 1] += h * ay
    vel[p, 2] += h * az
    omega[p, 0] += h * bx
    omega[p, 1] += h * by
    omega[p, 2] += h * bz


@njit(cache=True, parallel=True, _nrt=False)
def gather_kick_drift(dt, gx, gy, gz, P, L, W, C, drift):
    """Sum each particle's contact forces in canonical order, add wall forces and gravity
    (g, m/s^2), store a = F/m and alpha = T/I, and apply the second half kick; with
    ``drift`` (bool), then, for the same particle, the next step's :func:`kick_drift` (one
    parallel region instead of two: the same operations in the same order, so the same
    bits). One kernel for both, so numba compiles the gather once.

    L.sbuf[seg_start[p]:seg_start[p+1]] are p's contact slots (force, torque), in
    increasing partner id (see pair_forces). W.wmask[p] has bit w set while p touches wall w
    (it spares reading whist for the walls p is far from). Frozen particles get
    a = alpha = 0 and keep their velocities."""
    for p in prange(P.n):
        _gather_kick_item(p, dt, gx, gy, gz, P, L, W, C)
        if drift:
            _kick_drift_item(p, dt, P, L)


# ---------------------------------------------------------------------------------------
# cell list and Verlet list


@njit(cache=True)
def bin_particles(n, pos, G):
    """Counting sort of particles 0..n-1 into the cells of the grid G (its lo, inv_cell and
    dims; cells clamped to the grid). Writes G.cell_of (n), G.cell_start (ncell+1) and
    G.cell_items (n, particle indices by cell, increasing index within a cell)."""
    lo = G.lo
    inv_cell = G.inv_cell
    cell_of = G.cell_of
    cell_start = G.cell_start
    nx = G.dims[0]
    ny = G.dims[1]
    nz = G.dims[2]
    ncell = nx * ny * nz
    for c in range(ncell + 1):
        cell_start[c] = 0
    for p in range(n):
        ix = int((pos[p, 0] - lo[0]) * inv_cell)
        iy = int((pos[p, 1] - lo[1]) * inv_cell)
        iz = int((pos[p, 2] - lo[2]) * inv_cell)
        ix = min(max(ix, 0), nx - 1)
        iy = min(max(iy, 0), ny - 1)
        iz = min(max(iz, 0), nz - 1)
        c = (iz * ny + iy) * nx + ix
        cell_of[p] = c
        cell_start[c + 1] += 1
    for c in range(ncell):
        cell_start[c + 1] += cell_start[c]
    # fill (stable: increasing p within a cell); use cell_of-indexed cursor in cell_items
    fill = cell_start[:ncell].copy()
    for p in range(n):
        c = cell_of[p]
        G.cell_items[fill[c]] = p
        fill[c] += 1


@njit(cache=True, inline="always")
def _visit_neighbours(p, P, G, skin, out, start, cap):
    """Count (and, if out is long enough, write) the partners q of p with ids[q] > ids[p]
    within r_p + r_q + skin, not both frozen. Returns the count."""
    pos = P[P_POS]
    radius = P[P_RADIUS]
    ids = P[P_IDS]
    frozen = P[P_FROZEN]
    cell_start = G[G_CELL_START]
    cell_items = G[G_CELL_ITEMS]
    nx = G[G_DIMS][0]
    ny = G[G_DIMS][1]
    nz = G[G_DIMS][2]
    c = G[G_CELL_OF][p]
    ix = c % nx
    iy = (c // nx) % ny
    iz = c // (nx * ny)
    idp = ids[p]
    fp = frozen[p]
    rp = radius[p]
    cnt = 0
    for jz in range(max(iz - 1, 0), min(iz + 2, nz)):
        for jy in range(max(iy - 1, 0), min(iy + 2, ny)):
            for jx in range(max(ix - 1, 0), min(ix + 2, nx)):
                cc = (jz * ny + jy) * nx + jx
                for s in range(cell_start[cc], cell_start[cc + 1]):
                    q = cell_items[s]
                    if ids[q] <= idp:
                        continue
                    if fp and frozen[q]:
                        continue
                    dx = pos[p, 0] - pos[q, 0]
                    dy = pos[p, 1] - pos[q, 1]
                    dz = pos[p, 2] - pos[q, 2]
                    cut = rp + radius[q] + skin
                    if dx * dx + dy * dy + dz * dz < cut * cut:
                        if start + cnt < cap:
                            out[start + cnt] = q
                        cnt += 1
    return cnt


@njit(cache=True, parallel=True, _nrt=False)
def count_pairs(P, G, skin, counts):
    """counts[p] = number of half-list partners of p (see _visit_neighbours), for the P.n
    live particles binned into G."""
    for p in prange(P.n):
        counts[p] = _visit_neighbours(p, P, G, skin, counts, 0, 0)


@njit(cache=True, parallel=True, _nrt=False)
def search_pairs(P, G, skin, kmax, scratch, counts):
    """One neighbour search for the whole build: counts[p] = number of half-list partners
    of p, and the first min(counts[p], kmax) of them (in visiting order) written to
    scratch[p kmax : p kmax + kmax]. When no count exceeds kmax, :func:`fill_pairs_from`
    builds the list from scratch without a second search."""
    for p in prange(P.n):
        counts[p] = _visit_neighbours(p, P, G, skin, scratch, p * kmax, (p + 1) * kmax)


@njit(cache=True, parallel=True, _nrt=False)
def fill_pairs_from(P, kmax, scratch, first_start, pair_a, pair_b, pair_key):
    """The half list of :func:`fill_pairs` from :func:`search_pairs`'s scratch rows (the
    same pairs in the same order)."""
    for p in prange(P.n):
        s0 = first_start[p]
        cnt = first_start[p + 1] - s0
        for i in range(cnt):
            pair_b[s0 + i] = scratch[p * kmax + i]
        _sort_and_key(p, P, s0, cnt, pair_a, pair_b, pair_key)


@njit(cache=True, inline="always")
def _fill_pairs_item(p, P, G, skin, first_start, pair_a, pair_b, pair_key):
    """One item (p) of :func:`fill_pairs`."""
    cap = pair_b.shape[0]
    s0 = first_start[p]
    cnt = _visit_neighbours(p, P, G, skin, pair_b, s0, cap)
    _sort_and_key(p, P, s0, cnt, pair_a, pair_b, pair_key)


@njit(cache=True, inline="always")
def _sort_and_key(p, P, s0, cnt, pair_a, pair_b, pair_key):
    """Sort p's partners pair_b[s0:s0+cnt] by id and write pair_a and the keys."""
    ids = P[P_IDS]
    # insertion sort by partner id
    for i in range(s0 + 1, s0 + cnt):
        q = pair_b[i]
        iq = ids[q]
        j = i - 1
        while j >= s0 and ids[pair_b[j]] > iq:
            pair_b[j + 1] = pair_b[j]
            j -= 1
        pair_b[j + 1] = q
    idp = ids[p]
    for i in range(s0, s0 + cnt):
        pair_a[i] = p
        pair_key[i] = (idp << 32) | ids[pair_b[i]]


@njit(cache=True, parallel=True, _nrt=False)
def fill_pairs(P, G, skin, first_start, pair_a, pair_b, pair_key):
    """Write the half list: pairs of p occupy [first_start[p], first_start[p+1]), sorted
    by partner id; pair_key = ids[a] * 2^32 + ids[b]. Returns nothing; the caller sized the
    arrays from count_pairs (first_start[n] <= len(pair_a)), so nothing is dropped."""
    for p in prange(P.n):
        _fill_pairs_item(p, P, G, skin, first_start, pair_a, pair_b, pair_key)


@njit(cache=True)
def contact_slots(n, npairs, pair_a, pair_b, ids, first_start, seg_start, rev_pairs, slot_a,
                  slot_b):
    """Lay out the per-particle contact buffer: particle p owns rows
    [seg_start[p], seg_start[p+1]): first its pairs as "b" sorted by the partner's id (all
    lower than p's), then its pairs as "a" (already sorted, all higher). Writes seg_start
    (n+1), slot_a, slot_b (P); rev_pairs (P) is workspace."""
    for p in range(n + 1):
        seg_start[p] = 0
    for k in range(npairs):
        seg_start[pair_b[k] + 1] += 1
    # seg_start now holds, shifted by one, the number of pairs where p is "b"
    rev_start = np.empty(n + 1, dtype=np.int64)
    rev_start[0] = 0
    for p in range(n):
        rev_start[p + 1] = rev_start[p] + seg_start[p + 1]
    fill = rev_start[:n].copy()
    for k in range(npairs):
        b = pair_b[k]
        rev_pairs[fill[b]] = k
        fill[b] += 1
    _sort_reverse(n, pair_a, ids, rev_start, rev_pairs)
    for p in range(n + 1):
        seg_start[p] = rev_start[p] + first_start[p]
    for p in range(n):
        base = seg_start[p]
        r0 = rev_start[p]
        for i in range(r0, rev_start[p + 1]):
            slot_b[rev_pairs[i]] = base + (i - r0)
        nrev = rev_start[p + 1] - r0
        f0 = first_start[p]
        for k in range(f0, first_start[p + 1]):
            slot_a[k] = base + nrev + (k - f0)


@njit(cache=True, inline="always")
def _sort_reverse_item(
    p, n, pair_a, ids, rev_start, rev_pairs,
):  # fmt: skip
    """One item (p) of :func:`_sort_reverse`."""
    s0 = rev_start[p]
    s1 = rev_start[p + 1]
    for i in range(s0 + 1, s1):
        k = rev_pairs[i]
        ik = ids[pair_a[k]]
        j = i - 1
        while j >= s0 and ids[pair_a[rev_pairs[j]]] > ik:
            rev_pairs[j + 1] = rev_pairs[j]
            j -= 1
        rev_pairs[j + 1] = k


@njit(cache=True, parallel=True)
def _sort_reverse(
    n, pair_a, ids, rev_start, rev_pairs,
):  # fmt: skip
    """Sort each rev_pairs[rev_start[p]:rev_start[p+1]] by the id of the pairs' "a"."""
    for p in prange(n):
        _sort_reverse_item(
            p, n, pair_a, ids, rev_start, rev_pairs,
        )  # fmt: skip


@njit(cache=True)
def _history_rows_table(keys, ids, size, row_lo, row_hi):
    """:func:`history_rows` through an id-indexed table of ``size`` entries."""
    lo = np.zeros(size, dtype=np.int64)
    hi = np.zeros(size, dtype=np.int64)
    for i in range(keys.shape[0]):
        a = keys[i] >> 32
        if hi[a] == 0:
            lo[a] = i
        hi[a] = i + 1
    for p in range(ids.shape[0]):
        row_lo[p] = lo[ids[p]]
        row_hi[p] = hi[ids[p]]


def history_rows(keys, ids):
    """Where each row's old pairs lie in ``keys``: pair keys ids[a] * 2^32 + ids[b] in
    which every first id occupies one contiguous run (the rows of a pair list, or a sorted
    key array). Returns row_lo, row_hi (len(ids)) int64 with keys[row_lo[p]:row_hi[p]]
    the old pairs whose first id is ids[p] (empty if none).

    Ids are unique but may be sparse (any value up to MAX_ID): an id-indexed table is used
    only when the largest id is within a few times the counts, else the runs are sorted by
    id and looked up (the same result)."""
    n = ids.shape[0]
    row_lo = np.zeros(n, dtype=np.int64)
    row_hi = np.zeros(n, dtype=np.int64)
    if n == 0 or keys.shape[0] == 0:
        return row_lo, row_hi
    first = keys >> 32
    size = int(max(first.max(), ids.max())) + 1
    if size <= 4 * (n + keys.shape[0]) + 4096:
        _history_rows_table(keys, ids, size, row_lo, row_hi)
        return row_lo, row_hi
    starts = np.flatnonzero(np.r_[True, first[1:] != first[:-1]])
    ends = np.r_[starts[1:], first.shape[0]]
    order = np.argsort(first[starts], kind="stable")
    run_id = first[starts][order]
    i = np.minimum(np.searchsorted(run_id, ids), run_id.shape[0] - 1)
    hit = run_id[i] == ids
    row_lo[hit] = starts[order][i[hit]]
    row_hi[hit] = ends[order][i[hit]]
    return row_lo, row_hi


@njit(cache=True, inline="always")
def _carry_history_item(k, pair_a, pair_key, hist, old_keys, old_hist, row_lo, row_hi):
    """One item (k) of :func:`carry_history`."""
    nh = hist.shape[1]
    key = pair_key[k]
    a = pair_a[k]
    found = -1
    for i in range(row_lo[a], row_hi[a]):
        if old_keys[i] == key:
            found = i
            break
    if found >= 0:
        for c in range(nh):
            hist[k, c] = old_hist[found, c]
    else:
        for c in range(nh):
            hist[k, c] = 0.0


@njit(cache=True, parallel=True)
def carry_history(npairs, pair_a, pair_key, hist, old_keys, old_hist, row_lo, row_hi):
    """hist[k] = the old history of the pair with the same key (ids), else 0. The old
    pairs (old_keys, old_hist) of pair k's first particle (row pair_a[k]) are
    old_keys[row_lo[a]:row_hi[a]] (:func:`history_rows`): each new pair scans only its
    first particle's few old pairs."""
    for k in prange(npairs):
        _carry_history_item(k, pair_a, pair_key, hist, old_keys, old_hist, row_lo, row_hi)


@njit(cache=True)
def touching_history(npairs, pair_key, hist):
    """Keys and histories of the pairs with non-zero history (touching pairs), in list
    order (each first id's pairs stay one run, by increasing partner id)."""
    nh = hist.shape[1]
    m = 0
    for k in range(npairs):
        for c in range(nh):
            if hist[k, c] != 0.0:
                m += 1
                break
    keys = np.empty(m, dtype=np.int64)
    hs = np.empty((m, nh), dtype=np.float64)
    m = 0
    for k in range(npairs):
        nz = False
        for c in range(nh):
            if hist[k, c] != 0.0:
                nz = True
        if nz:
            keys[m] = pair_key[k]
            for c in range(nh):
                hs[m, c] = hist[k, c]
            m += 1
    return keys, hs


@njit(cache=True)
def active_history(npairs, pair_key, hist):
    """Keys and histories of the pairs with non-zero history (touching pairs), sorted by
    key."""
    keys, hs = touching_history(npairs, pair_key, hist)
    order = np.argsort(keys)
    return keys[order], hs[order]


# ---------------------------------------------------------------------------------------
# diagnostics (read-only)


@njit(cache=True)
def overlap_count(n, pos, radius, G, new_pos, new_rad):
    """For each new sphere (new_pos (M,3), new_rad (M)), the number of live particles
    (pos, radius, n rows) it overlaps (cell grid G as built by bin_particles with cells >=
    the largest diameter)."""
    lo = G.lo
    inv_cell = G.inv_cell
    cell_start = G.cell_start
    cell_items = G.cell_items
    nxc = G.dims[0]
    nyc = G.dims[1]
    nzc = G.dims[2]
    m = new_pos.shape[0]
    out = np.zeros(m, dtype=np.int64)
    for i in range(m):
        ix = int(np.floor((new_pos[i, 0] - lo[0]) * inv_cell))
        iy = int(np.floor((new_pos[i, 1] - lo[1]) * inv_cell))
        iz = int(np.floor((new_pos[i, 2] - lo[2]) * inv_cell))
        for jz in range(max(iz - 1, 0), min(iz + 2, nzc)):
            for jy in range(max(iy - 1, 0), min(iy + 2, nyc)):
                for jx in range(max(ix - 1, 0), min(ix + 2, nxc)):
                    cc = (jz * nyc + jy) * nxc + jx
                    for s in range(cell_start[cc], cell_start[cc + 1]):
                        q = cell_items[s]
                        dx = new_pos[i, 0] - pos[q, 0]
                        dy = new_pos[i, 1] - pos[q, 1]
                        dz = new_pos[i, 2] - pos[q, 2]
                        cut = new_rad[i] + radius[q]
                        if dx * dx + dy * dy + dz * dz < cut * cut:
                            out[i] += 1
    return out


@njit(cache=True, parallel=True, _nrt=False)
def fill_records(P, L):
    """L.rec = each particle's pos, vel, omega, acc, alpha, radius, mass (a fresh copy: the
    state may have been edited between calls)."""
    rec = L[L_REC]
    for p in prange(P.n):
        for c in range(3):
            rec[p, REC_POS + c] = P[P_POS][p, c]
            rec[p, REC_VEL + c] = P[P_VEL][p, c]
            rec[p, REC_OMEGA + c] = P[P_OMEGA][p, c]
            rec[p, REC_ACC + c] = P[P_ACC][p, c]
            rec[p, REC_ALPHA + c] = P[P_ALPHA][p, c]
        rec[p, REC_RADIUS] = P[P_RADIUS][p]
        rec[p, REC_MASS] = P[P_MASS][p]


# ---------------------------------------------------------------------------------------
# several steps in one call


@njit(cache=True)
def advance_block(max_steps, resume, half_skin2, dt, gx, gy, gz, P, L, W, C):
    """Up to ``max_steps`` whole steps (kick-drift, pair forces, gather-kick), exactly the
    operations the Python loop would do, without returning to Python in between. dt: time
    step (s); (gx, gy, gz): gravity (m/s^2); P, L, W, C: the particles, the pair list, the
    walls and the contact parameters (updated in place).

    Returns (steps completed, rebuild needed). When a step's drift moves a particle by more
    than half the skin (L.disp2 > half_skin2), the call returns before that step's forces
    with the rebuild flag set; the caller rebuilds the lists and calls again with
    resume=True, which skips the (already done) drift of that step. Moving walls
    (W.moving[w] = 1) advance by wvel dt every step, before the forces."""
    n = P.n
    wpoint = W.wpoint
    wvel = W.wvel
    fill_records(P, L)
    done = 0
    first = True
    drifted = False  # this step's kick-drift was done by the previous gather
    while done < max_steps:
        if not ((first and resume) or drifted):
            kick_drift(dt, P, L)
            if max_value(L.disp2, n) > half_skin2:
                return done, True
        first = False
        for w in range(W.nwalls):
            if W.moving[w]:
                for c in range(3):
                    wpoint[w, c] = wpoint[w, c] + dt * wvel[w, c]
        pair_forces(dt, P, L, C)
        # the next step's drift too, unless this is the block's last step (one call site
        # with a runtime flag: a literal True/False would compile the kernel twice)
        drifted = done + 1 < max_steps
        gather_kick_drift(dt, gx, gy, gz, P, L, W, C, drifted)
        done += 1
        if drifted and max_value(L.disp2, n) > half_skin2:
            return done, True
    return done, False
