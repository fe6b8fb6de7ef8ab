"""Options of a command, and any other dataclass read from TOML (body descriptions, profiles): one
dataclass gives the CLI flags and the TOML keys, with the same names.

Constraints are declared on the field (``option(1.0, "rate", gt=0)``) and checked wherever the object is
made: ``check_fields`` in ``__post_init__``, ``build`` for command options, ``from_mapping`` for a parsed TOML
table (nested dataclasses and arrays of tables included). An unknown key, a value of the wrong type or out of
its range is a ``ConfigError`` that names the key (``joints[2].max_speed``); CLI flags override the TOML
file, which overrides the defaults.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Sequence, TypeVar

from common.keys import DEFAULT_SESSION, InvalidIdError, check_id


class ConfigError(ValueError):
    """A bad option; the message names the option (and the file when it came from one)."""


_BOUNDS = {"gt": (lambda v, b: v > b, ">"), "ge": (lambda v, b: v >= b, ">="),
           "lt": (lambda v, b: v < b, "<"), "le": (lambda v, b: v <= b, "<=")}


def option(default: Any = dataclasses.MISSING, help: str = "", *, repeat: bool = False,
           choices: Sequence[str] | None = None, metavar: str | None = None, gt: float | None = None,
           ge: float | None = None, lt: float | None = None, le: float | None = None, id: bool = False) -> Any:
    """A dataclass field that is also a command-line option and a TOML key. ``repeat``: a list given as
    repeated flags (``--connect A --connect B``) instead of one comma-separated value (``--ids 1,2,3``).
    ``choices``, ``gt``/``ge``/``lt``/``le``: the allowed values (each item of a list), checked by
    ``check_fields``; numbers must also be finite. ``id``: a key id (docs/WIRE.md §1.1), or each item of a
    list; ``None`` passes."""
    bounds = {k: v for k, v in (("gt", gt), ("ge", ge), ("lt", lt), ("le", le)) if v is not None}
    meta = {"help": help, "repeat": repeat, "choices": choices, "metavar": metavar, "bounds": bounds, "id": id}
    if isinstance(default, (list, tuple, dict)) or dataclasses.is_dataclass(default):
        return field(default_factory=lambda d=default: _copy_default(d), metadata=meta)
    return field(default=default, metadata=meta)


def _copy_default(value: Any) -> Any:
    if isinstance(value, list):
        return list(value)
    if isinstance(value, dict):
        return dict(value)
    if dataclasses.is_dataclass(value):
        return dataclasses.replace(value)
    return value


def check_fields(obj: Any, error: type[ValueError] | None = None, label: str = "option {!r}") -> None:
    """Check the declared constraints of every field of the dataclass instance ``obj`` (call it from
    ``__post_init__``); raises ``error`` (default ``ConfigError``) naming the first field at fault, as
    ``label.format(name)``."""
    error = error or ConfigError
    for f in dataclasses.fields(obj):
        meta = f.metadata
        bounds, choices, is_id = meta.get("bounds") or {}, meta.get("choices"), meta.get("id", False)
        if not bounds and not choices and not is_id:
            continue
        value = getattr(obj, f.name)
        integer = f.type in (int, "int")  # a bounded int field takes no float (e.g. a window of 1.5 frames)
        for item in value if isinstance(value, (list, tuple)) else (value,):
            problem = _violation(item, bounds, choices, integer) or (_id_violation(item) if is_id else "")
            if problem:
                raise error(f"{label.format(f.name)}: {problem}")


def _violation(value: Any, bounds: dict[str, float], choices: Sequence[Any] | None, integer: bool = False) -> str:
    """Why ``value`` breaks the constraints, or ''."""
    if choices is not None and value not in choices:
        return f"expected one of {', '.join(map(str, choices))}, got {value!r}"
    if bounds and value is not None:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            return f"expected a finite number, got {value!r}"
        if integer and not isinstance(value, int):
            return f"expected an integer, got {value!r}"
        for kind, bound in bounds.items():
            ok, sign = _BOUNDS[kind]
            if not ok(value, bound):
                return f"must be {sign} {bound:g}, got {value!r}"
    return ""


def _id_violation(value: Any) -> str:
    if value is None:
        return ""
    try:
        check_id(value, "id")
    except InvalidIdError as exc:
        return str(exc)
    return ""


@dataclass
class CommonOptions:
    """The options every ``sbd run <service>`` takes (docs/WIRE.md §6.1)."""

    session: str = option(DEFAULT_SESSION, "session id", id=True)
    id: str | None = option(None, "instance id (default: the robot/entity it serves)", id=True)
    mode: str = option("peer", "Zenoh mode", choices=("peer", "client"))
    connect: list[str] = option([], "Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447", repeat=True,
                                metavar="EP")
    listen: list[str] = option([], "Zenoh endpoint to listen on", repeat=True, metavar="EP")
    config: str | None = option(None, "TOML file with the same options", metavar="FILE")
    log_level: str = option("INFO", "logging level", choices=("DEBUG", "INFO", "WARNING", "ERROR"))

    def validate(self) -> None:
        """Checks across fields; subclasses extend it (call super). The declared constraints of every
        field are checked first."""
        check_fields(self, label="option {!r}")


O = TypeVar("O", bound=CommonOptions)


def _base_type(tp: Any) -> tuple[Any, bool]:
    """(inner type, optional?) for ``X | None``."""
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0], True
    return tp, False


def _convert(name: str, tp: Any, value: Any, source: str) -> Any:
    """Check/convert a TOML value (or a CLI string) to the field's type; ConfigError names the key."""
    tp, optional = _base_type(tp)
    if value is None and optional:
        return None
    where = f" in {source}" if source else ""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"option {name!r}{where}: expected a table, got {type(value).__name__}")
        return from_mapping(tp, value, source, prefix=f"{name}.")
    if origin in (list, tuple):
        item_tp = typing.get_args(tp)[0]
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        if not isinstance(value, list):
            raise ConfigError(f"option {name!r}{where}: expected a list, got {type(value).__name__}")
        items = [_convert(f"{name}[{i}]" if dataclasses.is_dataclass(item_tp) else name, item_tp, v, source)
                 for i, v in enumerate(value)]
        return items if origin is list else tuple(items)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"option {name!r}{where}: expected true or false, got {value!r}")
    if tp is float:
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                raise ConfigError(f"option {name!r}{where}: expected a number, got {value!r}") from None
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ConfigError(f"option {name!r}{where}: must be finite, got {value!r}")
            return float(value)
        raise ConfigError(f"option {name!r}{where}: expected a number, got {type(value).__name__}")
    if tp is int:
        if isinstance(value, str):
            try:
                return int(value, 0)
            except ValueError:
                raise ConfigError(f"option {name!r}{where}: expected an integer, got {value!r}") from None
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"option {name!r}{where}: expected an integer, got {type(value).__name__}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"option {name!r}{where}: expected a string, got {type(value).__name__}")
    raise TypeError(f"unsupported option type {tp!r} for {name!r}")


