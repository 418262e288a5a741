"""The RPM and skew channels of one autopilot -> RpmSample / SkewSample, for the decoder
(:mod:`synthair_companion.mavlink.decode`).

The profile's ``pusher_rpm``, ``hover_rpm`` and ``skew_deg`` each list their sources
(:class:`~synthair_companion.settings.profile.ChannelSource`, in priority order): ESC
telemetry (ESC_TELEMETRY_1_TO_4/5_TO_8/9_TO_12 ``rpm``), RPM, RAW_RPM, a servo output
(SERVO_OUTPUT_RAW [us]), VFR_HUD ``throttle`` [%] or a NAMED_VALUE_FLOAT. A source of
several indices is their mean; a servo output or the throttle is mapped linearly from
its raw range onto its value range (clamped), the others are multiplied by the
source's ``scale``. Skew is in degrees in the profile and radians in the sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from math import isfinite

from synthair_companion.core import samples as S
from synthair_companion.mavlink.timebase import TimeBase
from synthair_companion.settings.profile import ChannelSource, InputsSection

_ESC_BASE = {"ESC_TELEMETRY_1_TO_4": 0, "ESC_TELEMETRY_5_TO_8": 4}
_SERVO_FIELDS = tuple(f"servo{i}_raw" for i in range(1, 17))


class ChannelDecoder:
    """The RPM and skew part of a decoder. ``use(kind, priority, key, t)``: the
    decoder's failover between the sources of an input; ``reject(why)``: count a
    rejected sample."""

    def __init__(self, inputs: InputsSection, time: TimeBase,
                 use: Callable[[str, list[str], str, float], bool],
                 reject: Callable[[str], None]) -> None:
        self.inputs = inputs
        self._time = time
        self._use = use
        self._reject = reject
        #: the latest value of each ESC and servo channel (a message carries some)
        self._esc_rpm: dict[int, float] = {}
        self._servo: dict[int, float] = {}
        self._groups_cache: dict[str, list] = {}

    @staticmethod
    def _linear(src: ChannelSource, raw: float) -> float:
        f = (raw - src.raw_min) / (src.raw_max - src.raw_min)
        f = min(max(f, 0.0), 1.0)
        return src.value_min + f * (src.value_max - src.value_min)

    def _groups(self, kind: str
                ) -> list[tuple[str, ChannelSource, list[str], str, tuple[int, ...]]]:
        """(group, source, priority list, priority key, the source's indices) for every
        configured source of ``kind`` (the profile is immutable: worked out once per
        kind; the indices as a plain tuple, as ESC telemetry reads them at 20 Hz)."""
        got = self._groups_cache.get(kind)
        if got is None:
            got = []
            for group, sources in (
                ("pusher", self.inputs.pusher_rpm),
                ("hover", self.inputs.hover_rpm),
                ("skew", self.inputs.skew_deg),
                ("pusher_cmd", self.inputs.pusher_command),
                ("hover_cmd", self.inputs.hover_command),
                ("skew_cmd", self.inputs.skew_command),
            ):
                for i, src in enumerate(sources or ()):
                    if src.message == kind:
                        prio = [f"{group}{j}" for j in range(len(sources))]
                        got.append((group, src, prio, f"{group}{i}", tuple(src.indices)))
            self._groups_cache[kind] = got
        return got

    def _samples(self, t, rx_s, kind: str, values: dict[int, float]) -> list[S.Sample]:
        """Emit RPM/skew samples for the sources that read ``kind`` messages."""
        out: list[S.Sample] = []
        servo = kind == "SERVO_OUTPUT_RAW"
        for group, src, prio, key, idx in self._groups(kind):
            if len(idx) == 1:  # the mean of one value is that value
                v = values.get(idx[0])
                if v is None:
                    continue
            else:
                got = [values[i] for i in idx if i in values]
                if not got:
                    continue
                v = sum(got) / len(got)
            if servo:
                if v <= 0:  # channel not driven
                    continue
                v = self._linear(src, v)
            else:
                v *= src.scale
            if not isfinite(v):
                self._reject(f"{kind}: non-finite")
                continue
            if not self._use(group, prio, key, t):
                continue
            out.append(_sample(t, rx_s, group, v, kind))
        return out

    # ------------------------------------------------------------------ messages
    def throttle(self, m, t, rx_s) -> list[S.Sample]:
        """VFR_HUD's throttle as an RPM source (the decoder reads its airspeed; ``t``:
        its stamp)."""
        out: list[S.Sample] = []
        for group, src, prio, key, _ in self._groups("THROTTLE"):
            if group != "skew" and self._use(group, prio, key, t):
                out.append(S.RpmSample(t, rx_s, group, self._linear(src, m.throttle), "THROTTLE"))
        return out

    def esc(self, m, rx_s):
        base = _ESC_BASE.get(m.get_type(), 8)
        esc_rpm = self._esc_rpm
        r0, r1, r2, r3 = m.rpm
        esc_rpm[base] = float(r0)
        esc_rpm[base + 1] = float(r1)
        esc_rpm[base + 2] = float(r2)
        esc_rpm[base + 3] = float(r3)
        return self._samples(self._time.now(rx_s), rx_s, "ESC_TELEMETRY", self._esc_rpm)

    def rpm(self, m, rx_s):
        vals = {i: v for i, v in enumerate((m.rpm1, m.rpm2)) if v >= 0 and isfinite(v)}
        return self._samples(self._time.now(rx_s), rx_s, "RPM", vals)

    def raw_rpm(self, m, rx_s):
        if m.frequency < 0 or not isfinite(m.frequency):
            return []
        return self._samples(self._time.now(rx_s), rx_s, "RAW_RPM", {m.index: m.frequency})

    def servo_raw(self, m, rx_s):
        base = 16 if m.port == 1 else 0
        servo = self._servo
        for i, name in enumerate(_SERVO_FIELDS, start=1):
            v = getattr(m, name, None)
            if v is not None:
                servo[base + i] = float(v)
        return self._samples(self._time.now(rx_s), rx_s, "SERVO_OUTPUT_RAW", self._servo)

    def named_float(self, m, rx_s):
        name = m.name
        if isinstance(name, bytes):
            name = name.decode(errors="replace")
        name = name.rstrip("\x00")
        t = self._time.now(rx_s)
        out: list[S.Sample] = []
        for group, src, prio, key, _ in self._groups("NAMED_VALUE_FLOAT"):
            if src.name != name:
                continue
            v = m.value * src.scale
            if not isfinite(v):
                self._reject("NAMED_VALUE_FLOAT: non-finite")
                continue
            if not self._use(group, prio, key, t):
                continue
            out.append(_sample(t, rx_s, group, v, "NAMED_VALUE_FLOAT"))
        return out


def _sample(t: float, rx_s: float, group: str, v: float, kind: str) -> S.Sample:
    """The sample of one channel value: skew [deg -> rad], an RPM (>= 0), or a command
    (an RpmSample of group ``*_cmd`` in the input's units, a skew command in rad)."""
    if group == "skew":
        return S.SkewSample(t, rx_s, math.radians(v), kind)
    if group == "skew_cmd":
        return S.RpmSample(t, rx_s, group, math.radians(v), kind)
    return S.RpmSample(t, rx_s, group, max(v, 0.0), kind)
