"""The contact law: linear spring-dashpot normal force, linear tangential spring with
Coulomb truncation (Cundall-Strack), as small pure functions of scalars.

Every function here takes and returns plain floats (no arrays, no Python objects), so that
both numba targets (CPU ``njit`` and, later, ``numba.cuda.jit(device=True)``) can compile
them unchanged.

Conventions for a contact between "i" and "j" (j may be a wall):

- ``n`` is the unit normal pointing from j to i; the overlap is
  ``delta = r_i + r_j - |x_i - x_j|`` (wall: ``r_i - (x_i - p).n``).
- ``v`` is the velocity of i's contact point relative to j's,
  ``v = v_i - v_j - (r_i w_i + r_j w_j) x n`` (wall: ``v_i - v_wall - r_i w_i x n``).
- The force returned acts on i; j receives its negative (Newton's third law is exact
  because each pair is evaluated once).

Normal force (paper's DEM section; k_n and gamma_n from the collision time t_c and the
restitution coefficient e with the pair's effective mass m_eff):

    F_n = (k_n delta - gamma_n v.n) n,
    k_n = m_eff (pi^2 + ln^2 e) / t_c^2,   gamma_n = -2 m_eff ln(e) / t_c.

F_n is *not* clamped at zero: near the end of a collision the dashpot makes it slightly
tensile, which is exactly what makes every binary collision last t_c and rebound with e
(the damped oscillator's half period). Clamping would shorten the contact and raise the
measured restitution.

Tangential force: a spring on the stored tangential displacement ``xi`` (the contact's
history) plus an optional dashpot, truncated at the Coulomb limit:

    F_t = -k_t xi - gamma_t v_t,     |F_t| <= mu |F_n|,

with k_t = kt_ratio * k_n (default 2/7) and gamma_t = gt_ratio * gamma_n (default 0: the
paper's "linear spring and Coulomb friction"). When the limit is exceeded, F_t is scaled
back onto it and ``xi`` is reset to the displacement that gives that force
(Cundall & Strack 1979). ``xi`` is rotated onto the current tangent plane (its length
kept) before the increment ``v_t dt`` is added.

Contact boundaries. Because of the dashpot, the force jumps at the start of a contact
(to -gamma_n v.n) and at its end (from the dashpot and the stretched tangential spring to
zero). A time-stepper that samples the force every dt then makes an O(dt) error in the
impulse, i.e. a first-order error in e whatever its order elsewhere. :func:`contact_step`
removes it: at the first sample of a contact it adds (tau - 1/2) F_0, with F_0 the force
at zero overlap and tau dt = delta / |v.n| the time since the contact began; at the first
sample after separation it adds (sigma - 1/2) F_s, with F_s the force at zero overlap and
sigma dt the time from the last contact sample to separation (from the stored previous
overlap). Both terms are the missing (or excess) part of the impulse of a force step. The
spring force k_n delta is continuous but has a kink at both ends; sampling it misses the
impulse (1/2) k_n |v.n| dt^2 (tau - 1/2)^2 (and the same with sigma), always repulsive, a
systematic loss of relative speed of (pi dt / t_c)^2 / 12 per collision, i.e. an apparent
restitution below e and an energy drift of an elastic gas. The same two samples therefore
also add (1/2) k_n |v.n| dt (tau - 1/2)^2 n and (1/2) k_n (rate) dt (sigma - 1/2)^2 n.
Likewise the tangential displacement of a new contact integrates the slip over tau dt,
not over the whole step, and F_s includes the slip up to separation.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def effective_mass(m_i, m_j):
    """m_eff = m_i m_j / (m_i + m_j) (kg)."""
    return m_i * m_j / (m_i + m_j)


@njit(cache=True, inline="always")
def contact_force(n, delta, v, u, h, law, dt):
    """Force on i from one contact, and the updated tangential history.

    n: unit normal (j -> i), a 3-tuple; delta: overlap (m, > 0); v: relative contact-point
    velocity at the force time (m/s, used by the dashpots); u: relative contact-point
    velocity at the middle of the step (m/s, integrated into the history); h: stored
    tangential displacement xi (m) (v, u, h: 3-tuples); law: (kn, gn, kt, gt, mu), the
    normal and tangential stiffness (N/m) and damping (kg/s) and the friction
    coefficient; dt: time step (s).

    Returns (fx, fy, fz, hx, hy, hz): force on i (N) and the new history (m).
    """
    nx, ny, nz = n
    vx, vy, vz = v
    ux, uy, uz = u
    hx, hy, hz = h
    kn, gn, kt, gt, mu = law
    # normal part
    vn = vx * nx + vy * ny + vz * nz
    fn = kn * delta - gn * vn
    # tangential relative velocities
    vtx = vx - vn * nx
    vty = vy - vn * ny
    vtz = vz - vn * nz
    un = ux * nx + uy * ny + uz * nz
    utx = ux - un * nx
    uty = uy - un * ny
    utz = uz - un * nz
    # rotate the history onto the current tangent plane, keeping its length
    h2 = hx * hx + hy * hy + hz * hz
    if h2 > 0.0:
        hn = hx * nx + hy * ny + hz * nz
        hx -= hn * nx
        hy -= hn * ny
        hz -= hn * nz
        p2 = hx * hx + hy * hy + hz * hz
        if p2 > 0.0:
            s = math.sqrt(h2 / p2)
            hx *= s
            hy *= s
            hz *= s
    # increment by the slip over this step
    hx += utx * dt
    hy += uty * dt
    hz += utz * dt
    ftx = -kt * hx - gt * vtx
    fty = -kt * hy - gt * vty
    ftz = -kt * hz - gt * vtz
    ft2 = ftx * ftx + fty * fty + ftz * ftz
    flim = mu * abs(fn)
    if ft2 > flim * flim:
        ft = math.sqrt(ft2)
        s = flim / ft
        ftx *= s
        fty *= s
        ftz *= s
        if kt > 0.0:
            hx = -(ftx + gt * vtx) / kt
            hy = -(fty + gt * vty) / kt
            hz = -(ftz + gt * vtz) / kt
        else:
            hx = 0.0
            hy = 0.0
            hz = 0.0
    return fn * nx + ftx, fn * ny + fty, fn * nz + ftz, hx, hy, hz


@njit(cache=True, inline="always")
def contact_step(n, delta, delta_prev, v, u, h, law, dt):
    """One sample of a contact, boundary corrections included.

    delta: overlap now (m; <= 0 if not touching); delta_prev: overlap at the previous
    sample (m; 0 if not touching then). Other arguments as :func:`contact_force`.

    Returns (fx, fy, fz, hx, hy, hz, dp): force on i (N), new tangential history (m) and
    the overlap to store for the next sample (max(delta, 0))."""
    nx, ny, nz = n
    vx, vy, vz = v
    kn = law[0]
    if delta <= 0.0:
        jump = delta_prev - delta
        vn = vx * nx + vy * ny + vz * nz
        # separated during this step (and moved continuously, not teleported by a user
        # edit of a position or a wall): sigma dt after the last sample
        if delta_prev > 0.0 and jump <= 2.0 * abs(vn) * dt + delta_prev:
            rate = jump / dt
            sigma = delta_prev / (delta_prev - delta)
            fx, fy, fz, _, _, _ = contact_force(n, 0.0, v, u, h, law, sigma * dt)
            w = sigma - 0.5
            # the spring's missing impulse near separation (its force ramps down to zero)
            fk = 0.5 * kn * rate * dt * w * w
            return (w * fx + fk * nx, w * fy + fk * ny, w * fz + fk * nz,
                    0.0, 0.0, 0.0, 0.0)  # fmt: skip
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if delta_prev > 0.0:
        fx, fy, fz, hx, hy, hz = contact_force(n, delta, v, u, h, law, dt)
        return fx, fy, fz, hx, hy, hz, delta
    # first sample of this contact: it began tau dt ago (the slip integrates from then)
    vn = vx * nx + vy * ny + vz * nz
    tau = 1.0
    if vn < 0.0:
        tau = delta / (-vn * dt)
        if tau > 1.0:
            tau = 1.0
    fx, fy, fz, hx, hy, hz = contact_force(n, delta, v, u, h, law, tau * dt)
    if vn < 0.0:
        ox, oy, oz, _, _, _ = contact_force(n, 0.0, v, u, (0.0, 0.0, 0.0), law, 0.0)
        w = tau - 0.5
        # dashpot step plus the spring's missing impulse since the contact began
        fk = 0.5 * kn * (-vn) * dt * w * w
        fx += w * ox + fk * nx
        fy += w * oy + fk * ny
        fz += w * oz + fk * nz
    return fx, fy, fz, hx, hy, hz, delta


@njit(cache=True, inline="always")
def wall_contact(n, d, ra, m, v, w, a, al, wv, hist, law_w, dt):
    """One sample of a particle-wall contact, for the CPU kernels and (compiled as a
    device function) the GPU kernels alike.

    n: the wall's unit normal; d: signed distance of the particle's centre from the wall
    plane (m); ra, m: the particle's radius (m) and mass (kg); v, w, a, al: its velocity,
    angular velocity, acceleration and angular acceleration; wv: the wall's velocity
    (3-tuples, SI); hist: the contact's stored (xi_x, xi_y, xi_z, overlap at the last
    sample); law_w: (k_n and gamma_n per unit mass of the wall contact, k_t / k_n,
    gamma_t / gamma_n, the wall's friction coefficient); dt (s).

    The contact point moves at v - wv + w x (-ra n); the dashpots see it half a step
    ahead (v* of the integrator, from a and al). Returns (fx, fy, fz, tx, ty, tz, hx, hy,
    hz, dp): the force (N) and torque (N m) on the particle and the history to store."""
    nx, ny, nz = n
    h = 0.5 * dt
    delta = ra - d
    wx = ra * w[0]
    wy = ra * w[1]
    wz = ra * w[2]
    ux = v[0] - wv[0] - (wy * nz - wz * ny)
    uy = v[1] - wv[1] - (wz * nx - wx * nz)
    uz = v[2] - wv[2] - (wx * ny - wy * nx)
    qx = ra * al[0]
    qy = ra * al[1]
    qz = ra * al[2]
    vx = ux + h * (a[0] - (qy * nz - qz * ny))
    vy = uy + h * (a[1] - (qz * nx - qx * nz))
    vz = uz + h * (a[2] - (qx * ny - qy * nx))
    kn = m * law_w[0]
    gn = m * law_w[1]
    fx, fy, fz, hx, hy, hz, dp = contact_step(
        (nx, ny, nz), delta, hist[3], (vx, vy, vz), (ux, uy, uz), (hist[0], hist[1], hist[2]),
        (kn, gn, law_w[2] * kn, law_w[3] * gn, law_w[4]), dt,
    )  # fmt: skip
    cx = ny * fz - nz * fy
    cy = nz * fx - nx * fz
    cz = nx * fy - ny * fx
    return fx, fy, fz, -ra * cx, -ra * cy, -ra * cz, hx, hy, hz, dp
