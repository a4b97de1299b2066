"""Unit-aware parsing of quantities.

Everything inside heapflow is SI (m, s, kg, m^2/s for the flux per unit gap q), except
angles, which are carried in degrees because the paper states every slope in degrees.

Configuration files and the CLI accept either a bare number (read in the SI unit of the
quantity, or degrees for angles) or a string with a unit, e.g. ``"11 cm^2/s"``,
``"0.69 m"``, ``"27.9 deg"``, ``"1e-4 s"``. The string is parsed with pint.
"""

from __future__ import annotations

import math
import re
from functools import lru_cache
from typing import Any

from .errors import HeapflowError

#: g (m/s^2): the gravitational acceleration of every scene, feed and fall-time estimate
#: (the paper's heap is on Earth; one value so that the engines and the analysis agree).
STANDARD_GRAVITY = 9.81

#: The unit a bare number is read in, for every kind of quantity heapflow knows.
SI_UNITS: dict[str, str] = {
    "length": "m",
    "time": "s",
    "mass": "kg",
    "density": "kg/m^3",
    "flux": "m^2/s",  # bulk volume flux per unit gap, q
    "velocity": "m/s",
    "acceleration": "m/s^2",
    "diffusivity": "m^2/s",  # the flux-slope constant A
    "angle": "deg",
    "dimensionless": "",
    "frequency": "1/s",
    "stiffness": "N/m",
    "area": "m^2",
    "scale": "m/px",  # pixel size of a camera image: "0.7mm/px", "0.7 mm / pixel", 7e-4
}

_PER_PIXEL = re.compile(r"\s*/\s*(px|pix|pixels?)\s*$", flags=re.IGNORECASE)


@lru_cache(maxsize=1)
def registry():
    """The shared pint UnitRegistry (created lazily: pint takes a while to start)."""
    import pint

    ureg = pint.UnitRegistry()
    return ureg


def parse_quantity(value: Any, kind: str, key: str = "value") -> float:
    """Parse ``value`` as a quantity of the given ``kind`` and return its magnitude in the
    heapflow unit for that kind (SI, degrees for angles).

    ``value`` is a number (taken as already in that unit) or a string such as
    ``"11 cm^2/s"``. ``key`` names the setting in error messages. Kind ``"scale"`` is a
    pixel size (m/px, e.g. ``"0.7mm/px"``) and must be positive.
    """
    if kind not in SI_UNITS:
        raise ValueError(f"unknown quantity kind {kind!r}")
    if kind == "scale":
        return _parse_scale(value, key)
    target = SI_UNITS[kind]
    if isinstance(value, bool):
        raise HeapflowError(f"{key}: expected a {kind} quantity, got a boolean")
    if isinstance(value, int | float):
        return float(value)
    if not isinstance(value, str):
        raise HeapflowError(
            f"{key}: expected a number or a string with a unit, got {type(value).__name__}"
        )
    text = value.strip()
    if not text:
        raise HeapflowError(f"{key}: empty quantity")
    try:
        return float(text)
    except ValueError:
        pass
    import pint

    ureg = registry()
    try:
        q = ureg.Quantity(text.replace("^", "**"))
    except (pint.errors.UndefinedUnitError, pint.errors.DefinitionSyntaxError) as exc:
        raise HeapflowError(f"{key}: cannot parse {value!r} ({exc})") from None
    except Exception as exc:  # pint raises a variety of parser errors
        raise HeapflowError(f"{key}: cannot parse {value!r} ({exc})") from None
    try:
        if target == "":
            out = q.to("dimensionless").magnitude
        else:
            out = q.to(target.replace("^", "**")).magnitude
    except pint.errors.DimensionalityError:
        raise HeapflowError(
            f"{key}: {value!r} is not a {kind} (expected units convertible to "
            f"{target or 'a pure number'})"
        ) from None
    return float(out)


def _parse_scale(value: Any, key: str) -> float:
    text = _PER_PIXEL.sub("", value.strip()) if isinstance(value, str) else value
    out = parse_quantity(text, "length", key=key)
    if not (math.isfinite(out) and out > 0):
        raise HeapflowError(f"{key}: must be a positive length per pixel, got {value!r}")
    return out


def parse_option(value: Any, kind: str, option: str) -> float | None:
    """The value of a command-line option ``option`` (e.g. ``"--width"``) that holds a
    quantity of ``kind`` (see :data:`SI_UNITS`): a bare number in the heapflow unit of the
    kind (SI; degrees for angles; m/px for ``"scale"``) or a string with a unit such as
    ``"5mm"``, ``"0.1 s"``, ``"11 cm^2/s"``, ``"0.7mm/px"``. Returns the magnitude in the
    heapflow unit, or None when ``value`` is None (the option was not given). Raises a
    one-line :class:`~heapflow.errors.HeapflowError` that names the option."""
    if value is None:
        return None
    try:
        return parse_quantity(value, kind, key=option)
    except HeapflowError as exc:
        raise HeapflowError(" ".join(str(exc).split())) from None
