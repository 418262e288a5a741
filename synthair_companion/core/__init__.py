"""The numerical core: sans-I/O, deterministic, fed by timestamped samples.

Nothing in this package reads the clock, sleeps, or touches a socket or file.
"""
