"""The firmware stub: a stand-in VBS controller that is a separate node on the CAN bus.

It knows the DBC (through :mod:`hil.protocol`) and nothing else of the bench: never the plant or
the sensor models, so it cannot cheat with state a real controller would not have.

- :mod:`firmware_stub.controllers`: the moving average, the Kalman filter, bang-bang (pure).
- :mod:`firmware_stub.node`: :class:`~firmware_stub.node.ControllerNode`, the CAN node.
- :mod:`firmware_stub.slcan_device`: the node as an slcan USB-CAN adapter on a pseudo-terminal.
- :mod:`firmware_stub.cli`: ``firmware-stub`` / ``python -m firmware_stub``.
"""
