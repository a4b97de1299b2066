"""netCDF field files (xarray), written atomically and read with clear errors."""

from __future__ import annotations

from pathlib import Path

from ..errors import DataFileError
from .atomic import atomic_path


def write_fields(ds, path: str | Path) -> Path:
    """Write an xarray Dataset to ``path`` as netCDF4, atomically."""
    path = Path(path)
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
