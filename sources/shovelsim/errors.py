"""The one base of every error shovelsim reports: a one-line message that names the file, key or FMU
(the CLI prints it and exits 1); the cause stays attached (``raise ... from err``) for a traceback."""


class ShovelsimError(Exception):
    """An input, build, FMU or run that cannot go on, said in one line."""
