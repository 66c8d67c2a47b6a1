"""What a fast ``hil run`` loads: a command line naming ``run`` imports neither the other
subcommands nor what only they use (a run's whole process is meant to take a third of a second,
and imports are most of it)."""

import subprocess
import sys

#: Modules a fast run with no dashboard and no report does not use. matplotlib only draws
#: report.html (in a process of its own); hil.recorded, hil.observer and hil.replay are
#: ``hil check``'s and ``hil replay``'s; the study machinery is sweep's and tune's.
NOT_FOR_A_RUN = ("matplotlib", "hil.recorded", "hil.observer", "hil.replay", "hil.study",
                 "hil.dashboard", "hil.cli.check", "hil.cli.sweep", "hil.cli.tune",
                 "hil.cli.watch", "hil.cli.replay", "hil.cli.report", "hil.report.html",
                 "hil.cli.devices")

_PROBE = """
import sys
from hil.cli import main
code = main(["run", "--no-dashboard", "--duration", "70", "--html", "off", "--out", sys.argv[1]])
print("exit:", code)
print("loaded:", *sorted(m for m in sys.modules if m.startswith(tuple(sys.argv[2:]))))
"""


def test_a_fast_run_imports_only_what_it_uses(tmp_path):
    done = subprocess.run([sys.executable, "-c", _PROBE, str(tmp_path / "run"), *NOT_FOR_A_RUN],
                          capture_output=True, text=True, timeout=120, check=False)
    lines = done.stdout.strip().splitlines()
    assert lines[-2] == "exit: 0", done.stdout + done.stderr
    loaded = [m for m in lines[-1].split()[1:] if m.split(".")[0] != "hil"
              or any(m == n or m.startswith(n + ".") for n in NOT_FOR_A_RUN)]
    assert loaded == [], f"a fast hil run imported {loaded}"
