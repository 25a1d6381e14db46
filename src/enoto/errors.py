"""User-facing errors. The CLI prints their one-line message and exits with code 2 (bad input)
or 3 (a run that diverged); no traceback."""


class EnotoError(Exception):
    """Bad input: a file, key, name or value that is not what was expected. Exit code 2."""

    exit_code = 2


class DivergedError(EnotoError):
    """Losses or parameters became NaN or infinite. Exit code 3."""

    exit_code = 3
