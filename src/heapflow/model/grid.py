"""The spatial grid shared by the models, and the raw result a model run hands to
:mod:`heapflow.model.output`.

The output lives on ``nx`` equal bins of width dx = W / nx (like the measured fields, which
are bin averages). The solvers work on the 2 nx + 1 nodes y_k = k dx / 2: the even nodes are
bin edges, the odd nodes bin centres. So q~ at a bin centre is a solver value, and the bin
mean of h~ is a difference of the cumulative flux at the two edges (exact conservation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Grid:
    """``width`` W (m) split into ``nx`` bins."""

    width: float
    nx: int

    @property
    def bin_width(self) -> float:
        """dx = W / nx (m)."""
        return self.width / self.nx

    @property
    def node_spacing(self) -> float:
        """Solver node spacing dx / 2 (m)."""
        return self.width / (2 * self.nx)

    @property
    def nodes(self) -> np.ndarray:
        """Solver nodes y_k, k = 0 .. 2 nx (m)."""
        return np.linspace(0.0, self.width, 2 * self.nx + 1)

    @property
    def centres(self) -> np.ndarray:
        """Bin centres, the output coordinate x (m)."""
        return self.nodes[1::2]

    @property
    def edges(self) -> np.ndarray:
        """Bin edges (m)."""
        return self.nodes[0::2]

    def bin_means_from_cum(self, cum: np.ndarray) -> np.ndarray:
        """Bin means of h~ from the cumulative flux Q at the nodes (last axis): Eq. 4
        integrated over each bin, h~ = (Q(left edge) - Q(right edge)) / dx (m)."""
        edge = cum[..., 0::2]
        return (edge[..., :-1] - edge[..., 1:]) / self.bin_width

    def centre_values(self, q: np.ndarray) -> np.ndarray:
        """Node values at the bin centres (last axis)."""
        return q[..., 1::2]


@dataclass
class TransitionResult:
    """Raw model output: q~ (m^2/s) and Q (m^2) at the nodes for each requested time
    (``q``, ``cum``: shape (nt, 2 nx + 1)); Q on a finer time history; the front position
    if the model defines one (m), else None (then it is measured from h~)."""

    q: np.ndarray
    cum: np.ndarray
    history_t: np.ndarray
    history_cum: np.ndarray
    x_front: np.ndarray | None
    history_x_front: np.ndarray | None
