"""A plain numpy reference of one engine step (slow and simple; for tests only).

:func:`reference_step` redoes one whole step of :func:`heapflow.dem.kernels.advance_block`
from the formulas of :mod:`heapflow.dem.contact`, written again in vectorised numpy: the
first half kick and drift, the moving walls, every particle pair found by brute force (no
cell or Verlet list; pairs are oriented from the lower to the higher id and evaluated once),
the spring-dashpot normal force with the pair's effective mass, the tangential spring on
the stored history with its rotation onto the tangent plane, the Coulomb truncation, the
boundary corrections of a contact's first and last sample, the wall contacts with their own
history and bounds, gravity and the second half kick.

It shares no code with the kernels, so agreement tests the kernels' bookkeeping (lists,
slots, segments, masks, history carrying) and the contact law's implementation. Forces are
summed in another order (``np.add.at`` over pairs, then walls), so results agree to
rounding, not bit for bit.
"""

from __future__ import annotations

import numpy as np


def _dot(a, b):
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def contact_force(n, delta, v, u, hist, kn, gn, kt, gt, mu, dt):
    """Vectorised :func:`heapflow.dem.contact.contact_force` over m contacts: n, v, u, hist
    (m,3); delta, kn, gn, kt, gt, mu, dt (m) or scalars. Returns (force (m,3), history)."""
    vn = _dot(v, n)
    fn = kn * delta - gn * vn
    vt = v - vn[:, None] * n
    ut = u - _dot(u, n)[:, None] * n
    h = hist.copy()
    h2 = _dot(h, h)
    hn = _dot(h, n)
    proj = h - hn[:, None] * n
    p2 = _dot(proj, proj)
    rot = (h2 > 0.0) & (p2 > 0.0)
    scale = np.sqrt(np.divide(h2, p2, out=np.ones_like(h2), where=rot))
    h = np.where((h2 > 0.0)[:, None], proj, h)
    h = np.where(rot[:, None], h * scale[:, None], h)
    h = h + ut * np.broadcast_to(dt, vn.shape)[:, None]
    kt = np.broadcast_to(kt, vn.shape)
    gt = np.broadcast_to(gt, vn.shape)
    ft = -kt[:, None] * h - gt[:, None] * vt
    ft2 = _dot(ft, ft)
    flim = mu * np.abs(fn)
    slip = ft2 > flim * flim
    s = np.divide(flim, np.sqrt(ft2), out=np.ones_like(ft2), where=slip)
    ft = np.where(slip[:, None], ft * s[:, None], ft)
    reset = np.divide(-(ft + gt[:, None] * vt), kt[:, None], out=np.zeros_like(ft),
                      where=(kt > 0.0)[:, None])  # fmt: skip
    h = np.where(slip[:, None], reset, h)
    return fn[:, None] * n + ft, h


