"""Studies over many runs: confidence bounds on pass rates and the ``hil tune`` search."""
