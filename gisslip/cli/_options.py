"""Option types shared by the subcommands: each checks its range, so a bad value is a usage error (exit 2).

argparse prints ``gisslip CMD: error: argument --limit: expected a percent in (0, 100], found '250'``
and exits 2, before any file is read.
"""

from __future__ import annotations

import argparse
import math


def _number(text: str, kind: type = float):
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a {'whole ' if kind is int else ''}number, found {text!r}"
        ) from None


def finite_positive(text: str) -> float:
    """A finite number > 0 (ranges, distances, spacings in metres)."""
    value = _number(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, found {text!r}")
    return value


def finite_nonnegative(text: str) -> float:
    """A finite number >= 0."""
    value = _number(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, found {text!r}")
    return value


def finite(text: str) -> float:
    """Any finite number."""
    value = _number(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, found {text!r}")
    return value


def slip_limit(text: str) -> float:
    """A slip limit in percent, in (0, 100]."""
    value = _number(text)
    if not (math.isfinite(value) and 0 < value <= 100):
        raise argparse.ArgumentTypeError(f"expected a slip limit in percent in (0, 100], found {text!r}")
    return value


def at_least_one(text: str) -> int:
    """A whole number >= 1 (workers, counts)."""
    value = _number(text, int)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, found {text!r}")
    return value


def headings(text: str) -> list:
    """One heading or a comma list: degrees clockwise from north in [0, 360), or 'worst'."""
    out: list = []
    for item in (h.strip() for h in text.split(",")):
        if not item:
            continue
        if item.lower() == "worst":
            out.append("worst")
            continue
        value = _number(item)
        if not (math.isfinite(value) and 0 <= value < 360):
            raise argparse.ArgumentTypeError(f"expected degrees in [0, 360) or 'worst', found {item!r}")
        out.append(value)
    if not out:
        raise argparse.ArgumentTypeError(f"expected degrees in [0, 360) or 'worst', found {text!r}")
    return out


def heading(text: str):
    """One heading: degrees clockwise from north in [0, 360), or 'worst'."""
    out = headings(text)
    if len(out) != 1:
        raise argparse.ArgumentTypeError(f"expected one heading in [0, 360) or 'worst', found {text!r}")
    return out[0]


def point(text: str) -> tuple[float, float]:
    """``X,Y``: two finite numbers."""
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected X,Y (two numbers), found {text!r}")
    x, y = (finite(v) for v in parts)
    return x, y


def port(text: str) -> int:
    """A TCP port, 0-65535 (0: a free one)."""
    from gisslip.errors import InputError
    from gisslip.net import parse_port

    try:
        return parse_port(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(exc.reason) from None


def host(text: str) -> str:
    """A host name or address that resolves."""
    from gisslip.errors import InputError
    from gisslip.net import resolve_host

    try:
        return resolve_host(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(exc.reason) from None
