"""Service integration (systemd notify); no dependencies beyond the standard library."""
