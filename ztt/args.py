"""The command line's argument types and its one error format, in the words the user typed.

Every error a ``ztt`` user can trigger is one line, ``ztt: error: ...``, exit
code 2, naming the flag as typed (``--plants``, not the config field
``n_plants``). A bad value reads::

    ztt: error: --features: 'x' is not allowed; allowed: all, reference
    ztt: error: --plants: 0 is not allowed; allowed: an integer >= 1

The argument types below check a flag's value when it is parsed;
:func:`in_flags` maps the config fields of one command to its flags (one
table per command) for what a config checks beyond a single value.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import re
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, NoReturn

__all__ = ["ArgumentParser", "UsageError", "not_allowed", "allowed_list", "int_arg",
           "float_arg", "choice_arg", "user_message", "in_flag", "in_flags",
           "check_out_dir"]


class UsageError(ValueError):
    """A bad command line, worded for the user (``ztt: error: <message>``, exit code 2)."""


def allowed_list(values: Iterable[Any]) -> str:
    """Return ``values`` as ``"a, b, c"``: plain words, each once, in order."""
    out: list[str] = []
    for v in values:
        s = str(v).strip().strip("'\"")
        if s and s not in out:
            out.append(s)
    return ", ".join(out)


def not_allowed(flag: str, value: Any, allowed: str) -> str:
    """Return the one message of a bad value: ``"--flag: 'x' is not allowed; allowed: ..."``."""
    shown = repr(value) if isinstance(value, str) else str(value)
    return f"{flag}: {shown} is not allowed; allowed: {allowed}"


def _num(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _interval(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    if lo is not None and hi is not None:
        return (f" in {'(' if lo_open else '['}{_num(lo)}, {_num(hi)}"
                f"{')' if hi_open else ']'}")
    if lo is not None:
        return f" {'>' if lo_open else '>='} {_num(lo)}"
    if hi is not None:
        return f" {'<' if hi_open else '<='} {_num(hi)}"
    return ""


def int_arg(lo: int | None = None, hi: int | None = None, unit: str = "") -> Callable[[str], int]:
    """Return an argparse ``type`` that parses an integer in ``[lo, hi]``.

    Parameters
    ----------
    lo, hi : int, optional
        The bounds (None: none).
    unit : str
        Shown after the rule, e.g. ``"[s]"``.

    Returns
    -------
    callable
        ``str -> int``; a bad value raises ``argparse.ArgumentTypeError``
        ``"'x' is not allowed; allowed: an integer >= lo"``.
    """
    rule = f"an integer{_interval(lo, hi, False, False)}" + (f" {unit}" if unit else "")

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; allowed: {rule}") from None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{v} is not allowed; allowed: {rule}")
        return v

    parse.__name__ = "integer"
    return parse


def float_arg(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
              hi_open: bool = False, unit: str = "",
              none: bool = False) -> Callable[[str], float | None]:
    """Return an argparse ``type`` that parses a finite number in an interval.

    Parameters
    ----------
    lo, hi : float, optional
        The bounds (None: none).
    lo_open, hi_open : bool
        Exclude the bound itself.
    unit : str
        Shown after the rule, e.g. ``"[s]"``.
    none : bool
        Also take ``none`` (returned as None).

    Returns
    -------
    callable
        ``str -> float`` (or None); a bad value raises ``argparse.ArgumentTypeError``.
    """
    rule = (f"a finite number{_interval(lo, hi, lo_open, hi_open)}" + (f" {unit}" if unit else "")
            + (", or none" if none else ""))

    def parse(text: str) -> float | None:
        if none and text.strip().lower() in ("none", ""):
            return None
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        bad = not math.isfinite(v)
        if lo is not None:
            bad |= v <= lo if lo_open else v < lo
        if hi is not None:
            bad |= v >= hi if hi_open else v > hi
        if bad:
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; allowed: {rule}")
        return v

    parse.__name__ = "number"
    return parse


def choice_arg(choices: Iterable[str], normalise: Callable[[str], str] = str
               ) -> Callable[[str], str]:
    """Return an argparse ``type`` that takes one of ``choices`` (after ``normalise``)."""
    allowed = tuple(choices)

    def parse(text: str) -> str:
        v = normalise(text)
        if v not in allowed:
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; allowed: "
                                             f"{allowed_list(allowed)}")
        return v

    parse.__name__ = "choice"
    return parse


# argparse's own messages, in the one format
_ARGPARSE = (
    (re.compile(r"^argument (?P<flag>[^:]+): invalid choice: (?P<val>'[^']*') "
                r"\(choose from (?P<list>.*)\)$"),
     lambda m: f"{_flag(m['flag'])}: {m['val']} is not allowed; allowed: "
               f"{allowed_list(m['list'].split(','))}"),
    (re.compile(r"^argument (?P<flag>[^:]+): invalid (?P<kind>int|float|\w+) value: "
                r"(?P<val>.*)$"),
     lambda m: f"{_flag(m['flag'])}: {m['val']} is not allowed; allowed: "
               f"{'an integer' if m['kind'] == 'int' else 'a number'}"),
    (re.compile(r"^argument (?P<flag>[^:]+): (?P<rest>.*)$"),
     lambda m: f"{_flag(m['flag'])}: {m['rest']}"),
)


def _flag(spec: str) -> str:
    """``--speeds/--speed`` (argparse's name of a flag with aliases): the first one."""
    return spec.split("/")[0]


class ArgumentParser(argparse.ArgumentParser):
    """An ``argparse`` parser whose errors are a :class:`UsageError` in the one format.

    :func:`ztt.cli.main` prints it as one line, ``ztt: error: ...``, and
    returns 2 (argparse would print the usage block and its own wording).
    """

    def error(self, message: str) -> NoReturn:
        """Raise ``message`` in the one format as a :class:`UsageError`."""
        for pattern, fmt in _ARGPARSE:
            m = pattern.match(message)
            if m:
                message = fmt(m)
                break
        raise UsageError(message)


# a library's messages about a field of a config: field=value must be RULE / ; allowed: LIST
_FIELD_RULE = re.compile(r"^(?:unknown )?(?P<field>\w+)=(?P<val>.+?) must be (?P<rule>.+)$")
_FIELD_LIST = re.compile(r"^(?:unknown )?(?P<field>\w+)=(?P<val>.+?); allowed: (?P<list>.+)$")
_UNKNOWN = re.compile(r"^unknown (?P<what>[\w -]+?) (?P<val>'[^']*'|\"[^\"]*\"); "
                      r"allowed: (?P<list>.+)$")


def _list_text(text: str) -> str:
    """Return a list as a library printed it (``['a', 'b']`` or ``a, b``) in the one format."""
    m = re.match(r"^\[(?P<items>[^\]]*)\](?P<tail>.*)$", text)
    if m:
        return allowed_list(m["items"].split(",")) + m["tail"]
    head, sep, tail = text.partition(" or ")
    return allowed_list(head.split(",")) + (f" or {tail}" if sep else "")


def user_message(message: str, fields: Mapping[str, str], what: Mapping[str, str] | None = None
                 ) -> str:
    """Return a library's message about a config field in the words of the command line.

    Parameters
    ----------
    message : str
        The message, e.g. ``"n_plants=0 must be an integer >= 1"``.
    fields : mapping of str to str
        Config field -> flag of one command, e.g. ``{"n_plants": "--plants"}``.
    what : mapping of str to str, optional
        The word of an ``"unknown <what> 'x'; allowed: ..."`` message -> flag,
        e.g. ``{"algorithm": "--algo"}``.

    Returns
    -------
    str
        ``"--plants: 0 is not allowed; allowed: an integer >= 1"``; a message
        that names no field of ``fields`` is returned with every ``field=``
        of the table replaced by its flag.
    """
    m = _FIELD_LIST.match(message)
    if m and m["field"] in fields:
        return not_allowed(fields[m["field"]], _Shown(m["val"]), _list_text(m["list"]))
    m = _FIELD_RULE.match(message)
    if m and m["field"] in fields:
        return not_allowed(fields[m["field"]], _Shown(m["val"]), m["rule"])
    m = _UNKNOWN.match(message)
    if m and what and m["what"] in what:
        return not_allowed(what[m["what"]], _Shown(m["val"]), _list_text(m["list"]))
    for f, flag in sorted(fields.items(), key=lambda kv: -len(kv[0])):
        message = re.sub(rf"(?<![\w-]){re.escape(f)}=", f"{flag} ", message)
    return message


class _Shown(str):
    """A value already shown as the user sees it (printed without quotes)."""

    def __repr__(self) -> str:
        return str(self)


def _normalised(flag: str, message: str, keep_what: bool = False) -> str:
    """``message`` about ``flag``'s value, in the format.

    A message that starts with a flag (``flag`` or another one, ``"--x: ..."``
    or ``"--x 'v' ..."``) is about that flag.
    """
    m = re.match(r"^(?P<flag>--[a-z][\w-]*):? (?P<rest>.*)$", message)
    if m:
        flag, message = m["flag"], m["rest"]
    m = _UNKNOWN.match(message)
    if m:
        shown = f"{m['what']} {m['val']}" if keep_what else m["val"]
        return not_allowed(flag, _Shown(shown), _list_text(m["list"]))
    return f"{flag}: {message}"


@contextlib.contextmanager
def in_flag(flag: str, keep_what: bool = False) -> Iterator[None]:
    """Re-raise a ``ValueError`` or ``FileNotFoundError`` of the block as one about ``flag``.

    ``"unknown reference 'x'; allowed: a, b"`` becomes ``"--references: 'x'
    is not allowed; allowed: a, b"`` (``"--flag: reference 'x' is not
    allowed; ..."`` with ``keep_what``: a flag of several options); another
    message gets ``"--flag: "`` in front (once). A message that starts with
    another flag is about that one.
    """
    try:
        yield
    except UsageError:
        raise
    except (ValueError, FileNotFoundError) as exc:
        raise UsageError(_normalised(flag, str(exc), keep_what)) from None


@contextlib.contextmanager
def in_flags(fields: Mapping[str, str], what: Mapping[str, str] | None = None) -> Iterator[None]:
    """Re-raise a ``ValueError`` of the block in the command line's words (:func:`user_message`).

    Parameters
    ----------
    fields : mapping of str to str
        Config field -> flag: the table of one command.
    what : mapping of str to str, optional
        See :func:`user_message`.
    """
    try:
        yield
    except UsageError:
        raise
    except ValueError as exc:
        raise UsageError(user_message(str(exc), fields, what)) from None


def check_out_dir(out: str) -> None:
    """Fail before any run if ``--out`` names an existing file."""
    if Path(out).exists() and not Path(out).is_dir():
        raise UsageError(f"--out: {out!r} exists and is not a directory")
