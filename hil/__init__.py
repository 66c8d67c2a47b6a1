"""vbs-hil: a hardware-in-the-loop bench for a variable buoyancy system (VBS).

Data flow: plant -> load cell -> bus -> controller -> bus -> valves -> plant, then checks and
reports. See ``docs/architecture.md`` for where each part lives.
"""

__version__ = "0.1.0"
