"""What every ``reach-jax`` command shares: JSON on stdout, notes on stderr, counted nouns."""

from __future__ import annotations

import json
import math
import sys

from reach_jax.errors import ReachJaxError


class CLIError(ReachJaxError):
    """A command-line input error (file missing, bad columns, an output folder that does not exist)."""


def finite_or_none(x):
    """``x`` with every non-finite float (NaN, ±inf) replaced by None, recursively through dicts and lists."""
    if isinstance(x, dict):
        return {k: finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_or_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def print_json(obj) -> None:
    """Print ``obj`` as strict JSON on stdout (NaN and inf become null: ``NaN`` is not JSON)."""
    print(json.dumps(finite_or_none(obj), indent=2, allow_nan=False))


def note(text: str) -> None:
    print(f"reach-jax: note: {text}", file=sys.stderr)


def plural(n: int, word: str) -> str:
    """``1 target``, ``3 targets``."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"
