"""Typed configuration: nested dataclasses to and from plain dicts / YAML, with dotted overrides.

Every configuration object of the package is a dataclass whose fields all have defaults and whose
types are ``bool``, ``int``, ``float``, ``str``, ``None``-able versions of those, tuples / lists of
them, or another such dataclass. :func:`from_dict` checks names and types and says which key is wrong;
:func:`load_yaml` is the one loader of YAML files (the experiment and data configs use it).

>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Optim:
...     lr: float = 1e-3
...     betas: tuple[float, float] = (0.9, 0.999)
>>> config = from_dict(Optim, {"lr": "5e-4"})  # YAML reads 5e-4 as a string
>>> apply_overrides(config, ["betas=[0.5, 0.9]"])
Optim(lr=0.0005, betas=(0.5, 0.9))
>>> from_dict(Optim, {"learning_rate": 1}, "optim")
Traceback (most recent call last):
...
evstereo.config.ConfigError: unknown config key 'optim.learning_rate'; known keys: betas, lr
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import yaml

from evstereo.errors import EvstereoError
from evstereo.io_utils import atomic_write_text, check_input_file

T = TypeVar("T")


class ConfigError(EvstereoError, ValueError):
    """A configuration value or key that does not fit the typed configuration."""


#: The most characters of a value an error message quotes (the rest is elided).
MAX_QUOTED_CHARS = 120
#: The most values a YAML file the package wrote may expand to through its aliases.
MAX_YAML_VALUES = 1_000_000


class _UniqueKeysLoader(yaml.SafeLoader):
    """PyYAML's safe loader refusing a mapping that gives one key twice (PyYAML keeps the last
    silently, so ``lr: 1e-3`` ... ``lr: 1e-4`` further down would train with the second)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.setdefault(key, key_node.start_mark)
                except TypeError:  # an unhashable key: PyYAML's own error names it
                    continue
                if first is not key_node.start_mark:
                    raise yaml.constructor.ConstructorError(
                        None,
                        None,
                        f"the key {quoted(key)} is given twice (first at line {first.line + 1})",
                        key_node.start_mark,
                    )
        return super().construct_mapping(node, deep=deep)


class _PlainDataLoader(_UniqueKeysLoader):
    """PyYAML's safe loader without aliases: ``*name`` is refused where it appears.

    An alias repeats a node without repeating its text, so eight nested levels of them turn 1 KB
    into a document of hundreds of millions of values (an "alias bomb"). No config needs them.
    """

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, f"found the alias *{event.anchor}; aliases are not accepted", event.start_mark
            )
        return super().compose_node(parent, index)


class _BoundedAliasLoader(_UniqueKeysLoader):
    """PyYAML's safe loader, refusing a document whose aliases expand to more than
    :data:`MAX_YAML_VALUES` values, or that contains itself."""

    def compose_document(self):
        node = super().compose_document()
        if node is not None and _expanded_values(node, {}) > MAX_YAML_VALUES:
            raise yaml.composer.ComposerError(
                None, None, f"its aliases expand to more than {MAX_YAML_VALUES:,} values", node.start_mark
            )
        return node


def _expanded_values(node: yaml.Node, sizes: dict[int, int | None]) -> int:
    """How many values ``node`` stands for once every alias is written out (shared nodes counted once each)."""
    key = id(node)
    if key in sizes:
        if sizes[key] is None:
            raise yaml.composer.ComposerError(None, None, "a node contains itself", node.start_mark)
        return sizes[key]
    sizes[key] = None
    if isinstance(node, yaml.SequenceNode):
        size = 1 + sum(_expanded_values(child, sizes) for child in node.value)
    elif isinstance(node, yaml.MappingNode):
        size = 1 + sum(_expanded_values(k, sizes) + _expanded_values(v, sizes) for k, v in node.value)
    else:
        size = 1
    sizes[key] = size
    return size


class _NoAliasDumper(yaml.SafeDumper):
    """PyYAML's safe dumper writing every value out, never as an alias of an earlier one."""

    def ignore_aliases(self, data) -> bool:
        return True


def parse_yaml(text: str, aliases: bool = False):
    """The plain data of a YAML document: what ``yaml.safe_load`` gives, without alias bombs.

    Args:
        aliases: False (configs and overrides): any alias (``*name``) is refused. True (files the
            package writes, calibrations): aliases are accepted while the document they make holds
            at most :data:`MAX_YAML_VALUES` values.

    Raises:
        yaml.YAMLError: not YAML, or refused aliases; :func:`yaml_problem` says it in one line.
        RecursionError: nested too deeply.
    """
    loader = _BoundedAliasLoader if aliases else _PlainDataLoader
    return yaml.load(text, Loader=loader)  # noqa: S506 - both are SafeLoader subclasses


def dump_yaml(document) -> str:
    """``document`` as YAML text, with no aliases (what :func:`parse_yaml` reads back)."""
    return yaml.dump(document, Dumper=_NoAliasDumper, sort_keys=False)


def yaml_problem(exc: yaml.YAMLError) -> str:
    """What is wrong with a YAML document, in one line (``"found the alias *a ... at line 3, column 5"``)."""
    problem = getattr(exc, "problem", None) or getattr(exc, "context", None) or type(exc).__name__
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{problem}{where}"


def quoted(value: Any) -> str:
    """``repr(value)``, cut to :data:`MAX_QUOTED_CHARS` characters for an error message."""
    text = repr(value)
    if len(text) <= MAX_QUOTED_CHARS:
        return text
    return f"{text[:MAX_QUOTED_CHARS]}... ({len(text):,} characters)"


