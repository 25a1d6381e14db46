"""User-facing errors. The CLI prints their one-line message and exits with code 2 (bad input)
or 3 (a run that diverged); no traceback."""

import difflib
from typing import Iterable


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """ "; did you mean 'X'?" for the closest of ``choices`` to a misspelled ``word``, else ""."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f"; did you mean '{close[0]}'?" if close else ""


class EnotoError(Exception):
    """Bad input: a file, key, name or value that is not what was expected. Exit code 2."""

    exit_code = 2


class WriteError(EnotoError):
    """A file could not be written (a full disk, a lost mount): what was kept is complete, and the
    run resumes once the cause is gone. Exit code 4."""

    exit_code = 4


def write_or_explain(path, write) -> None:
    """``write(tmp)`` to ``path``'s temporary name, then rename it into place; an ``OSError``
    removes the temporary file and becomes one :class:`WriteError` line that names the file, the
    cause, and what stays complete (the previous file of that name)."""
    import os
    from pathlib import Path

    path = Path(path)
    tmp = (
        path.with_name(path.stem + ".partial" + path.suffix)
        if path.suffix == ".npz"
        else path.with_name(path.name + ".partial")
    )
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write(tmp)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        kept = "the previous one is kept" if path.exists() else "no earlier one exists"
        raise WriteError(
            f"could not write {path} ({e.strerror or e}); {kept}, and every checkpoint written before "
            "is complete: once it can be written (space freed, the folder back), go on from there (enoto run, "
            "pretrain, finetune: the same command with --resume; enoto sweep: the same command)"
        ) from None


class DivergedError(EnotoError):
    """Losses or parameters became NaN or infinite. Exit code 3."""

    exit_code = 3
