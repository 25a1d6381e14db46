"""How the command line's functions read in ``--help``: the metavars and default hints tyro
would draw from their signatures, made plain (``--env STR`` rather than ``--env {None}|STR``,
``--exploration {none,ucb,…}`` without a ``None`` choice, no ``(default: None)`` after a
docstring that says what the default is, no ``(default: )`` after an empty list, positional
arguments named after their parameter, reST's double backquotes as single ones)."""

from __future__ import annotations

import functools
import inspect
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import tyro

_METAVARS = {str: "STR", int: "INT", float: "FLOAT", Path: "PATH"}


def metavar(hint: Any) -> str | None:
    """The metavar of ``X`` (a plain type or a Literal of choices), or None to keep tyro's."""
    if typing.get_origin(hint) is Literal:
        return "{" + ",".join(str(c) for c in typing.get_args(hint)) + "}"
    return _METAVARS.get(hint)


def _without_none(hint: Any) -> Any | None:
    """``X`` of ``X | None`` (None when the hint is not an optional of one type)."""
    if typing.get_origin(hint) in (Union, types.UnionType):
        rest = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(rest) == 1 and len(typing.get_args(hint)) == 2:
            return rest[0]
    return None


def optional_arg(hint: Any) -> Any:
    """tyro's marker of a dataclass field ``Annotated[hint | None, optional_arg(hint)]`` defaulting
    to None, drawn as ``hint`` alone (its choices without ``None``) and without ``(default: None)``
    (the field's type written out, as a type checker reads it)."""
    return tyro.conf.arg(metavar=metavar(hint), help_behavior_hint="")


def plain_help(fn):
    """``fn`` with the same behaviour, whose annotations tell tyro the plain metavar and hint of
    each parameter defaulting to None or to an empty tuple, and the name of each positional one."""
    hints = typing.get_type_hints(fn, include_extras=True)
    annotations = dict(hints)
    for name, param in inspect.signature(fn).parameters.items():
        hint = hints.get(name)
        if hint is None:
            continue
        if positional(hint):
            shown = name.upper()
            if typing.get_origin(typing.get_args(hint)[0]) is tuple:  # one or more
                shown = f"{shown.removesuffix('S')} [{shown.removesuffix('S')} ...]"
            elif param.default is None:
                shown = f"[{shown}]"
            annotations[name] = Annotated[hint, tyro.conf.arg(metavar=shown, help_behavior_hint="")]
        elif param.default is None and typing.get_origin(hint) is not Annotated:
            inner = _without_none(hint)
            shown = metavar(inner) if inner is not None else None
            annotations[name] = Annotated[
                hint, tyro.conf.arg(help_behavior_hint="", **({"metavar": shown} if shown else {}))
            ]
        elif param.default == () and typing.get_origin(hint) is Annotated:
            annotations[name] = Annotated[hint, tyro.conf.arg(help_behavior_hint="")]

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        return fn(*args, **kwargs)

    signature = inspect.signature(fn)
    wrapped.__signature__ = signature.replace(
        parameters=[p.replace(annotation=annotations.get(n, p.annotation)) for n, p in signature.parameters.items()]
    )
    wrapped.__annotations__ = annotations
    del wrapped.__wrapped__  # tyro would read the unwrapped function's annotations
    wrapped.__doc__ = (fn.__doc__ or "").replace("``", "`")
    return wrapped


def positional(hint: Any) -> bool:
    """Whether ``hint`` is ``tyro.conf.Positional[...]``."""
    return typing.get_origin(hint) is Annotated and any(
        m is tyro.conf.Positional
        for m in (getattr(tyro.conf.Positional[int], "__metadata__", ()))
        if m in hint.__metadata__
    )
