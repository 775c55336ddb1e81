"""Typed configuration trees: frozen dataclasses nested in one another (a run's config holds the
env's, which holds the reward's), loaded from YAML mappings, overridden by `--set KEY=VALUE`
and by command-line flags derived from the fields, and saved as YAML.

Every error is one `ConfigError` line naming the dotted key and what it accepts. A dataclass
checks its own values in `__post_init__` and raises `ConfigError(field, reason)`; the loader
prefixes the path of the section (`env.reward.r_expl: ...`).

Conventions a config class may declare (class attributes):
- `NAME_FIELD`: the field that picks a variant (`scheme` for rewards, `name` for models). A
  string given for the whole section means that field (`reward: sparse`), and setting it from
  the command line resets the section to that variant's defaults.
- `build(**values)` classmethod: how the section is made from its values (rewards take their
  scheme's study coefficients for those not given).
- `ALIASES`: short section names at the top level (`reward` for `env.reward`).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import types
import typing
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path

import yaml

from objnav_data.errors import ObjnavError


class ConfigError(ObjnavError):
    """A config value that is not accepted: `key: reason`."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(f"{key}: {reason}" if key else reason)
        self.key, self.reason = key, reason


def check(condition: bool, key: str, reason: str) -> None:
    """Raise ConfigError(key, reason) unless `condition`."""
    if not condition:
        raise ConfigError(key, reason)


def _hints(cls) -> dict:
    return typing.get_type_hints(cls)


def _describe(tp) -> str:
    if tp is int:
        return "a whole number"
    if tp is float:
        return "a finite number"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return " or ".join("null" if a is type(None) else _describe(a) for a in typing.get_args(tp))
    if origin is tuple:
        plural = {str: "strings", int: "whole numbers", float: "finite numbers", bool: "trues or falses"}
        item, fixed = _tuple_items(tp)
        if fixed is None:
            return f"a list of {plural.get(item, str(item))}"
        if len(set(fixed)) == 1:
            return f"a list of {len(fixed)} {plural.get(fixed[0], str(fixed[0]))}"
        return f"a list of {len(fixed)}: " + ", ".join(_describe(a) for a in fixed)
    if is_dataclass(tp):
        return f"a mapping of {tp.__name__} keys"
    return str(tp)


def _tuple_items(tp) -> tuple:
    """(the item type, None) for tuple[X, ...]; (None, the item types) for a fixed-length tuple."""
    args = typing.get_args(tp)
    if len(args) == 2 and args[1] is Ellipsis:
        return args[0], None
    return None, args


