"""Configuration of the bounded-heap DEM scene (``heapflow simulate``).

One TOML file describes the run. The shared sections ``[geometry]`` and ``[feed]`` come
from :mod:`heapflow.config` (the continuum models read the same ones, and an optional
``[model]`` table may sit in the same file); the sections below belong to the DEM scene.
Defaults are the paper's DEM (Xiao et al.): d = 2 mm +-10 %, e = 0.8, mu = mu_w = 0.4,
t_c = 1e-4 s, dt = t_c/40, feed 0.20 m above the surface, phi_bar = 0.58, u and phi binned on
10 mm x 2 mm, the surface on 5 mm bins, averages over 0.05 s.

Cross-section checks (dt against t_c, the feed zone against the particle size, an
impossible feed rate) are in :func:`check_config`; :func:`load_heap_config` runs them, so
a bad file is a one-line :class:`~heapflow.errors.ConfigError` before any work starts.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from ..config import (
    Angle,
    Density,
    FeedConfig,
    Flux,
    GeometrySection,
    Length,
    NonNegativeTime,
    PositiveLength,
    PositiveTime,
    Section,
    StepFeedConfig,
    Velocity,
    read_toml,
    validate,
)
from ..dem.material import check_timestep, default_timestep
from ..errors import ConfigError
from ..fixedmath import tan_degrees
from ..model.config import ModelSection
from ..units import STANDARD_GRAVITY

ModelTable = ModelSection | None

Fraction = Annotated[float, Field(gt=0, lt=1)]


class ParticlesSection(Section):
    """Monodisperse-ish spheres: d uniform in [d (1 - p), d (1 + p)]."""

    diameter: PositiveLength = 0.002
    """Mean particle diameter d (m); paper DEM: 2 mm."""
    polydispersity: Annotated[float, Field(ge=0, lt=1)] = 0.1
    """Half-width p of the uniform diameter distribution relative to d (paper: +-10 %)."""
    density: Annotated[Density, Field(gt=0)] = 2500.0
    """Material density rho (kg/m^3). Glass, 2500; the experiment's beads are 2440."""

    @property
    def d_min(self) -> float:
        return self.diameter * (1 - self.polydispersity)

    @property
    def d_max(self) -> float:
        return self.diameter * (1 + self.polydispersity)


class ContactSection(Section):
    """Linear spring-dashpot normal force, linear spring + Coulomb tangential force."""

    collision_time: PositiveTime = 1e-4
    """Binary collision time t_c (s)."""
    restitution: Annotated[float, Field(gt=0, le=1)] = 0.8
    """Normal coefficient of restitution e."""
    friction: Annotated[float, Field(ge=0)] = 0.4
    """Particle-particle friction coefficient mu."""
    wall_friction: Annotated[float, Field(ge=0)] = 0.4
    """Particle-wall friction coefficient mu_w (all five walls)."""
    tangential_stiffness_ratio: Annotated[float, Field(gt=0)] = 2.0 / 7.0
    """k_t / k_n."""


class RunSection(Section):
    """Time stepping, length, reproducibility and checkpoints."""

    dt: PositiveTime | None = None
    """Time step (s); None: collision_time / 40. Larger than collision_time / 10 is refused."""
    duration: PositiveTime = 1.0
    """Simulated time after the transition origin t = 0 (s); the run ends at t = duration."""
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    """Seed of every random choice (diameters, packing, insertion positions)."""
    threads: Annotated[int, Field(ge=1)] | None = None
    """Engine threads; None: all cores. Results do not depend on it."""
    checkpoint_interval: PositiveTime = 600.0
    """Wall time between checkpoints (s; e.g. "10 min"). Also written on SIGINT/SIGTERM."""
    lost: Literal["error", "warn", "ignore"] = "error"
    """What a particle that leaves the box, or whose position or velocity is not finite,
    does to the run (checked at every sample, as LAMMPS's ``thermo_modify lost``):
    ``error`` stops the run with a one-line message naming the step, the particle and
    the quantity, the last checkpoint kept; ``warn`` removes it, counts it and logs it;
    ``ignore`` removes and counts it."""


