"""STUDY.toml: the study's schema (validated like every heapflow config).

::

    [study]
    base = "heap_paper.toml"     # a heap run config (path relative to this file), or [base]
    rates = ["11 cm^2/s", "35 cm^2/s", "69 cm^2/s"]
    transitions = "all"          # every ordered pair of rates, or [["11 cm^2/s", "35 cm^2/s"], ...]
    steady = true                # the steady continuation at every rate too
    seeds = 5                    # seeds first_seed, first_seed + 1, ... (or a list)
    first_seed = 1
    duration = "10 s"            # after the change (default: the base's run.duration)
    steady_duration = "10 s"     # of the steady continuations (default: duration)
    ramp = "0.2 s"               # of every change (default: the base's step feed's ramp)

    [analysis]                   # per run, per transition and pooled (heapflow analyze/fit)
    window = "0.05 s"
    surface = "packing"
    method = "deming"
    confidence = 0.95

    [resources]                  # per run: what a worker (or a SLURM job) is given
    threads = 1
    memory = "4 GB"
    walltime = "24:00:00"

Quantities take units as everywhere else; unknown keys are one-line errors naming the key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator

from ..config import (
    Flux,
    NonNegativeTime,
    PositiveTime,
    Section,
    read_toml,
    validate,
)
from ..errors import ConfigError


class StudySection(Section):
    """What to run: the base heap, the feed rates, the transitions, the seeds."""

    base: str | None = None
    """Path of the base heap run config (relative to STUDY.toml), or None with [base]."""
    rates: Annotated[list[Annotated[Flux, Field(gt=0)]], Field(min_length=1)]
    """The feed rates q (m^2/s)."""
    transitions: Literal["all", "none"] | list[Annotated[list[Flux], Field(min_length=2,
                                                                        max_length=2)]] = "all"
    """"all" (every ordered pair of different rates), "none", or a list of [q1, q2]."""
    steady: bool = True
    """Also continue every prepared heap at its own rate (the steady flows)."""
    seeds: Annotated[int, Field(ge=1)] | list[Annotated[int, Field(ge=0)]] = 1
    """How many seeds (first_seed, first_seed + 1, ...), or the list of seeds."""
    first_seed: Annotated[int, Field(ge=0)] = 1
    duration: PositiveTime | None = None
    """Simulated time after the change of every transition (s); None: the base's."""
    steady_duration: PositiveTime | None = None
    """Simulated time of every steady continuation (s); None: ``duration``."""
    ramp: NonNegativeTime | None = None
    """Duration of every feed change (s); None: the base's step feed's ramp, else 0.2 s."""

    @field_validator("seeds")
    @classmethod
    def _distinct(cls, v):
        if isinstance(v, list) and len(set(v)) != len(v):
            raise ValueError("the seeds must be distinct")
        return v


class AnalysisSection(Section):
    """Options of ``heapflow analyze`` and ``heapflow fit`` for every run and ensemble."""

    window: PositiveTime = 0.05
    surface: Literal["packing", "optical"] = "packing"
    rates: Literal["bulk", "nominal"] = "bulk"
    method: Literal["deming", "ols_q_on_slope", "ols_slope_on_q"] = "deming"
    confidence: Annotated[float, Field(gt=0, lt=1)] = 0.95
    ci: Literal["formal", "bootstrap"] = "formal"


class ResourcesSection(Section):
    """What one run is given: threads (the engine's), memory and wall time of a cluster
    job, the SLURM/PBS partition, account and extra directives, the engine."""

    threads: Annotated[int, Field(ge=1)] = 1
    memory: str = "4 GB"
    walltime: str = "24:00:00"
    partition: str | None = None
    account: str | None = None
    job_extra: list[str] = []
    engine: Literal["heapflow"] = "heapflow"


class StudyConfig(Section):
    """One STUDY.toml. ``base`` (inline) is a heap run config (heapflow simulate's)."""

    study: StudySection
    base: dict[str, Any] | None = None
    analysis: AnalysisSection = AnalysisSection()
    resources: ResourcesSection = ResourcesSection()
    #: the file's folder (relative paths) and name; set by :func:`load_study`
    source: str | None = None

    def seed_list(self) -> list[int]:
        s = self.study.seeds
        return list(s) if isinstance(s, list) else [self.study.first_seed + k
                                                     for k in range(s)]

    def base_config(self) -> tuple[dict, str]:
        """The base heap config (a dict as from TOML) and where it came from."""
        st = self.study
        if (st.base is None) == (self.base is None):
            raise ConfigError(f"{self.source or 'STUDY.toml'}: study.base: give either a "
                              "path (study.base) or an inline [base] table")
        if self.base is not None:
            return dict(self.base), f"{self.source}: [base]"
        path = Path(st.base)
        if not path.is_absolute() and self.source is not None:
            path = Path(self.source).parent / path
        data = read_toml(path)
        data.pop("model", None)
        if data.get("feed", {}).get("kind", "step") == "table":
            f = Path(data["feed"]["file"])
            if not f.is_absolute():
                data["feed"]["file"] = str((path.parent / f).resolve())
        return data, str(path)


def load_study(path: str | Path) -> StudyConfig:
    """Read and validate STUDY.toml (one-line errors naming the key and the file)."""
    path = Path(path)
    data = read_toml(path)
    cfg = validate(StudyConfig, {**data, "source": str(path)}, source=str(path))
    if "source" in data:
        raise ConfigError(f"{path}: source: unknown key")
    return cfg
