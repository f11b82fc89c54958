"""``argparse`` value types shared by the subcommands (each error is an argparse error)."""

from __future__ import annotations

import argparse


def names(value: str) -> tuple[str, ...]:
    """``"a, b,c"`` -> ``("a", "b", "c")``; an empty list is an error."""
    out = tuple(v.strip() for v in value.split(",") if v.strip())
    if not out:
        raise argparse.ArgumentTypeError("expected a comma-separated list of names")
    return out


def ints(value: str) -> tuple[int, ...]:
    """``"3,1"`` -> ``(3, 1)``; a non-integer or an empty list is an error."""
    try:
        out = tuple(int(v) for v in value.split(",") if v.strip())
    except ValueError:
        msg = f"expected comma-separated integers, got {value!r}"
        raise argparse.ArgumentTypeError(msg) from None
    if not out:
        raise argparse.ArgumentTypeError("expected at least one trial id")
    return out


def positive_int(value: str) -> int:
    """An integer >= 1."""
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {n}")
    return n
