"""Whether a run holds enough to judge the controller on: ``record.longest_hold_s``.

A run is cut into holds (a stretch of constant setpoint and band, and, where the bench knows it,
payload). The stability checks judge each hold on the true plant force, and a hold shorter than
the settling limit cannot fail settling, never settled or not (its settling time is at most its
length): a run of only such holds passes every stability check on whatever it saw, and a 0.1 s
run reads "settled, in band, no overshoot, no limit cycle". Nor does the rest of such a run say
how the controller regulates: it is allowed that long to settle, and may do anything meanwhile.
So the run's longest hold must be at least the settling limit; shorter, the verdict is
``inconclusive`` (:func:`hil.checks.verdict`): too short to judge. What a short run saw fail
still fails it: too little data stops a pass, not a failure.

From the bus alone (``hil check LOG``, ``hil watch``) the holds are those of the Setpoint frames
(a payload taken aboard is not on the bus), and the same rule holds.

The default limit is the default settling limit, 15 s, and stays so when a scenario loosens
settling (one that allows 999 s means "settling does not matter", not "judge nothing shorter"). A
scenario's ``[limits]`` or a test may lower it on purpose, for a run that judges something else
(a fault's failsafe, the bus) and never meant to judge the controller's regulation.
"""

from __future__ import annotations

from collections.abc import Mapping

from hil.checks.measurement import Limit, Measurement
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS
from hil.checks.stability import holds

#: The check's name, for the verdict.
LONGEST_HOLD_CHECK = "record.longest_hold_s"
_LONGEST_HOLD = SPECS[LONGEST_HOLD_CHECK]


def measure(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """``record.longest_hold_s``: the length of the record's longest hold (0 for a record
    without a sample), against the time needed to judge one."""
    cut = holds(record)
    longest = max(cut, key=lambda h: h.stop - h.start) if cut else None
    held_s = 0.0 if longest is None else (longest.stop - longest.start) * record.sample_period_s
    needed_s = lim[LONGEST_HOLD_CHECK].bound
    where = ("no sample" if longest is None else
             f"the hold at {longest.setpoint_lbf:g} ± {longest.deadband_lbf:g} lbf from "
             f"t = {record.t_s[longest.start]:.1f} s")
    at_s = None if longest is None else float(record.t_s[longest.start])
    m = _LONGEST_HOLD.judge(held_s, lim, at_s=at_s, needed_s=needed_s, holds=len(cut))
    if m.passed:
        detail = (f"the longest hold: {where}, {held_s:g} s (at least {needed_s:g} s needed to "
                  "judge the controller's regulation)")
    else:
        detail = (f"too short to judge: the longest hold in the record is {held_s:g} s "
                  f"({where}; {len(cut)} holds in {record.duration_s:g} s) and at least "
                  f"{needed_s:g} s are needed (a hold shorter than the settling limit cannot fail "
                  "settling), so the run is inconclusive unless another check failed")
    return [Measurement(m.name, m.value, m.unit, m.limit, m.outcome, m.at_s, detail, m.extra)]