def _convert(tp, value, key: str, base=None):
    """`value` as type `tp`, or ConfigError naming `key`; `base` is a section's starting instance."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for a in args:
            if a is not type(None):
                try:
                    return _convert(a, value, key)
                except ConfigError:
                    pass
        raise ConfigError(key, f"takes {_describe(tp)}, got {value!r}")
    if is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if isinstance(value, str) and getattr(tp, "NAME_FIELD", None):
            value = {tp.NAME_FIELD: value}
        return from_dict(tp, value, prefix=f"{key}.", base=base)
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, str):  # YAML 1.1 reads 1e6 as a string
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            value = int(value)
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, str):  # YAML 1.1 reads 1e-4 as a string
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ConfigError(key, f"takes a finite number, got {value!r}")
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif origin is tuple:
        item, fixed = _tuple_items(tp)
        if isinstance(value, (list, tuple)) and (fixed is None or len(fixed) == len(value)):
            try:
                return tuple(_convert(item if fixed is None else fixed[i], v, key) for i, v in enumerate(value))
            except ConfigError:
                pass
    else:
        raise TypeError(f"config field {key} has a type the loader does not handle: {tp}")
    raise ConfigError(key, f"takes {_describe(tp)}, got {value!r}")


def _resolve_aliases(cls, data: dict, prefix: str) -> dict:
    aliases = getattr(cls, "ALIASES", {})
    if not aliases:
        return data
    data = dict(data)
    for short, full in aliases.items():
        if short not in data:
            continue
        section, _, leaf = full.rpartition(".")
        inner = dict(data.get(section) or {})
        if leaf in inner:
            raise ConfigError(prefix + short, f"given twice, as {short} and as {full}; keep one")
        inner[leaf] = data.pop(short)
        data[section] = inner
    return data


def _field_default(cls, name: str):
    f = next(f for f in fields(cls) if f.name == name)
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def from_dict(cls, data, prefix: str = "", base=None):
    """An instance of dataclass `cls` from a mapping; unknown keys and wrong types are errors.

    Keys not given take `base`'s values (the enclosing section's default instance, so a run's
    `env:` section starts from the run's env defaults, not EnvConfig's), except where the mapping
    picks another variant (`NAME_FIELD`), which starts from that variant's own defaults.
    """
    if not isinstance(data, dict):
        raise ConfigError(prefix.rstrip(".") or "config", f"takes a mapping of keys to values, got {data!r}")
    data = _resolve_aliases(cls, data, prefix)
    name_field = getattr(cls, "NAME_FIELD", None)
    if base is not None and name_field in data and data[name_field] != getattr(base, name_field):
        base = None
    hints = _hints(cls)
    known = [f.name for f in fields(cls) if f.init]
    for k in data:
        if k not in known:
            raise ConfigError(prefix + str(k), f"unknown key; known: {', '.join(known)}")
    values = {}
    for k in known:
        if k in data:
            inner = getattr(base, k) if base is not None else _field_default(cls, k)
            values[k] = _convert(hints[k], data[k], prefix + k, inner if is_dataclass(hints[k]) else None)
        elif base is not None:
            values[k] = getattr(base, k)
    try:
        build = getattr(cls, "build", None)
        return build(**values) if build is not None else cls(**values)
    except ConfigError as exc:
        raise ConfigError(prefix + exc.key, exc.reason) from None


def to_dict(obj) -> dict:
    """A config tree as plain YAML/JSON values (`from_dict` rebuilds it)."""
    out = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        if is_dataclass(v):
            v = to_dict(v)
        elif isinstance(v, tuple):
            v = list(v)
        out[f.name] = v
    return out


def _section_class(cls, parts: list[str]):
    for part in parts:
        cls = _hints(cls)[part]
    return cls


def apply(cls, data: dict, key: str, value, where: str) -> None:
    """Set dotted `key` to `value` in the plain tree `data` of config class `cls`."""
    *parents, name = key.split(".")
    aliases = getattr(cls, "ALIASES", {})
    if parents and parents[0] in aliases:
        parents = aliases[parents[0]].split(".") + parents[1:]
    elif not parents and name in aliases:
        *parents, name = aliases[name].split(".")
    node, section = data, cls
    for i, part in enumerate(parents):
        hints = _hints(section)
        if part not in hints or not is_dataclass(hints[part]):
            sections = [n for n, t in hints.items() if is_dataclass(t)] + list(aliases)
            raise ConfigError(".".join(parents[: i + 1]), f"{where}: not a config section; sections: "
                                                          f"{', '.join(sections) or 'none'}")
        section = hints[part]
        node = node.setdefault(part, {})
    known = [f.name for f in fields(section) if f.init]
    if name not in known:
        raise ConfigError(key, f"{where}: unknown key; known: {', '.join(known)}")
    if name == getattr(section, "NAME_FIELD", None) and parents:  # a new variant: its own defaults
        node.clear()
    node[name] = value


def with_settings(cfg, settings: list[str], given: list[tuple[str, object, str]] = (), where: str = "--set"):
    """`given` (key, value, which flag) pairs, then `--set KEY=VALUE` overrides (dotted keys, VALUE as
    YAML), type-checked like a YAML file; the config is checked once, with all of them applied."""
    cls = type(cfg)
    data = to_dict(cfg)
    for key, value, flag in given:
        apply(cls, data, key, value, flag)
    for item in settings:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError("", f"{where} {item!r}: expected KEY=VALUE, e.g. --set ppo.entropy_coef=0.02")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ConfigError(key, f"{where}: {text!r} is not a YAML value") from None
        apply(cls, data, key, value, f"{where} {item!r}")
    return from_dict(cls, data)


def load_yaml(cls, path: str | Path):
    """A config from a YAML file: one line for a missing file, bad YAML, or a bad value."""
    return config_of(cls, read_yaml(path), path)


def read_yaml(path: str | Path) -> dict:
    """A config file's mapping, as written (no defaults): one line for a missing file or bad YAML."""
    path = Path(path)
    if not path.is_file():
        raise ObjnavError(f"{path}: no such config file")
    try:
        data = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        where = getattr(exc, "problem_mark", None)
        at = f" at line {where.line + 1}" if where is not None else ""
        raise ObjnavError(f"{path}: not a YAML config{at}; a config is a mapping of keys to values") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ObjnavError(f"{path}: a config is a YAML mapping of keys to values")
    return data


