"""Options of a command: one dataclass gives the CLI flags and the TOML keys, with the same names.

An unknown key or a value of the wrong type is a ``ConfigError`` that names the key; CLI flags override the
TOML file, which overrides the defaults.
"""
from __future__ import annotations

import argparse
import dataclasses
import tomllib
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Sequence, TypeVar

from common.keys import DEFAULT_SESSION, InvalidIdError, check_id


class ConfigError(ValueError):
    """A bad option; the message names the option (and the file when it came from one)."""


def option(default: Any = dataclasses.MISSING, help: str = "", *, repeat: bool = False,
           choices: Sequence[str] | None = None, metavar: str | None = None) -> Any:
    """A dataclass field that is also a command-line option. ``repeat``: a list given as repeated flags
    (``--connect A --connect B``) instead of one comma-separated value (``--ids 1,2,3``)."""
    meta = {"help": help, "repeat": repeat, "choices": choices, "metavar": metavar}
    if isinstance(default, list):
        return field(default_factory=lambda d=default: list(d), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class CommonOptions:
    """The options every ``sbd run <service>`` takes (WIRE.md, "The sbd command")."""

    session: str = option(DEFAULT_SESSION, "session id")
    id: str | None = option(None, "instance id (default: the robot/entity it serves)")
    mode: str = option("peer", "Zenoh mode", choices=("peer", "client"))
    connect: list[str] = option([], "Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447", repeat=True,
                                metavar="EP")
    listen: list[str] = option([], "Zenoh endpoint to listen on", repeat=True, metavar="EP")
    config: str | None = option(None, "TOML file with the same options", metavar="FILE")
    log_level: str = option("INFO", "logging level", choices=("DEBUG", "INFO", "WARNING", "ERROR"))

    def validate(self) -> None:
        """Checks across fields; subclasses extend it (call super)."""
        _check_id_option("session", self.session)
        if self.id is not None:
            _check_id_option("id", self.id)


def _check_id_option(name: str, value: str) -> None:
    try:
        check_id(value, name)
    except InvalidIdError as exc:
        raise ConfigError(f"option {name!r}: {exc}") from None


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
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        if not isinstance(value, list):
            raise ConfigError(f"option {name!r}{where}: expected a list, got {type(value).__name__}")
        return [_convert(name, item_tp, v, source) for v in value]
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
        if meta.get("choices"):
            kwargs["choices"] = list(meta["choices"])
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
