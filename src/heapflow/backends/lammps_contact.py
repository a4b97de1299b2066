"""Our contact law in LAMMPS terms, and what the mapping does to e and t_c.

heapflow's engine (:mod:`heapflow.dem.contact`) gives every contact its own stiffness and
damping from the pair's effective mass m_eff = m_i m_j / (m_i + m_j) (a wall: m_i):

    k_n = m_eff (pi^2 + ln^2 e) / t_c^2,   gamma_n = -2 m_eff ln(e) / t_c,
    k_t = (2/7) k_n,   gamma_t = gt_ratio gamma_n (default 0),   |F_t| <= mu |F_n|,

so every binary collision lasts t_c and rebounds with e, whatever the sizes.

LAMMPS has no normal force whose stiffness scales with m_eff. ``pair_style
gran/hooke/history Kn Kt gamma_n gamma_t xmu dampflag`` takes one global k_n (force per
length) and a damping *per unit effective mass* (F_damp = -m_eff gamma_n v_n); with a
single k_n and gamma_n the collision time t_c = pi / sqrt(k_n/m_eff - gamma_n^2/4) and
restitution e = exp(-gamma_n t_c / 2) of a pair both change with m_eff.

The mapping used here, ``pair_style granular`` with per-type coefficients:

* particles are split into ``n_classes`` diameter classes (LAMMPS atom types) of equal
  width in d; class c has the mean mass m_c of its diameter interval;
* ``pair_coeff I J hooke k_IJ e damping coeff_restitution tangential linear_history
  kt_ratio*k_IJ gt_ratio mu`` with k_IJ = m_eff(m_I, m_J) (pi^2 + ln^2 e)/t_c^2. The
  ``coeff_restitution`` damping is eta = -2 ln(e) sqrt(m_eff k) / sqrt(pi^2 + ln^2 e)
  with the *actual* m_eff of each pair, i.e. exactly our gamma_n when k = k_n(m_eff):
  the restitution is e for every pair, whatever its masses; only k is per class.
  ``linear_history``'s tangential dashpot is xgammat * eta, so xgammat = gt_ratio;
* walls: one ``fix wall/gran granular`` per class group with k_c = m_c (pi^2+ln^2 e)/t_c^2
  (m_eff = m_i for a wall) and the same damping and tangential model with mu_w.

What remains: the contact time of a pair is t_c sqrt(m_eff / m_eff(I, J)) (the class's
k is used with the pair's own mass), so t_c spreads by the mass spread inside a class;
e is exact. :func:`contact_spread` computes both spreads for any class count; with the
paper's d = 2 mm +-10 % and 5 classes t_c stays within about +-4 % (one class: -15 % ..
+15 %), see docs/lammps.md. The Coulomb limit in LAMMPS uses |F_n| including the dashpot,
as ours does; the normal force is not clamped (no ``limit_damping``), as in ours. One
small difference stays: LAMMPS applies a pair's tangential force at the lever arm
r_i - delta/2 (ours: r_i), a relative change of delta/(2 r) ~ 1e-3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..dem.material import Material
from ..fixedmath import cube

#: Default number of diameter classes (LAMMPS atom types) for polydisperse particles.
DEFAULT_SIZE_CLASSES = 5


def sphere_mass(d, density):
    """Mass (kg) of a sphere of diameter ``d`` (m) and ``density`` (kg/m^3)."""
    return density * math.pi / 6.0 * cube(np.asarray(d, dtype=float))


def stiffness_per_mass(t_c: float, e: float) -> float:
    """(pi^2 + ln^2 e) / t_c^2 (1/s^2): k_n / m_eff, as the engine computes it."""
    return Material.stiffness_per_mass(t_c, e)


def damping_per_mass(t_c: float, e: float) -> float:
    """-2 ln(e) / t_c (1/s): gamma_n / m_eff, as the engine computes it."""
    return Material.damping_per_mass(t_c, e)


@dataclass(frozen=True)
class SizeClasses:
    """Diameter classes: ``edges`` (n+1, m) of equal width between d_min and d_max and the
    mean mass ``mass`` (n, kg) of each class for d uniform inside it."""

    edges: np.ndarray
    mass: np.ndarray

    @property
    def n(self) -> int:
        return int(self.mass.size)

    def classify(self, d) -> np.ndarray:
        """Class index (0-based) of each diameter (m)."""
        idx = np.searchsorted(self.edges, np.asarray(d, dtype=float), side="right") - 1
        return np.clip(idx, 0, self.n - 1)


def size_classes(d_min: float, d_max: float, density: float, n: int) -> SizeClasses:
    """``n`` classes of equal width in d over [d_min, d_max] (m), with their mean masses."""
    if n < 1:
        raise ValueError("need at least one size class")
    if d_max <= d_min:
        edges = np.array([d_min, d_min])
        return SizeClasses(edges, np.atleast_1d(sphere_mass(d_min, density)))
    edges = np.linspace(d_min, d_max, n + 1)
    a, b = edges[:-1], edges[1:]
    # mean of d^3 for d uniform in [a, b]
    mean_d3 = (b**4 - a**4) / (4.0 * (b - a))
    return SizeClasses(edges, density * math.pi / 6.0 * mean_d3)


@dataclass(frozen=True)
class ContactCoefficients:
    """LAMMPS coefficients, SI: pair stiffness ``k_pair (n, n)`` (N/m), wall stiffness
    ``k_wall (n)`` (N/m); e, kt_ratio, gt_ratio, mu, mu_wall as in our engine."""

    classes: SizeClasses
    k_pair: np.ndarray
    k_wall: np.ndarray
    e: float
    kt_ratio: float
    gt_ratio: float
    mu: float
    mu_wall: float

    def pair_coeff_lines(self) -> list[str]:
        """``pair_coeff I J ...`` commands for pair_style granular (types are 1-based)."""
        out = []
        n = self.classes.n
        for i in range(n):
            for j in range(i, n):
                k = self.k_pair[i, j]
                out.append(
                    f"pair_coeff {i + 1} {j + 1} hooke {k:.10g} {self.e:.10g} "
                    f"damping coeff_restitution tangential linear_history "
                    f"{self.kt_ratio * k:.10g} {self.gt_ratio:.10g} {self.mu:.10g}"
                )
        return out

    def wall_model(self, c: int) -> str:
        """The granular model arguments of ``fix wall/gran`` for class ``c`` (0-based)."""
        k = self.k_wall[c]
        return (
            f"granular hooke {k:.10g} {self.e:.10g} damping coeff_restitution "
            f"tangential linear_history {self.kt_ratio * k:.10g} {self.gt_ratio:.10g} "
            f"{self.mu_wall:.10g}"
        )


def contact_coefficients(
    d_min: float, d_max: float, density: float, t_c: float, e: float,
    kt_ratio: float = 2.0 / 7.0, gt_ratio: float = 0.0, mu: float = 0.4,
    mu_wall: float = 0.4, n_classes: int = DEFAULT_SIZE_CLASSES,
) -> ContactCoefficients:  # fmt: skip
    """Per-class LAMMPS coefficients reproducing k_n = m_eff (pi^2 + ln^2 e)/t_c^2 with the
    classes' mean masses (see the module docstring)."""
    cl = size_classes(d_min, d_max, density, n_classes)
    kpm = stiffness_per_mass(t_c, e)
    m = cl.mass
    meff = np.outer(m, m) / np.add.outer(m, m)
    return ContactCoefficients(
        classes=cl, k_pair=meff * kpm, k_wall=m * kpm, e=e, kt_ratio=kt_ratio,
        gt_ratio=gt_ratio, mu=mu, mu_wall=mu_wall,
    )


