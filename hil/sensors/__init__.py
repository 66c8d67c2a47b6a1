"""The load cell: true reaction force in, noisy quantised readings out (no I/O)."""
