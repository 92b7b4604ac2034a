"""Helpers shared by the command-line modules."""

from __future__ import annotations

from typing import Any

import yaml


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["key=value", ...]`` -> dict, each value parsed as YAML (numbers, booleans, lists)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise ValueError(f"--set {item}: the value is not YAML ({' '.join(str(exc).split())})") from None
    return out


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0,1,2"`` -> ``(0, 1, 2)``."""
    try:
        seeds = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise ValueError(f"seeds must be comma-separated integers, got {text!r}") from None
    if not seeds:
        raise ValueError("give at least one seed")
    from controllers.experiments.options import MAX_SEED

    if any(not 0 <= s <= MAX_SEED for s in seeds):
        raise ValueError(f"seeds must be integers in [0, {MAX_SEED}], got {text!r}")
    return seeds
