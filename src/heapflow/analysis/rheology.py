"""The stress of the coarse-grained fields and the mu(I) rheology of the flowing layer.

From the CG fields (:mod:`heapflow.analysis.cg`) with the contact stress, per node:

    sigma_ab  = sigma^k_ab + sigma^c_ab                     stress_xx, stress_zz, stress_xz
                (sigma_xz: the symmetric part (sigma^c_xz + sigma^c_zx)/2 + sigma^k_xz)
    p         = (sigma_xx + sigma_zz) / 2                   pressure
    tau       = sqrt(((sigma_xx - sigma_zz)/2)^2 + sigma_xz^2)   shear_stress
    mu        = tau / p                                      friction_coefficient
    gamma_dot = 2 sqrt(((du/dx - dw/dz)/2)^2 + ((du/dz + dw/dx)/2)^2)   shear_rate
    I         = gamma_dot d / sqrt(p / rho_p)               inertial_number

all compression positive, in the x-z plane of the heap: the in-plane invariants, because
the wall contacts that carry sigma_yy are not in the contact list (docs/measurement.md).
For simple shear u(z) gamma_dot = |du/dz|; tau and p are invariant under rotation, so they
are the shear stress on and the pressure normal to the planes of maximum shear whatever
the slope. The velocity gradients are centred differences on the nodes (one-sided at the
grid's edges).

:func:`flowing_layer_points` picks the nodes of the flowing layer where the rheology is
measured; :func:`fit_mu_of_i` fits Jop, Forterre & Pouliquen's (Nature 441, 2006) law
mu(I) = mu_s + (mu_2 - mu_s) / (1 + I_0 / I) to them (scipy's ``curve_fit``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import HeapflowError
from ..units import STANDARD_GRAVITY as G

#: Jop et al. (2006) for glass beads: mu_s = tan 20.9 deg, mu_2 = tan 32.76 deg, I_0.
JOP_GLASS = {"mu_s": math.tan(math.radians(20.9)), "mu_2": math.tan(math.radians(32.76)),
             "I_0": 0.279}

STRESS_FIELDS = {
    "stress_xx": ("Pa", "stress sigma_xx = kinetic + contact (compression positive)"),
    "stress_zz": ("Pa", "stress sigma_zz = kinetic + contact (compression positive)"),
    "stress_xz": ("Pa", "shear stress sigma_xz = kinetic + symmetric contact part"),
    "pressure": ("Pa", "in-plane pressure p = (sigma_xx + sigma_zz) / 2"),
    "shear_stress": ("Pa", "in-plane shear stress tau = sqrt(((sxx - szz)/2)^2 + sxz^2)"),
    "friction_coefficient": ("1", "effective friction mu = tau / p"),
    "shear_rate": ("s-1", "in-plane shear rate gamma_dot (deviatoric strain rate x 2)"),
    "inertial_number": ("1", "inertial number I = gamma_dot d / sqrt(p / rho_p)"),
}


def shear_rate(u, w, x, z) -> np.ndarray:
    """gamma_dot (1/s) of velocity fields ``u``, ``w`` (..., nx, nz) on nodes ``x``, ``z``
    (m): twice the magnitude of the in-plane deviatoric strain rate."""
    u, w = np.asarray(u, float), np.asarray(w, float)
    if u.shape[-2] < 2 or u.shape[-1] < 2:
        return np.full(u.shape, np.nan)
    du_dx, du_dz = np.gradient(u, x, z, axis=(-2, -1))
    dw_dx, dw_dz = np.gradient(w, x, z, axis=(-2, -1))
    return 2.0 * np.hypot(0.5 * (du_dx - dw_dz), 0.5 * (du_dz + dw_dx))


def stress_fields(ds, diameter: float, density: float) -> None:
    """Add the variables of the module docstring to a CG fields Dataset that has the
    contact stress (``contact_stress_xx`` ...); ``diameter`` d (m) and the material
    ``density`` rho_p (kg/m^3) of I. Where the contact stress is NaN so are they."""
    if "contact_stress_xx" not in ds:
        raise HeapflowError("stress: the fields hold no contact stress (frames without "
                            "contact forces)")
    dims = ds["contact_stress_xx"].dims
    g = {k: ds[k].values for k in ("kinetic_stress_xx", "kinetic_stress_zz",
                                   "kinetic_stress_xz", "contact_stress_xx",
                                   "contact_stress_zz", "contact_stress_xz",
                                   "contact_stress_zx")}
    sxx = g["kinetic_stress_xx"] + g["contact_stress_xx"]
    szz = g["kinetic_stress_zz"] + g["contact_stress_zz"]
    sxz = g["kinetic_stress_xz"] + 0.5 * (g["contact_stress_xz"] + g["contact_stress_zx"])
    p = 0.5 * (sxx + szz)
    tau = np.hypot(0.5 * (sxx - szz), sxz)
    rate = shear_rate(ds["velocity_x"].values, ds["velocity_z"].values, ds["x"].values,
                      ds["z"].values)
    with np.errstate(invalid="ignore", divide="ignore"):
        mu = np.where(p > 0, tau / p, np.nan)
        inertial = np.where(p > 0, rate * diameter / np.sqrt(np.abs(p) / density), np.nan)
    for name, val in (("stress_xx", sxx), ("stress_zz", szz), ("stress_xz", sxz),
                      ("pressure", p), ("shear_stress", tau), ("friction_coefficient", mu),
                      ("shear_rate", rate), ("inertial_number", inertial)):
        ds[name] = (dims, val)
        unit, long = STRESS_FIELDS[name]
        ds[name].attrs.update(units=unit, long_name=long)
    ds.attrs["inertial_number_diameter"] = float(diameter)


def overburden(ds) -> np.ndarray:
    """g times the CG mass above each node per unit area, g int_z^top rho dz' (Pa): the
    vertical stress sigma_zz would carry with no support from the side walls (exact for a
    layer uniform in x; the heap's slope changes it only where the surface curves)."""
    rho = np.nan_to_num(ds["density"].values, nan=0.0)
    z = ds["z"].values
    dz = np.diff(z, prepend=z[0] - (z[1] - z[0] if z.size > 1 else 0.0))
    mass = rho * dz  # node cells: the density times each node's share of z
    above = np.cumsum(mass[..., ::-1], axis=-1)[..., ::-1] - 0.5 * mass
    return G * above



@dataclass
class RheologyPoints:
    """The flowing layer's nodes: ``I``, ``mu``, ``pressure`` (Pa), ``depth`` below the
    surface (m), ``x`` (m), ``t`` (s), and what selected them."""

    I: np.ndarray  # noqa: E741 (the paper's symbol)
    mu: np.ndarray
    pressure: np.ndarray
    depth: np.ndarray
    x: np.ndarray
    t: np.ndarray
    selection: str
    #: sigma_zz over the overburden g int rho dz (:func:`overburden`): the share of the
    #: weight above that the contacts carry (the side walls hold the rest)
    load_share: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.I.size)


