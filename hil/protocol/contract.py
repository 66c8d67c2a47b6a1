"""What a controller's protocol lets the bench judge: the checks its mapping leaves unjudged.

A controller that echoes no counter, sends no heartbeat or reports no estimate is judged on
what it does send. The checks that need what it lacks are reported as not judged, with the
reason (``hil.checks.evaluate`` reads :func:`unjudged_checks` through ``RunRecord.not_judged``);
a run in which nothing could be judged is inconclusive, never a pass.
"""

from __future__ import annotations

from hil.protocol.frames import ControllerStatus, LoadCell, ValveCmd

_REPLY_CHECKS = ("timing.response_latency_p99_ms", "timing.missed_replies",
                 "timing.counter_mismatches", "timing.missed_while_bench_late")
_ESTIMATE_CHECKS = ("estimate.max_overshoot_lbf", "estimate.max_settling_time_s",
                    "estimate.min_time_in_band", "estimate.rms_error_lbf",
                    "estimate.limit_cycle_segments")


def unjudged_checks(codec, *, bystander: bool = False) -> dict[str, str]:
    """Check name -> why it cannot be judged over ``codec``'s mapping (empty for the DBC's own
    full protocol). ``bystander``: judged from the bus alone (``hil watch``, ``hil check LOG``),
    which knows no frame the bench sent and tells a second LoadCell sender only by its
    counter."""
    out: dict[str, str] = {}
    where = codec.mapping_path.name if codec.mapping_path else "the mapping"
    contract = codec.reply_contract
    if contract == "event":
        for name in _REPLY_CHECKS:
            out[name] = (f"{where}: the reply contract is event: no reply per LoadCell to time, "
                         "miss or match")
    elif contract == "any":
        out["timing.counter_mismatches"] = (
            f"{where}: the reply contract is any: the controller echoes no counter, so a reply "
            "is the first ValveCmd in the period")
    if bystander and not codec.has_counter(LoadCell):
        out["bus.foreign_frames"] = (
            f"{where}: the LoadCell carries no counter (loadcell.counter): from the bus "
            "alone a second LoadCell sender cannot be told from the bench")
    if not codec.has(ControllerStatus):
        out["timing.heartbeat_period_max_s"] = (
            f"{where}: no heartbeat (status) message is mapped")
    if not codec.has(ValveCmd, "estimate_lbf"):
        for name in _ESTIMATE_CHECKS:
            out[name] = f"{where}: the controller reports no estimate ([valve] estimate)"
    return out
