"""The bus checks: who sent what the run was judged on (``bus.foreign_frames``,
``bus.unsolicited_commands``) and what the bench rejected, for information
(``bus.rejected_frames``), and what the receiver lost before it could read it
(``bus.receive_dropped_frames``).

A CAN frame names no sender. The bench knows which frames on its own IDs it sent, so any other
is foreign; a ValveCmd is the controller's answer only if it echoes a LoadCell awaiting one, so
any other command that moved the valves (the plant obeys the bus, as a valve driver would) came
from the controller misbehaving or from another node, and the run cannot tell which. Either
fails the run by its own check, so the valve and stability checks it contaminated are never the
only ones blaming the controller.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from hil.checks.measurement import Limit, Measurement, Outcome
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS, CheckSpec

_FOREIGN = SPECS["bus.foreign_frames"]
_UNSOLICITED = SPECS["bus.unsolicited_commands"]
_REJECTED = SPECS["bus.rejected_frames"]
_DROPPED = SPECS["bus.receive_dropped_frames"]

#: The detail of a count the record does not hold (a run folder written before it was counted).
NOT_RECORDED = "not known: the record was written before the bench counted these"


def _by_kind(counts: Mapping[str, int]) -> str:
    return ", ".join(f"{k}: {v}" for k, v in sorted(counts.items()) if v)


def _unknown(spec: CheckSpec, lim: Mapping[str, Limit]) -> Measurement:
    return Measurement(spec.name, math.nan, spec.unit, lim[spec.name], Outcome.INFO, None,
                       NOT_RECORDED)


def measure_provenance(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """``bus.foreign_frames`` and ``bus.unsolicited_commands`` of ``record`` (not judged, value
    NaN, where the record does not know them)."""
    out = []
    foreign = record.foreign_frames
    if foreign is None:
        out.append(_unknown(_FOREIGN, lim))
    else:
        n = sum(foreign.values())
        out.append(_FOREIGN.judge(
            n, lim, detail=f"another sender on the bench's own IDs ({_by_kind(foreign)}): its "
            "frames are not the bench's, and what answers them is no reply to the bench"
            if n else "frames on the bench's own IDs that the bench did not send",
            **{k: v for k, v in foreign.items() if v}))
    unsolicited = record.unsolicited_commands
    if unsolicited is None:
        out.append(_unknown(_UNSOLICITED, lim))
    else:
        n = sum(unsolicited.values())
        moved = int(record.valve_unsolicited.sum())
        out.append(_UNSOLICITED.judge(
            n, lim, at_s=float(record.valve_t_s[record.valve_unsolicited][0]) if moved else None,
            detail=f"ValveCmd frames that answered no LoadCell ({_by_kind(unsolicited)}); the "
            f"plant obeyed them ({moved} valve changes), as a valve driver obeys the bus; a CAN "
            "frame names no sender: the controller under test or another node sent them"
            if n else "ValveCmd frames that answered no LoadCell",
            valve_changes=moved, **{k: v for k, v in unsolicited.items() if v}))
    return out


def measure(rejected: Mapping[str, int]) -> list[Measurement]:
    """``bus.rejected_frames``: the frames rejected, by kind (malformed, unknown, error)."""
    return [_REJECTED.judge(sum(rejected.values()),
                            detail=", ".join(f"{k}: {v}" for k, v in sorted(rejected.items())))]


def measure_dropped(dropped: int, lim: Mapping[str, Limit]) -> list[Measurement]:
    """``bus.receive_dropped_frames``: frames the kernel dropped from the receiver's socket
    queue (:mod:`hil.bus.drops`). Any at all leaves the record incomplete: a reply, a command or
    a heartbeat may be among them, so nothing the run says about them can be trusted."""
    detail = (
        f"{dropped} frames reached this receiver's socket and were never read (dropped by the "
        "kernel from its full receive queue, SO_RCVBUF, or still queued long after they came "
        "when it stopped: the receiver fell behind the bus); the record is incomplete, so the "
        "run cannot pass. Where to look: the load on "
        "this machine, the bus's frame rate, net.core.rmem_max (docs/performance.md, Capture "
        "under flood)" if dropped else
        "frames the kernel dropped from this receiver's socket queue (none: every frame that "
        "reached the socket was read)")
    return [_DROPPED.judge(dropped, lim, detail=detail)]
