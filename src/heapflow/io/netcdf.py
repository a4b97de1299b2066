"""netCDF field files (xarray), written atomically and read with clear errors.

:func:`write_fields` writes CF-1.8 files: ``Conventions = "CF-1.8"``, a ``history`` line
per write (newest first), the provenance of :mod:`heapflow.provenance` (``provenance`` as
JSON, ``heapflow_version``, ``git_commit``), and on the coordinates ``x``, ``x_surface``,
``z`` and ``t`` the attributes ``standard_name``, ``axis`` and ``units`` (m, m, s), without
a ``_FillValue``. CF has no standard names for a laboratory frame; the nearest ones are
used: ``projection_x_coordinate`` (distance from the left wall), ``height`` (above the
floor, ``positive = "up"``) and ``time``. Time is in seconds from the feed change, as a
number (``units = "s"``, not ``seconds since``, so that readers keep it a float).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import DataFileError
from .atomic import atomic_path

CONVENTIONS = "CF-1.8"

#: CF attributes of the coordinates heapflow's field files use.
COORDINATE_ATTRS = {
    "x": {"standard_name": "projection_x_coordinate", "axis": "X", "units": "m"},
    "x_surface": {"standard_name": "projection_x_coordinate", "axis": "X", "units": "m"},
    "z": {"standard_name": "height", "axis": "Z", "units": "m", "positive": "up"},
    "t": {"standard_name": "time", "axis": "T", "units": "s"},
    "t_history": {"standard_name": "time", "units": "s"},
}


def cf_dataset(ds, prov: dict | None = None):
    """A shallow copy of ``ds`` with the CF and provenance attributes (module docstring);
    ``prov``: a :func:`heapflow.provenance.provenance` dict (default: made now)."""
    from ..provenance import netcdf_attrs

    out = ds.copy(deep=False)
    out.attrs = dict(ds.attrs)
    out.attrs.update(netcdf_attrs(prov, previous_history=ds.attrs.get("history")))
    out.attrs["Conventions"] = CONVENTIONS
    for name, attrs in COORDINATE_ATTRS.items():
        if name in out.coords:
            var = out[name].variable.copy(deep=False)
            var.attrs = {**var.attrs, **attrs}
            var.encoding = {**var.encoding, "_FillValue": None}
            out = out.assign_coords({name: var})
    for name in out.coords:  # no coordinate gets a fill value
        out[name].encoding["_FillValue"] = None
    return out


def write_fields(ds, path: str | Path, prov: dict | None = None) -> Path:
    """Write an xarray Dataset to ``path`` as netCDF4 (CF-1.8, with provenance),
    atomically. ``prov``: the provenance dict to record (default: made now)."""
    path = Path(path)
    ds = cf_dataset(ds, prov)
    with atomic_path(path, suffix=".nc.tmp") as tmp:
        ds.to_netcdf(tmp, engine="netcdf4")
    return path


def read_fields(path: str | Path, required: tuple[str, ...] = ()):
    """Open a netCDF field file fully into memory; check required variables exist."""
    import xarray as xr

    path = Path(path)
    if not path.is_file():
        raise DataFileError(f"{path}: file not found")
    try:
        with xr.open_dataset(path, engine="netcdf4") as ds:
            ds = ds.load()
    except Exception as exc:  # netCDF4 raises OSError / RuntimeError variants
        raise DataFileError(f"{path}: not a readable netCDF file ({exc})") from None
    missing = [v for v in required if v not in ds.variables]
    if missing:
        raise DataFileError(f"{path}: missing variable(s) {', '.join(missing)}")
    return ds
