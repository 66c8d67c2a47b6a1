"""The ballast plant: pure physics of the chamber, its valves and its supply (no I/O)."""
