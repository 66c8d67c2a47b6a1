"""Opening a CAN bus: one spec string, python-can underneath, errors that say what to do.

A spec is ``interface[:channel][@bitrate]``::

    virtual:hil                    python-can's in-process bus (threads of one process)
    socketcan:vcan0                Linux SocketCAN (needs kernel CAN; see the error for vcan0)
    slcan:/dev/ttyACM0@500000      an slcan USB-CAN adapter (CANable, USBtin) or
                                   ``firmware-stub --slcan-pty``; @ is the CAN bit rate
    udp_multicast:239.74.163.2     python-can's multicast bus between processes, bound to its
                                   group, TTL 0 (this host only): see :mod:`hil.bus.multicast`
    pcan:PCAN_USBBUS1              any other python-can interface by its name

With no spec, :func:`open_bus` defers to python-can's own configuration (``config_context``,
``~/can.conf``, the ``CAN_INTERFACE``/``CAN_CHANNEL`` variables): there is no config format of
ours for what python-can already configures. Keyword arguments go to ``can.Bus`` as they are.
"""

from hil.bus.open import (
    SLCAN_PTY,
    SPECIAL_BUSES,
    BusSpec,
    BusSpecError,
    hears_own_frames,
    open_bus,
    parse_bus_spec,
)

__all__ = ["SLCAN_PTY", "SPECIAL_BUSES", "BusSpec", "BusSpecError", "hears_own_frames",
           "open_bus", "parse_bus_spec"]
