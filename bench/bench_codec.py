"""Micro-benchmark of the protocol codec's hot path: encode and decode of one frame, and the
whole paper run it serves, this tree against another side by side.

A fast paper run makes ~3150 samples, each four codec calls (LoadCell encoded by the bench and
decoded by the controller, ValveCmd the other way) and four frames built; issue 12 asks the
whole run for >= 3000x real time, ~33 us a sample for everything.

    .venv/bin/python bench/bench_codec.py [--rounds 7] [--number 20000]
    .venv/bin/python bench/bench_codec.py --before /path/to/other/tree [--runs 5]

In this process (always): per frame, in alternation round by round, the codec's straight-line
code (``now``, :mod:`hil.protocol.straight`), its general path (``general``: the hand-written
packer or cantools, what every frame took before the straight-line code) and the codec forced
through cantools' ``Message.encode``/``decode`` (``cantools``), for fixtures/vbs.dbc (Intel)
and fixtures/vbs-alt.dbc (Motorola, CRC-16); then a frame's constructor against dataclass' own.
Best and median of the rounds (the best is the least disturbed by other load).

``--before TREE`` (a checkout of another commit, e.g. ``git archive <commit> | tar -x -C TREE``)
adds two comparisons, each a pair of processes started in alternation (A B A B ...) so that a
shared machine's drift hits both alike, and the median of the pairwise ratios: the same public
``encode``/``decode`` calls under ``PYTHONPATH=TREE`` and under this tree, and the CPU seconds
of a whole paper ``run_bench`` (KF ±1.25, files written, the default lock-step link) after a
warm-up run in the same process.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PAPER_S = 315.0


def _frames():
    from hil.protocol import (
        ControllerState,
        ControllerStatus,
        LoadCell,
        Setpoint,
        ValveCmd,
        ValveMode,
    )
    return [
        LoadCell(force_lbf=-12.34, counter=11, motors_running=True),
        ValveCmd(fill=True, vent=False, mode=ValveMode.REGULATE, echo_counter=11,
                 estimate_lbf=3.21),
        Setpoint(setpoint_lbf=15.0, deadband_lbf=1.25),
        ControllerStatus(state=ControllerState.RUN, rejected_crc=3, counter=7),
    ]


def _codecs(**kwargs):
    from hil.paths import fixtures_dir
    from hil.protocol import load_codec
    return {"vbs": load_codec(**kwargs),
            "alt": load_codec(fixtures_dir() / "vbs-alt.dbc", fixtures_dir() / "vbs-alt.toml",
                              **kwargs)}


def _calls(codec, general: bool = False) -> dict[str, object]:
    """name -> a call of no arguments, one per frame and operation."""
    out = {}
    for frame in _frames():
        msg = codec.encode(frame)
        name = type(frame).__name__
        if general:
            out[f"{name} encode"] = lambda f=frame: codec._encode_general(f, False)
            out[f"{name} decode"] = lambda m=msg: codec._decode_general(m)
        else:
            out[f"{name} encode"] = lambda f=frame: codec.encode(f)
            out[f"{name} decode"] = lambda m=msg: codec.decode(m)
    return out


def _per_call_us(fn, number: int) -> float:
    return timeit.timeit(fn, number=number) / number * 1e6


def in_process(rounds: int, number: int) -> None:
    """Straight-line, general and cantools paths of this tree, round by round in turn."""
    from hil.protocol import ControllerStatus, LoadCell, Setpoint, ValveCmd
    now, reference = _codecs(), _codecs(force_cantools=True)
    print(f"per call, µs: best of {rounds} rounds of {number} (median in brackets)\n")
    print("| DBC | frame, call | now (straight-line) | general path | cantools path "
          "| general / now |\n|---|---|---|---|---|---|")
    for dbc in ("vbs", "alt"):
        columns = [_calls(now[dbc]), _calls(now[dbc], general=True),
                   _calls(reference[dbc])]
        got: dict[str, list[list[float]]] = {k: [[], [], []] for k in columns[0]}
        for _ in range(rounds):
            for key in got:
                for i, calls in enumerate(columns):
                    got[key][i].append(_per_call_us(calls[key], number))
        for key, (a, b, c) in got.items():
            cells = " | ".join(f"{min(x):.2f} ({statistics.median(x):.2f})" for x in (a, b, c))
            ratio = statistics.median(y / x for x, y in zip(a, b, strict=True))
            print(f"| {dbc} | {key} | {cells} | {ratio:.2f}× |")
    print("\nframe constructors, µs (dataclass' own __init__ on an identical twin class)\n")
    print("| frame | now | dataclass | dataclass / now |\n|---|---|---|---|")
    for cls in (LoadCell, ValveCmd, Setpoint, ControllerStatus):
        twin = dataclasses.dataclass(frozen=True, slots=True)(type(cls.__name__, (), {
            "__annotations__": dict(cls.__annotations__),
            **{f.name: f.default for f in dataclasses.fields(cls)
               if f.default is not dataclasses.MISSING}}))
        values = [1.5, 2] + [False] * (len(dataclasses.fields(cls)) - 2)
        a, b = [], []
        for _ in range(rounds):
            a.append(_per_call_us(lambda c=cls, v=values: c(*v), number))
            b.append(_per_call_us(lambda c=twin, v=values: c(*v), number))
        ratio = statistics.median(y / x for x, y in zip(a, b, strict=True))
        print(f"| {cls.__name__} (positional) | {min(a):.2f} | {min(b):.2f} | {ratio:.2f}× |")


# --- two trees, as processes ---------------------------------------------------------------


def _worker_calls(number: int) -> dict[str, float]:
    out = {}
    for dbc, codec in _codecs().items():
        for key, fn in _calls(codec).items():
            fn()
            out[f"{dbc} {key}"] = _per_call_us(fn, number)
    return out


def _worker_run(seed: int) -> dict[str, float]:
    from hil.runner.run import RunOptions, run_bench
    with tempfile.TemporaryDirectory() as folder:
        run_bench(RunOptions(controller="kf", deadband_lbf=1.25, seed=seed,
                             out_dir=Path(folder) / "warm-up"))
        start = time.process_time()
        run_bench(RunOptions(controller="kf", deadband_lbf=1.25, seed=seed,
                             out_dir=Path(folder) / "run"))
        return {"run": time.process_time() - start}


def _spawn(tree: Path | None, *args: str) -> dict[str, float]:
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = str(tree)  # ahead of this tree's editable install
    out = subprocess.run([sys.executable, __file__, *args], env=env, cwd=tempfile.gettempdir(),
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.splitlines()[-1])


def two_trees(before: Path, runs: int, number: int) -> None:
    check = _spawn(before, "--where")
    if not check["where"].startswith(str(before.resolve())):
        raise SystemExit(f"--before {before}: its hil is not imported ({check['where']})")
    now_got: list[dict[str, float]] = []
    before_got: list[dict[str, float]] = []
    for _ in range(runs):
        now_got.append(_spawn(None, "--worker-calls", str(number)))
        before_got.append(_spawn(before, "--worker-calls", str(number)))
    print(f"\nper call, µs, this tree against {before} (processes in alternation, "
          f"{runs} pairs, medians)\n")
    print("| DBC, frame, call | now | before | before / now |\n|---|---|---|---|")
    for key in now_got[0]:
        a = [g[key] for g in now_got]
        b = [g[key] for g in before_got]
        ratio = statistics.median(y / x for x, y in zip(a, b, strict=True))
        print(f"| {key} | {statistics.median(a):.2f} | {statistics.median(b):.2f} "
              f"| {ratio:.2f}× |")
    a, b = [], []
    for i in range(runs):
        a.append(_spawn(None, "--worker-run", str(i))["run"])
        b.append(_spawn(before, "--worker-run", str(i))["run"])
    ratio = statistics.median(y / x for x, y in zip(a, b, strict=True))
    ma, mb = statistics.median(a), statistics.median(b)
    print(f"\n| whole paper run_bench, files written, CPU ({runs} pairs) | now | before "
          f"| before / now |\n|---|---|---|---|")
    print(f"| KF ±1.25, lock-step | {ma * 1e3:.0f} ms ({PAPER_S / ma:,.0f}×) "
          f"| {mb * 1e3:.0f} ms ({PAPER_S / mb:,.0f}×) | {ratio:.2f}× |")
    print(f"  each: now {', '.join(f'{x * 1e3:.0f}' for x in a)} ms; "
          f"before {', '.join(f'{x * 1e3:.0f}' for x in b)} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--number", type=int, default=20000)
    parser.add_argument("--before", type=Path, metavar="TREE",
                        help="another checkout to compare per call and whole runs with")
    parser.add_argument("--runs", type=int, default=5, help="pairs of processes for --before")
    parser.add_argument("--worker-calls", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--worker-run", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--where", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.where:
        import hil
        print(json.dumps({"where": str(Path(hil.__file__).resolve())}))
        return
    if args.worker_calls is not None:
        print(json.dumps(_worker_calls(args.worker_calls)))
        return
    if args.worker_run is not None:
        print(json.dumps(_worker_run(args.worker_run)))
        return
    sys.path.insert(0, str(HERE))
    from machine import describe
    print(f"machine: {describe()}; load average {os.getloadavg()[0]:.1f} at the start\n")
    in_process(args.rounds, args.number)
    if args.before is not None:
        two_trees(args.before, args.runs, max(args.number // 4, 1000))
    print(f"\nload average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
