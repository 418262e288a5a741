"""The autopilot's boot clock: which messages carry it, when it going back is a
reboot, and the decoder's time base on it. The decoder (:class:`TimeBase`) and the
session (:mod:`synthair_companion.mavlink.session`, which requests the streams again
after a reboot) both use :func:`is_reboot`, so the two agree on when a reboot happened.

Time base: samples are stamped with the autopilot's own clock (time_boot_ms /
time_usec) shifted onto the epoch by the offset of the first timed message, and kept
until the autopilot reboots, when the offset is taken again. Messages without a time
field take the latest autopilot time seen (their arrival time before any).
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


class TimeBase:
    """The decoder's time base for one autopilot (see the module doc)."""

    def __init__(self) -> None:
        #: epoch [s] minus boot clock [s]: None until the first timed message
        self.offset_s: float | None = None
        self.last_boot_s: float | None = None
        #: the latest stamp [s]
        self.last_t: float | None = None
        #: reboots seen (the boot clock went back)
        self.reboots = 0

    def stamp_message(self, m, mtype: str, rx_s: float) -> float:
        """The time [s] of a message of type ``mtype`` (one of :data:`BOOT_CLOCK_FIELDS`,
        whose field and unit it reads), arrived at ``rx_s`` [s]."""
        field, unit_s = BOOT_CLOCK_FIELDS[mtype]
        return self.stamp(getattr(m, field) * unit_s, rx_s)

    def stamp(self, boot_s: float, rx_s: float) -> float:
        """The time [s] of a message whose boot clock reads ``boot_s`` [s], arrived at
        ``rx_s`` [s]."""
        if self.offset_s is None:
            self.offset_s = rx_s - boot_s
        elif is_reboot(self.last_boot_s, boot_s):
            self.reboots += 1
            self.offset_s = rx_s - boot_s
        self.last_boot_s = boot_s
        t = boot_s + self.offset_s
        self.last_t = t
        return t

    def now(self, rx_s: float) -> float:
        """The time [s] of a message without a time field, arrived at ``rx_s`` [s]."""
        return self.last_t if self.last_t is not None else rx_s
