"""Typed configuration: dataclasses loaded strictly from YAML and `key.sub=value` overrides.

Any dataclass tree works (the trainer's `TrainConfig` is one). Rules:

- Unknown keys are an error naming the source (file or "command line") and the dotted key;
  a wrong type is an error naming the key, the expected type and the value.
- A YAML file may start from another with `base: other.yaml` (resolved relative to the file);
  the file's own keys are merged over the base's, recursively for mappings.
- Overrides are `dotted.key=value` with the value parsed as YAML (`ppo.lr=1e-4`,
  `env.tasks={main: 4}`, `ssd.subskills=[pick,place]`, `policy.resnet=null`).
- Floats written `1e-4` (which YAML 1.1 reads as a string) are accepted for float fields.
- `from_dict(..., exact=True)` is the loader of JSON data files (scene and episode specs): there a
  number must be a JSON number (no strings, no `3.0` for an int field); ints stay valid floats.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")

BASE_KEY = "base"


class ConfigError(ValueError):
    """A configuration file or override that does not fit the typed schema."""


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _coerce(tp: Any, value: Any, where: str, exact: bool = False) -> Any:
    """Check `value` against the annotation `tp` (converting where lossless) or raise ConfigError.

    With `exact`, numbers are not parsed from strings and floats are not taken for ints.
    """
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None:
            if type(None) in args:
                return None
            raise ConfigError(f"{where}: expected {_type_name(tp)}, got null")
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(arg, value, where, exact)
            except ConfigError as e:
                errors.append(e)
        if len(errors) == 1:  # `X | None`: X's own error names the exact field that is wrong
            raise errors[0]
        raise ConfigError(f"{where}: expected {_type_name(tp)}, got {value!r}")
    if origin is typing.Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{where}: expected one of {list(typing.get_args(tp))}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping for {tp.__name__}, got {value!r}")
        return _build(tp, value, where, exact)
    if origin in (dict, Mapping) or tp is dict:
        kt, vt = typing.get_args(tp) or (Any, Any)
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        return {_coerce(kt, k, f"{where}.{k}", exact): _coerce(vt, v, f"{where}.{k}", exact)
                for k, v in value.items()}
    if origin in (list, tuple, Sequence) or tp in (list, tuple):
        args = typing.get_args(tp)
        if isinstance(value, str | bytes) or not isinstance(value, Sequence):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}: {value!r}")
            return tuple(_coerce(a, v, f"{where}[{i}]", exact)
                         for i, (a, v) in enumerate(zip(args, value, strict=True)))
        et = args[0] if args else Any
        items = [_coerce(et, v, f"{where}[{i}]", exact) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple or tp is tuple else items
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected true/false, got {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if exact:
            raise ConfigError(f"{where}: expected int, got {value!r}")
        if isinstance(value, float) and value.is_integer():
            return int(value)  # 1e6 written for an int field
        if isinstance(value, str):
            try:
                f = float(value)
            except ValueError:
                f = None
            if f is not None and f.is_integer():
                return int(f)
        raise ConfigError(f"{where}: expected int, got {value!r}")
    if tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str) and not exact:
            try:
                return float(value)
            except ValueError:
                pass
        raise ConfigError(f"{where}: expected float, got {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{where}: expected a string, got {value!r}")
    if isinstance(tp, type):
        if isinstance(value, tp):
            return value
        raise ConfigError(f"{where}: expected {tp.__name__}, got {value!r}")
    return value


@functools.cache
def _schema(cls: type) -> tuple[dict[str, Any], dict[str, dataclasses.Field]]:
    """(type hints, init fields) of a dataclass, resolved once per class (get_type_hints is slow)."""
    return typing.get_type_hints(cls), {f.name: f for f in dataclasses.fields(cls) if f.init}


def _build(cls: type[T], data: Mapping, where: str, exact: bool = False) -> T:
    hints, fields = _schema(cls)
    kwargs = {}
    for key, value in data.items():
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(f"{where}.{key}: unknown key (known keys of {cls.__name__}: {known})".lstrip("."))
        kwargs[key] = _coerce(hints[key], value, f"{where}.{key}".lstrip("."), exact)
    for key, f in fields.items():
        if key not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where}.{key}: missing (a required field of {cls.__name__})".lstrip("."))
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where or cls.__name__}: {e}") from e


def from_dict(cls: type[T], data: Mapping | None, source: str = "<dict>", *, exact: bool = False) -> T:
    """Build `cls` from a nested mapping; `source` (a file name) prefixes every error.

    `exact=True` for JSON data (see the module docstring): numbers must already be numbers.
    """
    try:
        return _build(cls, data or {}, "", exact)
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}") from None


def to_dict(cfg: Any) -> dict:
    """The plain nested dict of a config (YAML- and JSON-serialisable)."""
    def plain(v):
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, Mapping):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [plain(x) for x in v]
        return v
    return plain(cfg)


def _field_type(cls: Any, key: str) -> Any:
    """The dataclass type of field `key` of dataclass `cls` (unwrapping Optional), else None."""
    if cls is None or not dataclasses.is_dataclass(cls):
        return None
    tp = typing.get_type_hints(cls).get(key)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        tp = next((a for a in typing.get_args(tp) if dataclasses.is_dataclass(a)), None)
    return tp if dataclasses.is_dataclass(tp) else None


def merge(base: Mapping, over: Mapping, cls: Any = None) -> dict:
    """Recursive merge of `over` into `base`.

    With a schema `cls`, only dataclass-typed fields merge key by key; a dict-typed field (like
    `env.tasks`) in `over` replaces the base's whole dict, so a derived config can drop tasks.
    Without a schema every mapping merges.
    """
    out = dict(base)
    for k, v in over.items():
        sub = _field_type(cls, k)
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) and (cls is None or sub is not None):
            out[k] = merge(out[k], v, sub)
        else:
            out[k] = v
    return out


def read_yaml(path: Path | str, cls: Any = None, _seen: tuple[Path, ...] = ()) -> dict:
    """A YAML config file as a dict, with its `base:` chain merged in."""
    path = Path(path).resolve()
    if path in _seen:
        raise ConfigError(f"{path}: `base:` cycle through {[str(p) for p in _seen]}")
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: config file not found") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    base = data.pop(BASE_KEY, None)
    if base is not None:
        if not isinstance(base, str):
            raise ConfigError(f"{path}: {BASE_KEY}: expected a file name, got {base!r}")
        data = merge(read_yaml(path.parent / base, cls, (*_seen, path)), data, cls)
    return data


def parse_override(text: str) -> tuple[list[str], Any]:
    """`a.b.c=value` -> (["a", "b", "c"], parsed value)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"command line: override {text!r} is not of the form key.sub=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as e:
        raise ConfigError(f"command line: override {text!r}: value is not valid YAML: {e}") from None
    return key.strip().split("."), value


