"""``synthair demo``: the whole product on a simulated flight (issue 7).

The built-in simulator streams a flight as a live autopilot on UDP loopback, the
daemon runs against it exactly as ``synthair run`` would (MAVLink in and out, Zenoh on
loopback), a pitot fault is injected, and listeners inside the demo see what a ground
station (STATUSTEXT on a second MAVLink link) and a Zenoh consumer receive. See
:mod:`synthair_companion.demo.runner` (orchestration), :mod:`.status` (the live line)
and :mod:`.summary` (the numbers against the simulator's truth, the plot).
"""