def contact_step(n, delta, dprev, v, u, hist, kn, gn, kt, gt, mu, dt):
    """Vectorised :func:`heapflow.dem.contact.contact_step`: (force (m,3), history (m,3),
    overlap to store (m)) for contacts with overlap delta now and dprev at the last
    sample (<= 0: not touching)."""
    m = delta.shape[0]
    force = np.zeros((m, 3))
    hnew = np.zeros((m, 3))
    dstore = np.where(delta > 0.0, delta, 0.0)
    vn = _dot(v, n)
    args = (kn, gn, kt, gt, mu)
    # separated since the last sample (and moved there continuously)
    jump = dprev - delta
    sep = (delta <= 0.0) & (dprev > 0.0) & (jump <= 2.0 * np.abs(vn) * dt + dprev)
    if sep.any():
        i = np.flatnonzero(sep)
        sigma = dprev[i] / (dprev[i] - delta[i])
        f0, _ = contact_force(n[i], 0.0, v[i], u[i], hist[i], *(_at(a, i) for a in args),
                              sigma * dt)  # fmt: skip
        w = sigma - 0.5
        fk = 0.5 * _at(kn, i) * (jump[i] / dt) * dt * w * w
        force[i] = w[:, None] * f0 + fk[:, None] * n[i]
    # touching now and at the last sample
    cont = (delta > 0.0) & (dprev > 0.0)
    if cont.any():
        i = np.flatnonzero(cont)
        force[i], hnew[i] = contact_force(n[i], delta[i], v[i], u[i], hist[i],
                                          *(_at(a, i) for a in args), dt)  # fmt: skip
    # first sample of a contact: it began tau dt ago
    new = (delta > 0.0) & (dprev <= 0.0)
    if new.any():
        i = np.flatnonzero(new)
        vni = vn[i]
        tau = np.where(vni < 0.0, np.minimum(delta[i] / (-np.minimum(vni, -1e-300) * dt), 1.0),
                       1.0)  # fmt: skip
        f, h = contact_force(n[i], delta[i], v[i], u[i], hist[i], *(_at(a, i) for a in args),
                             tau * dt)  # fmt: skip
        o, _ = contact_force(n[i], 0.0, v[i], u[i], np.zeros((i.size, 3)),
                             *(_at(a, i) for a in args), 0.0)  # fmt: skip
        w = tau - 0.5
        fk = 0.5 * _at(kn, i) * (-vni) * dt * w * w
        approach = (vni < 0.0)[:, None]
        force[i] = np.where(approach, f + (w[:, None] * o + fk[:, None] * n[i]), f)
        hnew[i] = h
    return force, hnew, dstore


def _at(a, i):
    a = np.asarray(a)
    return a[i] if a.ndim else a


def _pair_forces(pos, vel, omega, acc, alpha, P, history, C, dt):
    """Brute-force pair contacts: (force (N,3), torque (N,3), new history dict)."""
    n = P.n
    ids = P.ids[:n]
    radius = P.radius[:n]
    mass = P.mass[:n]
    frozen = P.frozen[:n].astype(bool)
    ii, jj = np.triu_indices(n, 1)
    swap = ids[ii] > ids[jj]
    a = np.where(swap, jj, ii)
    b = np.where(swap, ii, jj)
    keys = (ids[a].astype(np.int64) << 32) | ids[b]
    dprev = np.array([history.get(int(k), np.zeros(4))[3] for k in keys]).reshape(-1)
    d = pos[a] - pos[b]
    r2 = _dot(d, d)
    rs = radius[a] + radius[b]
    live = ((r2 < rs * rs) | (dprev > 0.0)) & (r2 != 0.0) & ~(frozen[a] & frozen[b])
    a, b, keys, d, r2, rs, dprev = (x[live] for x in (a, b, keys, d, r2, rs, dprev))
    hist = np.array([history.get(int(k), np.zeros(4))[:3] for k in keys]).reshape(-1, 3)
    r = np.sqrt(r2)
    nrm = d / r[:, None]
    ra = radius[a][:, None]
    rb = radius[b][:, None]
    w = ra * omega[a] + rb * omega[b]
    u = vel[a] - vel[b] - np.cross(w, nrm)
    q = ra * alpha[a] + rb * alpha[b]
    v = u + 0.5 * dt * (acc[a] - acc[b] - np.cross(q, nrm))
    m_eff = mass[a] * mass[b] / (mass[a] + mass[b])
    kn = m_eff * C.kfac
    gn = m_eff * C.gfac
    f, h, dp = contact_step(nrm, rs - r, dprev, v, u, hist, kn, gn, C.kt_ratio * kn,
                            C.gt_ratio * gn, C.mu, dt)  # fmt: skip
    c = np.cross(nrm, f)
    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    np.add.at(force, a, f)
    np.add.at(force, b, -f)
    np.add.at(torque, a, -ra * c)
    np.add.at(torque, b, -rb * c)
    new_history = {}
    for k, hk, dk in zip(keys, h, dp, strict=True):
        row = np.append(hk, dk)
        if np.any(row != 0.0):
            new_history[int(k)] = row
    return force, torque, new_history


