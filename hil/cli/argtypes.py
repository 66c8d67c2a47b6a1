"""argparse types shared by the subcommands: a bad number is a usage error (exit 3) that says
what was expected, never a traceback."""

from __future__ import annotations

import argparse
import math


def _finite_float(text: str, *, strict: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value < 0 or (strict and value == 0):
        raise argparse.ArgumentTypeError(f"expected a number {'>' if strict else '>='} 0, "
                                         f"got {text}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    return _finite_float(text, strict=True)


def non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    return _finite_float(text, strict=False)


def non_negative_int(text: str) -> int:
    """argparse type: a whole number >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text}")
    return value


def bounded_float(low: float, high: float, unit: str, *, low_open: bool = True):
    """argparse type: a finite number in ``(low, high]`` (``[low, high]`` with
    ``low_open=False``), the range stated in the error. Every physical option has one: a number
    that passes ``> 0`` can still overflow the physics (``--latency-ms 1e308``)."""
    low_op = ">" if low_open else ">="

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        inside = (value > low if low_open else value >= low) and value <= high
        if not (math.isfinite(value) and inside):
            raise argparse.ArgumentTypeError(
                f"expected a number {low_op} {low:g} and <= {high:g} {unit}, got {text}")
        return value

    parse.__name__ = "number"  # argparse names the type in its own messages
    return parse


def bounded_int(low: int, high: int, what: str = ""):
    """argparse type: a whole number in ``[low, high]``, the range stated in the error."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(
                f"expected a whole number >= {low} and <= {high}{' ' + what if what else ''}, "
                f"got {text}")
        return value

    parse.__name__ = "whole number"
    return parse


#: Plausible ranges of the physical options, generous but finite (docs/reliability.md).
MAX_DURATION_S = 7 * 24 * 3600.0  # a week: the longest a scenario may be
MAX_LATENCY_MS = 1000.0  # a controller that answers a second late is no closed loop
MAX_DEADBAND_LBF = 100.0  # the DBC's Deadband_lbf signal: [0, 100] lbf
MAX_TIMEOUT_S = 3600.0

duration_s = bounded_float(0.0, MAX_DURATION_S, "s")
latency_ms = bounded_float(0.0, MAX_LATENCY_MS, "ms", low_open=False)
MIN_DEADBAND_LBF = 0.01  # the DBC's Deadband_lbf resolution: a smaller band is sent as 0
deadband_lbf = bounded_float(MIN_DEADBAND_LBF, MAX_DEADBAND_LBF,
                             "lbf (the DBC's Deadband_lbf range and resolution)",
                             low_open=False)
seconds = bounded_float(0.0, MAX_TIMEOUT_S, "s", low_open=False)
seed = bounded_int(0, 2**64 - 1)


def bus_log_name(text: str) -> str:
    """argparse type: a bus log's file name inside ``--out``, with a suffix python-can writes
    and reads back (not ``.txt``; not ``.mf4``: see :func:`hil.files.check_bus_log_name`)."""
    from hil.errors import ConfigError
    from hil.files import check_bus_log_name

    try:
        return check_bus_log_name(text)
    except ConfigError as error:
        raise argparse.ArgumentTypeError(error.message) from None


def parse_limit(text: str) -> tuple[str, float]:
    """argparse type: ``NAME=BOUND``."""
    name, eq, bound = text.partition("=")
    try:
        if not eq:
            raise ValueError
        return name.strip(), float(bound)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected NAME=BOUND like valves.max_opens_per_min=20, got {text!r}") from None


def limits_from(pairs: list[tuple[str, float]] | None) -> dict[str, float]:
    """``--limit`` options as a dict, checked against the known checks."""
    from hil.checks import resolve_limits

    limits = dict(pairs or [])
    resolve_limits(limits)  # refuses names that are no check
    return limits


def add_limit_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--limit", type=parse_limit, action="append", metavar="NAME=BOUND",
                        help="judge a check by another bound, e.g. valves.max_opens_per_min=20 "
                        "(repeatable)")
