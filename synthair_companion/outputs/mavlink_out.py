"""The MAVLink output sink's timing, sans-I/O: when each of our outputs is due (an
output-rate scheduler on the step times) and a STATUSTEXT rate limiter. The messages
themselves are built and packed in :mod:`synthair_companion.mavlink.encode`.

Nothing here opens a socket or reads the clock: every time comes from the caller (the
pipeline's step timestamps, seconds since the Unix epoch on the input's time base).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

# --- STATUSTEXT rate limiting -------------------------------------------------------


class Statustext(NamedTuple):
    severity: int
    text: str
    key: str


@dataclass
class _KeyState:
    tokens: float
    last_refill_s: float
    last_sent_s: float | None = None
    suppressed: int = 0
    pending: Statustext | None = None
    total_suppressed: int = 0


@dataclass
class StatusRateLimiter:
    """Rate limit for event STATUSTEXTs, keyed by event (e.g. ``"pitot"``), so a
    flapping sensor cannot flood the link (and the autopilot's log) while the operator
    always ends up seeing the *latest* state.

    Policy, all times from the caller:

    - Per key, a message passes only if at least ``min_interval_s`` (1 s) passed since
      the last one sent for that key, and the key's token bucket has a token: capacity
      ``burst`` (3), one token back every ``refill_interval_s`` (10 s). So a key sends
      at most 3 messages in a burst and then one per 10 s.
    - Over all keys, a global bucket of ``global_burst`` (10) tokens refilled one per
      ``global_refill_interval_s`` (1 s) caps the total.
    - A message that does not pass is *suppressed*: counted, and kept as the key's
      pending message (a newer one replaces it). :meth:`poll` (call it every step)
      sends the pending one as soon as the key may send again, with
      ``" (suppressed N messages)"`` appended, N being the messages of that key dropped
      since the last one sent (not counting the one sent now). A key whose latest
      message was sent has nothing pending, so after a flap the final state is always
      delivered, at most ``refill_interval_s`` late.
    """

    min_interval_s: float = 1.0
    burst: int = 3
    refill_interval_s: float = 10.0
    global_burst: int = 10
    global_refill_interval_s: float = 1.0
    _keys: dict[str, _KeyState] = field(default_factory=dict, repr=False)
    _global_tokens: float | None = field(default=None, repr=False)
    _global_refill_s: float = field(default=0.0, repr=False)
    sent: int = 0
    suppressed: int = 0

    def _refill(self, st: _KeyState, t_s: float) -> None:
        if t_s < st.last_refill_s:  # time went back (a looped log): restart the key
            st.tokens = float(self.burst)
            st.last_refill_s = t_s
            st.last_sent_s = None
        gained = (t_s - st.last_refill_s) / self.refill_interval_s
        if gained > 0:
            st.tokens = min(float(self.burst), st.tokens + gained)
            st.last_refill_s = t_s
        if self._global_tokens is None or t_s < self._global_refill_s:
            self._global_tokens = float(self.global_burst)
            self._global_refill_s = t_s
        g = (t_s - self._global_refill_s) / self.global_refill_interval_s
        if g > 0:
            self._global_tokens = min(float(self.global_burst), self._global_tokens + g)
            self._global_refill_s = t_s

    def _may_send(self, st: _KeyState, t_s: float) -> bool:
        if st.last_sent_s is not None and t_s - st.last_sent_s < self.min_interval_s:
            return False
        return st.tokens >= 1.0 - 1e-9 and (self._global_tokens or 0.0) >= 1.0 - 1e-9

    def _take(self, st: _KeyState, t_s: float) -> None:
        st.tokens = max(0.0, st.tokens - 1.0)
        assert self._global_tokens is not None
        self._global_tokens = max(0.0, self._global_tokens - 1.0)
        st.last_sent_s = t_s
        self.sent += 1

    def _state(self, key: str, t_s: float) -> _KeyState:
        st = self._keys.get(key)
        if st is None:
            st = self._keys[key] = _KeyState(tokens=float(self.burst), last_refill_s=t_s)
        return st

    def offer(self, key: str, t_s: float, severity: int, text: str) -> list[Statustext]:
        """A new event message; returns what to send now (0 or 1 message)."""
        st = self._state(key, t_s)
        self._refill(st, t_s)
        if self._may_send(st, t_s):
            self._take(st, t_s)
            out = Statustext(int(severity), self._with_summary(text, st.suppressed), key)
            st.suppressed = 0
            st.pending = None
            return [out]
        st.suppressed += 1
        st.total_suppressed += 1
        self.suppressed += 1
        st.pending = Statustext(int(severity), text, key)
        return []

    def poll(self, t_s: float) -> list[Statustext]:
        """Pending (latest suppressed) messages whose key may send again."""
        out: list[Statustext] = []
        for st in self._keys.values():
            if st.pending is None:
                continue
            self._refill(st, t_s)
            if self._may_send(st, t_s):
                self._take(st, t_s)
                p = st.pending
                text = self._with_summary(p.text, st.suppressed - 1)
                out.append(Statustext(p.severity, text, p.key))
                st.suppressed = 0
                st.pending = None
        return out

    def suppressed_for(self, key: str) -> int:
        st = self._keys.get(key)
        return 0 if st is None else st.total_suppressed

    @staticmethod
    def _with_summary(text: str, n: int) -> str:
        if n <= 0:
            return text
        return f"{text} (suppressed {n} message{'s' if n != 1 else ''})"


# --- output rates -------------------------------------------------------------------

#: Default output rates [Hz] (issue 5): AIRSPEED + NAMED_VALUE_FLOATs 10 Hz, WIND_COV
#: 2 Hz, HEARTBEAT 1 Hz (the MAVLink heartbeat rate).
DEFAULT_RATES_HZ: dict[str, float] = {"airspeed": 10.0, "wind": 2.0, "heartbeat": 1.0}


class RateScheduler:
    """Decides, from the step timestamps it is fed, which outputs are due.

    Each output with rate ``r`` > 0 has a due time; a step is chosen for it when the
    step is the one *nearest* to the due time, i.e. when ``t + dt/2 >= due`` with
    ``dt`` a running estimate of the step interval. Then ``due += 1/r`` (phase-locked,
    so the average rate is exact even when steps do not divide the period: 25 Hz steps
    give 10 Hz airspeed as alternating 80/120 ms). Picking the nearest step instead of
    the first one past the due time means that steps at the output rate with arrival
    jitter do not lose every other output. After a gap longer than one period the due
    time restarts from the current step (no burst of catch-up outputs), and when time
    goes back (a looped log, an autopilot reboot) the schedule restarts. Rate 0
    disables an output.
    """

    def __init__(self, rates_hz: Mapping[str, float] | None = None) -> None:
        rates = dict(DEFAULT_RATES_HZ if rates_hz is None else rates_hz)
        for name, r in rates.items():
            if not (r >= 0 and math.isfinite(r)):
                raise ValueError(f"output rate for {name!r} must be >= 0 Hz: {r}")
        self.rates_hz = rates
        self._due: dict[str, float | None] = {k: None for k in rates}
        self._last_t: float | None = None
        self._dt: float | None = None
        self.count: dict[str, int] = {k: 0 for k in rates}

    def reset(self) -> None:
        self._due = {k: None for k in self.rates_hz}
        self._last_t = None
        self._dt = None

    def due(self, t_s: float) -> list[str]:
        """Names of the outputs to send at this step (in ``rates_hz`` order)."""
        last = self._last_t
        if last is not None:
            step = t_s - last
            if step < 0:
                self.reset()
            elif step > 0:
                self._dt = step if self._dt is None else 0.9 * self._dt + 0.1 * step
        self._last_t = t_s
        half = 0.5 * (self._dt or 0.0)
        out = []
        for name, rate in self.rates_hz.items():
            if rate <= 0:
                continue
            period = 1.0 / rate
            due = self._due[name]
            if due is None or t_s - due > period:
                # first step, or a gap: send now and restart the phase here
                self._due[name] = t_s + period
            elif t_s + min(half, 0.5 * period) >= due:
                self._due[name] = due + period
            else:
                continue
            self.count[name] += 1
            out.append(name)
        return out


__all__ = [
    "DEFAULT_RATES_HZ",
    "RateScheduler",
    "StatusRateLimiter",
    "Statustext",
]
