"""Typed `key=value` command-line overrides of a frozen config dataclass (no jax imports).

Nested configs take dotted keys (`agent.bc_lambda=0.02`); tuple fields take comma lists, with
or without brackets (`agent.controllers=[base0,base1]`).
"""

import dataclasses
from typing import Any, TypeVar

T = TypeVar("T")


def _coerce(kind: type, raw: str, key: str) -> Any:
    if kind is bool:
        if raw.lower() in ("true", "1", "yes"):
            return True
        if raw.lower() in ("false", "0", "no"):
            return False
        raise ValueError(f"bad value {raw!r} for {key}: expected true or false")
    if kind is tuple:
        items = [s.strip() for s in raw.strip().strip("[]()").split(",") if s.strip()]
        if not items:
            raise ValueError(f"bad value {raw!r} for {key}: expected a list such as [a,b]")
        return tuple(items)
    try:
        return kind(raw)
    except ValueError:
        raise ValueError(f"bad value {raw!r} for {key}: expected {kind.__name__}") from None


def field_names(cfg, prefix: str = "") -> list[str]:
    """All settable keys of a (nested) config dataclass instance, dotted for nested ones."""
    names = []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            names += field_names(value, f"{prefix}{f.name}.")
        else:
            names.append(prefix + f.name)
    return names


def _set(cfg: Any, key: str, raw: str, full_key: str) -> Any:
    head, _, rest = key.partition(".")
    current = getattr(cfg, head)
    if rest:
        return dataclasses.replace(cfg, **{head: _set(current, rest, raw, full_key)})
    return dataclasses.replace(cfg, **{head: _coerce(type(current), raw, full_key)})


def apply_overrides(cfg: T, argv: list[str]) -> T:
    """Returns `cfg` with `key=value` overrides, each coerced to the type of the current value.

    Args:
      cfg: a (possibly nested) frozen dataclass instance.
      argv: arguments such as `["task=cup_cup", "agent.tau=0.01"]`.

    Returns:
      The new config.

    Raises:
      ValueError: naming the valid keys for an unknown key or a bare word, or the expected type
        for a value that does not parse.
    """
    names = field_names(cfg)
    for arg in argv:
        key, sep, raw = arg.partition("=")
        if not sep or key not in names:
            what = f"unknown key {key!r}" if sep else f"expected key=value, got {arg!r}"
            raise ValueError(f"{what}; valid keys: {', '.join(names)}")
        cfg = _set(cfg, key, raw, key)
    return cfg


def parse_overrides(cls: type[T], argv: list[str]) -> T:
    """Builds `cls()` with `key=value` overrides (see `apply_overrides`)."""
    return apply_overrides(cls(), argv)
