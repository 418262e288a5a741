"""The autopilot's boot clock: which messages carry it, and when it going back is a
reboot. The decoder's time base (:mod:`synthair_companion.mavlink.decode`) and the
session (:mod:`synthair_companion.mavlink.session`, which requests the streams again
after a reboot) both use this rule, so the two agree on when a reboot happened.
"""

from __future__ import annotations

#: The boot clock going back by more than this [s] is a reboot of the autopilot (less
#: is messages of different streams arriving out of order).
REBOOT_STEP_S = 1.0

#: Messages whose time field is the autopilot's boot clock, and that field's unit [s]
#: (the messages the decoder takes its time base from).
BOOT_CLOCK_FIELDS: dict[str, tuple[str, float]] = {
    **{n: ("time_boot_ms", 1e-3) for n in (
        "SYSTEM_TIME", "ATTITUDE", "ATTITUDE_QUATERNION", "SCALED_IMU", "SCALED_IMU2",
        "SCALED_IMU3", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "SCALED_PRESSURE",
        "SCALED_PRESSURE2")},
    "HIGHRES_IMU": ("time_usec", 1e-6),
    "RAW_IMU": ("time_usec", 1e-6),
}


def is_reboot(last_boot_s: float | None, boot_s: float) -> bool:
    """Whether the boot clock reading ``boot_s`` [s] after ``last_boot_s`` (None: the
    first reading) is a reboot: ``boot_s < last_boot_s - REBOOT_STEP_S``."""
    return last_boot_s is not None and boot_s < last_boot_s - REBOOT_STEP_S
