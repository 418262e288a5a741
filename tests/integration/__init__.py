"""Tests against real peers (ArduPilot SITL); a package so that its conftest does not
shadow tests/conftest.py."""
