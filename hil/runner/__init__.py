"""The closed loop and everything that runs it: clocks, the controller under test, recording."""
