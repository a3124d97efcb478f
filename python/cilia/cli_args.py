"""Argument checks shared by the command-line modules: each names the option and its range."""

from __future__ import annotations

import math

import typer


def positive(value: float | None, name: str, unit: str) -> float | None:
    """``value`` if it is finite and > 0 (or ``None``); else a ``BadParameter`` for ``name``."""
    if value is not None and not (math.isfinite(value) and value > 0.0):
        raise typer.BadParameter(f"must be finite and > 0 ({unit}), got {value!r}", param_hint=name)
    return value


def numbers(text: str | None, count: int, name: str, what: str) -> tuple[float, ...] | None:
    """``count`` finite numbers from ``"a,b,..."`` (``x`` also separates, as in ``640x480``)."""
    if text is None:
        return None
    parts = [p for p in text.replace("x", ",").split(",") if p.strip()]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise typer.BadParameter(f"must be {what}, got {text!r}", param_hint=name)
    return values
