"""All of MAVLink: framing and signing of received bytes, tlog reading, decoding into
typed samples (SI units), encoding of our messages and the session with the autopilot."""

import os

# The ardupilotmega v2 dialect includes common and the ArduPilot messages we need
# (WIND, RPM, ESC_TELEMETRY_*, AIRSPEED_AUTOCAL). integration_notes.md: set before import.
os.environ.setdefault("MAVLINK20", "1")
