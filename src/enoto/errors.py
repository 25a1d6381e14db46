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


GO_ON = (
    "every checkpoint written before is complete: once it can be written (space freed, the folder back), go on "
    "from there (enoto run, pretrain, finetune: the same command with --resume; enoto sweep: the same command)"
)
"""What a write that failed leaves, and how a run goes on from it."""
DATA_GO_ON = "the files made before are complete: once it can be written, the same `enoto data make` reuses them"
"""The same for ``enoto data make`` (behaviour runs, samples and datasets are renamed into place whole)."""


def write_or_explain(path, write, then: str = GO_ON) -> None:
    """``write(tmp)`` to ``path``'s temporary name, then rename it into place; an ``OSError``
    removes the temporary file and becomes one :class:`WriteError` line that names the file, the
    cause, what stays complete (the previous file of that name) and ``then``, how to go on."""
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
        raise WriteError(f"could not write {path} ({e.strerror or e}); {kept}; {then}") from None


def write_text(path, text: str, then: str = GO_ON) -> None:
    """``path.write_text(text)`` through :func:`write_or_explain`: whole or not at all."""
    write_or_explain(path, lambda tmp: tmp.write_text(text), then)


def disk_full(error: OSError) -> str | None:
    """The one line for an ``OSError`` of a full disk or quota (any writer, an appended log line
    included), or None for any other ``OSError``."""
    import errno

    if error.errno not in (errno.ENOSPC, errno.EDQUOT):
        return None
    where = f"write {error.filename}" if error.filename else "write to the disk"
    return f"could not {where} ({error.strerror or error}); {GO_ON}"


class DivergedError(EnotoError):
    """Losses or parameters became NaN or infinite. Exit code 3."""

    exit_code = 3
