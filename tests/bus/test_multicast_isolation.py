"""udp_multicast: one group is one bus, and its frames stay on this host unless asked.

Everything runs inside a private network namespace holding only loopback (``ip netns exec``): the
pytest process itself never joins a group, so not one IGMP report reaches a real interface.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from tests.judged import QUICK_STEP

pytestmark = pytest.mark.netns

GROUP_A = "239.74.163.150"
GROUP_B = "239.74.163.151"
PORT = 43113


def _python(netns: str, script: str, *, env: dict | None = None, timeout: float = 60) -> dict:
    result = subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, "-c", textwrap.dedent(script)],
        capture_output=True, text=True, timeout=timeout, env={**os.environ, **(env or {})})
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


# Reads the options back from the kernel on the bus's own descriptor, with no help from hil.
READ_BACK = """
    import json, os, socket
    from hil.bus import open_bus

    def options(bus):
        s = socket.socket(fileno=os.dup(bus.fileno()))
        v4 = s.family == socket.AF_INET
        level = socket.IPPROTO_IP if v4 else socket.IPPROTO_IPV6
        ttl = socket.IP_MULTICAST_TTL if v4 else socket.IPV6_MULTICAST_HOPS
        loop = socket.IP_MULTICAST_LOOP if v4 else socket.IPV6_MULTICAST_LOOP
        all_groups = 49 if v4 else 29  # Linux IP_MULTICAST_ALL, IPV6_MULTICAST_ALL
        out = {"bound": list(s.getsockname()[:2]), "ttl": s.getsockopt(level, ttl),
               "loop": s.getsockopt(level, loop), "all": s.getsockopt(level, all_groups)}
        s.close()
        return out

    report = {}
    for name, spec, kwargs in SPECS:
        bus = open_bus(spec, **kwargs)
        try:
            report[name] = options(bus)
        finally:
            bus.shutdown()
    print(json.dumps(report))
