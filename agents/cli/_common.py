"""Helpers shared by the command-line modules."""

from __future__ import annotations

import argparse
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
    """``"0,1,2"`` -> ``(0, 1, 2)``: distinct training seeds (argparse type)."""
    from agents.envs import MAX_TRAINING_SEED

    try:
        seeds = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated integers, got {text!r}") from None
    if not seeds:
        raise argparse.ArgumentTypeError("give at least one seed")
    if any(not 0 <= s <= MAX_TRAINING_SEED for s in seeds):
        raise argparse.ArgumentTypeError(f"seeds must be integers in [0, {MAX_TRAINING_SEED:,}] (larger seeds are the "
                                         f"evaluations'), got {text!r}")  # fmt: skip
    if len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"seeds must be distinct, got {text!r}")
    return seeds