class PreparationSection(Section):
    """How the heap reaches the q1 steady state before t = 0.

    ``packed`` (default, cheaper): build a packed heap whose surface is the q1 steady-state
    profile, a plane at ``angle`` from the endwall (height ``base_height``) up to the left
    wall; let it settle for ``relax_time`` without feed; then feed at q1 for ``duration``.
    ``fill``: start from an empty box, feed at ``fill_rate`` until the surface at the
    endwall reaches ``base_height`` (at most ``fill_max_time``), then feed at q1 for
    ``duration``.
    """

    method: Literal["packed", "fill"] = "packed"
    angle: Angle = 28.0
    """Expected q1 steady surface angle alpha_1 (deg) of the packed heap (paper: 27.9)."""
    surface: str = "plane"
    """Surface of the packed heap: ``plane`` (at ``angle``), ``shipped`` (the measured
    q1 steady surface of the package's W = 30 cm run) or the path of a run directory,
    run.h5 or x,h table (m) whose steady surface shape is built (shifted to
    ``base_height`` at the endwall; ``angle`` then only sizes the box)."""
    surface_window: PositiveTime = 0.5
    """Time over which a run's surface is averaged, up to its t = 0 (s)."""
    base_height: Annotated[Length, Field(ge=0)] = 0.01
    """Height of the heap surface at the endwall at the end of preparation (m)."""
    relax_time: NonNegativeTime = 0.05
    """Settling time of the built heap with the feed off (s)."""
    compaction: Literal["random", "none"] = "random"
    """How far the built lattice is expected to sink while it settles: ``random`` (fill it
    to h(x) / c, c = phi_lattice / phi_bar: the lattice collapses into a random packing at
    phi_bar) or ``none`` (fill it to h(x): the lattice stays as built, which it does in a
    tall heap, where the static-bed skipping freezes it before it collapses; docs/heap.md,
    "The built lattice")."""
    duration: PositiveTime = 0.5
    """Feeding at q1 before t = 0 (s); the steady-state check uses its last part."""
    fill_rate: Flux | None = None
    """Feed rate while filling (m^2/s); None: q1."""
    fill_max_time: PositiveTime = 60.0
    """Give up filling after this long (s)."""
    steady_window: PositiveTime = 0.3
    """Length of the steady-state check just before t = 0 (s)."""
    steady_tolerance: Fraction = 0.1
    """Allowed relative deviation of the rise velocity from q1/W."""
    require_steady: bool = False
    """Stop with an error if the steady-state check fails (else warn and record it)."""


class SamplingSection(Section):
    """On-the-fly fields (the paper's volumetric binning) and particle snapshots."""

    dx: PositiveLength = 0.01
    """Bin width in x for u and phi (m); paper: 10 mm."""
    dz: PositiveLength = 0.002
    """Bin height in z for u and phi (m); paper: 2 mm."""
    surface_bin: PositiveLength = 0.005
    """Bin width in x of the surface height h (m); paper: 5 mm."""
    window: PositiveTime = 0.05
    """Averaging window of every sampled field (s); paper: 0.05 s."""
    interval: PositiveTime = 0.005
    """Time between samples inside a window (s)."""
    snapshot_interval: NonNegativeTime = 0.1
    """Time between full particle snapshots (s); 0: only the first and the last."""
    surface_fraction: Fraction = 0.5
    """The surface is where the gap-averaged packing fraction drops below this fraction of
    phi_bar."""
    sample_preparation: bool = True
    """Also sample the q1 feeding before t = 0 (needed by the steady-state check)."""
    contacts: bool = True
    """Record each snapshot's particle-particle contact list (ids and the force; the
    branch vector follows from the positions; on the LAMMPS engine LAMMPS's own, from
    ``compute pair/local``) for the contact stress and mu(I) of ``heapflow analyze
    --cg``. About 40 bytes a contact: on the paper case 1.3 MB for the 32 000 contacts of
    a snapshot beside 2.7 MB of particles (docs/measurement.md); false leaves it out."""


