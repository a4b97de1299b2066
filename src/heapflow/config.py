"""Validated configuration: quantity types with units, the shared sections, TOML loading.

A heapflow configuration is one TOML file. Sections:

``[geometry]``  the bounded heap: width W, gap T, feed-zone width (shared by everything)
``[feed]``      the feed schedule q(t) (shared by the models and the DEM)
``[model]``     continuum-model constants (A, B, angles, output times)
further sections (particles, contact, preparation, sampling, run) belong to the DEM scene
and are declared by :mod:`heapflow.heap.config`.

Quantities accept a bare number in the SI unit of the quantity (degrees for angles) or a
string with a unit: ``width = "0.69 m"``, ``q1 = "11 cm^2/s"``, ``alpha1 = "27.9 deg"``.
Unknown keys are errors; an error names the key (``feed.q2``) and what is wrong.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

from .errors import ConfigError, HeapflowError
from .units import parse_quantity


def _quantity(kind: str):
    def validate(value: Any) -> float:
        try:
            v = parse_quantity(value, kind, key=kind)
        except HeapflowError as exc:
            # pydantic adds the key path; keep only the reason
            msg = str(exc)
            if msg.startswith(kind + ": "):
                msg = msg[len(kind) + 2 :]
            raise ValueError(msg) from None
        if not math.isfinite(v):
            raise ValueError(f"must be a finite {kind}, got {v}")
        return v

    return BeforeValidator(validate)


Length = Annotated[float, _quantity("length")]
Time = Annotated[float, _quantity("time")]
Mass = Annotated[float, _quantity("mass")]
Density = Annotated[float, _quantity("density")]
Flux = Annotated[float, _quantity("flux")]
Velocity = Annotated[float, _quantity("velocity")]
Acceleration = Annotated[float, _quantity("acceleration")]
Diffusivity = Annotated[float, _quantity("diffusivity")]
Angle = Annotated[float, _quantity("angle")]  # degrees
Dimensionless = Annotated[float, _quantity("dimensionless")]

PositiveLength = Annotated[Length, Field(gt=0)]
PositiveTime = Annotated[Time, Field(gt=0)]
NonNegativeTime = Annotated[Time, Field(ge=0)]
NonNegativeFlux = Annotated[Flux, Field(ge=0)]


class Section(BaseModel):
    """Base of every config section: unknown keys are errors, values re-validated on
    assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)


class GeometrySection(Section):
    """The quasi-2D bounded heap (paper defaults: W = 0.69 m, T = 12 mm)."""

    width: PositiveLength = 0.69
    """W, heap width from the left wall to the endwall (m)."""
    gap: PositiveLength = 0.012
    """T, gap between the front and back walls (m)."""
    feed_zone_width: Annotated[Length, Field(ge=0)] = 0.03
    """Width of the feed zone next to the left wall, x in [0, feed_zone_width] (m)."""
    height: PositiveLength | None = None
    """Height of the box (m); None: tall enough for the run."""

    def model_post_init(self, __context):
        if self.feed_zone_width >= self.width:
            raise ValueError("geometry.feed_zone_width: must be smaller than geometry.width")


# --- feed schedules -------------------------------------------------------------------


class ConstantFeedConfig(Section):
    kind: Literal["constant"] = "constant"
    rate: NonNegativeFlux

    def build(self, base_dir: Path | None = None):
        from .feed import constant_feed

        return constant_feed(self.rate)


class StepFeedConfig(Section):
    """q1 until t_change, a linear ramp of duration ``ramp``, then q2."""

    kind: Literal["step"] = "step"
    q1: NonNegativeFlux
    q2: NonNegativeFlux
    t_change: Time = 0.0
    ramp: NonNegativeTime = 0.0

    def build(self, base_dir: Path | None = None):
        from .feed import step_feed

        return step_feed(self.q1, self.q2, self.t_change, self.ramp)


class PiecewiseFeedConfig(Section):
    """rates[i] from times[i] to times[i+1] (ramp of ``ramp`` s at each change)."""

    kind: Literal["piecewise"] = "piecewise"
    times: list[Time]
    rates: list[NonNegativeFlux]
    ramp: NonNegativeTime = 0.0

    def build(self, base_dir: Path | None = None):
        from .feed import piecewise_constant_feed

        return piecewise_constant_feed(self.times, self.rates, self.ramp)


class PeriodicFeedConfig(Section):
    """Alternation: rate_a for duty*period, then rate_b; rate_b before t_start."""

    kind: Literal["periodic"] = "periodic"
    rate_a: NonNegativeFlux
    rate_b: NonNegativeFlux
    period: PositiveTime
    duty: Annotated[float, Field(gt=0, lt=1)] = 0.5
    t_start: Time = 0.0
    ramp: NonNegativeTime = 0.0

    def build(self, base_dir: Path | None = None):
        from .feed import PeriodicFeed

        return PeriodicFeed(
            self.rate_a, self.rate_b, self.period, self.duty, self.t_start, self.ramp
        )


class TableFeedConfig(Section):
    """A CSV table of (time, rate); relative paths are relative to the config file."""

    kind: Literal["table"] = "table"
    file: str
    time_unit: str = "s"
    rate_unit: str = "m^2/s"
    interpolation: Literal["linear", "previous"] = "linear"
    ramp: NonNegativeTime = 0.0

    def build(self, base_dir: Path | None = None):
        from .feed import feed_from_csv

        path = Path(self.file)
        if base_dir is not None and not path.is_absolute():
            path = base_dir / path
        return feed_from_csv(path, self.time_unit, self.rate_unit, self.interpolation, self.ramp)


