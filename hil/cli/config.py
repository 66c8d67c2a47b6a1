"""``hil config``: the bench settings in effect here and where each came from.

Reads the bench config (``vbs-hil.toml``, or ``[tool.vbs-hil]`` in ``pyproject.toml``, found from
the working directory upward, or ``$VBS_HIL_CONFIG``), applies the options given here as
``hil run`` would, and prints every setting with its source: ``FILE:key``, the option, or
``default``. A bad value in the file is a one-line error naming the file and the key (exit 3).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from hil.benchconfig import MAX_STUB_START_TIMEOUT_S, BenchConfig, load_bench_config
from hil.cli.argtypes import bounded_float
from hil.runner.controller import CONTROLLERS


def add_bench_arguments(parser: argparse.ArgumentParser, *, controller: bool = True,
                        clock: bool = True) -> None:
    """The options that override the bench config: ``--stub-timeout`` and, if asked for,
    ``--controller`` and ``--fast``/``--realtime`` (default None: the config's, else the
    default)."""
    if controller:
        parser.add_argument("--controller", choices=CONTROLLERS, default=None,
                            help="ma/kf: start the firmware stub; external: one already on the "
                            "bus (default: the bench config's, else kf)")
    if clock:
        group = parser.add_mutually_exclusive_group()
        group.add_argument("--fast", dest="fast", action="store_const", const=True, default=None,
                           help="simulated time in lock-step with the controller (the default "
                           "unless the bench config says clock = \"realtime\")")
        group.add_argument("--realtime", dest="fast", action="store_const", const=False,
                           help="wall-clock real time")
    parser.add_argument("--stub-timeout", default=None, metavar="S",
                        type=bounded_float(0.0, MAX_STUB_START_TIMEOUT_S, "s"),
                        help="how long the firmware stub process may take to come up (default: "
                        "the bench config's stub_start_timeout_s, else 60 s)")


def bench_from_args(args: argparse.Namespace) -> BenchConfig:
    """The bench config that applies here with this command's options over it."""
    bench = load_bench_config()
    apply_args(bench, args)
    return bench


def apply_args(bench: BenchConfig, args: argparse.Namespace) -> None:
    """Command-line options over the file's values (an option not given leaves them): the one
    merge every subcommand that reads the bench config uses. ``--bus`` keeps the file's bus
    keywords only for the bus the file names (:meth:`BenchConfig.override_bus`)."""
    bench.override("bus", getattr(args, "bus", None), "--bus")
    bench.override("controller", getattr(args, "controller", None), "--controller")
    fast = getattr(args, "fast", None)
    if fast is not None:
        bench.override("clock", "fast" if fast else "realtime",
                       "--fast" if fast else "--realtime")
    bench.override("stub_start_timeout_s", getattr(args, "stub_timeout", None), "--stub-timeout")
    for key in ("dbc", "mapping"):
        value = getattr(args, key, None)
        bench.override(key, Path(value) if value is not None else None, f"--{key}")
    bench.override_limits(dict(getattr(args, "limit", None) or []))


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    from hil.cli.argtypes import add_limit_argument

    parser = subparsers.add_parser(
        "config", help="the bench settings in effect here and where each came from",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bus", metavar="SPEC", help="as hil run --bus")
    add_bench_arguments(parser)
    add_limit_argument(parser)
    parser.add_argument("--json", action="store_true",
                        help="print the settings as JSON: key -> {value, source}")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from hil.cli.argtypes import limits_from

    limits_from(args.limit)  # a --limit that names no check: refused as hil run would
    bench = bench_from_args(args)  # a malformed --bus: refused naming it
    rows = bench.rows()
    if args.json:
        data: dict[str, Any] = {"file": str(bench.path) if bench.path else None}
        data["settings"] = {k: {"value": _jsonable(bench.value(k)), "source": source}
                            for k, _v, source in rows}
        print(json.dumps(data, indent=2))
        return 0
    print(f"bench config: {bench.path}" if bench.path else
          "bench config: none (no vbs-hil.toml or [tool.vbs-hil] in pyproject.toml from here "
          "upward; VBS_HIL_CONFIG names one)")
    width = max(len(k) for k, _v, _s in rows)
    value_width = min(max(len(v) for _k, v, _s in rows), 40)
    for key, value, source in rows:
        print(f"  {key:<{width}}  {value:<{value_width}}  {source}")
    return 0


def _jsonable(value: Any) -> Any:
    return str(value) if isinstance(value, Path) else value