def flowing_layer_points(ds, x_min: float | None = None, min_depth: float | None = None,
                         i_range=(1e-3, 1.0), t_range=None) -> RheologyPoints:
    """Nodes inside the flowing layer: deeper than ``min_depth`` below the surface (default
    the kernel cutoff, where the kernel no longer reaches above the surface), above the
    flowing-layer depth delta(x, t), beyond ``x_min`` (default the impact zone, else the
    feed zone), with I in ``i_range`` and finite mu; ``t_range`` (s) limits the times."""
    for need in ("inertial_number", "friction_coefficient", "surface_height",
                 "flowing_layer_depth"):
        if need not in ds:
            raise HeapflowError(f"mu(I): the fields have no {need} (heapflow analyze --cg "
                                "on a run whose frames carry contact forces)")
    cutoff = float(ds.attrs.get("cg_cutoff", 0.0))
    min_depth = cutoff if min_depth is None else float(min_depth)
    if x_min is None:
        x_min = float(ds.attrs.get("fit_x_min", ds.attrs.get("feed_zone_width", 0.0)))
    t, x, z = ds["t"].values, ds["x"].values, ds["z"].values
    h = ds["surface_height"].values[:, :, None]
    delta = ds["flowing_layer_depth"].values[:, :, None]
    depth = h - z[None, None, :]
    I, mu = ds["inertial_number"].values, ds["friction_coefficient"].values  # noqa: E741
    keep = (np.isfinite(I) & np.isfinite(mu) & (depth >= min_depth) & (depth <= delta)
            & (I >= i_range[0]) & (I <= i_range[1]) & (x[None, :, None] >= x_min))
    if t_range is not None:
        keep &= ((t >= t_range[0]) & (t <= t_range[1]))[:, None, None]
    T, X, _ = np.meshgrid(t, x, z, indexing="ij")
    sel = (f"depth {min_depth * 1e3:.1f} mm .. delta below the surface, x >= "
           f"{x_min * 1e2:.1f} cm, {i_range[0]:g} <= I <= {i_range[1]:g}")
    with np.errstate(invalid="ignore", divide="ignore"):
        share = ds["stress_zz"].values / overburden(ds)
    return RheologyPoints(I[keep], mu[keep], ds["pressure"].values[keep], depth[keep],
                          X[keep], T[keep], sel, share[keep])


