"""The demo's live status line: redrawn in place on a terminal, a plain line every few
seconds otherwise (logs, CI); messages (the STATUSTEXTs as they arrive) go above it."""

from __future__ import annotations

import math
import shutil
import sys
import time
from typing import TextIO

from synthair_companion.core.pipeline import StepResult

#: What the status line's fields are (printed once before the flight).
LEGEND = ("status: sim time, flight phase, airspeed true / pitot / synthetic±1 sigma [m/s] "
          "(? = converging), wind [m/s from], faults")
#: Seconds between lines when the output is not a terminal.
PLAIN_INTERVAL_S = 5.0
#: Seconds between redraws on a terminal.
TTY_INTERVAL_S = 0.25


def wind_text(wind_ned: tuple[float, float, float] | None) -> str:
    """``5.8 from 271°``: speed and the direction the wind blows from (meteorological)."""
    if wind_ned is None or not all(math.isfinite(x) for x in wind_ned[:2]):
        return "-"
    wn, we = wind_ned[0], wind_ned[1]
    speed = math.hypot(wn, we)
    frm = math.degrees(math.atan2(-we, -wn)) % 360.0
    return f"{speed:4.1f} from {frm:03.0f}°"


def fault_text(faults: dict[str, int]) -> str:
    """``sensors OK``, ``PITOT FAULT: synthetic used``, ``GNSS FAULT``..."""
    active = [k.replace("_fault", "").upper() for k, v in faults.items() if v]
    if not active:
        return "sensors OK"
    if "PITOT" in active:
        others = [a for a in active if a != "PITOT"]
        return "PITOT FAULT: synthetic used" + (" +" + ",".join(others) if others else "")
    return ",".join(active) + " FAULT"


def status_text(sim_t: float, total_s: float, phase: str, true_tas: float | None,
                res: StepResult | None, faults: dict[str, int]) -> str:
    """One status line: sim time, phase, true / pitot / synthetic airspeed, wind, faults
    (under 100 characters; :data:`LEGEND` says what the fields are)."""
    head = f"t {sim_t:5.1f}/{total_s:.0f}s {phase:<10}"
    tas = "  - " if true_tas is None else f"{true_tas:4.1f}"
    if res is None:
        return f"{head} true {tas}  (estimator starting)"
    pit = "  - " if res.pitot_tas_mps is None else f"{res.pitot_tas_mps:4.1f}"
    syn = f"{res.airspeed_mps:4.1f}±{res.airspeed_sigma_mps:.2f}"
    syn += " " if res.valid else "?"
    return (f"{head} true {tas}  pitot {pit}  synth {syn} wind {wind_text(res.wind_ned_mps)}"
            f"  {fault_text(faults) if res.valid else 'converging'}")


class StatusLine:
    """Writes the status line to ``stream`` (stderr by default)."""

    def __init__(self, stream: TextIO | None = None, tty: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.interval_s = TTY_INTERVAL_S if self.tty else PLAIN_INTERVAL_S
        self._shown = False
        self._last = ""
        self._next = 0.0

    def _width(self) -> int:
        return max(40, shutil.get_terminal_size((120, 24)).columns - 1)

    def update(self, text: str, force: bool = False) -> None:
        """Show ``text`` (on a terminal: in place; otherwise at most every few seconds)."""
        now = time.monotonic()
        if not force and now < self._next:
            self._last = text
            return
        self._next = now + self.interval_s
        self._last = text
        if self.tty:
            self.stream.write("\r\x1b[2K" + text[: self._width()])
            self._shown = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        """A line above the status line (which is redrawn under it on a terminal)."""
        if self.tty and self._shown:
            self.stream.write("\r\x1b[2K")
        self.stream.write(text + "\n")
        if self.tty and self._shown and self._last:
            self.stream.write(self._last[: self._width()])
        self.stream.flush()

    def finish(self) -> None:
        """End the in-place line (a newline after the last redraw)."""
        if self.tty and self._shown:
            self.stream.write("\n")
            self.stream.flush()
        self._shown = False
