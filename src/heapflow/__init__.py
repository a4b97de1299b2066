"""heapflow: transient granular flow in quasi-2D bounded heaps.

DEM simulation of the bounded heap, measurement of surface, flux and slope fields, and the
continuum models of Xiao, Ottino, Lueptow & Umbanhowar, "Transient response in granular
quasi-2D bounded heap flow" (wedge model, Eq. 2; moving-boundary diffusion model, Eqs. 3-6).
"""

__version__ = "0.1.0"

from .errors import ConfigError, DataFileError, HeapflowError  # noqa: E402

__all__ = ["ConfigError", "DataFileError", "HeapflowError", "__version__"]