def _fields(cls: type) -> dict[str, dataclasses.Field]:
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        f.type = hints[f.name]
        out[f.name] = f
    return out


D = TypeVar("D")


def from_mapping(cls: type[D], data: dict[str, Any], source: str = "", prefix: str = "") -> D:
    """Make the dataclass ``cls`` from a parsed TOML table: every key known and of its field's type (nested
    dataclasses from tables, tuples/lists of them from arrays of tables), required fields present, declared
    constraints met. ``prefix`` names where the table sits (``"joints[2]."``) in error messages."""
    where = f" in {source}" if source else ""
    fields = _fields(cls)
    values: dict[str, Any] = {}
    for key, value in data.items():
        key = key.replace("-", "_")
        if key not in fields or not fields[key].init:
            known = ", ".join(n for n, f in fields.items() if f.init)
            raise ConfigError(f"unknown option {prefix + key!r}{where}; known: {known}")
        values[key] = _convert(prefix + key, fields[key].type, value, source)
    for name, f in fields.items():
        if f.init and name not in values and f.default is dataclasses.MISSING \
                and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"option {prefix + name!r}{where}: missing")
    try:
        obj = cls(**values)
        check_fields(obj)
    except ConfigError as exc:
        raise ConfigError(_located(str(exc), prefix, where)) from None
    return obj