def to_dict(config: Any) -> dict:
    """A dataclass (nested) as a plain dict of YAML-friendly values (tuples become lists)."""
    if not dataclasses.is_dataclass(config):
        raise TypeError(f"expected a dataclass instance, got {type(config).__name__}")
    return _plain(config)


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def from_dict(cls: type[T], data: dict | None, where: str = "") -> T:
    """Build dataclass ``cls`` from ``data``; missing keys take their defaults.

    Raises:
        ConfigError: for an unknown key (listing the known ones) or a value of the wrong type.
    """
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(f"{where or cls.__name__}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown config key {quoted(_join(where, unknown[0]))}; known keys: {', '.join(sorted(fields))}"
        )
    values = {name: _convert(hints[name], value, _join(where, name)) for name, value in data.items()}
    return cls(**values)


def _join(where: str, name: str) -> str:
    return f"{where}.{name}" if where else name


def _convert(hint: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in (a for a in args if a is not type(None)):
            try:
                return _convert(option, value, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: cannot be {quoted(value)}")
    if dataclasses.is_dataclass(hint):
        if dataclasses.is_dataclass(value):
            return value
        return from_dict(hint, value, where)
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: must be one of {list(args)}, got {quoted(value)}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {quoted(value)}")
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            items = [_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value)]
        elif origin is tuple and args:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
            items = [_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value))]
        else:
            item_type = args[0] if args else Any
            items = [_convert(item_type, v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {quoted(value)}")
        return dict(value)
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected true/false, got {quoted(value)}")
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{where}: expected an integer, got {quoted(value)}")
        return value
    if hint is float:
        if isinstance(value, str):
            # YAML 1.1 reads "1e-3" (no dot) as a string: accept a finite number written so.
            try:
                number = float(value)
            except ValueError:
                number = math.nan
            if math.isfinite(number):
                return number
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {quoted(value)}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: must be a finite number, got {quoted(value)}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {quoted(value)}")
        return value
    if isinstance(hint, type) and not isinstance(value, hint):
        raise ConfigError(f"{where}: expected {hint.__name__}, got {quoted(value)}")
    return value


def apply_overrides(config: T, overrides: list[str] | tuple[str, ...]) -> T:
    """Return a copy of ``config`` with ``key.sub=value`` overrides applied (values parsed as YAML).

    Example: ``apply_overrides(cfg, ["optim.lr=1e-3", "data.crop=[96, 128]"])``.
    """
    data = to_dict(config)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {quoted(item)} must look like key=value")
        key, raw = item.split("=", 1)
        key = key.strip()
        node = data
        parts = key.split(".")
        for i, part in enumerate(parts[:-1]):
            if not isinstance(node.get(part), dict):
                raise ConfigError(
                    f"unknown config key {quoted('.'.join(parts[: i + 1]))} in override {quoted(item)}"
                )
            node = node[part]
        if parts[-1] not in node:
            raise ConfigError(
                f"unknown config key {quoted(key)} in override {quoted(item)}; known keys here: "
                f"{', '.join(sorted(node))}"
            )
        try:
            node[parts[-1]] = parse_yaml(raw) if raw.strip() else ""
        except yaml.YAMLError as exc:
            raise ConfigError(
                f"override {quoted(item)}: its value is not plain YAML data ({yaml_problem(exc)})"
            ) from None
        except RecursionError:
            raise ConfigError(f"override {quoted(item)}: its value is nested too deeply") from None
    return from_dict(type(config), data)


def read_yaml(path: str | os.PathLike) -> dict:
    """The mapping a YAML file holds (``{}`` for a file that says ``{}``).

    Raises:
        ConfigError: naming the file: missing, not YAML, a key given twice, empty (nothing but
            blanks and comments: a truncated file, or one never filled in; ``{}`` takes every
            default), or not a mapping at the top level.
    """
    path = check_input_file(path, "config file", ConfigError)
    try:
        document = parse_yaml(path.read_text())
        if document is None:
            raise ConfigError(
                f"{path}: the config file is empty (no setting, only blanks or comments): write the "
                "settings, or `{}` to take every default (the paper's)"
            )
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({yaml_problem(exc)})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a YAML config: not UTF-8 text (a binary file?)") from None
    except RecursionError:
        raise ConfigError(f"{path}: not a usable YAML config: nested too deeply") from None
    if not isinstance(document, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(document).__name__}")
    return document


def load_yaml(
    cls: type[T],
    path: str | os.PathLike,
    overrides: list[str] | tuple[str, ...] = (),
    build: Callable[[dict], T] | None = None,
) -> T:
    """The package's one YAML config loader: read ``path`` into dataclass ``cls`` and apply ``overrides``.

    Args:
        build: turns the file's mapping into the config instead of ``from_dict(cls, mapping)`` (to
            read one section of the file, or a config saved by an earlier version).

    Raises:
        ConfigError: naming the file and the offending key.
    """
    document = read_yaml(path)
    try:
        config = build(document) if build is not None else from_dict(cls, document)
        return apply_overrides(config, overrides)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc


def save_yaml(config: Any, path: str | os.PathLike) -> Path:
    """Write a dataclass config as YAML, atomically."""
    return atomic_write_text(path, dump_yaml(to_dict(config)))


def diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Human-readable differences between two config dicts, e.g. ``["model.use_mga: True != False"]``."""
    lines = []
    for key in sorted(set(a) | set(b)):
        name = _join(prefix, key)
        if key not in a:
            lines.append(f"{name}: missing != {b[key]!r}")
        elif key not in b:
            lines.append(f"{name}: {a[key]!r} != missing")
        elif isinstance(a[key], dict) and isinstance(b[key], dict):
            lines.extend(diff(a[key], b[key], name))
        elif a[key] != b[key]:
            lines.append(f"{name}: {a[key]!r} != {b[key]!r}")
    return lines
