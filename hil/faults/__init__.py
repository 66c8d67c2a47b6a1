"""Fault injection: timed disturbances of the sensor, the plant's valves and supply, the bus and
the controller process, each played at the bench's existing seam and judged by named checks.

The data (:mod:`.schedule`), the catalogue (:mod:`.catalogue`) and the parsers (:mod:`.parse`)
are pure; each seam module holds its kinds and the code that plays them.
"""

from hil.faults.catalogue import FaultKind, Param, catalogue
from hil.faults.parse import check_fits, faults_from_tables, make_window, parse_fault
from hil.faults.schedule import FaultSchedule, FaultWindow

__all__ = ["FaultKind", "FaultSchedule", "FaultWindow", "Param", "catalogue", "check_fits",
           "faults_from_tables", "make_window", "parse_fault"]
