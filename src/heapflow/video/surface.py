"""The free surface in one image: Otsu's threshold plus the first background-to-particle
transition from the top of each pixel column, located to a fraction of a pixel.

Method (paper: "the free surface ... is identified by the sharp transition in the image
intensity between the background and particles"):

1. Intensity histograms (256 levels) of the frame and of vertical strips of columns, from
   every ``hist_step``-th pixel.
2. Otsu's split of each histogram (the level that maximises the between-class variance)
   and its two class means; the threshold level is their midpoint, which is where Otsu's
   optimum lies for separated classes and, unlike the arg-max, is not pushed to one end of
   an empty gap between the classes. Pixels above the level are particles. A strip keeps
   its own level only if it holds both populations (effectiveness eta >= ``eta_min`` and
   its class means straddle the frame's level); otherwise the frame's level is used. This
   follows uneven lighting across the image without being fooled by strips that are all
   background.
3. In each column, the surface is the first row ``r`` such that row ``r - 1`` is background,
   row ``r`` is above the level, and at least a fraction ``fill`` of the ``run_length``
   rows from ``r`` down are above a weak level halfway between the background mean and
   the level (hysteresis: the dark rims and gaps between the grains of the top layer do
   not matter). A flying grain or a speck of noise, followed by background, fails the
   test and is skipped; ``run_length`` should span about three grain diameters. A column
   that is particles from its top row on (the surface is above the region of interest) or
   never reaches particles has no surface (NaN).
4. Sub-pixel position: linear interpolation of the intensity between rows ``r - 1`` and
   ``r`` to the threshold level, the half-intensity point of the edge.

Two implementations of steps 1 and 3 sit side by side: a plain numpy reference
(``*_numpy``) and numba kernels used by :class:`SurfaceFinder`; the tests check they agree.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

LEVELS = 256


# --- Otsu --------------------------------------------------------------------------------


def otsu_threshold(hist):
    """Otsu's threshold of one or many 256-level histograms ``hist (..., 256)``.

    Returns ``(k, eta, mean_low, mean_high)``: the threshold level ``k`` (pixels > k are the
    bright class), the effectiveness ``eta`` = between-class / total variance in [0, 1]
    (0 for an empty or single-valued histogram) and the mean level of each class.
    """
    h = np.asarray(hist, dtype=float)
    levels = np.arange(h.shape[-1], dtype=float)
    total = h.sum(axis=-1, keepdims=True)
    p = h / np.where(total > 0, total, 1.0)
    omega = np.cumsum(p, axis=-1)
    mu = np.cumsum(p * levels, axis=-1)
    mu_t = mu[..., -1:]
    denom = omega * (1.0 - omega)
    ok = denom > 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma_b = np.where(ok, (mu_t * omega - mu) ** 2 / np.where(ok, denom, 1.0), 0.0)
    k = np.argmax(sigma_b, axis=-1)
    sb = np.take_along_axis(sigma_b, k[..., None], axis=-1)[..., 0]
    var_t = (p * (levels - mu_t) ** 2).sum(axis=-1)
    eta = np.where(var_t > 0, sb / np.where(var_t > 0, var_t, 1.0), 0.0)
    w0 = np.take_along_axis(omega, k[..., None], axis=-1)[..., 0]
    m0 = np.take_along_axis(mu, k[..., None], axis=-1)[..., 0]
    mt = mu_t[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        mean_low = np.where(w0 > 0, m0 / np.where(w0 > 0, w0, 1.0), np.nan)
        mean_high = np.where(w0 < 1, (mt - m0) / np.where(w0 < 1, 1.0 - w0, 1.0), np.nan)
    return k, eta, mean_low, mean_high


# --- histograms --------------------------------------------------------------------------


def strip_histograms_numpy(img, strip_width: int, step: int = 1):
    """Histograms ``(n_strips + 1, 256)`` of uint8 ``img (rows, cols)``: one per strip of
    ``strip_width`` columns, the last row the whole image; every ``step``-th pixel."""
    sub = img[::step, ::step]
    cols = np.arange(0, img.shape[1], step) // strip_width
    n_strips = -(-img.shape[1] // strip_width)
    idx = cols[None, :] * LEVELS + sub.astype(np.int64)
    hist = np.bincount(idx.ravel(), minlength=n_strips * LEVELS).reshape(n_strips, LEVELS)
    return np.vstack([hist, hist.sum(axis=0, keepdims=True)])


@numba.njit(cache=True, nogil=True)
def _strip_histograms(img, strip_width, step):
    n_rows, n_cols = img.shape
    n_strips = (n_cols + strip_width - 1) // strip_width
    hist = np.zeros((n_strips + 1, LEVELS), np.int64)
    for r in range(0, n_rows, step):
        row = img[r]
        for s in range(n_strips):
            # the sampled columns c = 0, step, 2 step, ... that fall in strip s
            c0 = ((s * strip_width + step - 1) // step) * step
            c1 = min((s + 1) * strip_width, n_cols)
            h = hist[s]
            for c in range(c0, c1, step):
                h[row[c]] += 1
    for s in range(n_strips):
        for v in range(LEVELS):
            hist[n_strips, v] += hist[s, v]
    return hist


def strip_histograms(img, strip_width: int, step: int = 1):
    """As :func:`strip_histograms_numpy`, compiled."""
    return _strip_histograms(np.ascontiguousarray(img), int(strip_width), int(step))


# --- the first transition ----------------------------------------------------------------


def _need(run_length: int, fill: float) -> int:
    return max(1, int(np.ceil(fill * run_length - 1e-9)))


def first_transition_numpy(img, threshold, run_length: int, weak=None, fill: float = 0.6):
    """Sub-pixel row of the first background-to-particle transition in every column.

    ``img (rows, cols)`` uint8; ``threshold (cols)`` the level per column (particles are
    above it). A transition is a row ``r`` with row ``r - 1`` at or below ``threshold``,
    row ``r`` above it, and at least a fraction ``fill`` of the ``run_length`` rows
    ``r .. r + run_length - 1`` above ``weak (cols)`` (default: ``threshold``): a heap
    underneath, not a flying grain or a speck of noise. Returns float rows (pixel centres
    at integers) interpolated to ``threshold``; NaN where a column has no transition or
    where the rows from the top of the image already pass the test (the surface is above
    the image).
    """
    img = np.asarray(img)
    n_rows, n_cols = img.shape
    thr = np.asarray(threshold, dtype=float)
    weak = thr if weak is None else np.asarray(weak, dtype=float)
    strong = img > thr[None, :]
    held = img > weak[None, :]
    cs = np.vstack([np.zeros((1, n_cols), np.int64), np.cumsum(held, axis=0)])
    r_all = np.arange(n_rows)
    count = cs[np.minimum(r_all + run_length, n_rows)] - cs[r_all]
    ok = count >= _need(run_length, fill)
    out = np.full(n_cols, np.nan)
    if n_rows < 2:
        return out
    top = strong[0] & ok[0]
    cand = ~strong[:-1] & strong[1:] & ok[1:]
    has = cand.any(axis=0) & ~top
    r = np.argmax(cand, axis=0) + 1
    cols = np.nonzero(has)[0]
    r = r[cols]
    lo = img[r - 1, cols].astype(float)
    hi = img[r, cols].astype(float)
    out[cols] = (r - 1) + (thr[cols] - lo) / (hi - lo)
    return out


@numba.njit(cache=True, nogil=True)
def _first_transition(img, threshold, weak, run_length, need):
    """Row by row over all columns (the image's memory order); a candidate transition is
    checked by looking ``run_length`` rows ahead in its column; stops once every column
    is decided."""
    n_rows, n_cols = img.shape
    out = np.full(n_cols, np.nan)
    done = np.zeros(n_cols, np.bool_)
    remaining = n_cols
    for r in range(n_rows):
        if remaining == 0:
            break
        row = img[r]
        for c in range(n_cols):
            if done[c]:
                continue
            v = row[c]
            if v <= threshold[c] or (r > 0 and img[r - 1, c] > threshold[c]):
                continue
            n = 0
            for k in range(r, min(r + run_length, n_rows)):
                if img[k, c] > weak[c]:
                    n += 1
            if n >= need:
                done[c] = True
                remaining -= 1
                if r > 0:
                    lo = float(img[r - 1, c])
                    out[c] = (r - 1) + (threshold[c] - lo) / (float(v) - lo)
    return out


def first_transition(img, threshold, run_length: int, weak=None, fill: float = 0.6):
    """As :func:`first_transition_numpy`, compiled; rows below the lowest surface are not
    read."""
    thr = np.asarray(threshold, dtype=np.float64)
    weak = thr if weak is None else np.asarray(weak, dtype=np.float64)
    return _first_transition(np.ascontiguousarray(img), thr, weak, int(run_length),
                             _need(run_length, fill))


# --- intensity ---------------------------------------------------------------------------


def to_intensity(frame) -> np.ndarray:
    """Intensity (uint8, rows x cols) of a frame: grey frames pass through, RGB(A) frames
    are weighted 0.299 R + 0.587 G + 0.114 B (ITU-R BT.601), 16-bit frames are scaled to
    8 bits, float frames in [0, 1] are scaled by 255."""
    a = np.asarray(frame)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        rgb = a[..., :3]
        if rgb.dtype == np.uint8:
            r, g, b = (rgb[..., i].astype(np.uint16) for i in range(3))
            return ((77 * r + 150 * g + 29 * b + 128) >> 8).astype(np.uint8)
        rgb = rgb.astype(float)
        a = 0.299 * rgb[..., 0] + 0.587 * rgb[..., 1] + 0.114 * rgb[..., 2]
    elif a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim != 2:
        raise ValueError(f"a frame must be 2-D grey or 3-D RGB(A), got shape {a.shape}")
    if a.dtype == np.uint8:
        return a
    if a.dtype == np.uint16:
        return (a >> 8).astype(np.uint8)
    if np.issubdtype(a.dtype, np.floating):
        scale = 255.0 if np.nanmax(a) <= 1.0 else 1.0
        return np.clip(np.rint(a * scale), 0, 255).astype(np.uint8)
    return np.clip(a, 0, 255).astype(np.uint8)


def detect_polarity(img) -> str:
    """``"bright"`` if particles (the bottom of the image) are brighter than the background
    (the top), else ``"dark"``: compares the mean of the top and bottom 10 % of rows."""
    n = max(1, img.shape[0] // 10)
    top = float(np.mean(img[:n]))
    bottom = float(np.mean(img[-n:]))
    return "bright" if bottom >= top else "dark"


# --- the finder --------------------------------------------------------------------------


@dataclass
class SurfaceFinder:
    """Finds the free surface in grey frames (uint8, rows x cols).

    Parameters: ``polarity`` ``"bright"`` (particles brighter than the background, e.g. lit
    glass beads on a dark backdrop), ``"dark"`` (backlit), or ``"auto"`` (decided on the
    first frame by :func:`detect_polarity`); ``strip_width`` columns per local threshold;
    ``run_length`` rows (about three grain diameters) of which a fraction ``fill`` must be
    particles below a transition; ``eta_min`` the least Otsu
    effectiveness for a bimodal histogram; ``hist_step`` pixel stride of the histograms;
    ``min_columns`` the least fraction of columns with a surface for a frame to count.
    """

    polarity: str = "auto"
    strip_width: int = 64
    run_length: int = 8
    fill: float = 0.6
    eta_min: float = 0.75
    hist_step: int = 2
    min_columns: float = 0.1
    _resolved: str | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        if self.polarity not in ("auto", "bright", "dark"):
            raise ValueError(f"polarity must be auto, bright or dark, got {self.polarity!r}")
        if self.run_length < 1 or not 0 < self.fill <= 1:
            raise ValueError("run_length must be >= 1 and fill in (0, 1]")

    def thresholds(self, img) -> tuple[np.ndarray, np.ndarray, float, float] | None:
        """Per-column threshold levels, the weak (hysteresis) levels a quarter of the way
        from the background mean to the particle mean, the frame's level and its Otsu
        effectiveness; None if the frame is not bimodal (no surface can be seen)."""
        n_cols = img.shape[1]
        hist = strip_histograms(img, self.strip_width, self.hist_step)
        _, eta, m_lo, m_hi = otsu_threshold(hist)
        etag = float(eta[-1])
        if not etag >= self.eta_min or not (m_hi[-1] - m_lo[-1]) >= 8.0:
            return None
        level = 0.5 * (m_lo + m_hi)
        lg = float(level[-1])
        etas, lo, hi = eta[:-1], m_lo[:-1], m_hi[:-1]
        with np.errstate(invalid="ignore"):
            local = (etas >= self.eta_min) & (lo < lg) & (hi > lg)
        strip = np.where(local, level[:-1], lg).astype(float)
        strip_lo = np.where(local, lo, m_lo[-1]).astype(float)
        col = np.repeat(strip, self.strip_width)[:n_cols]
        weak = np.repeat(0.5 * (strip + strip_lo), self.strip_width)[:n_cols]
        return col, weak, lg, etag

    def find(self, img) -> np.ndarray | None:
        """Sub-pixel surface row of every column (NaN where none), or None when the frame
        has no detectable surface."""
        img = np.asarray(img)
        if self.polarity == "auto" and self._resolved is None:
            self._resolved = detect_polarity(img)
        pol = self._resolved if self.polarity == "auto" else self.polarity
        if pol == "dark":
            img = 255 - img
        th = self.thresholds(img)
        if th is None:
            return None
        rows = first_transition(img, th[0], self.run_length, weak=th[1], fill=self.fill)
        if np.count_nonzero(np.isfinite(rows)) < self.min_columns * rows.size:
            return None
        return rows