class StaticBedSection(Section):
    """Static-bed skipping: the cost follows the flowing layer, not the heap volume."""

    enabled: bool = True
    freeze_depth: PositiveLength = 0.02
    """Particles deeper than this below the local surface and at rest are frozen (m)."""
    remove_depth: PositiveLength | None = None
    """Frozen particles deeper than this leave the active arrays (m); None:
    freeze_depth + 4 d_max."""
    rest_speed: Annotated[Velocity, Field(gt=0)] = 0.001
    """At rest: speed (and rim speed r |omega|) below this (m/s); the creep of the bed
    below the flowing layer is slower."""
    interval: PositiveTime = 0.01
    """Time between classifications (s)."""


class FeederSection(Section):
    """Particle insertion in the feed zone (x from 0 to geometry.feed_zone_width)."""

    drop_height: PositiveLength = 0.20
    """Height of the insertion plane above the surface at the left end (m)."""
    phi_bar: Fraction = 0.58
    """Mean heap packing fraction phi_bar: inserted solid volume per second = q T phi_bar."""
    insertion_speed: Annotated[Velocity, Field(ge=0)] = 1.0
    """Downward speed of inserted particles (m/s), as if released 5 cm higher."""
    slab_thickness: PositiveLength = 0.01
    """Thickness of the insertion slab above the insertion plane (m)."""
    max_stream_fraction: Fraction = 0.25
    """Solid fraction of the falling stream in the slab above which the rate is refused."""
    interval_steps: Annotated[int, Field(ge=1)] | None = None
    """Steps between insertions; None: short enough that the inserted volume stays within
    one particle of the target."""
    ballistic: bool = True
    """Collision-free feed stream: the scene keeps the falling particles in flight under
    gravity alone (the engine's own free-flight arithmetic, so the same bits) and hands
    each to the engine before it could touch anything (docs/heap.md, "Feed")."""
    handoff_distance: PositiveLength | None = None
    """With ``ballistic``: an in-flight particle goes to the engine when it could come
    this close (m) to an engine particle or a wall it approaches before the next feed
    event; None: 3 particle diameters."""


def _default_feed() -> StepFeedConfig:
    return StepFeedConfig(q1=11e-4, q2=35e-4, t_change=0.0, ramp=0.2)


class HeapRunConfig(Section):
    """The whole bounded-heap DEM run (one TOML file)."""

    geometry: GeometrySection = GeometrySection()
    feed: FeedConfig = Field(default_factory=_default_feed)
    particles: ParticlesSection = ParticlesSection()
    contact: ContactSection = ContactSection()
    run: RunSection = RunSection()
    preparation: PreparationSection = PreparationSection()
    sampling: SamplingSection = SamplingSection()
    static_bed: StaticBedSection = StaticBedSection()
    feeder: FeederSection = FeederSection()
    model: ModelTable = None

    # --- derived values (SI) -----------------------------------------------------------

    @property
    def dt(self) -> float:
        """Time step (s)."""
        if self.run.dt is not None:
            return self.run.dt
        return default_timestep(self.contact.collision_time)

    @property
    def handoff_distance(self) -> float:
        """The ballistic stream's handoff distance (m): ``feeder.handoff_distance`` or 3 d."""
        h = self.feeder.handoff_distance
        return h if h is not None else 3.0 * self.particles.diameter

    @property
    def remove_depth(self) -> float:
        sb = self.static_bed
        if sb.remove_depth is not None:
            return sb.remove_depth
        return sb.freeze_depth + 4 * self.particles.d_max

    def schedule(self, base_dir: Path | None = None):
        return self.feed.build(base_dir)

    def surface_profile(self):
        """(x, h) (m) of ``preparation.surface`` for the packed heap, None for a plane."""
        pr = self.preparation
        if pr.surface == "plane":
            return None
        from .prepare import steady_profile

        return steady_profile(pr.surface, self.geometry.width, pr.surface_window)

    def box_height(self, schedule=None) -> float:
        """Height of the box (m): the given one, or :meth:`needed_height`."""
        if self.geometry.height is not None:
            return self.geometry.height
        return self.needed_height(schedule)

    def needed_height(self, schedule=None) -> float:
        """Room for the heap at the end of the run, the drop height and the insertion slab
        (m)."""
        g, p = self.geometry, self.preparation
        sched = schedule if schedule is not None else self.schedule()
        h_left = p.base_height + g.width * tan_degrees(p.angle + 5)
        rise = sched.volume(-p.duration, self.run.duration) / g.width
        return h_left + 1.5 * rise + self.feeder.drop_height + self.feeder.slab_thickness + 0.03


