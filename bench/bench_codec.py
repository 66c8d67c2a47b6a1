"""Micro-benchmark of the protocol codec's hot path: encode and decode of one frame.

The bench runs ~3150 LoadCell/ValveCmd round trips per 315 s simulated run and aims at >= 1000x
real time through the bus, so each encode and each decode must stay well under ~15 us.

    .venv/bin/python bench/bench_codec.py [--repeat 7] [--number 20000]

Prints the best of ``--repeat`` runs (the least disturbed by other load) and the median, per
frame, next to cantools' own ``Message.encode``/``decode`` for comparison.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import timeit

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

    codec = load_codec()
    print(f"python {platform.python_version()} on {platform.machine()}, {platform.platform()}")
    print(f"{'frame':<18}{'op':<18}{'best us':>10}{'median us':>12}")
    for frame in FRAMES:
        name = type(frame).__name__
        msg = codec.encode(frame)
        data = bytes(msg.data)
        message = codec.message(type(frame))
        values = message.decode(data, decode_choices=False)
        rows = [
            ("encode", lambda f=frame: codec.encode(f)),
            ("decode", lambda m=msg: codec.decode(m)),
            ("cantools encode", lambda m=message, v=values: m.encode(v, strict=False)),
            ("cantools decode", lambda m=message, d=data: m.decode(d, decode_choices=False)),
        ]
        for op, fn in rows:
            best, median = _time(fn, args.repeat, args.number)
            print(f"{name:<18}{op:<18}{best:>10.2f}{median:>12.2f}")


if __name__ == "__main__":
    main()
