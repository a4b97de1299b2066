"""heapflow.study: the paper's study as one resumable command (``heapflow study``).

Steady flows and every single transition among a set of feed rates, for several seeds,
branched from shared preparations (one prepared heap per rate and seed, continued from its
checkpoint at the feed change), scheduled through Dask (this machine, a running scheduler
or SLURM), and pooled into the flux-slope collapse and a per-transition table against the
moving-front model. See docs/study.md.

    from heapflow.study import load_study, plan_study, run_study
    study = load_study("examples/study_tiny.toml")
    plan = plan_study(study)            # the runs, their order and simulated seconds
    result = run_study(study, "out/tiny", scheduler="local")
"""

from .config import StudyConfig, load_study
from .plan import StudyPlan, plan_study

__all__ = ["StudyConfig", "StudyPlan", "load_study", "plan_study", "run_study"]


def run_study(*args, **kwargs):
    """:func:`heapflow.study.execute.run_study` (imported on use: it needs Dask)."""
    from .execute import run_study as _run

    return _run(*args, **kwargs)
