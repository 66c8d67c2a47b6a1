"""The bench's error tree.

::

    HilError (Exception)
     +-- ConfigError (ValueError)      a profile, scenario or option the user wrote is wrong
     +-- BusError                      a CAN bus could not be opened or used
     |    +-- BusUnavailableError      the interface or device does not exist here
     +-- ProtocolError (ValueError)    a frame could not be encoded or decoded
     +-- ControllerError               the controller under test broke the reply contract

Every error that a user can cause carries a message naming the file, field or frame and what was
expected, so the command line prints it without a traceback.
"""

from __future__ import annotations


class HilError(Exception):
    """Base class of every error the bench raises on purpose."""


class ConfigError(HilError, ValueError):
    """A profile, scenario or option is invalid.

    Args:
        message: what is wrong and what is allowed.
        source: the file (or other origin) the value came from, if any.
        field: the dotted name of the offending field, if any.
    """

    def __init__(self, message: str, *, source: str | None = None, field: str | None = None):
        self.message = message
        self.source = source
        self.field = field
        where = ": ".join(p for p in (source, field) if p)
        super().__init__(f"{where}: {message}" if where else message)


class BusError(HilError):
    """A CAN bus could not be opened or used."""


class BusUnavailableError(BusError):
    """The interface, channel or device asked for does not exist on this machine."""


class ProtocolError(HilError, ValueError):
    """A frame could not be encoded or decoded against the DBC."""


class ControllerError(HilError):
    """The controller under test broke the reply contract (died, hung, answered wrongly)."""
