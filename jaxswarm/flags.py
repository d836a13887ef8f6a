"""Command-line flags read against a config dataclass, as tyro names them.

tyro writes each command's `--help` from its config dataclass and the fields' docstrings;
this module reads the arguments against the same fields, so that every mistake is one line
naming the flag and what it takes, in jaxswarm's words (tyro reports it as a framed panel):

    --seed 3                     an int; also 4e6, 4_000_000 (integral values only)
    --env.reward-scale 0.5       a float
    --resume / --no-resume       a bool field (a section's: --replay.no-prioritised)
    --select.score min_win_rate  a Literal field: one of its choices
    --smfmarl.actor-hidden 64 64 a tuple field: the values up to the next flag (none: empty)
    RUN RUN ...                  a tyro.conf.Positional field

`--name=value` works as `--name value`, and underscores as hyphens. `read_flags` returns the
given values by dotted field name ("env.team_size"); the caller applies them to a default
config, whose checks then run (`jaxswarm.override`).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import typing
from typing import Any

import tyro

INT = re.compile(r"[+-]?\d[\d_]*")
NUMBER = re.compile(r"[+-]?(\d[\d_]*\.?[\d_]*|\.\d[\d_]*)([eE][+-]?\d+)?")


@dataclasses.dataclass(frozen=True)
class Flag:
    field: str  # the dotted field name: "env.team_size"
    kind: Any  # its annotation, Annotated markers stripped
    positional: bool = False


def flags_of(cls: type, prefix: str = "") -> dict[str, Flag]:
    """{"--env.team-size": Flag("env.team_size", int), ...} of a config dataclass, nested
    dataclass fields as sections; positional fields under their field name."""
    hints = typing.get_type_hints(cls, include_extras=True)
    flags = {}
    for field in dataclasses.fields(cls):
        kind, markers = hints[field.name], ()
        if typing.get_origin(kind) is typing.Annotated:
            kind, *markers = typing.get_args(kind)
        dotted = prefix + field.name
        if dataclasses.is_dataclass(kind):
            flags.update(flags_of(kind, dotted + "."))
        elif any(m is tyro.conf.Positional for m in markers):
            flags[dotted] = Flag(dotted, kind, positional=True)
        else:
            flags["--" + dotted.replace("_", "-")] = Flag(dotted, kind)
    return flags


def metavar(kind: Any) -> str:
    if kind is bool:
        return ""
    if typing.get_origin(kind) is typing.Literal:
        return "{" + ",".join(map(str, typing.get_args(kind))) + "}"
    if typing.get_origin(kind) is tuple:
        return metavar(typing.get_args(kind)[0]) + " ..."
    return {int: "INT", float: "FLOAT", str: "STR"}.get(kind, "VALUE")


def convert(flag: str, kind: Any, text: str) -> Any:
    """`text` as a value of type `kind`; ValueError "--flag: ..." saying what it takes."""
    if kind is int:
        if INT.fullmatch(text):
            return int(text)
        if NUMBER.fullmatch(text):
            value = float(text.replace("_", ""))
            if math.isfinite(value) and value == int(value):
                return int(value)
        raise ValueError(f"{flag}: {text!r} is not an integer")
    if kind is float:
        try:
            return float(text.replace("_", "") if NUMBER.fullmatch(text) else text)
        except ValueError:
            raise ValueError(f"{flag}: {text!r} is not a number") from None
    if typing.get_origin(kind) is typing.Literal:
        choices = typing.get_args(kind)
        if text not in choices:
            raise ValueError(f"{flag}: {text!r} is not one of {list(choices)}")
        return text
    return text


def read_flags(cls: type, args: list[str], known_only: bool = False) -> dict:
    """{dotted field: value} of the flags given in `args` for the fields of `cls`; with
    `known_only`, ({...}, the other arguments) instead, for another class to read.

    ValueError, one line, for a flag of no field (naming the closest one), a missing or
    malformed value and a stray argument."""
    flags = flags_of(cls)
    named = {name: f for name, f in flags.items() if not f.positional}
    positional = [f for f in flags.values() if f.positional]
    negated = {
        name.rsplit(".", 1)[0] + "." + "no-" + name.rsplit(".", 1)[1] if "." in name
        else "--no-" + name[2:]: f
        for name, f in named.items() if f.kind is bool
    }  # fmt: skip
    values: dict[str, Any] = {}
    loose: list[str] = []
    i = 0
    while i < len(args):
        token = args[i]
        i += 1
        if not token.startswith("--") or token == "--":
            loose.append(token)
            continue
        name, has_value, inline = token.partition("=")
        name = name.replace("_", "-")
        if name in negated and not has_value:
            values[negated[name].field] = False
            continue
        if known_only and name not in named:
            loose.append(token)
            continue
        if name not in named:
            close = difflib.get_close_matches(name, [*named, *negated], n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]}?" if close else ""
            raise ValueError(f"unrecognized option {name}{hint}")
        flag = named[name]
        if flag.kind is bool:
            if has_value:
                raise ValueError(f"{name} takes no value (--{name[2:]} or its --no- form)")
            values[flag.field] = True
            continue
        if typing.get_origin(flag.kind) is tuple:
            item = typing.get_args(flag.kind)[0]
            given = [inline] if has_value else []
            while not has_value and i < len(args) and not args[i].startswith("--"):
                given.append(args[i])
                i += 1
            values[flag.field] = tuple(convert(name, item, text) for text in given)
            continue
        if not has_value:
            if i >= len(args) or args[i].startswith("--"):
                raise ValueError(f"{name} needs a value ({metavar(flag.kind)})")
            inline = args[i]
            i += 1
        values[flag.field] = convert(name, flag.kind, inline)
    if known_only:
        return values, loose
    for flag in positional:
        if typing.get_origin(flag.kind) is tuple:
            item = typing.get_args(flag.kind)[0]
            values[flag.field] = tuple(convert(flag.field, item, t) for t in loose)
            loose = []
        elif loose:
            values[flag.field] = convert(flag.field, flag.kind, loose.pop(0))
        else:
            raise ValueError(f"give the {flag.field.replace('_', ' ')}")
    if loose:
        raise ValueError(f"unrecognized argument {loose[0]!r}")
    return values
