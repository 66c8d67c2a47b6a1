"""Try many bad inputs on the ``hil`` command line and count what goes wrong.

Every case runs ``python -m hil ...`` as a subprocess in a fresh working folder, with a timeout.
A bad input must end in exit 3 with a message on stderr, no Python traceback, within the
timeout, and with no file written in the working folder (nothing half-written). The figures of
docs/reliability.md ("Bad input") are this script's output::

    .venv/bin/python bench/attack_inputs.py            # all cases, the table at the end
    .venv/bin/python bench/attack_inputs.py --list     # the cases only

Exit status 0 when every case behaved, 1 otherwise.
"""

from __future__ import annotations

import argparse
import collections
import concurrent.futures
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

TIMEOUT_S = 60.0
GOOD_RUN_S = "3"


@dataclass(frozen=True)
class Case:
    """One bad input: its class (a row of the table), a name, the argv after ``hil``."""

    cls: str
    name: str
    argv: tuple[str, ...]


@dataclass
class Outcome:
    case: Case
    code: int | None
    traceback: bool
    hang: bool
    accepted: bool
    left_files: list[str]
    first_line: str


def _python() -> list[str]:
    return [sys.executable, "-m", "hil"]


def make_inputs(root: Path) -> dict[str, Path]:
    """The bad files, made once under ``root`` (read-only to the cases)."""
    p: dict[str, Path] = {}
    (root / "a-folder.toml").mkdir()
    p["folder"] = root / "a-folder.toml"
    os.mkfifo(root / "fifo.toml")
    p["fifo"] = root / "fifo.toml"
    p["/dev/zero"] = Path("/dev/zero")
    os.symlink(root / "loop-b.toml", root / "loop-a.toml")
    os.symlink(root / "loop-a.toml", root / "loop-b.toml")
    p["symlink loop"] = root / "loop-a.toml"
    p["unreadable (/proc/self/mem)"] = Path("/proc/self/mem")
    (root / "latin1.toml").write_bytes("name = 'Gr\xfcn'\n".encode("latin-1"))
    p["not UTF-8"] = root / "latin1.toml"
    (root / "empty.blf").write_bytes(b"")
    p["empty file"] = root / "empty.blf"
    p["missing"] = root / "missing.toml"
    return p


def make_good_run(root: Path) -> Path:
    """A real run folder to corrupt (``hil run`` for a few simulated seconds)."""
    good = root / "good"
    subprocess.run([*_python(), "run", "--duration", GOOD_RUN_S, "--out", str(good),
                    "--no-dashboard"], check=True, capture_output=True, cwd=root)
    (good / "report.html").unlink(missing_ok=True)
    return good


def _variant(root: Path, good: Path, name: str, edit) -> Path:
    folder = root / name
    shutil.copytree(good, folder)
    edit(folder)
    return folder


def _rewrite(path: Path, change) -> None:
    path.write_bytes(change(path.read_bytes()))


def _trace_lines(folder: Path, change) -> None:
    lines = (folder / "trace.csv").read_text().splitlines()
    (folder / "trace.csv").write_text("\n".join(change(lines)) + "\n")


def _report(folder: Path, change) -> None:
    report = json.loads((folder / "report.json").read_text())
    change(report)
    (folder / "report.json").write_text(json.dumps(report))


def _set_t(line: str, t: str) -> str:
    return ",".join([t, *line.split(",")[1:]])


