"""Typed `key=value` command-line overrides of a frozen config dataclass (no jax imports)."""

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
    try:
        return kind(raw)
    except ValueError:
        raise ValueError(f"bad value {raw!r} for {key}: expected {kind.__name__}") from None


def parse_overrides(cls: type[T], argv: list[str]) -> T:
    """Builds `cls()` with `key=value` overrides, each coerced to the type of its default.

    Args:
      cls: a dataclass whose fields all have defaults.
      argv: arguments such as `["task=cup_cup", "episodes=10"]`.

    Returns:
      The config.

    Raises:
      ValueError: naming the valid keys for an unknown key or a bare word, or the expected type
        for a value that does not parse.
    """
    defaults = cls()
    names = [f.name for f in dataclasses.fields(cls)]
    values = {}
    for arg in argv:
        key, sep, raw = arg.partition("=")
        if not sep or key not in names:
            what = f"unknown key {key!r}" if sep else f"expected key=value, got {arg!r}"
            raise ValueError(f"{what}; valid keys: {', '.join(names)}")
        values[key] = _coerce(type(getattr(defaults, key)), raw, key)
    return dataclasses.replace(defaults, **values)