def stream_fraction(cfg: HeapRunConfig, rate: float) -> float:
    """Solid fraction of the falling stream in the insertion slab for a feed rate q (m^2/s).

    The stream carries q T phi_bar (m^3/s) through the usable cross-section
    (L_f - d_max)(T - d_max) at the mean speed over the slab, s / t_s, where
    s = v0 t_s + g t_s^2 / 2.
    """
    g, fd, d = cfg.geometry, cfg.feeder, cfg.particles.d_max
    area = (g.feed_zone_width - d) * (g.gap - d)
    s, v0, grav = fd.slab_thickness, fd.insertion_speed, STANDARD_GRAVITY
    t_s = (-v0 + math.sqrt(v0 * v0 + 2 * grav * s)) / grav
    speed = s / t_s
    return rate * g.gap * fd.phi_bar / (area * speed)


def check_config(cfg: HeapRunConfig, source: str | None = None, base_dir: Path | None = None):
    """Cross-section checks; raise a one-line ConfigError naming the key. Returns the feed
    schedule."""
    pre = f"{source}: " if source else ""

    def fail(msg: str):
        raise ConfigError(pre + msg)

    g, p = cfg.geometry, cfg.particles
    try:
        check_timestep(cfg.dt, cfg.contact.collision_time, key="run.dt")
    except ConfigError as exc:
        fail(str(exc))
    if g.gap < 1.5 * p.d_max:
        fail(f"geometry.gap: {g.gap:.3g} m is narrower than 1.5 particle diameters")
    if g.feed_zone_width < 1.5 * p.d_max:
        fail(f"geometry.feed_zone_width: {g.feed_zone_width:.3g} m is narrower than 1.5 d_max")
    s = cfg.sampling
    if s.interval > s.window:
        fail("sampling.interval: longer than sampling.window")
    for key in ("dx", "surface_bin"):
        if getattr(s, key) > g.width:
            fail(f"sampling.{key}: wider than geometry.width")
    if s.surface_bin < p.d_max:
        fail("sampling.surface_bin: narrower than a particle")
    if cfg.static_bed.enabled and cfg.remove_depth < cfg.static_bed.freeze_depth + 2 * p.d_max:
        fail("static_bed.remove_depth: must exceed freeze_depth by at least 2 d_max")
    if cfg.preparation.steady_window > cfg.preparation.duration:
        fail("preparation.steady_window: longer than preparation.duration")
    if not 0 < cfg.preparation.angle < 60:
        fail("preparation.angle: must lie between 0 and 60 degrees")
    if cfg.preparation.method == "packed" and cfg.preparation.surface != "plane":
        try:
            cfg.surface_profile()
        except ConfigError as exc:
            fail(str(exc))
    try:
        sched = cfg.schedule(base_dir)
    except ConfigError as exc:
        fail(str(exc))
    rates = [sched.max_rate()]
    if cfg.preparation.method == "fill" and cfg.preparation.fill_rate is not None:
        rates.append(cfg.preparation.fill_rate)
    q_max = max(rates)
    frac = stream_fraction(cfg, q_max)
    if frac > cfg.feeder.max_stream_fraction:
        q_ok = q_max * cfg.feeder.max_stream_fraction / frac
        fail(
            f"feed: the rate {q_max * 1e4:.3g} cm^2/s cannot be inserted without overlap "
            f"(falling-stream solid fraction {frac:.2f} > feeder.max_stream_fraction "
            f"{cfg.feeder.max_stream_fraction}); at most {q_ok * 1e4:.3g} cm^2/s with this "
            "feed zone, gap and feeder.insertion_speed"
        )
    if cfg.geometry.height is not None and cfg.geometry.height < cfg.needed_height(sched) * 0.6:
        fail("geometry.height: too low for the heap, the drop height and the run's rise")
    return sched


