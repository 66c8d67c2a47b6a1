"""Whether a run holds a hold that judges the controller: ``record.longest_judged_hold_s``.

A run is cut into holds (a stretch of constant setpoint and band, and, where the bench knows it,
payload). The stability checks judge each hold on the true plant force, and settling can fail
only in a hold where the force was out of the band at some point (at its start, after a step,
pushed out by a payload change, a depth or a fault) and the hold then went on for longer than
the settling limit. A hold the force never left judges nothing of the controller's regulation:
the plant starting on its setpoint, a controller that does nothing passes every stability check.
Nor does a hold the force left too late to fail settling in. So a run is judged only if it holds
one such hold: the figure is, over the holds, the longest time from the first sample out of the
band to the hold's last sample (0 for a hold the force never left), and it must be at least the
settling limit: a hold that never settled reads a settling time of its whole length, one sample
more than that span, so a hold out of band for exactly the limit's samples (150 at 10 Hz, a
settling time of 15.0 s, which passes 15 s) is 14.9 s here and judges nothing. Shorter, the
verdict is ``inconclusive`` (:func:`hil.checks.verdict`): nothing to judge the controller on.
What such a run saw fail still fails it: too little evidence stops a pass, not a failure; and
the figure passing passes nothing by itself.

The force is the plant's true force where the record has it; from the bus alone (``hil check
LOG``, ``hil watch``) it is the measured force, and the holds are those of the Setpoint frames (a
payload taken aboard is not on the bus).

The bound follows a tighter settling limit down (a scenario that allows 6 s to settle is judged
by a span of 6 s) but never up: a scenario that allows 999 s means "settling does not
matter", not "judge nothing shorter", and keeps the default 15 s. A scenario's ``[limits]``, a
bench config or ``--limit`` may lower it on purpose, for a run that judges something else (a
fault's failsafe, the bus); the detail then says so. A bound of 0 or less would judge a run with
no judged hold at all, and is refused (:func:`hil.checks.resolve_limits`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hil.checks.measurement import Limit, Measurement, format_figure
from hil.checks.record import RunRecord
from hil.checks.specs import SPECS
from hil.checks.stability import Hold, holds

#: The check's name, for the verdict.
JUDGED_HOLD_CHECK = "record.longest_judged_hold_s"
_JUDGED_HOLD = SPECS[JUDGED_HOLD_CHECK]
_SETTLING = "stability.max_settling_time_s"


def judged_force_lbf(record: RunRecord) -> np.ndarray:
    """The force a hold is judged on: the true force where the record has the plant, else (a
    bus log, a bystander's record) the measured force."""
    true = record.force_true_lbf
    return true if np.isfinite(true).any() else record.force_measured_lbf


def first_out(hold: Hold, force_lbf: np.ndarray) -> int | None:
    """The first sample of ``hold`` with ``force_lbf`` out of its band (NaN is not out of it),
    None if the force never left it."""
    x = force_lbf[hold.start : hold.stop]
    out = (x < hold.setpoint_lbf - hold.deadband_lbf) | (x > hold.setpoint_lbf + hold.deadband_lbf)
    return hold.start + int(np.argmax(out)) if out.any() else None


def judged_span_s(hold: Hold, out_at: int | None, period_s: float) -> float:
    """The time from ``out_at``, the hold's first sample out of the band, to its last sample (0
    if the force never left the band).

    Settling can fail a hold only if this is at least the settling limit: a hold that never
    settled reads a settling time of its whole length, one sample more than this span, so a
    150-sample hold out from its start (14.9 s here, 15.0 s of settling) cannot fail 15 s.
    """
    return 0.0 if out_at is None else (hold.stop - 1 - out_at) * period_s


def needed_limit(lim: Mapping[str, Limit]) -> tuple[Limit, str]:
    """The limit the figure is judged by, and a phrase saying where it comes from: the lower of
    the check's own bound and the settling limit."""
    own = lim[JUDGED_HOLD_CHECK].bound
    settling = lim[_SETTLING].bound
    default = _JUDGED_HOLD.default.bound
    if own >= settling:
        return Limit(">=", settling), (
            f"the settling limit, {settling:g} s" + ("" if settling >= default else
                                                     f" (the run's, tighter than {default:g} s)"))
    return Limit(">=", own), (f"{own:g} s, the check's limit lowered from {default:g} s on "
                              "purpose (a scenario, bench config or --limit)"
                              if own < default else f"{own:g} s, the check's limit")


def measure(record: RunRecord, lim: Mapping[str, Limit]) -> list[Measurement]:
    """``record.longest_judged_hold_s``: over the record's holds, the longest time from the
    force first out of the band to the hold's last sample (0 for a record without such a hold),
    against the time needed for settling to be able to fail."""
    force = judged_force_lbf(record)
    cut = holds(record)
    period = record.sample_period_s
    outs = [first_out(h, force) for h in cut]
    spans = [judged_span_s(h, o, period) for h, o in zip(cut, outs, strict=True)]
    best = int(np.argmax(spans)) if cut else None
    held_s = 0.0 if best is None else spans[best]
    out_at = None if best is None else outs[best]
    limit, why = needed_limit(lim)
    what = "true force" if force is record.force_true_lbf else "measured force"
    m = Measurement.judge(JUDGED_HOLD_CHECK, held_s, _JUDGED_HOLD.unit, limit,
                          at_s=None if out_at is None else float(record.t_s[out_at]),
                          needed_s=limit.bound, holds=len(cut),
                          judged_holds=sum(1 for j in spans if j))
    needed = (f"at least {format_figure(limit.bound)} s needed for settling to be able to fail: "
              f"{why}")
    if not cut:
        where = "no sample"
    elif out_at is None:
        where = (f"the {what} never left the band in any of the {len(cut)} holds in "
                 f"{record.duration_s:g} s: the controller had nothing to regulate")
    else:
        h = cut[best]
        where = (f"the hold at {h.setpoint_lbf:g} ± {h.deadband_lbf:g} lbf from "
                 f"t = {record.t_s[h.start]:.1f} s, the {what} out of the band at "
                 f"t = {m.at_s:.1f} s and the hold's last sample {format_figure(held_s)} s after")
    if m.passed:
        detail = f"the longest judged hold: {where} ({needed})"
    else:
        detail = (f"too short to judge: {where}; {needed}, so the run is inconclusive unless "
                  "another check failed")
    return [Measurement(m.name, m.value, m.unit, m.limit, m.outcome, m.at_s, detail, m.extra)]