FeedConfig = Annotated[
    ConstantFeedConfig
    | StepFeedConfig
    | PiecewiseFeedConfig
    | PeriodicFeedConfig
    | TableFeedConfig,
    Field(discriminator="kind"),
]


# --- loading --------------------------------------------------------------------------


_FEED_KINDS = {"constant", "step", "piecewise", "periodic", "table"}


def _known_keys(model_cls: type[BaseModel] | None, parts: list[str], data: dict | None
                ) -> list[str]:
    """The keys a section at ``parts[:-1]`` accepts (for "did you mean")."""
    if model_cls is None:
        return []
    cls: Any = model_cls
    node: Any = data
    for p in parts[:-1]:
        field = getattr(cls, "model_fields", {}).get(p)
        if field is None:
            return []
        node = node.get(p) if isinstance(node, dict) else None
        ann = field.annotation
        candidates = [a for a in _flatten_union(ann) if isinstance(a, type)
                      and issubclass(a, BaseModel)]
        if not candidates:
            return []
        kind = node.get("kind") if isinstance(node, dict) else None
        cls = next((c for c in candidates
                    if kind is not None and c.model_fields.get("kind") is not None
                    and c.model_fields["kind"].default == kind), candidates[0])
    return list(getattr(cls, "model_fields", {}))


def _flatten_union(ann) -> list:
    import typing

    args = typing.get_args(ann)
    if typing.get_origin(ann) is Annotated:
        return _flatten_union(args[0])
    if args and typing.get_origin(ann) not in (list, dict, tuple):
        out = []
        for a in args:
            out += _flatten_union(a)
        return out
    return [ann]


def did_you_mean(key: str, known: list[str]) -> str:
    """" (did you mean 'q1'?)" for the closest known key, or ""."""
    import difflib

    def norm(k: str) -> str:
        return k.lower().replace("_", "").replace("-", "")

    by_norm = {norm(k): k for k in known}
    if norm(key) in by_norm:
        return f" (did you mean {by_norm[norm(key)]!r}?)"
    close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def format_validation_error(exc: ValidationError, source: str | None = None,
                            model_cls: type[BaseModel] | None = None,
                            data: dict | None = None) -> str:
    """One line naming the first bad key and what is wrong with it. Unknown keys come
    first (a mistyped key also makes the key it was meant to be "missing"), with the
    closest known key when ``model_cls`` is given."""
    import difflib

    errors = exc.errors()
    errors = sorted(errors, key=lambda e: e.get("type") != "extra_forbidden")
    err = errors[0]
    missing = [e for e in errors if e.get("type") == "missing"]
    unknown = [str(e.get("loc", ("",))[-1]) for e in errors
               if e.get("type") == "extra_forbidden"]
    if missing and unknown and not difflib.get_close_matches(
            str(missing[0].get("loc", ("",))[-1]), unknown, n=1, cutoff=0.6):
        # not a mistyped key: the keys of another kind (a step feed's q1, q2 under
        # kind = "table"); what this kind needs comes first
        err = missing[0]
    # drop discriminator tags pydantic inserts into the path (e.g. feed.step.q1)
    parts = [str(p) for p in err.get("loc", ())]
    parts = [p for i, p in enumerate(parts) if not (i > 0 and p in _FEED_KINDS)]
    loc = ".".join(parts) or "(top level)"
    msg = err.get("msg", "invalid")
    etype = err.get("type", "")
    if etype == "extra_forbidden":
        msg = "unknown key" + did_you_mean(parts[-1], _known_keys(model_cls, parts, data))
    elif etype == "missing":
        msg = "missing required key"
    elif msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    prefix = f"{source}: " if source else ""
    extra = ""
    if err is not errors[0] and etype == "missing":
        kind = _given_kind(data, parts)
        extra = (f"{f' for kind = {kind!r}' if kind else ''} ({', '.join(unknown[:3])}"
                 f"{' ...' if len(unknown) > 3 else ''}: not keys of this kind)")
    elif len(errors) > 1:
        extra = f" (and {len(errors) - 1} more)"
    return f"{prefix}{loc}: {msg}{extra}"


def _given_kind(data, parts) -> str | None:
    """The ``kind`` given in the section of ``data`` that holds the key at ``parts``."""
    node = data
    for p in parts[:-1]:
        if not isinstance(node, dict) or p not in node:
            return None
        node = node[p]
    return node.get("kind") if isinstance(node, dict) else None


def read_toml(path: str | Path) -> dict:
    """Read a TOML file; a missing or malformed file is a one-line ConfigError."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file") from None
    except RecursionError:
        raise ConfigError(f"{path}: nested too deeply to read (arrays or tables inside "
                          "each other hundreds of levels deep)") from None


def validate(model_cls: type[BaseModel], data: dict, source: str | None = None):
    """Validate ``data`` against ``model_cls``; errors become one-line ConfigErrors."""
    try:
        return model_cls.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, source, model_cls, data)) from None


def load(model_cls: type[BaseModel], path: str | Path):
    """Read and validate a TOML config file."""
    return validate(model_cls, read_toml(path), source=str(path))


def to_toml_dict(model: BaseModel) -> dict:
    """The resolved configuration (defaults filled in, SI values) as a TOML-ready dict."""

    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if x is not None}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return clean(model.model_dump(mode="json"))


def write_toml(model: BaseModel, path: str | Path, header: str | None = None) -> None:
    """Write the resolved config atomically (temporary name, then rename)."""
    import tomli_w

    from .io.atomic import atomic_write_bytes

    text = tomli_w.dumps(to_toml_dict(model))
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + text
    atomic_write_bytes(Path(path), text.encode())
