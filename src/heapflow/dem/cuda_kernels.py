"""numba-cuda kernels of the engine: the same steps as :mod:`heapflow.dem.kernels`, one
CUDA thread per particle or per listed pair.

The contact law is not rewritten here: :func:`device_function` compiles the plain Python
functions behind :mod:`heapflow.dem.contact`'s ``njit`` functions a second time with
``cuda.jit(device=True)``, so the CPU and the GPU engines run one source of the physics.
The kernels below only move data: they read the same arrays as the CPU kernels (in the
same row order, with the same canonical pair orientation and the same per-particle
summation order: contact slots, then walls in wall order, then gravity), so a CUDA run
differs from a CPU run only where the GPU's arithmetic does (NVVM contracts a*b + c into
fused multiply-adds; the simulator, which runs these kernels as Python on the CPU, gives
the CPU engine's bits).

No kernel uses atomics: each pair writes its own two rows of the contact buffer and each
particle sums its own rows, so a run is bitwise the same on the same GPU every time.

Stopping for a list rebuild without a host round trip per step: the host launches a block
of B steps back to back. ``flags[j]`` (int32, zeroed before the block) is set by step j's
drift when a particle has moved more than half the skin since the last build, or when
step j - 1 was flagged; every later kernel of step j, and every kernel of later steps,
then returns at once. The host reads ``flags`` once per block: the steps done are the
unflagged ones, and a flag means "rebuild, then resume without that step's drift", the
same contract as :func:`heapflow.dem.kernels.advance_block`.
"""

from __future__ import annotations

import math
import os
import types

import numpy as np
from numba import cuda

from . import contact as _contact

#: Threads per block (the simulator runs each thread as a Python thread: fewer there).
SIMULATOR = os.environ.get("NUMBA_ENABLE_CUDASIM", "0") not in ("", "0")
THREADS = 32 if SIMULATOR else 128


def _sequential_simulator_blocks() -> None:
    """Under the CUDA simulator, run a block's threads one after the other, in the calling
    thread.

    The simulator starts one Python thread per CUDA thread and polls them in a busy loop
    so that it can release threads waiting in ``syncthreads``: thread start-up and that
    loop cost most of a launch. No kernel here synchronises threads (each thread's work is
    independent), so running each thread's body to its end, with the simulator's thread
    and block indices set on the calling thread, gives the same result several times
    faster. A kernel that calls ``syncthreads`` cannot run in this mode: none here does."""
    import threading

    try:
        from numba.cuda.simulator import kernel as sim_kernel
        from numba.cuda.simulator.kernelapi import Dim3
    except ImportError:  # another simulator layout: keep its own scheduling
        return
    manager = getattr(sim_kernel, "BlockManager", None)
    if manager is None or getattr(manager, "_heapflow_sequential", False):
        return

    def run(self, grid_point, *args):
        me = threading.current_thread()
        keys = ("blockIdx", "threadIdx", "thread_id")
        saved = {k: getattr(me, k) for k in keys if hasattr(me, k)}
        bx, by, _ = (tuple(self._block_dim) + (1, 1))[:3]
        me.blockIdx = Dim3(*grid_point)
        try:
            for block_point in np.ndindex(*self._block_dim):
                tx, ty, tz = (tuple(block_point) + (0, 0))[:3]
                me.threadIdx = Dim3(tx, ty, tz)
                me.thread_id = tx + bx * (ty + by * tz)
                self._f(*args)
        finally:
            for k in keys:
                if k in saved:
                    setattr(me, k, saved[k])
                elif hasattr(me, k):
                    delattr(me, k)

    manager.simulator_run = manager.run  # the simulator's own scheduling (for comparison)
    manager.run = run
    manager._heapflow_sequential = True


if SIMULATOR:
    _sequential_simulator_blocks()


def device_function(fn, **replace):
    """``fn``'s plain Python function (``fn.py_func`` of an ``njit`` function) compiled as a
    CUDA device function, with the globals named in ``replace`` swapped (so that a device
    function calls the device versions of the functions it uses)."""
    py = getattr(fn, "py_func", fn)
    glb = dict(py.__globals__)
    glb.update(replace)
    clone = types.FunctionType(py.__code__, glb, py.__name__, py.__defaults__, py.__closure__)
    clone.__doc__ = py.__doc__
    return cuda.jit(device=True, inline="always")(clone)


effective_mass = device_function(_contact.effective_mass)
contact_force = device_function(_contact.contact_force)
contact_step = device_function(_contact.contact_step, contact_force=contact_force)
wall_contact = device_function(_contact.wall_contact, contact_step=contact_step)


# Argument groups: plain tuples of device arrays (numba-cuda passes a tuple's arrays as
# separate kernel parameters), read by constant index as in heapflow.dem.kernels.
#: P: the particles' (capacity, ...) rows.
P_POS, P_VEL, P_OMEGA, P_ACC, P_ALPHA, P_RADIUS, P_MASS, P_INERTIA, P_FROZEN = range(9)
#: L: the Verlet list, its contact buffer and the displacement tracking.
(L_PAIR_A, L_PAIR_B, L_SLOT_A, L_SLOT_B, L_HIST, L_SBUF, L_PFLAG, L_SEG_START, L_POS0,
 L_DISP2) = range(10)  # fmt: skip
