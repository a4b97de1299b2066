"""The library's end-to-end workflows: what each ``heapflow`` command does, callable from
Python (the commands only parse their options, call one of these and print).

    from heapflow.workflows import run_demo, measure_runs, fit_fields, make_figures_from

    fit = run_demo(None, "runs/demo")                  # DEM, fields, fits, model, figures
    ds = measure_runs(["runs/a"], "a.nc", window=0.05)  # heapflow analyze
    fit = fit_fields("a.nc", model="auto")              # heapflow fit

Every quantity is SI (m, s, kg, m^2/s for the flux per unit gap q), angles in degrees.
Errors are one-line :class:`~heapflow.errors.HeapflowError` messages; some name the
command-line option that sets the value (``--seeds``, ``--window``, ...). The video
workflows are in :mod:`heapflow.video.pipeline`, the engine benchmark in
:mod:`heapflow.bench`, the study in :mod:`heapflow.study`.

One module per command: :mod:`.demo` (``heapflow demo``, ``--quick``), :mod:`.plans`
(``--dry-run`` plans and estimates), :mod:`.runs` (``simulate``, ``steady``, ``export``),
:mod:`.analysis` (``analyze``, ``fit``, ``figures``), :mod:`.model` (``model``),
:mod:`.lammps` (``lammps-check``); :mod:`.common` holds what they share. Everything is
importable from here.
"""

from ..io.jsonable import jsonable  # noqa: F401  (public here too)
from .analysis import (  # noqa: F401
    fit_fields,
    make_figures_from,
    measure_runs,
)
from .common import (  # noqa: F401
    DEFAULT_CONFIG,
    HEAP_30CM_RANGES,
    LIVE_CHECK_CONFIG,
    QUICK_CASES,
    SHIPPED_RUN,
    QuickCase,
    RunFailed,
    model_rms_line,
    packaged_config,
    shipped_run,
    warn_implausible,
)
from .demo import (  # noqa: F401
    check_against_30cm,
    live_check,
    run_demo,
    run_quick_demo,
)
from .lammps import (  # noqa: F401
    lammps_check,
)
from .model import (  # noqa: F401
    ModelRun,
    model_summary,
    run_model,
)
from .plans import (  # noqa: F401
    calibrate,
    calibration_size,
    default_sections_note,
    dry_run,
    plan_lines,
    plan_run,
    say_estimate,
)
from .runs import (  # noqa: F401
    export_run,
    simulate,
    steady_check,
)
