"""The ``[model]`` config section and the model-run configuration file.

A model-run file has the shared ``[geometry]`` and ``[feed]`` sections of
:mod:`heapflow.config` and a ``[model]`` section::

    [geometry]
    width = "0.69 m"

    [feed]
    kind = "step"
    q1 = "11 cm^2/s"
    q2 = "35 cm^2/s"

    [model]
    variant = "moving-front"       # or "fickian", "nonlinear"
    alpha1 = "27.9 deg"
    alpha_w = "29.7 deg"
    A = "0.028 m^2/s"
    B = "-0.015 m^2/s"
    times = ["0.25 s", 0.75, 2.0, 3.8, 6.5, 9.8]

The nonlinear variant takes ``[model.flux_law]``: ``kind = "linear"`` (A, B; default),
``kind = "polynomial"`` with ``coefficients = [c0, c1, ...]`` (q = sum c_i tan^i alpha,
m^2/s) or ``kind = "table"`` with ``tan_alpha = [...]`` and ``flux = [...]``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from ..config import (
    Angle,
    Diffusivity,
    FeedConfig,
    Flux,
    GeometrySection,
    Length,
    NonNegativeTime,
    PositiveTime,
    Section,
)


class LinearLawConfig(Section):
    """q = A tan(alpha) + B with the section's A and B."""

    kind: Literal["linear"] = "linear"

    def build(self, model: ModelSection):
        from .nonlinear import LinearFluxLaw

        return LinearFluxLaw(model.A, model.B if model.B is not None else 0.0)


class PolynomialLawConfig(Section):
    """q = sum_i coefficients[i] tan^i(alpha) (each coefficient a flux, m^2/s)."""

    kind: Literal["polynomial"]
    coefficients: Annotated[list[Flux], Field(min_length=2)]

    def build(self, model: ModelSection):
        from .nonlinear import PolynomialFluxLaw

        return PolynomialFluxLaw(tuple(self.coefficients))


class TableLawConfig(Section):
    """q interpolated linearly in a table of (tan alpha, q)."""

    kind: Literal["table"]
    tan_alpha: Annotated[list[float], Field(min_length=2)]
    flux: Annotated[list[Flux], Field(min_length=2)]

    def build(self, model: ModelSection):
        from .nonlinear import TableFluxLaw

        return TableFluxLaw(tuple(self.tan_alpha), tuple(self.flux))


FluxLawConfig = Annotated[
    LinearLawConfig | PolynomialLawConfig | TableLawConfig, Field(discriminator="kind")
]


class ModelSection(Section):
    """Constants and numerics of the continuum models (SI; angles in degrees)."""

    variant: Literal["moving-front", "fickian", "nonlinear"] = "moving-front"
    A: Annotated[Diffusivity, Field(gt=0)] | None = None
    """A of q = -A dh/dx + B (m^2/s), > 0."""
    B: Flux | None = None
    """B of q = -A dh/dx + B (m^2/s)."""
    alpha1: Angle | None = None
    """alpha_1, mean surface angle in the q1 steady state (degrees)."""
    alpha_w: Angle | None = None
    """alpha_w, the wedge angle (degrees)."""
    times: Annotated[list[NonNegativeTime], Field(min_length=1)] = [
        0.25, 0.75, 2.0, 3.8, 6.5, 9.8]
    """Output times (s, >= 0, increasing)."""
    nx: Annotated[int, Field(ge=4)] = 138
    """Number of output bins on [0, W] (138 = 5 mm bins on the paper's 0.69 m heap)."""
    slope_fit: Literal["full", "beyond-feed-zone"] = "full"
    """Fit the mean slope over the whole heap or only beyond the feed zone."""
    front_threshold: Annotated[Length, Field(gt=0)] = 1e-3
    """|h~| that marks the front where the model has none (m; the paper's d/2)."""
    dt_max: PositiveTime | None = None
    """Largest Crank-Nicolson step (s); None: the variant's default."""
    dt_first: PositiveTime | None = None
    """First Crank-Nicolson step (s); None: the variant's default."""
    growth: Annotated[float, Field(gt=0, le=1)] | None = None
    """Step growth factor minus one; None: the variant's default."""
    rtol: Annotated[float, Field(gt=0, lt=1e-2)] = 1e-7
    allow_negative_flux: bool = False
    flux_law: FluxLawConfig = LinearLawConfig()


class ModelRunConfig(Section):
    """A whole ``heapflow model`` configuration file."""

    geometry: GeometrySection = GeometrySection()
    feed: FeedConfig
    model: ModelSection = ModelSection()


def run_config(cfg: ModelRunConfig, base_dir: Path | None = None):
    """Run the model a validated :class:`ModelRunConfig` describes; returns the Dataset."""
    import json

    from ..config import to_toml_dict
    from .api import Numerics, solve

    m = cfg.model
    law = None
    if m.variant == "nonlinear":
        if m.flux_law.kind == "linear" and (m.A is None or m.B is None):
            from ..errors import ConfigError

            raise ConfigError("model.B: the nonlinear variant with a linear law needs A and B")
        law = m.flux_law.build(m)
    return solve(
        m.variant,
        width=cfg.geometry.width,
        feed=cfg.feed.build(base_dir),
        A=m.A,
        B=m.B,
        times=m.times,
        alpha1=m.alpha1,
        alpha_w=m.alpha_w,
        nx=m.nx,
        flux_law=law,
        feed_zone_width=cfg.geometry.feed_zone_width,
        slope_fit=m.slope_fit,
        numerics=Numerics(front_threshold=m.front_threshold, dt_max=m.dt_max,
                          dt_first=m.dt_first, growth=m.growth, rtol=m.rtol),
        allow_negative_flux=m.allow_negative_flux,
        feed_description=json.dumps(to_toml_dict(cfg.feed)),
    )
