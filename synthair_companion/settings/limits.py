"""Upper bounds of the configured rates and frequencies: what a companion computer and
its links can honour (a value past one is a typo, and ``1e308`` Hz a busy loop)."""

from __future__ import annotations

#: The filter's step rate [Hz] (profile ``[filter] rate_hz``): a step every 5 ms, 50
#: times what one costs (README: 9,000-15,000 steps/s offline), and 8x the paper's 25 Hz.
MAX_FILTER_HZ = 200.0
#: Our outputs [Hz]: an airspeed bundle (AIRSPEED and four NAMED_VALUE_FLOATs, about
#: 150 bytes) at 100 Hz is 15 kB/s, a sixth of a 921600-baud companion link.
MAX_OUTPUT_HZ = 100.0
#: HEARTBEAT is MAVLink's 1 Hz liveness signal [Hz]: ten times that is already plenty.
MAX_HEARTBEAT_HZ = 10.0
#: Zenoh health [Hz]: a status summary (1 Hz by default) for dashboards, not control.
MAX_HEALTH_HZ = 10.0
#: Requested streams [Hz]: an autopilot sends a message at most once a main-loop pass
#: (ArduPilot's loop runs at 50-400 Hz).
MAX_STREAM_HZ = 400.0
#: The prefilter cutoff [Hz] is capped at 0.4 x the step rate: past 0.4 x MAX_FILTER_HZ
#: every setting is the cap.
MAX_PREFILTER_HZ = 0.4 * MAX_FILTER_HZ
#: Serial links [baud]: the fastest standard rate Linux's termios names (B4000000).
MAX_BAUD = 4_000_000