@dataclass
class MuOfIFit:
    """mu(I) = mu_s + (mu_2 - mu_s) / (1 + I_0 / I) fitted to ``n`` points, with standard
    errors; ``rms`` the residual's rms."""

    mu_s: float
    mu_2: float
    I_0: float
    errors: dict
    rms: float
    n: int

    @property
    def constrained(self) -> bool:
        """Whether the data pin mu_2 and I_0 down (standard errors below their values):
        not when every I is far below I_0, where the law is mu_s + a linear rise."""
        return bool(self.errors["mu_2"] < self.mu_2 and self.errors["I_0"] < self.I_0)

    def __call__(self, I):  # noqa: E741
        return mu_of_i(np.asarray(I, float), self.mu_s, self.mu_2, self.I_0)

    def as_dict(self) -> dict:
        return {"mu_s": self.mu_s, "mu_2": self.mu_2, "I_0": self.I_0,
                "errors": dict(self.errors), "rms": self.rms, "n_points": self.n,
                "constrained": self.constrained}


def mu_of_i(I, mu_s, mu_2, I_0):  # noqa: E741
    """Jop et al. (2006): mu_s + (mu_2 - mu_s) / (1 + I_0 / I)."""
    return mu_s + (mu_2 - mu_s) / (1.0 + I_0 / I)


def fit_mu_of_i(points: RheologyPoints, min_points: int = 20) -> MuOfIFit:
    """Least-squares fit of :func:`mu_of_i` (scipy ``curve_fit``, bounded: 0 <= mu_s <=
    mu_2 <= 3, 1e-4 <= I_0 <= 10), started from Jop et al.'s glass values."""
    from scipy.optimize import curve_fit

    if points.n < min_points:
        raise HeapflowError(f"mu(I): {points.n} flowing-layer points, at least {min_points} "
                            "needed (more frames, a wider window, or a smaller kernel)")
    import warnings

    from scipy.optimize import OptimizeWarning

    p0 = [JOP_GLASS["mu_s"], JOP_GLASS["mu_2"], JOP_GLASS["I_0"]]
    try:
        with warnings.catch_warnings():  # an unresolved covariance is said by the errors
            warnings.simplefilter("ignore", OptimizeWarning)
            popt, pcov = curve_fit(mu_of_i, points.I, points.mu, p0=p0,
                                   bounds=([0.0, 0.0, 1e-4], [3.0, 3.0, 10.0]))
    except (RuntimeError, ValueError) as exc:
        raise HeapflowError(f"mu(I): the fit did not converge ({exc})") from None
    err = np.sqrt(np.clip(np.nan_to_num(np.diag(pcov), nan=np.inf), 0.0, np.inf))
    res = points.mu - mu_of_i(points.I, *popt)
    return MuOfIFit(float(popt[0]), float(popt[1]), float(popt[2]),
                    {"mu_s": float(err[0]), "mu_2": float(err[1]), "I_0": float(err[2])},
                    float(np.sqrt(np.mean(res**2))), points.n)