def config_of(cls, data: dict, path: str | Path):
    """`from_dict`, its errors naming the file `data` came from."""
    try:
        return from_dict(cls, data)
    except ConfigError as exc:
        raise ConfigError(exc.key, f"{exc.reason} (in {path})") from None


def save_yaml(cfg, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))


# ----- flags derived from fields -----
@dataclass(frozen=True)
class Flag:
    """A command-line flag for the config keys `keys` (`--size` sets width and height)."""

    name: str
    keys: tuple[str, ...]
    help: str = ""


def field_of(cls, key: str) -> dataclasses.Field:
    *parents, name = key.split(".")
    section = _section_class(cls, parents)
    return next(f for f in fields(section) if f.name == name)


def add_flags(parser: argparse.ArgumentParser | argparse._ArgumentGroup, cls, flags: list[Flag]) -> None:
    """One option per Flag; its type and default come from the field (the default is shown)."""
    for flag in flags:
        key = flag.keys[0]
        *parents, name = key.split(".")
        tp = _hints(_section_class(cls, parents))[name]
        f = field_of(cls, key)
        default = f.default if f.default is not dataclasses.MISSING else None
        dest = flag.name.lstrip("-").replace("-", "_")
        text = f"{flag.help} " if flag.help else ""
        text += f"(config key {', '.join(flag.keys)}; default {default!r})"
        if tp is bool:
            parser.add_argument(flag.name, dest=dest, action=argparse.BooleanOptionalAction, default=None, help=text)
        elif typing.get_origin(tp) is tuple:
            parser.add_argument(flag.name, dest=dest, nargs="+", default=None, help=text, metavar=name.upper())
        else:
            parser.add_argument(flag.name, dest=dest, default=None, help=text, metavar=name.upper())


def flag_values(cls, args: argparse.Namespace, flags: list[Flag]) -> list[tuple[str, object, str]]:
    """(key, value, flag) for every flag given on the command line; a value is read as YAML, except
    for string fields, which take the text as it is."""
    out = []
    for flag in flags:
        value = getattr(args, flag.name.lstrip("-").replace("-", "_"))
        if value is None:
            continue
        *parents, name = flag.keys[0].split(".")
        tp = _hints(_section_class(cls, parents))[name]
        takes_text = tp is str or (typing.get_origin(tp) in (typing.Union, types.UnionType)
                                   and str in typing.get_args(tp))
        if isinstance(value, str) and not takes_text:
            try:
                value = yaml.safe_load(value)
            except yaml.YAMLError:
                raise ConfigError(flag.keys[0], f"{flag.name} {value!r} is not a value") from None
        out += [(k, value, flag.name) for k in flag.keys]
    return out


class UsageError(ObjnavError):
    """A command line argparse refused (unknown flag, missing value)."""


class OneLineParser(argparse.ArgumentParser):
    """argparse whose usage errors raise `UsageError` (one line, exit 2 from the CLI), no usage block.
    Flags are taken whole, never abbreviated: `--replay DIR` was `--replay-batch DIR`, refused as
    "replay.batch: takes a whole number", and a flag added later would make a script's abbreviation
    ambiguous."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> typing.NoReturn:
        raise UsageError(f"{message} (see {self.prog} --help)")