def make_recorded(root: Path, good: Path) -> dict[str, Path]:
    """Run folders and bus logs, each broken in one way."""
    v: dict[str, Path] = {}

    def add(name, edit):
        v[name] = _variant(root, good, name, edit)

    add("trace truncated mid-row", lambda f: _rewrite(
        f / "trace.csv", lambda b: b[: len(b) - 25]))
    add("trace unsorted times", lambda f: _trace_lines(
        f, lambda ls: [ls[0], ls[2], ls[1], *ls[3:]]))
    add("trace duplicate time", lambda f: _trace_lines(
        f, lambda ls: [ls[0], ls[1], _set_t(ls[2], ls[1].split(",")[0]), *ls[3:]]))
    add("trace NaN time", lambda f: _trace_lines(f, lambda ls: [ls[0], _set_t(ls[1], "nan"),
                                                                   *ls[2:]]))
    add("trace inf force", lambda f: _trace_lines(
        f, lambda ls: [ls[0], ",".join([*ls[1].split(",")[:3], "inf", *ls[1].split(",")[4:]]),
                       *ls[2:]]))
    add("trace valve cell 2", lambda f: _trace_lines(
        f, lambda ls: [ls[0], ",".join([*ls[1].split(",")[:6], "2", *ls[1].split(",")[7:]]),
                       *ls[2:]]))
    add("trace header only", lambda f: _trace_lines(f, lambda ls: ls[:1]))
    add("trace empty file", lambda f: (f / "trace.csv").write_text(""))
    add("trace not UTF-8", lambda f: _rewrite(f / "trace.csv", lambda b: b + b"\xff\xfe\n"))
    add("trace is a folder", lambda f: ((f / "trace.csv").unlink(), (f / "trace.csv").mkdir()))
    add("trace is a FIFO", lambda f: ((f / "trace.csv").unlink(), os.mkfifo(f / "trace.csv")))
    add("report truncated", lambda f: _rewrite(f / "report.json", lambda b: b[: len(b) // 2]))
    add("report aborted \"false\"", lambda f: _report(f, lambda r: r.update(aborted="false")))
    add("report period as string", lambda f: _report(
        f, lambda r: r["record"].update(sample_period_s="0.1")))
    add("report period 0", lambda f: _report(f, lambda r: r["record"].update(sample_period_s=0)))
    add("report clock 7", lambda f: _report(f, lambda r: r["record"].update(clock=7)))
    add("report limits a list", lambda f: _report(f, lambda r: r["record"].update(limits=[1])))
    add("report rejected count \"3\"", lambda f: _report(
        f, lambda r: r["bus"].update(rejected={"crc": "3"})))
    add("report bus.log a path", lambda f: _report(
        f, lambda r: r["bus"].update(log="../good/bus.blf")))
    add("report a JSON list", lambda f: (f / "report.json").write_text("[1, 2]"))
    add("report NaN", lambda f: _rewrite(
        f / "report.json", lambda b: b.replace(b'"samples": ', b'"samples": NaN, "x": ', 1)))
    add("report is a FIFO", lambda f: ((f / "report.json").unlink(),
                                        os.mkfifo(f / "report.json")))
    add("blf truncated", lambda f: _rewrite(f / "bus.blf", lambda b: b[: len(b) // 2]))
    add("blf corrupt bytes", lambda f: _rewrite(
        f / "bus.blf", lambda b: b[:200] + bytes(range(256)) * 4 + b[200 + 1024:]))
    add("blf empty", lambda f: (f / "bus.blf").write_bytes(b""))
    add("blf garbage header", lambda f: (f / "bus.blf").write_bytes(b"LOGG" + b"\0" * 60))
    # Bus logs alone.
    logs = root / "logs"
    logs.mkdir()
    unsorted = logs / "unsorted.log"
    unsorted.write_text("(5.000000) vcan0 100#0000000000000000\n"
                        "(1.000000) vcan0 100#0000000000000000\n")
    v["candump log going back 4 s"] = unsorted
    foreign = logs / "foreign.log"
    foreign.write_text("(1.000000) vcan0 123#00\n(2.000000) vcan0 124#00\n")
    v["candump log of foreign frames only"] = foreign
    csvlog = logs / "nan.csv"
    csvlog.write_text("timestamp,arbitration_id,extended,remote,error,dlc,data\n"
                      "nan,0x100,0,0,0,8,AAAAAAAAAAA=\n")
    v["csv log NaN time"] = csvlog
    broken_csv = logs / "short.csv"
    broken_csv.write_text("timestamp,arbitration_id,extended,remote,error,dlc,data\n1.0,0x100\n")
    v["csv log short row"] = broken_csv
    empty_asc = logs / "empty.asc"
    empty_asc.write_text("")
    v["asc log empty"] = empty_asc
    candump = logs / "garbage.log"
    candump.write_text("(1.0) vcan0 zz#zz\n")
    v["candump log garbage"] = candump
    wrong_suffix = logs / "log.xyz"
    wrong_suffix.write_text("hello\n")
    v["log unknown suffix"] = wrong_suffix
    for name in ("blf truncated", "blf corrupt bytes", "blf empty"):
        v[f"{name} (log alone)"] = v[name] / "bus.blf"
    return v


_PLANT_BAD = {
    "vehicle.wet_weight_lbf": ("[vehicle]", "wet_weight_lbf = 1e308"),
    "environment.depth_m": ("[environment]", "depth_m = 1e308"),
    "chamber.volume_max_l": ("[chamber]", "volume_max_l = 1e308"),
    "chamber.initial_volume_l": ("[chamber]", "volume_max_l = 1e308\ninitial_volume_l = 1e300"),
    "cylinder.water_volume_l": ("[cylinder]", "water_volume_l = 1e308"),
    "cylinder.initial_pressure_bar": ("[cylinder]", "initial_pressure_bar = 1e308"),
    "fill.rate_lbf_per_s": ("[fill]", "rate_lbf_per_s = 1e308"),
    "fill.reference_depth_m": ("[fill]", "reference_depth_m = 1e308"),
    "fill.regulator_pressure_bar": ("[fill]",
                                    "model = 'regulated'\nregulator_pressure_bar = 1e308"),
    "vent.rate_lbf_per_s": ("[vent]", "rate_lbf_per_s = 1e308"),
    "vent.reference_volume_l": ("[vent]", "model = 'gas_head'\nreference_volume_l = 1e308"),
    "loadcell.range_max_lbf": ("[loadcell]", "range_max_lbf = 1e308"),
    "loadcell.range_min_lbf": ("[loadcell]", "range_min_lbf = -1e308"),
    "loadcell.lowpass_cutoff_hz": ("[loadcell]", "lowpass_cutoff_hz = 1e308"),
    "loadcell.sample_rate_hz": ("[loadcell]", "sample_rate_hz = 1e308"),
    "loadcell.noise.tones": ("[loadcell.noise]", "model = 'emi'\ntones = [[1e308, 1e308]]"),
    "loadcell.noise.motors_on_s": ("[loadcell.noise]", "model = 'emi'\nmotors_on_s = [[0, 1e308]]"),
    "loadcell.noise.sigma_lbf nan": ("[loadcell.noise]", "sigma_lbf = nan"),
    "environment.depth_m inf": ("[environment]", "depth_m = inf"),
    "vehicle.wet_weight_lbf a string": ("[vehicle]", "wet_weight_lbf = '60'"),
    "unknown key": ("[vehicle]", "weight = 60"),
    "not TOML": ("", "[vehicle\nwet_weight_lbf ="),
}

_SCENARIO_BAD = {
    "duration_s 0.05 (no sample)": "duration_s = 0.05",
    "duration_s 1e308": "duration_s = 1e308",
    "deadband_lbf 101": "deadband_lbf = 101",
    "setpoint.high_lbf 1e308": "[setpoint]\nhigh_lbf = 1e308",
    "setpoint.high_lbf beyond the DBC": "[setpoint]\nhigh_lbf = 400",
    "setpoint.low_lbf beyond the DBC": "[setpoint]\nlow_lbf = -400",
    "setpoint.period_s 1e-300": "[setpoint]\nperiod_s = 1e-300",
    "setpoint.steps setpoint 1e308": "[setpoint]\nkind = 'steps'\nsteps = [[0, 1e308]]",
    "setpoint.steps time 1e308": "[setpoint]\nkind = 'steps'\nsteps = [[0, 10], [1e308, 20]]",
    "setpoint.steps beyond the DBC": "[setpoint]\nkind = 'steps'\nsteps = [[0, 10], [1, 500]]",
    "disturbances.depth_profile_m depth 1e308":
        "[disturbances]\ndepth_profile_m = [[0, 6], [1, 1e308]]",
    "disturbances.depth_profile_m time 1e308":
        "[disturbances]\ndepth_profile_m = [[0, 6], [1e308, 7]]",
    "disturbances.payload_changes_lbf 1e308":
        "[disturbances]\npayload_changes_lbf = [[1, 1e308]]",
    "disturbances.payload_changes_lbf time inf":
        "[disturbances]\npayload_changes_lbf = [[inf, 1]]",
    "limits nan": "[limits]\n'valves.max_opens_per_min' = nan",
    "limits unknown check": "[limits]\n'no.such' = 1",
    "limits a string": "[limits]\n'valves.max_opens_per_min' = 'x'",
    "plant a FIFO": "plant = '{fifo}'",
    "plant /dev/zero": "plant = '/dev/zero'",
    "name nested too deeply": "x = " + "[" * 2000 + "]" * 2000,
}


def toml_cases(root: Path, inputs: dict[str, Path]) -> list[Case]:
    cases = []
    folder = root / "toml"
    folder.mkdir()
    for name, (table, body) in _PLANT_BAD.items():
        path = folder / f"plant-{len(cases)}.toml"
        path.write_text(f"{table}\n{body}\n")
        cases.append(Case("plant profile: out of range, wrong type, not TOML", name,
                          ("run", "--plant", str(path), "--duration", "1", "--no-dashboard")))
    for name, body in _SCENARIO_BAD.items():
        path = folder / f"scenario-{len(cases)}.toml"
        path.write_text(body.format(fifo=inputs["fifo"]) + "\n")
        cases.append(Case("scenario: out of range, beyond the DBC, wrong type", name,
                          ("run", "--scenario", str(path), "--no-dashboard")))
    return cases


def file_type_cases(inputs: dict[str, Path]) -> list[Case]:
    cases = []
    for kind, path in inputs.items():
        p = str(path)
        uses = {
            "scenario": ("run", "--scenario", p, "--no-dashboard"),
            "plant profile": ("run", "--plant", p, "--duration", "1", "--no-dashboard"),
            "hil check": ("check", p),
            "hil replay": ("replay", p, "--bus", "virtual:attack", "--fast"),
            "hil report": ("report", p),
        }
        if kind == "folder":
            uses["hil replay"] = ("replay", p, "--bus", "virtual:attack", "--fast")
            uses.pop("hil check")  # an empty folder: no run folder (below, as its own case)
            uses.pop("hil report")
        for use, argv in uses.items():
            cases.append(Case(f"path is {kind}", use, argv))
    cases.append(Case("path is folder", "hil check (empty folder)",
                      ("check", str(inputs["folder"]))))
    cases.append(Case("path is folder", "hil report a folder named .json",
                      ("report", str(inputs["folder"]))))
    cases.append(Case("path is not UTF-8", "sweep JSON for hil report",
                      ("report", str(inputs["not UTF-8"].with_suffix(".json")))))
    return cases


def recorded_cases(recorded: dict[str, Path]) -> list[Case]:
    cases = []
    for name, path in recorded.items():
        cls = ("recorded bus log" if path.is_file() or path.is_fifo() else "recorded run folder")
        cases.append(Case(cls, f"{name}: hil check", ("check", str(path))))
        if cls == "recorded bus log" and "foreign" not in name:  # replay plays any frames
            cases.append(Case(cls, f"{name}: hil replay",
                              ("replay", str(path), "--bus", "virtual:attack", "--fast")))
        elif name.startswith("blf"):
            cases.append(Case(cls, f"{name}: hil replay",
                              ("replay", str(path / "bus.blf"), "--bus", "virtual:attack",
                               "--fast")))
    return cases


def cli_cases(root: Path) -> list[Case]:
    run = ("run", "--no-dashboard")
    bad = {
        "--latency-ms 1e308": (*run, "--latency-ms", "1e308"),
        "--latency-ms -1": (*run, "--latency-ms", "-1"),
        "--latency-ms nan": (*run, "--latency-ms", "nan"),
        "--duration 0.05 (no sample)": (*run, "--duration", "0.05"),
        "--duration 1e308": (*run, "--duration", "1e308"),
        "--duration 0": (*run, "--duration", "0"),
        "--deadband 101": (*run, "--deadband", "101"),
        "--deadband 1e-300": (*run, "--deadband", "1e-300", "--duration", "1"),
        "--deadband inf": (*run, "--deadband", "inf"),
        "--seed -1": (*run, "--seed", "-1"),
        "--seed 2**70": (*run, "--seed", str(2**70)),
        "--bus-log x.mf4 (no asammdf)": (*run, "--bus-log", "x.mf4", "--duration", "1"),
        "--bus-log x.xyz": (*run, "--bus-log", "x.xyz"),
        "--bus-log ../escape.blf": (*run, "--bus-log", "../escape.blf", "--duration", "1"),
        "--bus-log /tmp/abs.blf": (*run, "--bus-log", "/tmp/vbs-hil-attack-abs.blf"),
        "--bus virtual:x@500000 (ignored bit rate)": (*run, "--bus", "virtual:x@500000"),
        "--bus udp_multicast:239.0.0.1@1M": (*run, "--bus", "udp_multicast:239.0.0.1@1M"),
        "--bus slcan:/dev/x@99999999999k": (*run, "--bus", "slcan:/dev/x@99999999999k"),
        "--bus slcan:/dev/x@(400 nines)": (*run, "--bus", "slcan:/dev/x@" + "9" * 400),
        "--bus nosuch:x": (*run, "--bus", "nosuch:x", "--duration", "1"),
        "--bus ':x'": (*run, "--bus", ":x"),
        "--bus slcan:/dev/ttyNOSUCH (device missing)": (*run, "--bus", "slcan:/dev/ttyNOSUCH",
                                                        "--duration", "1"),
        "--controller external, no bus configured": (*run, "--controller", "external",
                                                     "--duration", "1"),
        "--out is a file": (*run, "--out", "/etc/hostname", "--duration", "1"),
        "--out under /dev/null": (*run, "--out", "/dev/null/x", "--duration", "1"),
        "--scenario no-such-name": (*run, "--scenario", "no-such-name"),
        "--plant no-such-name": (*run, "--plant", "no-such-name"),
        "sweep --seeds 0": ("sweep", "--seeds", "0"),
        "sweep --seeds 10**9": ("sweep", "--seeds", str(10**9)),
        "sweep --workers 0": ("sweep", "--workers", "0", "--seeds", "1"),
        "sweep --workers 10**6": ("sweep", "--workers", str(10**6)),
        "sweep --deadband nan": ("sweep", "--deadband", "nan"),
        "sweep --deadband 1e308": ("sweep", "--deadband", "1e308"),
        "sweep --controller xyz": ("sweep", "--controller", "xyz", "--seeds", "1"),
        "sweep --duration 0.05": ("sweep", "--duration", "0.05", "--seeds", "1",
                                  "--controller", "kf", "--deadband", "5"),
        "devices --timeout -1": ("devices", "--timeout", "-1"),
        "devices --timeout nan": ("devices", "--timeout", "nan"),
        "devices --timeout 1e308": ("devices", "--timeout", "1e308"),
        "replay --skip 1e308": ("replay", "x.blf", "--skip", "1e308"),
        "replay --gap -1": ("replay", "x.blf", "--gap", "-1"),
        "replay --frames NoSuch": ("replay", str(root / "good" / "bus.blf"), "--frames",
                                   "NoSuch", "--bus", "virtual:attack"),
        "watch --duration 1e308": ("watch", "--duration", "1e308", "--bus", "virtual:attack"),
        "watch --log x.mf4": ("watch", "--log", "x.mf4", "--bus", "virtual:attack",
                              "--duration", "0.5"),
        "watch --log in a missing folder": ("watch", "--log", "no/such/dir/x.blf", "--bus",
                                            "virtual:attack", "--duration", "0.5"),
        "check --limit x=1": ("check", str(root / "good"), "--limit", "x=1"),
        "check --limit valves.max_opens_per_min=nan": (
            "check", str(root / "good"), "--limit", "valves.max_opens_per_min=nan"),
        "check --limit no equals": ("check", str(root / "good"), "--limit", "valves"),
        "report --out under /dev/null": ("report", str(root / "good"), "--out",
                                         "/dev/null/r.html"),
    }
    return [Case("command-line option out of range or unsupported", name, argv)
            for name, argv in bad.items()]


def all_cases(root: Path) -> list[Case]:
    inputs = make_inputs(root)
    good = make_good_run(root)
    recorded = make_recorded(root, good)
    (root / "latin1.json").write_bytes((root / "latin1.toml").read_bytes())
    return (file_type_cases(inputs) + toml_cases(root, inputs) + recorded_cases(recorded)
            + cli_cases(root))


def _snapshot(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def run_case(case: Case, root: Path) -> Outcome:
    """Run one case in its own working folder under ``root``; judge what it did."""
    work = Path(tempfile.mkdtemp(prefix="case-", dir=root / "work"))
    env = {**os.environ, "COLUMNS": "200", "CAN_INTERFACE": "", "CAN_CHANNEL": ""}
    env.pop("CAN_INTERFACE")
    env.pop("CAN_CHANNEL")
    start = time.monotonic()
    try:
        proc = subprocess.run([*_python(), *case.argv], cwd=work, capture_output=True,
                              text=True, timeout=TIMEOUT_S, env=env, stdin=subprocess.DEVNULL)
        code, stderr, hang = proc.returncode, proc.stderr, False
    except subprocess.TimeoutExpired as expired:
        code, hang = None, True
        stderr = (expired.stderr or b"").decode(errors="replace") if isinstance(
            expired.stderr, bytes) else (expired.stderr or "")
    del start
    left = sorted(_snapshot(work))
    outside = Path("/tmp/vbs-hil-attack-abs.blf")
    if outside.exists():
        left.append(str(outside))
        outside.unlink()
    lines = [line for line in stderr.splitlines() if line.strip()]
    first = next((line for line in lines if "error" in line), lines[-1] if lines else "")
    shutil.rmtree(work, ignore_errors=True)
    return Outcome(case, code, "Traceback" in stderr, hang,
                   accepted=code in (0, 1, 2), left_files=left, first_line=first[:160])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--list", action="store_true", help="list the cases, run none")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--verbose", "-v", action="store_true", help="every case's message")
    args = parser.parse_args(argv)
    root = Path(tempfile.mkdtemp(prefix="vbs-hil-attack-"))
    (root / "work").mkdir()
    try:
        cases = all_cases(root)
        if args.list:
            for case in cases:
                print(f"{case.cls}: {case.name}: hil {' '.join(case.argv)}")
            return 0
        with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
            outcomes = list(pool.map(lambda c: run_case(c, root), cases))
    finally:
        shutil.rmtree(root, ignore_errors=True)
    by_class: dict[str, list[Outcome]] = collections.defaultdict(list)
    for o in outcomes:
        by_class[o.case.cls].append(o)
    bad = []
    print("| class | cases | tracebacks | hangs | wrongly accepted | files left |")
    print("|---|---:|---:|---:|---:|---:|")
    for cls, group in by_class.items():
        print(f"| {cls} | {len(group)} | {sum(o.traceback for o in group)} | "
              f"{sum(o.hang for o in group)} | {sum(o.accepted for o in group)} | "
              f"{sum(bool(o.left_files) for o in group)} |")
    total = outcomes
    print(f"| **all** | **{len(total)}** | **{sum(o.traceback for o in total)}** | "
          f"**{sum(o.hang for o in total)}** | **{sum(o.accepted for o in total)}** | "
          f"**{sum(bool(o.left_files) for o in total)}** |")
    for o in outcomes:
        wrong = o.traceback or o.hang or o.accepted or o.left_files or o.code != 3
        if wrong:
            bad.append(o)
        if wrong or args.verbose:
            flag = "BAD " if wrong else "ok  "
            print(f"{flag}[{o.case.cls}] {o.case.name}: exit {o.code}"
                  f"{' TRACEBACK' if o.traceback else ''}{' HANG' if o.hang else ''}"
                  f"{' files: ' + ', '.join(o.left_files[:4]) if o.left_files else ''}"
                  f"\n      {o.first_line}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