#: W: particle-wall history and contact bits, then the walls' geometry and friction.
W_WHIST, W_WMASK, W_WPOINT, W_WNORMAL, W_WVEL, W_WLO, W_WHI, W_WMU, W_MOVING = range(9)
#: C: the contact law per unit effective mass (as heapflow.dem.kernels.ContactParams).
C_KFAC, C_GFAC, C_KFAC_W, C_GFAC_W, C_KT_RATIO, C_GT_RATIO, C_MU = range(7)


@cuda.jit(device=True, inline="always")
def _drift_item(p, dt, half_skin2, P, L):
    """Particle p's first half kick and drift; True when it has moved more than half the
    skin since L.pos0 (see :func:`heapflow.dem.kernels.kick_drift`)."""
    pos = P[P_POS]
    vel = P[P_VEL]
    omega = P[P_OMEGA]
    acc = P[P_ACC]
    alpha = P[P_ALPHA]
    pos0 = L[L_POS0]
    disp2 = L[L_DISP2]
    h = 0.5 * dt
    if P[P_FROZEN][p]:
        disp2[p] = 0.0
        return False
    d2 = 0.0
    for c in range(3):
        v = vel[p, c] + h * acc[p, c]
        vel[p, c] = v
        x = pos[p, c] + dt * v
        pos[p, c] = x
        omega[p, c] = omega[p, c] + h * alpha[p, c]
        d = x - pos0[p, c]
        d2 += d * d
    disp2[p] = d2
    return d2 > half_skin2


@cuda.jit
def kick_drift(j, n, dt, half_skin2, P, L, flags):
    """Step j's first half kick and drift (the first step of a block); sets flags[j]
    when a particle moved more than half the skin since the last list build."""
    p = cuda.grid(1)
    if p < n and _drift_item(p, dt, half_skin2, P, L):
        flags[j] = 1


@cuda.jit
def move_walls(j, nwalls, dt, W, flags):
    """Advance the moving walls by wvel dt (one thread)."""
    if cuda.grid(1) != 0 or flags[j] != 0:
        return
    wpoint = W[W_WPOINT]
    wvel = W[W_WVEL]
    for w in range(nwalls):
        if W[W_MOVING][w]:
            for c in range(3):
                wpoint[w, c] = wpoint[w, c] + dt * wvel[w, c]


@cuda.jit
def pair_forces(j, npairs, dt, P, L, C, flags):
    """Force of every listed pair, once, into its two contact-buffer rows (see
    :func:`heapflow.dem.kernels.pair_forces`)."""
    k = cuda.grid(1)
    if k >= npairs or flags[j] != 0:
        return
    pos = P[P_POS]
    vel = P[P_VEL]
    omega = P[P_OMEGA]
    acc = P[P_ACC]
    alpha = P[P_ALPHA]
    radius = P[P_RADIUS]
    hist = L[L_HIST]
    sbuf = L[L_SBUF]
    pflag = L[L_PFLAG]
    h = 0.5 * dt
    a = L[L_PAIR_A][k]
    b = L[L_PAIR_B][k]
    sa = L[L_SLOT_A][k]
    sb = L[L_SLOT_B][k]
    dx = pos[a, 0] - pos[b, 0]
    dy = pos[a, 1] - pos[b, 1]
    dz = pos[a, 2] - pos[b, 2]
    r2 = dx * dx + dy * dy + dz * dz
    ra = radius[a]
    rb = radius[b]
    rs = ra + rb
    dprev = hist[k, 3]
    if (r2 >= rs * rs and dprev <= 0.0) or r2 == 0.0:
        if pflag[k]:
            for c in range(6):
                sbuf[sa, c] = 0.0
                sbuf[sb, c] = 0.0
            pflag[k] = 0
        if r2 == 0.0:
            for c in range(4):
                hist[k, c] = 0.0
        return
    r = math.sqrt(r2)
    nx = dx / r
    ny = dy / r
    nz = dz / r
    delta = rs - r
    wx = ra * omega[a, 0] + rb * omega[b, 0]
    wy = ra * omega[a, 1] + rb * omega[b, 1]
    wz = ra * omega[a, 2] + rb * omega[b, 2]
    ux = vel[a, 0] - vel[b, 0] - (wy * nz - wz * ny)
    uy = vel[a, 1] - vel[b, 1] - (wz * nx - wx * nz)
    uz = vel[a, 2] - vel[b, 2] - (wx * ny - wy * nx)
    qx = ra * alpha[a, 0] + rb * alpha[b, 0]
    qy = ra * alpha[a, 1] + rb * alpha[b, 1]
    qz = ra * alpha[a, 2] + rb * alpha[b, 2]
    vx = ux + h * (acc[a, 0] - acc[b, 0] - (qy * nz - qz * ny))
    vy = uy + h * (acc[a, 1] - acc[b, 1] - (qz * nx - qx * nz))
    vz = uz + h * (acc[a, 2] - acc[b, 2] - (qx * ny - qy * nx))
    m_eff = effective_mass(P[P_MASS][a], P[P_MASS][b])
    kn = m_eff * C[C_KFAC]
    gn = m_eff * C[C_GFAC]
    fx, fy, fz, hx, hy, hz, dp = contact_step(
        (nx, ny, nz), delta, dprev, (vx, vy, vz), (ux, uy, uz),
        (hist[k, 0], hist[k, 1], hist[k, 2]),
        (kn, gn, C[C_KT_RATIO] * kn, C[C_GT_RATIO] * gn, C[C_MU]), dt,
    )  # fmt: skip
    hist[k, 0] = hx
    hist[k, 1] = hy
    hist[k, 2] = hz
    hist[k, 3] = dp
    cx = ny * fz - nz * fy
    cy = nz * fx - nx * fz
    cz = nx * fy - ny * fx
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
    pflag[k] = 1


