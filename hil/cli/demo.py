"""``hil demo``: the embedded default run of the README's quick start.

Until the closed loop lands this plays the paper's plant and load cell open loop: a fill, a hold
and a vent, printed as the load cell would report them.
"""

from __future__ import annotations

import argparse

import numpy as np
from rich.console import Console
from rich.table import Table

from hil.plant.model import PlantModel
from hil.plant.profile import load_plant_profile
from hil.sensors.loadcell import LoadCell
from hil.sensors.noise import calibrate_ar1
from hil.units import n_to_lbf


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demo", help="run the embedded default experiment")
    parser.add_argument("--plant", default="paper", help="plant profile name or path")
    parser.add_argument("--seed", type=int, default=1, help="noise seed")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    console = Console()
    profile = load_plant_profile(args.plant)
    model = PlantModel(profile)
    cell = LoadCell(profile.loadcell, np.random.default_rng(args.seed))
    noise = profile.loadcell.noise
    ar1 = calibrate_ar1(noise.sigma_lbf, noise.ma_window, noise.ma_reduction)
    console.print(
        f"[bold]vbs-hil[/] plant [cyan]{profile.name}[/]: fill {profile.fill.rate_lbf_per_s:g} "
        f"lbf/s ({profile.fill.model}), vent {profile.vent.rate_lbf_per_s:g} lbf/s "
        f"({profile.vent.model}), load cell {profile.loadcell.sample_rate_hz:g} Hz, noise "
        f"{noise.model} σ={noise.sigma_lbf:g} lbf (AR(1) φ={ar1.phi:.3f} calibrated to a "
        f"{noise.ma_window}-sample MA reduction of {noise.ma_reduction:.1%})"
    )
    table = Table("t (s)", "valves", "true F_R (lbf)", "measured (lbf)", "chamber (L)",
                  "cylinder (bar)", title="open loop: 5 s fill, 10 s hold, 5 s vent")
    state = model.initial_state()
    measured = []
    period = cell.period_s
    for k in range(round(25.0 / period) + 1):
        t = k * period
        fill, vent = 2.0 <= t < 7.0, 17.0 <= t < 22.0
        out = model.observe(state)
        reading = cell.sample(t, out.reaction_force_n)
        measured.append(reading.force_lbf)
        if k % round(1.0 / period) == 0:
            table.add_row(
                f"{t:5.1f}", "fill" if fill else "vent" if vent else "-",
                f"{n_to_lbf(out.reaction_force_n):7.2f}", f"{reading.force_lbf:7.2f}",
                f"{out.chamber_volume_m3 * 1000:6.2f}", f"{out.cylinder_pressure_pa / 1e5:6.1f}",
            )
        state = model.step(state, fill, vent, period)
    console.print(table)
    return 0
