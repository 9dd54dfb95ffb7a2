"""The one `key=value` parser of every command: options are dataclass fields declared with
`option(...)`, which carries the --help line, the allowed values and the range check.

    @dataclasses.dataclass(frozen=True)
    class Args:
        run: str | None = option(None, "the run directory to evaluate", required=True)
        episodes: int = option(50, "episodes to sample", check=at_least(2))

    args = parse(Args, argv)           # ConfigError naming the key on any bad argument
    print(help_text("python -m rail_jax.evaluate", Args))

Types come from the annotations: str, int, float, bool (true/false/1/0), `X | None` (none or
an empty value gives None) and `tuple[X, ...]` (comma-separated).
"""

from __future__ import annotations

import dataclasses
import difflib
import textwrap
import typing


class ConfigError(ValueError):
    """A bad setting; str() is the one-line message the CLIs print after 'error: '."""


def option(default, help: str, choices: tuple | None = None, check=None, required: bool = False):
    """A dataclass field with its --help line; `choices` the allowed values, `check` a
    (test, what the value must be) pair, `required` that the command needs it given."""
    return dataclasses.field(default=default, metadata=dict(
        help=help, choices=choices, check=check, required=required))


def at_least(low):
    return (lambda v: v >= low, f">= {low}")


def above(low):
    return (lambda v: v > low, f"> {low}")


def within(low, high, closed=(False, False)):
    lo_ok = (lambda v: v >= low) if closed[0] else (lambda v: v > low)
    hi_ok = (lambda v: v <= high) if closed[1] else (lambda v: v < high)
    brackets = "[" if closed[0] else "(", "]" if closed[1] else ")"
    return (lambda v: lo_ok(v) and hi_ok(v), f"in {brackets[0]}{low}, {high}{brackets[1]}")


_KIND = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}


def _types(cls) -> dict:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _convert(key: str, text: str, tp):
    args = typing.get_args(tp)
    if type(None) in args:
        if text.lower() in ("none", ""):
            return None
        rest = [a for a in args if a is not type(None)]
        if len(rest) > 1:  # e.g. float | str: the first type the text reads as
            return next((_scalar(a, text) for a in rest if _reads_as(a, text)), text)
        tp = rest[0]
    if typing.get_origin(tp) is tuple:
        item = typing.get_args(tp)[0]
        try:
            return tuple(_scalar(item, t.strip()) for t in text.split(","))
        except ValueError:
            raise ConfigError(f"{key}: expected comma-separated {_KIND[item].split(' ', 1)[1]}s, "
                              f"got {text!r}") from None
    try:
        return _scalar(tp, text)
    except ValueError:
        raise ConfigError(f"{key}: expected {_KIND[tp]}, got {text!r}") from None


def _reads_as(tp, text: str) -> bool:
    try:
        _scalar(tp, text)
        return True
    except ValueError:
        return False


def _scalar(tp, text: str):
    if tp is bool:
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError(text)
        return text.lower() in ("true", "1")
    return tp(text)


def check(obj):
    """obj with every field's choices and range checked; ConfigError naming the first bad key."""
    for f in dataclasses.fields(obj):
        value, meta = getattr(obj, f.name), f.metadata
        if value is None:
            if meta.get("required"):
                raise ConfigError(f"{f.name}: required ({meta['help']})")
            continue
        items = value if isinstance(value, tuple) else (value,)
        for v in items:
            if meta.get("choices") is not None and v not in meta["choices"]:
                raise ConfigError(f"{f.name}: must be one of {', '.join(map(str, meta['choices']))}, "
                                  f"got {v!r}")
            if meta.get("check") is not None and not meta["check"][0](v):
                raise ConfigError(f"{f.name}: must be {meta['check'][1]}, got {v}")
    return obj


def parse(cls, argv: list[str], base=None):
    """`key=value` strings over `base` (default: cls's defaults), checked."""
    types, updates = _types(cls), {}
    for arg in argv:
        key, sep, text = arg.partition("=")
        if not sep:
            raise ConfigError(f"{arg}: expected key=value (--help lists the keys)")
        if key not in types:
            near = difflib.get_close_matches(key, types, n=1, cutoff=0.0)
            raise ConfigError(f"{key}: unknown key; did you mean {near[0]}? (--help lists the keys)")
        updates[key] = _convert(key, text, types[key])
    return check(dataclasses.replace(base if base is not None else cls(), **updates))


def split(argv: list[str], cls) -> tuple[list[str], list[str]]:
    """The args that name a field of cls apart from the rest (for commands that add their own
    keys to the trainer's)."""
    names = {f.name for f in dataclasses.fields(cls)}
    own = [a for a in argv if a.partition("=")[0] in names and "=" in a]
    return own, [a for a in argv if a not in own]


def wants_help(argv: list[str]) -> bool:
    return any(a in ("-h", "--help", "help") for a in argv)


def help_text(prog: str, *classes, usage: str = "[key=value ...]", notes: str = "") -> str:
    """The --help of a command whose keys are the fields of `classes`."""
    lines, shown = [f"usage: {prog} {usage}", ""], set()
    for cls in classes:
        for f in dataclasses.fields(cls):
            if f.name in shown:  # a command's own key of a trainer's name (sweep's lists)
                continue
            shown.add(f.name)
            meta = f.metadata
            default = "required" if meta.get("required") else f"default {_show(f.default)}"
            lines.append(f"  {f.name}  ({default})")
            text = meta.get("help", "")
            if meta.get("choices"):
                text += f" [one of: {', '.join(map(str, meta['choices']))}]"
            lines.extend(_wrap(text, "      "))
    if notes:
        lines += ["", notes]
    return "\n".join(lines)


def _show(v) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, tuple):
        return ",".join(map(str, v))
    return "none" if v is None else str(v)


def _wrap(text: str, indent: str, width: int = 96) -> list[str]:
    return textwrap.wrap(text, width, initial_indent=indent, subsequent_indent=indent) or []
