"""heapflow.analysis: measured fields, fits and the front, from runs, snapshots and dumps.

    from heapflow.analysis import analyze_run, fit_all, print_table
    fields = analyze_run("runs/demo")          # xarray Dataset (docs/contracts.md)
    fit = fit_all(fields)                      # A, B (with CIs and methods), C, n, angles
    print_table(fit)                           # beside the paper's values

See docs/measurement.md for every definition.
"""

_EXPORTS = {
    "analyze_run": "pipeline", "analyze_runs": "pipeline", "run_info": "pipeline",
    "fit_all": "fits", "print_table": "fits", "results_table": "fits",
    "fit_flux_slope": "fits", "fit_front": "fits", "mean_slopes": "fits",
    "predict_model": "fits", "compare_with_model": "fits", "PAPER": "fits",
    "ensemble_average": "fields", "build_fields": "fields", "ParticleFields": "fields",
    "front_position": "front", "compare_sets": "ensemble",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