"""


def _read_back(netns: str, specs: list, env: dict | None = None) -> dict:
    return _python(netns, READ_BACK.replace("SPECS", repr(specs)), env=env)


def test_the_socket_is_bound_to_its_group_hears_no_other_and_stays_on_the_host(netns):
    # An IPv6 group can be joined once a route names an interface for it (delivery over lo is
    # another matter: IPv4 is what the bench uses; here only the options are read back).
    subprocess.run(["ip", "-n", netns, "-6", "route", "add", "ff00::/8", "dev", "lo"],
                   check=True, capture_output=True, timeout=30)
    got = _read_back(netns, [
        ("v4", f"udp_multicast:{GROUP_A}", {}),
        ("v6", "udp_multicast:ff15::74:150", {}),
    ])
    # TTL 0: looped back to this host's members, never transmitted; loopback on for them.
    assert got["v4"] == {"bound": [GROUP_A, PORT], "ttl": 0, "loop": 1, "all": 0}
    assert got["v6"] == {"bound": ["ff15::74:150", PORT], "ttl": 0, "loop": 1, "all": 0}


def test_leaving_the_host_is_an_explicit_hop_limit(netns):
    got = _read_back(netns, [("kwarg", f"udp_multicast:{GROUP_A}", {"hop_limit": 1})])
    assert got["kwarg"]["ttl"] == 1
    # python-can's own configuration is the other way to ask (CAN_CONFIG, ~/can.conf)
    got = _read_back(netns, [("config", f"udp_multicast:{GROUP_A}", {})],
                     env={"CAN_CONFIG": json.dumps({"hop_limit": 2})})
    assert got["config"] == {"bound": [GROUP_A, PORT], "ttl": 2, "loop": 1, "all": 0}


def test_a_bad_hop_limit_is_refused_in_one_line(netns):
    script = f"""
        import json
        from hil.bus import open_bus
        from hil.errors import ConfigError
        try:
            open_bus("udp_multicast:{GROUP_A}", hop_limit=300)
        except ConfigError as error:
            print(json.dumps({{"error": str(error)}}))
        else:
            print(json.dumps({{"error": None}}))
    """
    error = _python(netns, script)["error"]
    assert error == (f"udp_multicast:{GROUP_A}: hop_limit: expected a TTL from 0 (this host "
                     "only) to 255, got 300")


ISOLATION = f"""
    import json, socket, can
    from can.interfaces.udp_multicast.utils import pack_message
    from hil.bus import open_bus

    a1, a2, b = (open_bus(f"udp_multicast:{{g}}") for g in ("{GROUP_A}", "{GROUP_A}", "{GROUP_B}"))

    def drain(bus, wait):
        got = []
        while (msg := bus.recv(wait)) is not None:
            got.append(msg.arbitration_id)
        return got

    a1.send(can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False))
    b.send(can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=False))
    # A well-formed frame and a stray byte sent unicast to the port: not any group's traffic.
    frame = pack_message(can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(frame, ("127.0.0.1", {PORT}))
        s.sendto(b"\\x00", ("127.0.0.1", {PORT}))
    report = {{"a1": drain(a1, 0.5), "a2": drain(a2, 0.2), "b": drain(b, 0.2)}}
    for bus in (a1, a2, b):
        bus.shutdown()
    print(json.dumps(report))
"""


def test_two_groups_in_one_namespace_are_two_buses(netns):
    got = _python(netns, ISOLATION)
    assert got == {"a1": [0x100], "a2": [0x100], "b": [0x101]}


def _hil(netns: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        ["ip", "netns", "exec", netns, sys.executable, "-m", "hil", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_an_external_run_on_a_group_with_no_controller_does_not_pass(netns, tmp_path):
    stub = subprocess.Popen(
        ["ip", "netns", "exec", netns, sys.executable, "-m", "firmware_stub", "--bus",
         f"udp_multicast:{GROUP_A}", "--controller", "kf"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert stub.stdout.readline().startswith("firmware-stub ready")
        out = tmp_path / "external"
        run = _hil(netns, "run", "--controller", "external", "--bus",
                   f"udp_multicast:{GROUP_B}", "--duration", "30", "--out", str(out),
                   "--no-dashboard")
        stdout, stderr = run.communicate(timeout=120)
        assert stub.poll() is None  # the stub was on its own group all along
        assert run.returncode not in (0, None), stdout + stderr
        report = out / "report.json"
        if report.exists():
            assert json.loads(report.read_text())["verdict"] != "pass"
        assert "Traceback" not in stderr
    finally:
        stub.terminate()
        stub.wait(timeout=10)


def test_two_bench_and_stub_pairs_on_two_groups_at_once_do_not_cross_talk(netns, tmp_path):
    # Real time, so that the two loops certainly overlap (fast runs end within a second).
    # 8 s with a step 0.5 s in: the limit is lowered on purpose (the step's 7.4 s judge the
    # controller), this is about the groups.
    runs = {
        group: (tmp_path / group, _hil(
            netns, "run", "--realtime", "--controller", "kf", "--bus", f"udp_multicast:{group}",
            "--scenario", str(QUICK_STEP), "--duration", "8", "--limit",
            "record.longest_judged_hold_s=6", "--out",
            str(tmp_path / group), "--no-dashboard"))
        for group in (GROUP_A, GROUP_B)
    }
    reports = {}
    for group, (out, process) in runs.items():
        stdout, stderr = process.communicate(timeout=120)
        # 2, inconclusive: two real-time benches and two stubs on two shared cores may make a
        # bench late, which the bench says of itself; cross-talk would fail the controller.
        assert process.returncode in (0, 2), stdout + stderr
        reports[group] = json.loads((out / "report.json").read_text())
    for group, report in reports.items():
        bus = report["bus"]
        failed = {c["name"] for c in report["checks"] if c["outcome"] == "fail"}
        assert failed <= {"timing.bench_schedule_error_p99_us"}, (group, failed)
        assert report["verdict"] in ("pass", "inconclusive"), group
        assert bus["spec"] == f"udp_multicast:{group}"
        assert report["record"]["counter_mismatches"] == 0, group
        assert bus["rejected"] == {}, group
        assert bus["late_replies"] == 0, group
        # Each of its own frames looped back once, and no other bench's LoadCell or Setpoint.
        assert bus["own_frames_seen"] == bus["frames_sent"], group


LISTEN = f"""
    import json, sys, time
    from hil.bus import open_bus

    bus = open_bus("udp_multicast:{GROUP_A}")
    print("ready", flush=True)
    got, end = [], time.monotonic() + float(sys.argv[1])
    while (left := end - time.monotonic()) > 0:
        msg = bus.recv(left)
        if msg is not None:
            got.append(msg.arbitration_id)
    bus.shutdown()
    print(json.dumps(got), flush=True)
"""

SEND = f"""
    import json, sys, time, can
    from hil.bus import open_bus

    kwargs = json.loads(sys.argv[1])
    sender = open_bus("udp_multicast:{GROUP_A}", **kwargs)
    local = open_bus("udp_multicast:{GROUP_A}")
    for _ in range(5):
        sender.send(can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False))
        time.sleep(0.02)
    got = []
    while (msg := local.recv(0.3)) is not None:
        got.append(msg.arbitration_id)
    sender.shutdown()
    local.shutdown()
    print(json.dumps(got))
