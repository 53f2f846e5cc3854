"""Typed `key=value` command-line overrides of a frozen config dataclass (no jax imports).

Nested configs take dotted keys (`agent.bc_lambda=0.02`); tuple fields take comma lists, with
or without brackets (`agent.controllers=[base0,base1]`).
"""

import dataclasses
import inspect
import re
import sys
from typing import Any, Callable, TypeVar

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
    if kind is int:  # whole numbers also as 2e5 or 200_000
        try:
            return int(raw)
        except ValueError:
            pass
        try:
            value = float(raw)
        except ValueError:
            value = float("nan")
        if value.is_integer():
            return int(value)
        raise ValueError(f"bad value {raw!r} for {key}: expected a whole number "
                         "such as 200000 or 2e5")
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
    check_keys(argv, field_names(cfg))
    for arg in argv:
        key, _, raw = arg.partition("=")
        cfg = _set(cfg, key, raw, key)
    return cfg


def check_keys(argv: list[str], names: list[str]) -> None:
    """A ValueError naming the valid keys for an argument that is not `key=value` of `names`."""
    for arg in argv:
        key, sep, _ = arg.partition("=")
        if not sep or key not in names:
            what = f"unknown key {key!r}" if sep else f"expected key=value, got {arg!r}"
            raise ValueError(f"{what}; valid keys: {', '.join(names)}")


def parse_overrides(cls: type[T], argv: list[str]) -> T:
    """Builds `cls()` with `key=value` overrides (see `apply_overrides`)."""
    return apply_overrides(cls(), argv)


USER_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError,
               PermissionError)
HELP_WORDS = ("--help", "-h", "help")


def guarded(main: Callable[[list[str]], int], prog: str) -> Callable[..., int]:
    """Wraps a CLI's `main(argv) -> status`: a user mistake becomes one line and status 2.

    `main` raises ValueError, FileNotFoundError, NotADirectoryError or PermissionError for bad
    input (before writing anything); this prints `<prog>: error: <message>` to stderr.
    """

    def wrapper(argv: list[str] | None = None) -> int:
        try:
            return main(sys.argv[1:] if argv is None else argv)
        except USER_ERRORS as err:
            print(f"{prog}: error: {err}", file=sys.stderr)
            return 2

    return wrapper


def field_docs(cls: type) -> dict[str, str]:
    """One-line descriptions of a config dataclass's fields, read from their source comments.

    A field's description is its trailing `# ...` comment, or the comment lines just above it.
    """
    try:
        lines = inspect.getsource(cls).splitlines()
    except (OSError, TypeError):
        return {}
    docs, above = {}, []
    for ln in lines:
        text = ln.strip()
        if text.startswith("#"):
            above.append(text.lstrip("# ").strip())
            continue
        m = re.match(r"(\w+): [^=]+=.*?(?:#\s*(.*))?$", text)
        if m:
            docs[m.group(1)] = m.group(2) or " ".join(above)
        above = []
    return docs


def settings_help(cfg, prefix: str = "") -> list[str]:
    """`key=default  description` lines for every settable key of a (nested) config."""
    docs = field_docs(type(cfg))
    out = []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out += settings_help(value, f"{prefix}{f.name}.")
            continue
        shown = ",".join(value) if isinstance(value, tuple) else str(value).lower() \
            if isinstance(value, bool) else str(value)
        out.append(f"  {prefix + f.name + '=' + shown:<34} {docs.get(f.name, '')}")
    return out
