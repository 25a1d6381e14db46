"""User-facing errors. The CLI prints their one-line message and exits with code 2 (bad input)
or 3 (a run that diverged); no traceback."""


import difflib
from typing import Iterable


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """"; did you mean 'X'?" for the closest of ``choices`` to a misspelled ``word``, else ""."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f"; did you mean '{close[0]}'?" if close else ""


class EnotoError(Exception):
    """Bad input: a file, key, name or value that is not what was expected. Exit code 2."""

    exit_code = 2


class DivergedError(EnotoError):
    """Losses or parameters became NaN or infinite. Exit code 3."""

    exit_code = 3
