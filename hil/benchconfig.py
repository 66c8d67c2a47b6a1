"""The bench PC's settings: ``vbs-hil.toml`` (or ``[tool.vbs-hil]`` in ``pyproject.toml``).

A bench keeps its adapter, bit rates, controller, protocol files, limits, output folder and clock
in one file instead of typing them on every command. :func:`find_config` looks for it from the
working directory upward (the first folder holding either file wins; ``vbs-hil.toml`` before
``pyproject.toml``), or takes the file named by ``$VBS_HIL_CONFIG`` (``none``: no file at all).
``hil run``, ``hil sweep``, ``hil watch``, ``hil replay``, ``hil check`` (of a bus log),
``hil config`` and the pytest plugin read it; an option given on the command line wins over it,
and it wins over the defaults. The ``[bus]`` keywords belong to the bus the file names: a
command-line bus on the same interface and channel keeps them (its own ``@bitrate`` first),
another bus gets none (:meth:`BenchConfig.override_bus`).

The file (every key optional; paths are relative to the file's folder)::

    controller = "external"            # ma, kf or external
    clock = "realtime"                 # fast or realtime
    out = "runs"                       # where run folders go (hil run without --out)
    dbc = "board.dbc"                  # the controller's DBC and the mapping onto the bench's
    mapping = "board-mapping.toml"     # roles (docs/protocol.md)
    stub_start_timeout_s = 60          # how long the firmware stub process may take to start

    [bus]
    spec = "pcan:PCAN_USBBUS1"         # or interface = "pcan" and channel = "PCAN_USBBUS1"
    bitrate = 500000
    data_bitrate = 2000000             # CAN FD's data phase
    fd = true
    [bus.options]                      # any other can.Bus keyword, passed as is
    f_clock_mhz = 80

    [limits]
    "valves.max_opens_per_min" = 12

Every value is checked when the file is read: a bad one is a :class:`~hil.errors.ConfigError`
naming the file and the key (``hil`` prints it on one line and exits 3).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.errors import ConfigError

CONFIG_FILE = "vbs-hil.toml"
PYPROJECT = "pyproject.toml"
PYPROJECT_TABLE = ("tool", "vbs-hil")
#: A path to the bench config, or ``none`` for no file at all (tests, a clean run).
ENV_VAR = "VBS_HIL_CONFIG"

#: The clocks a run keeps (``hil run --fast/--realtime``, ``clock``, the plugin's ``hil_clock``).
CLOCKS = ("fast", "realtime")
#: The firmware stub process's default start-up allowance: the slow qemu guest took 21.8 s under
#: a bus flood, so 20 s was too tight; a stub that is up prints its ready line at once anyway.
DEFAULT_STUB_START_TIMEOUT_S = 60.0
MAX_STUB_START_TIMEOUT_S = 3600.0
#: can.Bus keywords that have a key of their own here, so [bus.options] cannot say them twice.
OWN_BUS_KEYS = ("interface", "channel", "bitrate", "data_bitrate", "fd", "bustype")

#: Every setting ``hil config`` shows, with its default and what it means.
DEFAULTS: dict[str, tuple[Any, str]] = {
    "bus": (None, "bus spec; none: the in-process virtual bus (stub) or python-can's config"),
    "bus.bitrate": (None, "nominal bit rate, bit/s (can.Bus bitrate)"),
    "bus.data_bitrate": (None, "CAN FD data-phase bit rate, bit/s (can.Bus data_bitrate)"),
    "bus.fd": (None, "open the bus for CAN FD (can.Bus fd; SocketCAN: on by default)"),
    "controller": ("kf", "ma, kf (the firmware stub) or external (a board on the bus)"),
    "clock": ("fast", "fast (simulated time) or realtime (wall clock)"),
    "out": (Path("runs"), "folder for run folders (hil run without --out)"),
    "dbc": (None, "the controller's DBC (default: fixtures/vbs.dbc)"),
    "mapping": (None, "mapping of the bench's roles onto the DBC's messages and signals"),
    "stub_start_timeout_s": (DEFAULT_STUB_START_TIMEOUT_S,
                             "how long the firmware stub process may take to come up, s"),
}


@dataclass(frozen=True)
class Setting:
    """One effective value and where it came from: ``FILE:key``, ``--option`` or ``default``."""

    value: Any
    source: str


@dataclass
class BenchConfig:
    """The effective bench settings.

    Attributes:
        path: the config file read, or None.
        settings: dotted key → :class:`Setting` for every key of :data:`DEFAULTS`, plus
            ``bus.options.<keyword>`` and ``limits.<check>`` for each one given.
    """

    path: Path | None = None
    settings: dict[str, Setting] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for key, (default, _doc) in DEFAULTS.items():
            self.settings.setdefault(key, Setting(default, "default"))

    def value(self, key: str) -> Any:
        """The effective value of ``key`` (None if neither given nor defaulted)."""
        setting = self.settings.get(key)
        return None if setting is None else setting.value

    def source(self, key: str) -> str:
        setting = self.settings.get(key)
        return "default" if setting is None else setting.source

    def override(self, key: str, value: Any, source: str) -> None:
        """A command-line value over the file's (None: not given, the file's stays); the bus
        goes through :meth:`override_bus`."""
        if key == "bus":
            self.override_bus(value, source)
        elif value is not None:
            self.settings[key] = Setting(value, source)

    def override_bus(self, spec: str | None, source: str) -> None:
        """A bus named by ``source`` (``--bus``, ``--hil-bus``, ``hil_bus``) over the file's.

        The file's bus keywords (bit rates, FD, ``[bus.options]``) are that bus's: they stay
        for the same interface and channel, and are shown as not applied for another one
        (PCAN options would reach an slcan adapter). A spec's own ``@bitrate`` beats the
        file's bit rate. None: no bus named, the file's stays.

        Raises:
            ConfigError: naming ``source``, for a malformed spec.
        """
        if spec is None:
            return
        spec = spec.strip()
        parsed = _parse_spec(spec, source)
        named = self.settings["bus"]
        same = _bus_identity(named.value) == _bus_identity(spec)
        self.settings["bus"] = Setting(str(parsed) if parsed is not None else spec, source)
        if not same:
            owner = named.value or "python-can's configured bus"
            for key, setting in list(self.settings.items()):
                if key.startswith("bus.") and setting.value is not None:
                    self.settings[key] = Setting(None, f"not applied: {setting.source} is for "
                                                 f"{owner}, not {source} {spec}")
        if parsed is not None and parsed.bitrate is not None:
            self.settings["bus.bitrate"] = Setting(parsed.bitrate, source)

    def override_limits(self, limits: Mapping[str, float], source: str = "--limit") -> None:
        for name, bound in limits.items():
            self.settings[f"limits.{name}"] = Setting(float(bound), source)

    @property
    def limits(self) -> dict[str, float]:
        """Check name → bound, from the file and ``--limit``."""
        return {k.removeprefix("limits."): s.value for k, s in self.settings.items()
                if k.startswith("limits.")}

    @property
    def file_limits(self) -> dict[str, float]:
        """Check name → bound, from the file alone: a bench's defaults, which a scenario's own
        limits override (``--limit`` overrides both)."""
        return {k.removeprefix("limits."): s.value for k, s in self.settings.items()
                if k.startswith("limits.") and not s.source.startswith("--")}

    @property
    def fast(self) -> bool:
        return self.value("clock") == "fast"

    def bus_kwargs(self) -> dict[str, Any]:
        """The ``can.Bus`` keywords besides the spec: bit rates, FD and ``[bus.options]``."""
        out = {k.removeprefix("bus.options."): s.value for k, s in self.settings.items()
               if k.startswith("bus.options.") and s.value is not None}
        for key in ("bitrate", "data_bitrate", "fd"):
            if self.value(f"bus.{key}") is not None:
                out[key] = self.value(f"bus.{key}")
        return out

    def rows(self) -> list[tuple[str, str, str]]:
        """(key, value, source) for ``hil config``, in a stable order."""
        order = list(DEFAULTS)
        extra = sorted(k for k in self.settings if k not in DEFAULTS)
        rows = []
        for key in order[:4] + [k for k in extra if k.startswith("bus.options.")] + order[4:] + [
                k for k in extra if k.startswith("limits.")]:
            setting = self.settings[key]
            rows.append((key, _show(setting.value), setting.source))
        return rows


def _show(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _parse_spec(spec: str, source: str) -> Any:
    """The parsed spec (``hil.bus.open.BusSpec``), None for ``virtual`` and ``slcan-pty`` (the
    bench's own, no python-can spec)."""
    from hil.bus.open import SPECIAL_BUSES, BusSpecError, parse_bus_spec

    if spec in SPECIAL_BUSES:
        return None
    try:
        return parse_bus_spec(spec)
    except BusSpecError as error:
        raise ConfigError(str(error), field=source) from None


def _bus_identity(spec: str | None) -> tuple[str, str | None] | str | None:
    """What makes two specs the same adapter: interface and channel, not the bit rate."""
    if spec is None:
        return None
    parsed = _parse_spec(spec, "bus")
    return spec if parsed is None else (parsed.interface, parsed.channel)


def find_config(start: str | Path | None = None) -> tuple[Path, tuple[str, ...]] | None:
    """The bench config file that applies in ``start`` (default: the working directory) and the
    table inside it (``()`` for ``vbs-hil.toml``, ``("tool", "vbs-hil")`` for pyproject), or
    None. ``$VBS_HIL_CONFIG`` names the file instead (``none``: no file)."""
    named = os.environ.get(ENV_VAR, "").strip()
    if named.lower() == "none":
        return None
    if named:
        path = Path(named).expanduser()
        return path, PYPROJECT_TABLE if path.name == PYPROJECT else ()
    folder = Path(start if start is not None else Path.cwd()).absolute()
    for here in (folder, *folder.parents):
        candidate = here / CONFIG_FILE
        if candidate.is_file():
            return candidate, ()
        pyproject = here / PYPROJECT
        if pyproject.is_file() and _has_table(pyproject):
            return pyproject, PYPROJECT_TABLE
    return None


def _has_table(pyproject: Path) -> bool:
    import tomllib

    try:
        text = pyproject.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return False  # not ours to judge: pip and pytest will say what is wrong with it
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        # Broken, but with our table in it: passing over it would run the bench on defaults
        # (the stub for the user's board, looser limits); loading it says what is wrong.
        return f"[{'.'.join(PYPROJECT_TABLE)}" in text
    return isinstance(data.get("tool"), dict) and PYPROJECT_TABLE[1] in data["tool"]


def load_bench_config(start: str | Path | None = None) -> BenchConfig:
    """The bench config that applies here (:func:`find_config`), validated; an empty
    :class:`BenchConfig` (all defaults) if there is none.

    Raises:
        ConfigError: naming the file and the key, for an unknown key, a wrong type or a value
            outside what is allowed.
    """
    found = find_config(start)
    if found is None:
        return BenchConfig()
    path, table_path = found
    from hil.config import load_toml

    data: Any = load_toml(path, "a vbs-hil bench config")
    for name in table_path:
        if not isinstance(data, dict) or name not in data:
            raise ConfigError(f"has no [{'.'.join(table_path)}] table", source=str(path))
        data = data[name]
    prefix = ".".join(table_path)
    return parse_bench_config(data, path, prefix)


def parse_bench_config(table: Mapping[str, Any], path: Path, prefix: str = "") -> BenchConfig:
    """Validate a bench config table read from ``path`` (``prefix``: its table in the file)."""
    reader = _Reader(path, prefix)
    config = BenchConfig(path=path)
    if not isinstance(table, Mapping):
        raise reader.error("", "expected a table")
    allowed = ("bus", "limits", *[k for k in DEFAULTS if "." not in k and k != "bus"])
    reader.refuse_unknown(table, allowed, "")
    base = path.parent
    if "bus" in table:
        _read_bus(reader, table["bus"], config)
    for key in ("controller", "clock"):
        if key in table:
            from hil.runner.controller import CONTROLLERS  # not at the top: it imports us

            choices = CONTROLLERS if key == "controller" else CLOCKS
            value = reader.string(table[key], key).strip().lower()
            if value not in choices:
                raise reader.error(key, f"got {table[key]!r}, expected one of "
                                   + ", ".join(choices))
            reader.put(config, key, value)
    if "out" in table:
        out = base / reader.string(table["out"], "out")
        if out.exists() and not out.is_dir():
            raise reader.error("out", f"{out} is a file; expected a folder (or a path not yet "
                               "there) for the runs' output")
        reader.put(config, "out", out)
    for key in ("dbc", "mapping"):
        if key in table:
            file = base / reader.string(table[key], key)
            if not file.is_file():
                raise reader.error(key, f"no such file {file}; expected a path relative to "
                                   f"{path.name}'s folder")
            reader.put(config, key, file)
    if "stub_start_timeout_s" in table:
        value = reader.number(table["stub_start_timeout_s"], "stub_start_timeout_s")
        if not 0 < value <= MAX_STUB_START_TIMEOUT_S:
            raise reader.error("stub_start_timeout_s", f"got {value:g}, expected a number > 0 "
                               f"and <= {MAX_STUB_START_TIMEOUT_S:g} s")
        reader.put(config, "stub_start_timeout_s", float(value))
    if "limits" in table:
        _read_limits(reader, table["limits"], config)
    return config


def _read_bus(reader: _Reader, value: Any, config: BenchConfig) -> None:
    from hil.bus.open import MAX_BITRATE, NO_BITRATE, SPECIAL_BUSES, BusSpecError, parse_bus_spec

    if isinstance(value, str):
        value = {"spec": value}
    if not isinstance(value, Mapping):
        raise reader.error("bus", f"expected a spec string or a table, got {value!r}")
    reader.refuse_unknown(value, ("spec", "interface", "channel", "bitrate", "data_bitrate",
                                  "fd", "options"), "bus")
    spec_key = "bus.spec"
    if "spec" in value:
        if "interface" in value or "channel" in value:
            raise reader.error("bus.spec", "give either spec or interface and channel, not both")
        spec = reader.string(value["spec"], "bus.spec").strip()
    elif "interface" in value:
        spec_key = "bus.interface"
        spec = reader.string(value["interface"], "bus.interface").strip()
        if "channel" in value:
            spec += ":" + reader.string(value["channel"], "bus.channel").strip()
    elif "channel" in value:
        raise reader.error("bus.channel", "a channel needs its interface: bus.interface")
    else:
        spec = None
    parsed = None
    if spec is not None:
        if spec not in SPECIAL_BUSES:
            try:
                parsed = parse_bus_spec(spec)
            except BusSpecError as error:
                raise reader.error(spec_key, str(error)) from None
            spec = str(parsed)
        reader.put(config, "bus", spec, spec_key)
        if parsed is not None and parsed.bitrate is not None:
            # The spec's @rate is this bus's bit rate: kept when --bus names the bus bare.
            reader.put(config, "bus.bitrate", parsed.bitrate, spec_key)
    for key in ("bitrate", "data_bitrate"):
        if key not in value:
            continue
        rate = reader.integer(value[key], f"bus.{key}")
        if not 0 < rate <= MAX_BITRATE:
            raise reader.error(f"bus.{key}", f"got {rate}, expected a bit rate > 0 and <= "
                               f"{MAX_BITRATE:_} bit/s")
        if parsed is not None and key == "bitrate" and parsed.bitrate not in (None, rate):
            raise reader.error("bus.bitrate", f"got {rate}, but bus.spec says @{parsed.bitrate}:"
                               " give it once")
        if parsed is not None and parsed.interface in NO_BITRATE:
            raise reader.error(f"bus.{key}", f"{parsed.interface} {NO_BITRATE[parsed.interface]}"
                               "; leave it out")
        reader.put(config, f"bus.{key}", rate)
    if "fd" in value:
        if not isinstance(value["fd"], bool):
            raise reader.error("bus.fd", f"expected true or false, got {value['fd']!r}")
        reader.put(config, "bus.fd", value["fd"])
    if "options" in value:
        options = value["options"]
        if not isinstance(options, Mapping):
            raise reader.error("bus.options", f"expected a table of can.Bus keywords, got "
                               f"{options!r}")
        for name, option in options.items():
            if name in OWN_BUS_KEYS:
                own = "spec" if name in ("interface", "channel", "bustype") else name
                raise reader.error(f"bus.options.{name}", f"has a key of its own: bus.{own}")
            if isinstance(option, Mapping):
                raise reader.error(f"bus.options.{name}", "expected a value, got a table")
            reader.put(config, f"bus.options.{name}", option)


def _read_limits(reader: _Reader, value: Any, config: BenchConfig) -> None:
    from hil.checks import resolve_limits

    if not isinstance(value, Mapping):
        raise reader.error("limits", f"expected a table of check = bound, got {value!r}")
    for name, bound in value.items():
        try:
            resolve_limits({name: bound})  # the one judge of a limit's name and bound
        except ConfigError as error:
            raise reader.error(f"limits.{name}", error.message) from None
        reader.put(config, f"limits.{name}", float(bound))


class _Reader:
    """Type checks that name the file and the key."""

    def __init__(self, path: Path, prefix: str):
        self.path = path
        self.prefix = prefix

    def where(self, key: str) -> str:
        return ".".join(p for p in (self.prefix, key) if p)

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(message, source=str(self.path), field=self.where(key) or None)

    def put(self, config: BenchConfig, key: str, value: Any, file_key: str | None = None) -> None:
        config.settings[key] = Setting(value, f"{self.path.name}:{self.where(file_key or key)}")

    def refuse_unknown(self, table: Mapping[str, Any], allowed: tuple[str, ...], at: str) -> None:
        unknown = sorted(set(table) - set(allowed))
        if unknown:
            key = f"{at}.{unknown[0]}" if at else unknown[0]
            raise self.error(key, f"unknown key; allowed here: {', '.join(sorted(allowed))}")

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.error(key, f"expected a non-empty string, got {value!r}")
        return value

    def integer(self, value: Any, key: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected a whole number, got {value!r}")
        return value

    def number(self, value: Any, key: str) -> float:
        import math

        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(
                value):
            raise self.error(key, f"expected a finite number, got {value!r}")
        return float(value)
