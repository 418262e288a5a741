"""The simulator's waypoint sequencing (sim/legs.waypoint_ahead)."""

from __future__ import annotations

from types import SimpleNamespace

from synthair_companion.sim.legs import waypoint_ahead

WPS = [(1000.0, 0.0), (1000.0, 1000.0)]


def _leg():
    return SimpleNamespace(wps=WPS, i=0, prev=(0.0, 0.0))


def test_within_the_acceptance_radius_the_next_waypoint_is_the_target():
    leg = _leg()
    assert waypoint_ahead(leg, SimpleNamespace(p=(500.0, 0.0)), 40.0) == WPS[0]
    assert waypoint_ahead(leg, SimpleNamespace(p=(980.0, 10.0)), 40.0) == WPS[1]
    assert leg.prev == WPS[0] and leg.i == 1


def test_a_waypoint_passed_wide_counts_as_reached():
    """80 m beside the waypoint and past it along the path: without this the path
    follower chased the line from prev through the waypoint for the rest of the
    flight (a quadplane-mission hour flew one straight line for 55 min)."""
    leg = _leg()
    assert waypoint_ahead(leg, SimpleNamespace(p=(990.0, 80.0)), 40.0) == WPS[0]
    assert waypoint_ahead(leg, SimpleNamespace(p=(1010.0, 80.0)), 40.0) == WPS[1]
    assert leg.i == 1