def load_heap_config(path: str | Path) -> HeapRunConfig:
    """Read, validate and check a heap run config (TOML)."""
    path = Path(path)
    cfg = validate(HeapRunConfig, read_toml(path), source=str(path))
    check_config(cfg, source=str(path), base_dir=path.parent)
    return cfg


def heap_config_from_dict(data: dict, source: str | None = None) -> HeapRunConfig:
    """Validate and check a config given as a dict (as from TOML)."""
    cfg = validate(HeapRunConfig, data, source=source)
    check_config(cfg, source=source)
    return cfg


# --- plausible ranges for a lab heap (warnings, not errors) ---------------------------

#: (name, low, high, SI unit, the unit a slip of the bare number usually meant)
PLAUSIBLE = {
    "width": (0.02, 5.0, "m", "cm"),
    "gap": (1e-3, 0.5, "m", "mm"),
    "diameter": (5e-5, 0.05, "m", "mm"),
    "flux": (1e-7, 1e-2, "m^2/s", "cm^2/s"),
}


_UNIT_NAMES = {"m": "metres", "m^2/s": "square metres per second"}


def _si_text(value: float, unit: str) -> str:
    return f"{value:.4g} {unit}"


def plausibility_warnings(**values: tuple[str, float | None]) -> list[str]:
    """One warning line per value outside the plausible range of a lab heap, with the
    units spelled out. ``values``: ``kind=(key, value in SI)`` with kind one of
    :data:`PLAUSIBLE` (width, gap, diameter, flux), e.g. ``width=("--width", 69.0)``."""
    out = []
    for kind, (key, value) in values.items():
        if value is None or not math.isfinite(value) or value == 0:
            continue
        lo, hi, unit, meant = PLAUSIBLE[kind]
        if lo <= value <= hi:
            continue
        side = "above" if value > hi else "below"
        out.append(
            f"{key} = {_si_text(value, unit)} is {side} the plausible range of a lab heap "
            f"({_si_text(lo, unit)} to {_si_text(hi, unit)}); a bare number is read in "
            f"{unit} ({_UNIT_NAMES[unit]}): write \"{value:.4g} {meant}\" if you meant {meant}")
    return out


def heap_config_warnings(cfg: HeapRunConfig) -> list[str]:
    """:func:`plausibility_warnings` of a heap run config: W, T, d and every feed rate."""
    sched = cfg.schedule() if cfg.feed.kind != "table" else None
    rates = [("feed (largest rate)", sched.max_rate())] if sched is not None else []
    if cfg.preparation.fill_rate is not None:
        rates.append(("preparation.fill_rate", cfg.preparation.fill_rate))
    out = plausibility_warnings(width=("geometry.width", cfg.geometry.width),
                                gap=("geometry.gap", cfg.geometry.gap),
                                diameter=("particles.diameter", cfg.particles.diameter))
    for key, q in rates:
        out += plausibility_warnings(flux=(key, q))
    return out
