"""Continuum models of the bounded-heap transition (paper Eqs. 1-6 and two extensions).

* :func:`solve` runs any variant and returns an xarray Dataset with ``q_dev``, ``h_dev``,
  ``flux``, ``x_front``, ``mean_slope`` (the field names of docs/contracts.md);
* :func:`wedge_constant`, :func:`wall_arrival_time`, :func:`front_position`: the wedge
  model (Eqs. 1-2);
* :func:`similarity_flux`, :func:`similarity_surface_deviation`: Eq. 6 and its h~;
* :class:`LinearFluxLaw`, :class:`PolynomialFluxLaw`, :class:`TableFluxLaw`,
  :func:`steady_mean_slope`: the flux-slope law of the nonlinear variant.

See docs/models.md.
"""

from .api import DEFAULT_STEPS, FIG3_TIMES, VARIANTS, Numerics, as_feed, single_step, solve
from .moving_front import (
    front_slope,
    similarity_cumulative_flux,
    similarity_flux,
    similarity_surface_deviation,
)
from .nonlinear import (
    FluxLaw,
    LinearFluxLaw,
    PolynomialFluxLaw,
    TableFluxLaw,
    steady_mean_slope,
)
from .wedge import front_position, wall_arrival_time, wedge_constant, wedge_surface_deviation

__all__ = [
    "DEFAULT_STEPS",
    "FIG3_TIMES",
    "VARIANTS",
    "FluxLaw",
    "LinearFluxLaw",
    "Numerics",
    "PolynomialFluxLaw",
    "TableFluxLaw",
    "as_feed",
    "front_position",
    "front_slope",
    "similarity_cumulative_flux",
    "similarity_flux",
    "similarity_surface_deviation",
    "single_step",
    "solve",
    "steady_mean_slope",
    "wall_arrival_time",
    "wedge_constant",
    "wedge_surface_deviation",
]
