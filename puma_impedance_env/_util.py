"""Small shared helpers (parameter coercion)."""

from __future__ import annotations

from dataclasses import fields
from typing import Any, TypeVar

T = TypeVar("T")


def coerce_dataclass(cls: type[T], value: Any, name: str, allow_bool: bool = False) -> T | None:
    """Parameter dataclass from an instance, a dict of overrides or ``None``.

    ``None`` gives the defaults, unless ``allow_bool``: then ``None``/``False`` mean
    "off" (returns ``None``) and ``True`` the defaults.  Unknown keys raise a
    ``ValueError`` that lists the allowed ones.
    """
    if allow_bool:
        if value is None or value is False:
            return None
        if value is True:
            return cls()
    elif value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        unknown = set(value) - known
        if unknown:
            raise ValueError(f"{name}: unknown parameter(s) {sorted(unknown)}; allowed: {sorted(known)}")
        return cls(**value)
    kinds = "a bool, " if allow_bool else ""
    raise ValueError(f"{name} must be {cls.__name__}, a dict of overrides, {kinds}or None, got {type(value).__name__}")