def _wall_forces(pos, vel, omega, acc, alpha, P, W, wpoint, C, dt):
    """Wall contacts of the free particles: (force, torque, new whist, new wmask)."""
    n = P.n
    radius = P.radius[:n]
    free = ~P.frozen[:n].astype(bool)
    whist = W.whist[:n].copy()
    wmask = W.wmask[:n].copy()
    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    for w in range(W.nwalls):
        nrm = np.broadcast_to(W.wnormal[w], (n, 3))
        d = _dot(pos - wpoint[w], nrm)
        bit = np.int64(1) << w
        touched = (wmask & bit) != 0
        look = free & ((d < radius) | touched)
        xc = pos - d[:, None] * nrm
        inside = (d > -radius) & np.all((xc >= W.wlo[w]) & (xc <= W.whi[w]), axis=1)
        whist[look & ~inside, w] = 0.0
        i = np.flatnonzero(look & inside)
        ra = radius[i][:, None]
        u = vel[i] - W.wvel[w] - np.cross(ra * omega[i], nrm[i])
        v = u + 0.5 * dt * (acc[i] - np.cross(ra * alpha[i], nrm[i]))
        m = P.mass[i]
        kn = m * C.kfac_w
        gn = m * C.gfac_w
        f, h, dp = contact_step(nrm[i], radius[i] - d[i], whist[i, w, 3], v, u, whist[i, w, :3],
                                kn, gn, C.kt_ratio * kn, C.gt_ratio * gn, W.wmu[w], dt)
        whist[i, w, :3] = h
        whist[i, w, 3] = dp
        force[i] += f
        torque[i] += -ra * np.cross(nrm[i], f)
        on = look & (whist[:, w, 3] > 0.0)
        wmask[look] &= ~bit
        wmask[on] |= bit
    return force, torque, whist, wmask


def reference_step(particles, history, walls, params, dt, gravity):
    """One engine step in plain numpy; the inputs are not modified.

    particles: a :class:`heapflow.dem.kernels.Particles` (or anything with its fields) of
    numpy arrays; history: {id_a * 2^32 + id_b: (4,) array (tangential displacement (m),
    overlap at the last sample (m))} for the pairs with a history (id_a < id_b); walls: a
    :class:`~heapflow.dem.kernels.WallSet`; params: a
    :class:`~heapflow.dem.kernels.ContactParams`; dt: time step (s); gravity: 3 floats
    (m/s^2).

    Returns a dict of the new arrays (live rows, the input's row order): ``pos``, ``vel``,
    ``omega``, ``acc``, ``alpha``, ``whist``, ``wmask``, ``wpoint`` and ``history`` (the
    new pair histories, non-zero ones only)."""
    P, W, C = particles, walls, params
    n = P.n
    h = 0.5 * dt
    free = ~P.frozen[:n].astype(bool)[:, None]
    pos, vel, omega, acc, alpha = (np.array(a[:n], dtype=np.float64)
                                   for a in (P.pos, P.vel, P.omega, P.acc, P.alpha))  # fmt: skip
    # first half kick and drift
    vel = np.where(free, vel + h * acc, vel)
    pos = np.where(free, pos + dt * vel, pos)
    omega = np.where(free, omega + h * alpha, omega)
    wpoint = np.array(W.wpoint, dtype=np.float64)
    for w in range(W.nwalls):
        if W.moving[w]:
            wpoint[w] = wpoint[w] + dt * W.wvel[w]
    fp, tp, new_history = _pair_forces(pos, vel, omega, acc, alpha, P, history, C, dt)
    fw, tw, whist, wmask = _wall_forces(pos, vel, omega, acc, alpha, P, W, wpoint, C, dt)
    g = np.asarray(gravity, dtype=np.float64)
    acc = np.where(free, (fp + fw) / P.mass[:n, None] + g, 0.0)
    alpha = np.where(free, (tp + tw) / P.inertia[:n, None], 0.0)
    vel = vel + h * acc
    omega = omega + h * alpha
    return {"pos": pos, "vel": vel, "omega": omega, "acc": acc, "alpha": alpha,
            "whist": whist, "wmask": wmask, "wpoint": wpoint, "history": new_history}
