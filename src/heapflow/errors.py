"""Exceptions that the CLI turns into one-line messages and exit status 2."""


class HeapflowError(Exception):
    """A user-facing error: bad input, a bad file, an impossible request.

    The message is a single line that names the offending key or file.
    """


class ConfigError(HeapflowError):
    """A configuration value or file is invalid."""


class DataFileError(HeapflowError):
    """A data file (HDF5, netCDF, dump, CSV, video) is missing, malformed or truncated."""


class WriteError(DataFileError):
    """Writing an output failed (a full disk, a quota, the file-size limit, an I/O
    error); the last checkpoint is kept. A run that failed: exit status 1."""

    exit_status = 1


class SimulationError(HeapflowError):
    """A run that stopped on a failure of its own (a particle lost or not finite with
    ``run.lost = "error"``): the last checkpoint is kept. Exit status 1."""

    exit_status = 1