"""


def _listener(netns: str, seconds: float) -> subprocess.Popen:
    process = subprocess.Popen(
        ["ip", "netns", "exec", netns, sys.executable, "-c", textwrap.dedent(LISTEN),
         str(seconds)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "ready", process.stderr.read()
    return process


@pytest.mark.parametrize(("kwargs", "leaves"), [({}, False), ({"hop_limit": 1}, True)])
def test_frames_leave_the_host_only_when_asked(two_hosts, kwargs, leaves):
    here, there = two_hosts
    listener = _listener(there, 2.0)
    try:
        result = subprocess.run(
            ["ip", "netns", "exec", here, sys.executable, "-c", textwrap.dedent(SEND),
             json.dumps(kwargs)], capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
        heard_there = json.loads(listener.communicate(timeout=30)[0].splitlines()[-1])
    finally:
        listener.kill()
    assert json.loads(result.stdout) == [0x100] * 5  # this host hears them either way
    assert heard_there == ([0x100] * 5 if leaves else [])


def test_watch_and_replay_keep_to_their_group(netns, tmp_path):
    # A recorded run to replay: the bench's side of 5 s with a step 0.5 s in (the limit
    # lowered on purpose, the run is only a bus log to replay).
    recorded = tmp_path / "recorded"
    done = subprocess.run([sys.executable, "-m", "hil", "run", "--scenario", str(QUICK_STEP),
                           "--duration", "5", "--limit", "record.longest_judged_hold_s=4",
                           "--out",
                           str(recorded), "--no-dashboard"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    stub = subprocess.Popen(
        ["ip", "netns", "exec", netns, sys.executable, "-m", "firmware_stub", "--bus",
         f"udp_multicast:{GROUP_A}", "--controller", "kf"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watchers = {}
    try:
        assert stub.stdout.readline().startswith("firmware-stub ready")
        for group in (GROUP_A, GROUP_B):
            watchers[group] = _hil(netns, "watch", "--bus", f"udp_multicast:{group}",
                                   "--duration", "6", "--no-dashboard")
        for process in watchers.values():  # each says when it watches
            assert process.stdout.readline().startswith("hil watch:")
        replay = _hil(netns, "replay", str(recorded / "bus.blf"), "--bus",
                      f"udp_multicast:{GROUP_A}", "--fast", "--gap", "0.01",
                      "--frames", "LoadCell,Setpoint")
        out, err = replay.communicate(timeout=60)
        assert replay.returncode == 0, out + err
        said = {group: process.communicate(timeout=60)[0] for group, process in watchers.items()}
    finally:
        for process in [stub, *watchers.values()]:
            process.kill()
            process.wait(timeout=10)
    frames_a = int(said[GROUP_A].split("hil watch: ")[-1].split(" frames")[0])
    assert frames_a > 100, said[GROUP_A]  # the replayed LoadCells and the stub's answers
    assert "hil watch: 0 frames" in said[GROUP_B], said[GROUP_B]