def _check_path(cls: type, parts: list[str], text: str) -> None:
    """Fail early, naming the override, when its dotted key is not a field (dict fields end the walk)."""
    tp: Any = cls
    for i, part in enumerate(parts):
        if not dataclasses.is_dataclass(tp):
            return
        hints = typing.get_type_hints(tp)
        if part not in hints:
            known = ", ".join(sorted(hints))
            raise ConfigError(f"command line: {text!r}: unknown key {'.'.join(parts[:i + 1])} "
                              f"(known keys of {tp.__name__}: {known})")
        tp = hints[part]
        if typing.get_origin(tp) in (typing.Union, types.UnionType):
            dcs = [a for a in typing.get_args(tp) if dataclasses.is_dataclass(a)]
            tp = dcs[0] if dcs else tp


def apply_overrides(cls: type, data: Mapping, overrides: Sequence[str]) -> dict:
    """Set each `dotted.key=value` exactly at its path (`env.tasks.main=4` changes one entry,
    `env.tasks={main: 4}` replaces the dict)."""
    out = dict(data)
    for text in overrides:
        parts, value = parse_override(text)
        _check_path(cls, parts, text)
        out = _set(out, parts, value)
    return out


def _set(data: Mapping, parts: list[str], value: Any) -> dict:
    out = dict(data)
    if len(parts) == 1:
        out[parts[0]] = value
        return out
    inner = out.get(parts[0])
    out[parts[0]] = _set(inner if isinstance(inner, Mapping) else {}, parts[1:], value)
    return out


def load_config(cls: type[T], path: Path | str | None = None, overrides: Sequence[str] = (),
                base: Mapping | None = None) -> T:
    """`cls` from (its defaults ← `base` dict ← YAML file ← overrides), validated strictly.

    `cls` must be constructible without arguments (every field has a default).
    """
    data = to_dict(cls())
    if base:
        data = merge(data, base, cls)
    source = "defaults"
    if path is not None:
        data = merge(data, read_yaml(path, cls), cls)
        source = str(path)
        from_dict(cls, data, source)  # blame the file itself before any override is applied
    data = apply_overrides(cls, data, overrides)
    return from_dict(cls, data, f"{source} + command line" if overrides else source)


def dump_yaml(cfg: Any) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)
