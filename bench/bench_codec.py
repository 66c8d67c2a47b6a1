"""Micro-benchmark of the protocol codec's hot path: encode and decode of one frame.

The bench runs ~3150 LoadCell/ValveCmd round trips per 315 s simulated run and aims at >= 1000x
real time through the bus, so each encode and each decode must stay well under ~15 us.

    .venv/bin/python bench/bench_codec.py [--repeat 7] [--number 20000]

Prints the best of ``--repeat`` runs (the least disturbed by other load) and the median, per
frame, for the codec on its hand-written packer (``fast``), the same codec forced through
cantools' ``Message.encode``/``decode`` (``cantools path``: what a Motorola or multiplexed DBC
gets), and the ratio of the two, measured side by side in one run: the reason the fast path is
kept for Intel, non-multiplexed messages. Then the same for fixtures/vbs-alt.dbc, which is all
cantools path.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import timeit

from hil.paths import fixtures_dir
from hil.protocol import (
    ControllerState,
    ControllerStatus,
    LoadCell,
    Setpoint,
    ValveCmd,
    ValveMode,
    load_codec,
)

FRAMES = [
    LoadCell(force_lbf=-12.34, counter=201, motors_running=True),
    ValveCmd(fill=True, vent=False, mode=ValveMode.REGULATE, echo_counter=201, estimate_lbf=3.21),
    Setpoint(setpoint_lbf=15.0, deadband_lbf=1.25),
    ControllerStatus(state=ControllerState.RUN, rejected_crc=3, counter=17),
]


def _time(fn, repeat: int, number: int) -> tuple[float, float]:
    runs = [t / number * 1e6 for t in timeit.repeat(fn, repeat=repeat, number=number)]
    return min(runs), statistics.median(runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--number", type=int, default=20000)
    args = parser.parse_args()

    fast = load_codec()
    slow = load_codec(force_cantools=True)
    print(f"python {platform.python_version()} on {platform.machine()}, {platform.platform()}")
    print(f"{'frame':<18}{'op':<8}{'fast us':>9}{'cantools path us':>18}{'ratio':>8}"
          f"{'  (medians)':>14}")
    for frame in FRAMES:
        name = type(frame).__name__
        msg = fast.encode(frame)
        for op, a, b in (("encode", lambda f=frame: fast.encode(f), lambda f=frame: slow.encode(f)),
                         ("decode", lambda m=msg: fast.decode(m), lambda m=msg: slow.decode(m))):
            best_a, med_a = _time(a, args.repeat, args.number)
            best_b, med_b = _time(b, args.repeat, args.number)
            print(f"{name:<18}{op:<8}{best_a:>9.2f}{best_b:>18.2f}{best_b / best_a:>7.1f}x"
                  f"   {med_a:.2f} / {med_b:.2f}")
    alt = load_codec(fixtures_dir() / "vbs-alt.dbc", fixtures_dir() / "vbs-alt.toml")
    for frame in FRAMES:
        # 4-bit counters on the alt DBC
        for name in ("counter", "echo_counter"):
            if hasattr(frame, name):
                frame = dataclasses.replace(frame, **{name: getattr(frame, name) % 16})
        msg = alt.encode(frame)
        for op, fn in (("encode", lambda f=frame: alt.encode(f)),
                       ("decode", lambda m=msg: alt.decode(m))):
            best, median = _time(fn, args.repeat, args.number)
            print(f"alt {type(frame).__name__:<14}{op:<8}{'':>9}{best:>18.2f}"
                  f"{'':>8}   median {median:.2f}")


if __name__ == "__main__":
    main()