_NAMED = re.compile(r"option '([^']*)'( in [^:;]*)?(.*)", re.S)


def _located(message: str, prefix: str, where: str) -> str:
    """A message ``option 'x': ...`` raised while making a nested table, renamed ``option '<prefix>x' in
    <file>: ...`` (messages already located pass through)."""
    m = _NAMED.match(message)
    if not m:
        return message
    name, located, rest = m.groups()
    if located:
        return message
    if not name.startswith(prefix):
        name = prefix + name
    return f"option {name!r}{where}{rest}"


def load_file(cls: type[D], path: str) -> D:
    """``from_mapping`` of a TOML file; errors name the file and the key."""
    return from_mapping(cls, load_toml(path), source=path)


def add_arguments(parser: argparse.ArgumentParser, cls: type) -> None:
    """Add one flag per field of the options dataclass ``cls`` (defaults suppressed: see ``parse``)."""
    for name, f in _fields(cls).items():
        flag = "--" + name.replace("_", "-")
        meta = f.metadata
        help_text = meta.get("help", "")
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        if default not in (None, [], ""):
            shown = ",".join(map(str, default)) if isinstance(default, list) else default
            help_text += f" (default: {shown})"
        tp, _ = _base_type(f.type)
        kwargs: dict[str, Any] = {"dest": name, "default": argparse.SUPPRESS, "help": help_text}
        if meta.get("metavar"):
            kwargs["metavar"] = meta["metavar"]
        if tp is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, **kwargs)
            continue
        choices = meta.get("choices")
        if choices is not None and not meta.get("metavar"):
            # argparse checks a fixed set of single values; a list's items, a registry's names (entry points
            # included) and values a metavar describes are checked by check_fields, as in a TOML file
            if isinstance(choices, (tuple, list)) and typing.get_origin(tp) not in (list, tuple):
                kwargs["choices"] = list(choices)
            else:
                kwargs["help"] += f" (one of: {', '.join(map(str, choices))})"
        if meta.get("repeat"):
            kwargs["action"] = "append"
        parser.add_argument(flag, **kwargs)


def load_toml(path: str) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file {path!r} not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path!r}: {exc}") from None
    return {k.replace("-", "_"): v for k, v in data.items()}


def build(cls: type[O], cli: dict[str, Any], file_values: dict[str, Any] | None = None,
          source: str = "") -> O:
    """Make the options: defaults, then ``file_values`` (from TOML, checked), then ``cli`` (from argparse)."""
    fields = _fields(cls)
    values: dict[str, Any] = {}
    for key, value in (file_values or {}).items():
        if key not in fields:
            raise ConfigError(f"unknown option {key!r} in {source or 'config'}; known: {', '.join(fields)}")
        values[key] = _convert(key, fields[key].type, value, source)
    for key, value in cli.items():
        if fields[key].metadata.get("repeat") and isinstance(value, list):
            value = [v for item in value for v in (item if isinstance(item, list) else [item])]
        values[key] = _convert(key, fields[key].type, value, "")
    options = cls(**values)
    options.validate()
    return options


def parse(cls: type[O], argv: Sequence[str], prog: str = "sbd run",
          description: str | None = None) -> O:
    """Parse ``argv`` (and the ``--config`` file it names) into ``cls``."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_arguments(parser, cls)
    cli = vars(parser.parse_args(list(argv)))
    file_values = load_toml(cli["config"]) if cli.get("config") else None
    return build(cls, cli, file_values, cli.get("config", ""))