@cuda.jit(device=True, inline="always")
def _wall_contact(p, w, d, dt, P, W, C):
    """Force and torque on p from wall w at signed distance d of its centre (see
    heapflow.dem.kernels._wall_contact); updates the particle-wall history."""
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
        (C[C_KFAC_W], C[C_GFAC_W], C[C_KT_RATIO], C[C_GT_RATIO], W[W_WMU][w]), dt,
    )  # fmt: skip
    whist[p, w, 0] = hx
    whist[p, w, 1] = hy
    whist[p, w, 2] = hz
    whist[p, w, 3] = dp
    return fx, fy, fz, tx, ty, tz


@cuda.jit(device=True, inline="always")
def _gather_item(p, nwalls, dt, g, P, L, W, C):
    """Particle p's contact sum in canonical order, its walls, gravity g (3-tuple,
    m/s^2), a = F/m, alpha = T/I and the second half kick (see
    :func:`heapflow.dem.kernels.gather_kick_drift` without the drift)."""
    pos = P[P_POS]
    vel = P[P_VEL]
    omega = P[P_OMEGA]
    acc = P[P_ACC]
    alpha = P[P_ALPHA]
    sbuf = L[L_SBUF]
    seg_start = L[L_SEG_START]
    wpoint = W[W_WPOINT]
    wnormal = W[W_WNORMAL]
    wmask = W[W_WMASK]
    h = 0.5 * dt
    if P[P_FROZEN][p]:
        for c in range(3):
            acc[p, c] = 0.0
            alpha[p, c] = 0.0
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
    mask = wmask[p]
    newmask = mask - mask  # int64 zero and one, whatever the platform's int
    one = newmask + 1
    for w in range(nwalls):
        d = (
            (pos[p, 0] - wpoint[w, 0]) * wnormal[w, 0]
            + (pos[p, 1] - wpoint[w, 1]) * wnormal[w, 1]
            + (pos[p, 2] - wpoint[w, 2]) * wnormal[w, 2]
        )
        bit = one << w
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
    wmask[p] = newmask
    m = P[P_MASS][p]
    ax = fx / m + g[0]
    ay = fy / m + g[1]
    az = fz / m + g[2]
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
    vel[p, 0] += h * ax
    vel[p, 1] += h * ay
    vel[p, 2] += h * az
    omega[p, 0] += h * bx
    omega[p, 1] += h * by
    omega[p, 2] += h * bz


@cuda.jit
def gather_kick(j, n, nwalls, dt, g, P, L, W, C, flags):
    """Step j's gather and second kick (the last step of a block)."""
    p = cuda.grid(1)
    if p < n and flags[j] == 0:
        _gather_item(p, nwalls, dt, g, P, L, W, C)


@cuda.jit
def gather_kick_drift(j, n, nwalls, dt, g, half_skin2, P, L, W, C, flags):
    """Step j's gather and second kick, then, for the same particle, step j + 1's first
    kick and drift: one launch instead of two (the same operations in the same order as
    the CPU's gather_kick_drift). Sets flags[j + 1] when step j + 1's drift used up half
    the skin, or when step j was flagged (so that every later kernel of the block stops)."""
    p = cuda.grid(1)
    if p >= n:
        return
    if flags[j] != 0:
        flags[j + 1] = 1
        return
    _gather_item(p, nwalls, dt, g, P, L, W, C)
    if _drift_item(p, dt, half_skin2, P, L):
        flags[j + 1] = 1


def launch(n: int) -> tuple[int, int]:
    """(blocks, threads per block) covering n items: :data:`THREADS` per block, fewer
    when n is smaller (the simulator pays for every thread, idle or not)."""
    t = max(1, min(THREADS, int(n)))
    return max(1, (int(n) + t - 1) // t), t
