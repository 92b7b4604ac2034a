"""The checks of every argument, one rule for all: the env's, and the controllers' and residual layer's above it.

The rule: **numbers are real numbers** -- Python ``int``/``float`` or NumPy integer and
floating scalars (and arrays of those dtypes where several values are taken); ``bool``,
strings (even numeric ones), complex numbers, ``None`` and other objects are refused.
Where a parameter group is taken (``motor``, ``trajectory``, ...) the value is the
parameter class, a mapping of overrides of its fields, or ``None`` (the defaults).
Every refusal is a ``ValueError`` whose message names the parameter as the user wrote
it (``motor.v_max``, ``wall_position``, ...) and states its allowed range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import fields
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

__all__ = ["coerce_dataclass", "real_number", "real_array", "real_pair", "integer", "flag", "range_text"]


def coerce_dataclass(cls: type[T], value: Any, name: str, allow_bool: bool = False) -> T | None:
    """Parameter dataclass from an instance, a mapping of overrides or ``None``.

    ``None`` gives the defaults, unless ``allow_bool``: then ``None``/``False`` mean
    "off" (returns ``None``) and ``True`` the defaults.  Unknown keys raise a
    ``ValueError`` that lists the allowed ones; anything else (a number, a string, a
    list, ...) raises a ``ValueError`` naming ``name``.
    """
    if allow_bool:
        if value is None or value is False or (isinstance(value, np.bool_) and not value):
            return None
        if value is True or (isinstance(value, np.bool_) and value):
            return cls()
    elif value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        known = [f.name for f in fields(cls)]  # type: ignore[arg-type]
        unknown = [key for key in value if key not in known]
        if unknown:
            raise ValueError(
                f"{name}: unknown parameter(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(known)}"
            )
        return cls(**dict(value))
    kinds = "True/False, " if allow_bool else ""
    raise ValueError(
        f"{name} must be a {cls.__name__}, a mapping of overrides of its fields, {kinds}or None; "
        f"got {_shown(value)} ({type(value).__name__})"
    )


def _shown(value: Any, limit: int = 80) -> str:
    """``repr(value)``, shortened for messages."""
    try:
        text = repr(value)
    except Exception:  # pragma: no cover - a hostile __repr__
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _bound(x: float) -> str:
    """A bound for messages: ``2 pi`` for a full turn, else ``%g``."""
    if abs(abs(x) - 2.0 * math.pi) < 1e-12:
        return "-2 pi" if x < 0 else "2 pi"
    return f"{x:g}"


def range_text(minimum: float | None = None, positive: bool = False, maximum: float | None = None, unit: str = "") -> str:
    """The allowed range in interval notation, e.g. ``"in (0, 1000] V"`` or ``"finite"``."""
    low = 0.0 if positive and minimum is None else minimum
    suffix = f" {unit}" if unit else ""
    if low is None and maximum is None:
        return "finite" + suffix.rstrip()
    if maximum is None:
        return f"{'>' if positive else '>='} {_bound(low)}{suffix}"
    if low is None:
        return f"<= {_bound(maximum)}{suffix}"
    return f"in {'(' if positive else '['}{_bound(low)}, {_bound(maximum)}]{suffix}"


def _is_real_scalar(value: Any) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return False
    if isinstance(value, (int, float, np.integer, np.floating)):
        return True
    return isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf"


def real_number(
    value: Any,
    name: str,
    *,
    minimum: float | None = None,
    positive: bool = False,
    maximum: float | None = None,
    unit: str = "",
) -> float:
    """``value`` as a finite float within the range, or a ``ValueError`` naming ``name`` and the range.

    Real numbers only: ``bool``, strings and complex numbers are refused.

    :param minimum: inclusive lower bound.
    :param positive: require ``value > 0`` (or ``> minimum`` if both are given: then ``minimum`` is exclusive).
    :param maximum: inclusive upper bound.
    :param unit: the unit, for the message.
    """
    allowed = range_text(minimum, positive, maximum, unit)
    if not _is_real_scalar(value):
        raise ValueError(f"{name} must be a real number {allowed}; got {_shown(value)} ({type(value).__name__})")
    try:
        x = float(value)
    except OverflowError:  # an int beyond the float range
        x = math.inf
    low = 0.0 if positive and minimum is None else minimum
    if (
        not math.isfinite(x)
        or (low is not None and (x <= low if positive else x < low))
        or (maximum is not None and x > maximum)
    ):
        raise ValueError(f"{name} must be a real number {allowed}; got {_shown(value)}")
    return x


def real_array(
    value: Any,
    name: str,
    size: int,
    *,
    minimum: float | None = None,
    positive: bool = False,
    maximum: float | None = None,
    unit: str = "",
    scalar: bool = True,
    what: str = "values",
) -> np.ndarray:
    """``value`` as a read-only float array of ``size`` finite values within the range, or a ``ValueError``.

    Real numbers only (integer or floating values; no bools, strings, ``None`` or objects).

    :param size: the number of values (a scalar is broadcast to all of them if ``scalar``).
    :param what: what the values are, for the message (e.g. ``"angles"``).
    """
    allowed = range_text(minimum, positive, maximum, unit)
    count = f"a real number or {size} real numbers" if scalar else f"{size} real numbers"
    expected = f"{name} must be {count} ({what}), each {allowed}"
    arr = None
    if not isinstance(value, (str, bytes, Mapping)) and value is not None:
        try:
            arr = np.asarray(value)
        except (TypeError, ValueError, OverflowError):  # ragged or exotic
            arr = None
    if arr is None or arr.dtype.kind not in "iuf" or (arr.ndim == 0 and isinstance(value, (bool, np.bool_))):
        raise ValueError(f"{expected}; got {_shown(value)} ({type(value).__name__})")
    if arr.ndim == 0 and scalar:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise ValueError(f"{expected}; got shape {arr.shape}")
    arr = arr.astype(np.float64)
    low = 0.0 if positive and minimum is None else minimum
    bad = ~np.isfinite(arr)
    if low is not None:
        bad |= (arr <= low) if positive else (arr < low)
    if maximum is not None:
        bad |= arr > maximum
    if bad.any():
        raise ValueError(f"{expected}; got {_shown(value)}")
    arr.setflags(write=False)
    return arr


def real_pair(
    value: Any,
    name: str,
    *,
    minimum: float | None = None,
    positive: bool = False,
    maximum: float | None = None,
    unit: str = "",
) -> tuple[float, float]:
    """``value`` as a ``(low, high)`` pair of real numbers with ``low <= high`` within the range, or a ``ValueError``."""
    allowed = range_text(minimum, positive, maximum, unit)
    expected = f"{name} must be a (low, high) pair of real numbers {allowed} with low <= high, or None"
    if isinstance(value, (str, bytes, Mapping)) or value is None:
        raise ValueError(f"{expected}; got {_shown(value)} ({type(value).__name__})")
    try:
        items = list(value)
    except TypeError:
        raise ValueError(f"{expected}; got {_shown(value)} ({type(value).__name__})") from None
    if len(items) != 2:
        raise ValueError(f"{expected}; got {_shown(value)}")
    try:
        lo, hi = (real_number(v, name, minimum=minimum, positive=positive, maximum=maximum, unit=unit) for v in items)
    except ValueError:
        raise ValueError(f"{expected}; got {_shown(value)}") from None
    if lo > hi:
        raise ValueError(f"{expected}; got low > high: {_shown(value)}")
    return (lo, hi)


def integer(value: Any, name: str, *, minimum: int, maximum: int | None = None) -> int:
    """``value`` as an int within ``[minimum, maximum]``, or a ``ValueError`` naming ``name`` and the range.

    Integers only (``bool`` and floats are refused, even integral ones such as ``2.0``). Bounds of five digits and
    more are written with thousands separators (``[1, 10,000,000,000]``).
    """
    low, high = (f"{n:,}" if n is not None and abs(n) >= 10_000 else str(n) for n in (minimum, maximum))
    allowed = f"an integer >= {low}" if maximum is None else f"an integer in [{low}, {high}]"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be {allowed}; got {_shown(value)} ({type(value).__name__})")
    n = int(value)
    if n < minimum or (maximum is not None and n > maximum):
        raise ValueError(f"{name} must be {allowed}; got {_shown(value)}")
    return n


def flag(value: Any, name: str) -> bool:
    """``value`` as a bool (``True``/``False`` only), or a ``ValueError`` naming ``name``."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False; got {_shown(value)} ({type(value).__name__})")
    return bool(value)
