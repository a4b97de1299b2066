"""CLI sub-commands. Each module defines ``register(app)`` adding its commands to the
typer application; :mod:`heapflow.cli` lists the modules.

Conventions shared by every command: options are spelled ``--lower-case-with-hyphens``
(older spellings stay as hidden aliases for a release); switches show no type marker;
``--threads`` means the same everywhere (:data:`THREADS_HELP`); ``--json`` prints one JSON
object on stdout whose numbers carry units (``{"C": {"value": ..., "unit": "m^2/s"}}``)
and sends the human text to stderr; ``--quiet`` turns the progress bar off.
"""

#: The exit statuses (the same text as ``heapflow --help``).
EXIT_STATUS = (
    "Exit status: 0 success; 1 a run or analysis that failed; 2 a usage or input error, "
    "or a missing optional dependency; 130 interrupted (a DEM run writes its checkpoint "
    "first: continue with --resume)."
)

#: Help of every --threads option of a DEM run.
THREADS_HELP = "Engine threads (default: the config's run.threads, else all cores)."


def exit_status_epilog() -> str:
    return EXIT_STATUS


def hidden_alias(new: str, old, value):
    """The value of an option given under its new spelling ``new`` or its hidden old one
    (``old``); both at once is an error."""
    from ..errors import ConfigError

    if old is not None and value is not None and old != value:
        raise ConfigError(f"{new}: given twice (also under its old spelling)")
    return value if value is not None else old
