"""Plant plus load cell for the paper's 315 s experiment: how many times faster than real time.

Run: ``.venv/bin/python bench/bench_plant.py`` (or ``make bench``). The loop is the one the bench
runs per load-cell sample: one exact plant interval, one load-cell reading, and a bang-bang
decision on the reading (so valves switch as in the paper), with no bus.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe

from hil.plant.model import PlantModel
from hil.plant.profile import load_plant_profile
from hil.sensors.loadcell import LoadCell

DURATION_S = 315.0


def run_once(profile_name: str, seed: int) -> float:
    profile = load_plant_profile(profile_name)
    model = PlantModel(profile)
    cell = LoadCell(profile.loadcell, np.random.default_rng(seed))
    state = model.initial_state()
    period = cell.period_s
    fill = vent = False
    start = time.perf_counter()
    for k in range(round(DURATION_S / period)):
        t = k * period
        setpoint = 45.0 if (t // 52.5) % 2 == 0 else 15.0
        reading = cell.sample(t, model.observe(state).reaction_force_n)
        error = reading.force_lbf - setpoint
        fill, vent = error > 5.0, error < -5.0
        state = model.step(state, fill, vent, period)
    return time.perf_counter() - start


def main() -> None:
    print(f"machine: {describe()}")
    for name in ("paper", "field"):
        times = [run_once(name, seed) for seed in range(15)]
        best, median = min(times), statistics.median(times)
        print(
            f"plant+loadcell [{name}] 315 s: median {median * 1e3:.1f} ms "
            f"({DURATION_S / median:,.0f}x real time), best {best * 1e3:.1f} ms "
            f"({DURATION_S / best:,.0f}x)"
        )


if __name__ == "__main__":
    main()
