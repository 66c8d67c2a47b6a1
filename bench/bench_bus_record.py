"""udp_multicast in a private network namespace: one record per frame, and stray datagrams.

    .venv/bin/python bench/bench_bus_record.py [--duration 315] [--stray-period 0.02]

Needs root and iproute2 (the namespace holds nothing but loopback; it is deleted after). Three
``hil run --controller kf --deadband 2.5`` on one group:

1. fast, nothing else on the group: the records python-can reads from ``bus.blf`` against the
   frames the bench sent and the controller sent (``report.json``), and
   ``timing.missed_replies`` of ``hil check R`` and of ``hil check R/bus.blf``;
2. fast, and 3. real time (20 s), while a plain socket sends ``b"x"`` to the group every
   ``--stray-period`` s: the bus errors counted, the controller failures recorded, the missed
   replies and the verdict.

Run it with another checkout's ``hil`` by putting that checkout first: ``cd /tmp &&
PYTHONPATH=/path/to/checkout python /path/to/bench_bus_record.py``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).resolve().parent))
from netns import private_namespace  # found on the path above

GROUP = "239.74.163.171"
STRAYS = """
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
while True:
    s.sendto(b"x", ("{group}", 43113))
    time.sleep({period})
"""


def _run(ns: str, out: Path, *args: str) -> dict:
    subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-m", "hil", "run", "--controller",
                    "kf", "--deadband", "2.5", "--bus", f"udp_multicast:{GROUP}", "--out",
                    str(out), "--no-dashboard", *args], capture_output=True, timeout=900)
    return json.loads((out / "report.json").read_text())


def _missed(target: Path, json_path: Path) -> float:
    subprocess.run([sys.executable, "-m", "hil", "check", str(target), "--json", str(json_path)],
                   capture_output=True, timeout=300)
    checks = json.loads(json_path.read_text())["checks"]
    return next(c["value"] for c in checks if c["name"] == "timing.missed_replies")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=315.0)
    parser.add_argument("--stray-period", type=float, default=0.02)
    args = parser.parse_args()
    with private_namespace("hil-bench") as ns, tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        out = root / "clean"
        report = _run(ns, out, "--duration", str(args.duration))
        frames = list(can.LogReader(str(out / "bus.blf")))
        bus = report["bus"]
        by = Counter((m.is_rx, m.arbitration_id) for m in frames)
        print(f"clean fast run: bus.blf {len(frames)} records; bench sent "
              f"{bus['frames_sent']}, controller sent "
              f"{bus['frames_received'] - bus['own_frames_seen']} (own frames looped back: "
              f"{bus['own_frames_seen']}); records as received on the bench's IDs: "
              f"{by[(True, 0x100)] + by[(True, 0x080)]}; channels "
              f"{sorted({str(m.channel) for m in frames})}; verdict {report['verdict']}")
        print(f"  timing.missed_replies: hil check R {_missed(out, root / 'a.json'):g}, "
              f"hil check R/bus.blf {_missed(out / 'bus.blf', root / 'b.json'):g}")
        for name, extra in (("fast", ["--duration", str(args.duration)]),
                            ("real-time", ["--realtime", "--duration", "20"])):
            strays = subprocess.Popen(
                ["ip", "netns", "exec", ns, sys.executable, "-c",
                 STRAYS.format(group=GROUP, period=args.stray_period)])
            try:
                report = _run(ns, root / name, *extra)
            finally:
                strays.kill()
                strays.wait()
            checks = {c["name"]: c for c in report["checks"]}
            print(f"{name} run with a stray every {args.stray_period:g} s: bus errors "
                  f"{report['bus']['rejected'].get('bus_errors', 0)}, controller failures "
                  f"{[f['how'] for f in report['controller_failures']]}, missed replies "
                  f"{checks['timing.missed_replies']['value']:g}, verdict "
                  f"{report['verdict']}")


if __name__ == "__main__":
    main()
