"""Plant profiles: the simulated ballast hardware, as typed and validated plain data.

A profile is a TOML file under ``fixtures/plants/``. Forces are given in lbf (the domain's unit),
everything else in SI with the unit in the key's name. :func:`load_plant_profile` refuses unknown
keys, wrong types and impossible combinations, naming the file and the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hil.config import from_table, load_toml, spec
from hil.errors import ConfigError
from hil.paths import fixtures_dir
from hil.plant.gas import ambient_pressure_pa
from hil.sensors.profile import LoadCellProfile


@dataclass(frozen=True)
class EnvironmentProfile:
    """Where the vehicle sits: the default depth and the water and air around it."""

    depth_m: float = spec(6.096, ge=0.0, le=11_000.0, doc="depth of the chamber (20 ft)")
    seawater_density_kg_per_m3: float = spec(1025.0, ge=900.0, le=1100.0)
    air_temperature_c: float = spec(20.0, gt=-2.0, lt=60.0)


@dataclass(frozen=True)
class VehicleProfile:
    """The vehicle apart from the chamber's air."""

    wet_weight_lbf: float = spec(
        60.0, gt=0.0, le=10_000.0,
        doc="weight in water with an empty chamber: the reaction force at empty"
    )


@dataclass(frozen=True)
class ChamberProfile:
    """The open-bottom air ballast chamber."""

    volume_max_l: float = spec(
        30.0, gt=0.0, le=10_000.0, doc="air beyond this spills out of the bottom")
    initial_volume_l: float = spec(
        6.64, ge=0.0, le=10_000.0, doc="air volume at the start, at initial depth")

    def validate(self) -> None:
        if self.initial_volume_l > self.volume_max_l:
            raise ConfigError(
                f"{self.initial_volume_l:g} L does not fit a chamber of volume_max_l = "
                f"{self.volume_max_l:g} L",
                field="initial_volume_l",
            )


@dataclass(frozen=True)
class CylinderProfile:
    """The compressed-air supply (default: an AL80 scuba cylinder)."""

    water_volume_l: float = spec(11.1, gt=0.0, le=1000.0)
    initial_pressure_bar: float = spec(207.0, gt=0.0, le=1000.0, doc="absolute")


@dataclass(frozen=True)
class FillProfile:
    """The fill valve and the supply line behind it.

    ``rate_lbf_per_s`` is what the paper measured: the buoyancy rate with the valve open, at
    ``reference_depth_m`` and a full cylinder. The other models derive their orifice from it, so a
    model change keeps that reference point and changes only how the rate varies.
    """

    model: str = spec(
        "constant",
        choices=("constant", "regulated", "cylinder"),
        doc="constant mass flow (the paper); choked orifice behind a first-stage regulator; "
        "orifice fed straight from the cylinder",
    )
    rate_lbf_per_s: float = spec(6.0, gt=0.0, le=1000.0)
    reference_depth_m: float = spec(6.096, ge=0.0, le=11_000.0)
    regulator_pressure_bar: float = spec(
        9.5, gt=0.0, le=1000.0, doc="intermediate pressure above ambient")


@dataclass(frozen=True)
class VentProfile:
    """The vent valve: constant mass flow (the paper) or flow driven by the gas-column head."""

    model: str = spec("constant", choices=("constant", "gas_head"))
    rate_lbf_per_s: float = spec(6.0, gt=0.0, le=1000.0,
                                 doc="at reference_depth_m and reference_volume_l")
    reference_depth_m: float = spec(6.096, ge=0.0, le=11_000.0)
    reference_volume_l: float = spec(
        13.3, gt=0.0, le=10_000.0, doc="gas_head only: chamber volume of the rate")


@dataclass(frozen=True)
class IntegrationProfile:
    """How finely the plant is integrated where no closed form applies."""

    max_step_s: float = spec(0.001, gt=0.0, le=0.001)


@dataclass(frozen=True)
class PlantProfile:
    """Everything the bench simulates: the ballast plant and the load cell that measures it."""

    name: str = spec("default")
    environment: EnvironmentProfile = field(default_factory=EnvironmentProfile)
    vehicle: VehicleProfile = field(default_factory=VehicleProfile)
    chamber: ChamberProfile = field(default_factory=ChamberProfile)
    cylinder: CylinderProfile = field(default_factory=CylinderProfile)
    fill: FillProfile = field(default_factory=FillProfile)
    vent: VentProfile = field(default_factory=VentProfile)
    integration: IntegrationProfile = field(default_factory=IntegrationProfile)
    loadcell: LoadCellProfile = field(default_factory=LoadCellProfile)

    def validate(self) -> None:
        ambient_bar = (
            ambient_pressure_pa(
                self.environment.depth_m, self.environment.seawater_density_kg_per_m3
            )
            / 1e5
        )
        if self.cylinder.initial_pressure_bar <= ambient_bar:
            raise ConfigError(
                f"{self.cylinder.initial_pressure_bar:g} bar cannot fill a chamber at "
                f"{ambient_bar:.3f} bar ambient ({self.environment.depth_m:g} m): "
                "expected more than the ambient pressure",
                field="cylinder.initial_pressure_bar",
            )
        if self.fill.model == "regulated":
            needed = ambient_bar + self.fill.regulator_pressure_bar
            if self.cylinder.initial_pressure_bar < needed:
                raise ConfigError(
                    f"a regulator set {self.fill.regulator_pressure_bar:g} bar above ambient "
                    f"needs at least {needed:.2f} bar in the cylinder, which holds "
                    f"{self.cylinder.initial_pressure_bar:g} bar",
                    field="fill.regulator_pressure_bar",
                )


def plant_profile_path(name_or_path: str | Path = "paper") -> Path:
    """The file a plant profile name (``fixtures/plants/NAME.toml``) or path stands for.

    Raises:
        ConfigError: for a name that is no shipped profile.
    """
    path = Path(name_or_path)
    if path.suffix != ".toml" and not path.exists():
        candidate = fixtures_dir() / "plants" / f"{name_or_path}.toml"
        if not candidate.exists():
            known = sorted(p.stem for p in (fixtures_dir() / "plants").glob("*.toml"))
            raise ConfigError(
                f"no plant profile named {str(name_or_path)!r}; known: {', '.join(known)}, "
                "or a path to a .toml file"
            )
        path = candidate
    return path


def load_plant_profile(name_or_path: str | Path = "paper") -> PlantProfile:
    """Load a plant profile by name (``fixtures/plants/NAME.toml``) or by path."""
    path = plant_profile_path(name_or_path)
    table = load_toml(path, "a plant profile (.toml)")
    table.setdefault("name", path.stem)
    return from_table(PlantProfile, table, source=str(path))
