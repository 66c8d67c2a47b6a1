"""A scenario whose short run judges the controller (``record.longest_judged_hold_s``), for tests
that need a run that can pass: ``tests/quick-step.toml``."""

from pathlib import Path

#: A 10 lbf step 0.5 s in, 16 s in all (15.4 s of it after the force left the band).
QUICK_STEP = Path(__file__).with_name("quick-step.toml")
