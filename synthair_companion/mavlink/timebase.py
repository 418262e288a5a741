"""The autopilot's boot clock: which messages carry it, when it going back is a
reboot, and the decoder's time base on it. The decoder (:class:`TimeBase`) and the
session (:mod:`synthair_companion.mavlink.session`, which requests the streams again
after a reboot) each read the clock through a :class:`BootClock`, so the two agree on
when a reboot happened.

A timed frame off the clock (more than :data:`REBOOT_STEP_S` behind its latest
reading, or ahead of it by more than the arrival time passed plus
:data:`FORWARD_JUMP_S`) is a jump: held out (its samples dropped and counted), and
nothing reset. Only evidence one frame cannot forge moves the clock
(:class:`BootClock`): :data:`REBOOT_FRAMES` consecutive timed frames on one other clock
(each within REBOOT_STEP_S, plus the arrival time passed, of the one before) over at
least :data:`REBOOT_SPAN_S`, with a HEARTBEAT among them or a SYSTEM_TIME on the new
clock. Behind, that is a reboot; ahead, the clock really moved on while frames were
lost.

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


#: Consecutive frames on a new, earlier clock that make a reboot: an autopilot streams
#: tens of timed messages per second, so 5 take a fraction of a second.
REBOOT_FRAMES = 5
#: ... arriving over at least this long [s] with no frame on the old clock among them:
#: a live autopilot sends a timed frame every few tens of ms, so a flood of replayed
#: frames between its own never makes a run this long.
REBOOT_SPAN_S = 0.5
#: A reading ahead of the last by more than the arrival time since plus this [s] is a
#: jump: link latency and a ground station's batched tlog stamps move by far less, a
#: link outage moves both clocks alike.
FORWARD_JUMP_S = 5.0

#: :meth:`BootClock.read` verdicts
ON_CLOCK, JUMP, REBOOT = 0, 1, 2


def is_reboot(last_boot_s: float | None, boot_s: float) -> bool:
    """Whether the boot clock reading ``boot_s`` [s] after ``last_boot_s`` (None: the
    first reading) is behind it by more than REBOOT_STEP_S: a reboot if it lasts."""
    return last_boot_s is not None and boot_s < last_boot_s - REBOOT_STEP_S


class BootClock:
    """One autopilot's boot clock as its frames read it (see the module doc)."""

    __slots__ = ("last_s", "last_rx_s", "jumps", "resyncs", "_run", "_run_last_s",
                 "_run_rx_s", "_run_first_rx_s", "_evidence")

    def __init__(self) -> None:
        #: the latest reading accepted [s] and its arrival time [s]
        self.last_s: float | None = None
        self.last_rx_s = 0.0
        #: readings held out, and runs ahead of the clock taken as the clock
        self.jumps = 0
        self.resyncs = 0
        self._run = 0  # consecutive frames off the clock, on one other clock
        self._run_last_s = 0.0
        self._run_rx_s = 0.0
        self._run_first_rx_s = 0.0
        self._evidence = False  # a HEARTBEAT or SYSTEM_TIME came during the run

    def heartbeat(self) -> None:
        """A HEARTBEAT of the autopilot: evidence for a run in progress."""
        if self._run:
            self._evidence = True

    def read(self, boot_s: float, rx_s: float, system_time: bool = False) -> int:
        """A timed frame reading ``boot_s`` [s], arrived at ``rx_s`` [s] (``system_time``:
        a SYSTEM_TIME): ON_CLOCK, JUMP (held out) or REBOOT (the new clock, taken)."""
        last = self.last_s
        if last is None:
            self.last_s, self.last_rx_s = boot_s, rx_s
            return ON_CLOCK
        behind = is_reboot(last, boot_s)
        if not behind and boot_s <= last + max(rx_s - self.last_rx_s, 0.0) + FORWARD_JUMP_S:
            self._run, self._evidence = 0, False
            if boot_s > last:
                self.last_s, self.last_rx_s = boot_s, rx_s
            return ON_CLOCK
        # off the clock: the run of frames on one other clock, or the start of one
        step = max(rx_s - self._run_rx_s, 0.0) + REBOOT_STEP_S
        if self._run and abs(boot_s - self._run_last_s) <= step:
            self._run += 1
        else:
            self._run, self._evidence, self._run_first_rx_s = 1, False, rx_s
        self._run_last_s, self._run_rx_s = boot_s, rx_s
        self._evidence = self._evidence or system_time
        if (self._run < REBOOT_FRAMES or not self._evidence
                or rx_s - self._run_first_rx_s < REBOOT_SPAN_S):
            self.jumps += 1
            return JUMP
        self._run, self._evidence = 0, False
        self.last_s, self.last_rx_s = boot_s, rx_s
        if behind:
            return REBOOT
        self.resyncs += 1  # the clock really went ahead (frames lost in a gap)
        return ON_CLOCK


class TimeBase:
    """The decoder's time base for one autopilot (see the module doc)."""

    def __init__(self) -> None:
        #: epoch [s] minus boot clock [s]: None until the first timed message
        self.offset_s: float | None = None
        self.clock = BootClock()
        #: the latest stamp [s]
        self.last_t: float | None = None
        #: reboots seen (the boot clock went back, and stayed back)
        self.reboots = 0

    def stamp_message(self, m, mtype: str, rx_s: float) -> float | None:
        """The time [s] of a message of type ``mtype`` (one of :data:`BOOT_CLOCK_FIELDS`,
        whose field and unit it reads), arrived at ``rx_s`` [s]; None: held out."""
        field, unit_s = BOOT_CLOCK_FIELDS[mtype]
        return self.stamp(getattr(m, field) * unit_s, rx_s, mtype == "SYSTEM_TIME")

    def stamp(self, boot_s: float, rx_s: float, system_time: bool = False) -> float | None:
        """The time [s] of a message whose boot clock reads ``boot_s`` [s], arrived at
        ``rx_s`` [s]; None: a jump, held out."""
        verdict = self.clock.read(boot_s, rx_s, system_time)
        if verdict == JUMP:
            return None
        if self.offset_s is None or verdict == REBOOT:
            if verdict == REBOOT:
                self.reboots += 1
            self.offset_s = rx_s - boot_s
        t = boot_s + self.offset_s
        self.last_t = t
        return t

    def now(self, rx_s: float) -> float:
        """The time [s] of a message without a time field, arrived at ``rx_s`` [s]."""
        return self.last_t if self.last_t is not None else rx_s