def _pair_grid(d_min, d_max, n):
    d = np.linspace(d_min, d_max, n)
    return np.meshgrid(d, d, indexing="ij")


def contact_spread(
    d_min: float, d_max: float, density: float, t_c: float, e: float,
    n_classes: int = DEFAULT_SIZE_CLASSES, scheme: str = "classes", n_grid: int = 201,
) -> dict:  # fmt: skip
    """Collision time and restitution of every pair (and wall contact) over the size range.

    ``scheme``: ``"classes"`` (this backend: per-class k, coeff_restitution damping) or
    ``"gran/hooke/history"`` (one global k_n and gamma_n-per-mass set for the mean mass,
    the classic LAMMPS style). Returns min/max of t_c/t_c_target and e/e_target for
    particle pairs and wall contacts, from the damped linear oscillator of each contact.
    """
    d1, d2 = _pair_grid(d_min, d_max, n_grid)
    m1, m2 = sphere_mass(d1, density), sphere_mass(d2, density)
    meff = m1 * m2 / (m1 + m2)
    dw = np.linspace(d_min, d_max, n_grid)
    mw = sphere_mass(dw, density)
    kpm = stiffness_per_mass(t_c, e)
    gpm = damping_per_mass(t_c, e)
    if scheme == "classes":
        cl = size_classes(d_min, d_max, density, n_classes)
        c1, c2 = cl.classify(d1), cl.classify(d2)
        mc1, mc2 = cl.mass[c1], cl.mass[c2]
        k = (mc1 * mc2 / (mc1 + mc2)) * kpm
        kw = cl.mass[cl.classify(dw)] * kpm
        # damping eta = -2 ln e sqrt(m k)/sqrt(pi^2+ln^2 e): damping ratio fixed -> e exact
        zeta = -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)
        tc_pair = math.pi / (np.sqrt(k / meff) * math.sqrt(1 - zeta**2))
        tc_wall = math.pi / (np.sqrt(kw / mw) * math.sqrt(1 - zeta**2))
        e_pair = np.full_like(tc_pair, e)
        e_wall = np.full_like(tc_wall, e)
    elif scheme == "gran/hooke/history":
        dm = 0.5 * (d_min + d_max)
        m_ref = float(sphere_mass(dm, density))
        kn = 0.5 * m_ref * kpm  # set for a pair of mean-diameter particles
        gamma = gpm  # per unit effective mass

        def osc(kk, mm):
            w2 = kk / mm - 0.25 * gamma * gamma
            tc = math.pi / np.sqrt(w2)
            return tc, np.exp(-0.5 * gamma * tc)

        tc_pair, e_pair = osc(kn, meff)
        tc_wall, e_wall = osc(kn, mw)
    else:
        raise ValueError(f"unknown scheme {scheme!r}")

    def rng(a, ref):
        return float(np.min(a) / ref), float(np.max(a) / ref)

    return {
        "scheme": scheme,
        "n_classes": n_classes if scheme == "classes" else 1,
        "tc_pair": rng(tc_pair, t_c),
        "e_pair": rng(e_pair, e),
        "tc_wall": rng(tc_wall, t_c),
        "e_wall": rng(e_wall, e),
        "tc_min": float(min(np.min(tc_pair), np.min(tc_wall))),
    }
