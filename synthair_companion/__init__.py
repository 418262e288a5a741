"""synthair-companion: synthetic air data and pitot fault monitoring beside an autopilot."""

__version__ = "0.1.0"
