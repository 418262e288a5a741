"""Rewrite a recorded tlog with injected sensor faults.

What changes (only frames from the autopilot, component ``autopilot_component``,
default 1; a companion's own AIRSPEED or NAMED_VALUE_FLOAT in the same log is left
alone):

* pitot faults -- the laws act on the equivalent airspeed each message reports:
  ``SCALED_PRESSURE.press_diff`` [hPa] (EAS = sqrt(ratio * dp[Pa]) and back,
  dp = EAS'^2 / ratio, so the decoder reads exactly the faulty EAS),
  ``AIRSPEED.airspeed`` (id 295, EAS on ArduPilot; ``raw_press`` scaled by
  (EAS'/EAS)^2, or EAS'^2/ratio Pa from a zero reading) and ``VFR_HUD.airspeed``.
  The pitot ratio is, in this order: the ``ratio`` argument; the latest
  AIRSPEED_AUTOCAL.ratio seen (the first one in the log before any is seen); a
  PARAM_VALUE ARSPD_RATIO / ARSPD1_RATIO; 1.9936 (ArduPilot's default), the same
  rule as :class:`synthair_companion.mavlink.decode.Decoder`.
* GNSS faults -- ``GLOBAL_POSITION_INT.vx/vy/vz`` [cm/s], ``LOCAL_POSITION_NED.vx/vy/vz``
  [m/s], ``GPS_RAW_INT.vel`` [cm/s] (with ``cog`` for a frozen vector; an unknown
  65535 speed is left as is); gnss-loss drops these three messages.
* RPM faults -- ``ESC_TELEMETRY_1_TO_4/5_TO_8/9_TO_12.rpm[]``, ``RPM.rpm1/rpm2``
  (negative = not available, kept), ``RAW_RPM.frequency`` and, for a profile that
  reads an RPM from a servo output, ``SERVO_OUTPUT_RAW.servoN_raw`` [us] (the law acts
  on the RPM the source's linear map gives and is mapped back; 0 us = not driven, kept).
  Which channels: with the profile's ``inputs``, ``rpm-*`` act on the channels its
  ``pusher_rpm`` sources name and ``hover-rpm-*`` on those of ``hover_rpm`` (a fault
  whose input has no such source is refused); without, ``rpm-*`` act on every ESC,
  RPM and RAW_RPM channel and ``hover-rpm-*`` are refused (the log does not say which
  channels are the hover rotors).
* ``skew-stuck`` -- ``NAMED_VALUE_FLOAT`` named ``skew_name`` (default "SKEW").
* ``accel-{x,y,z}-bias`` / ``-stuck`` -- ``xacc``/``yacc``/``zacc`` of every IMU message
  the decoder reads the accelerometer from: ``HIGHRES_IMU`` [m/s^2] and ``SCALED_IMU``,
  ``SCALED_IMU2``, ``SCALED_IMU3``, ``RAW_IMU`` [mG, int16, rounded and clamped]; the
  units are :data:`synthair_companion.mavlink.decode.ACCEL_UNIT_MPS2`. A non-finite
  sample is left alone.

Each message type (and ESC / RPM channel) of each system is its own fault stream
with its own state (see :mod:`synthair_companion.faults.transforms`); fault time is
``record timestamp - timestamp of the first record of the file``.

Framing (:func:`synthair_companion.mavlink.encode.repack`): a changed frame is re-packed
with the original MAVLink version, system, component, sequence number and (v2)
compatibility flags, and a fresh CRC; MAVLink 2 payloads are zero-truncated as the
protocol prescribes, MAVLink 1 payloads keep their length. The record timestamp is
kept. Everything else -- unchanged records, frames of other types, bad frames and any
bytes between records -- is copied byte for byte.
Signed MAVLink 2 frames cannot be re-packed without the key (the signature covers
the payload): they are left unchanged and counted in ``RewriteStats.signed_unchanged``
(gnss-loss still drops them: dropping needs no signature).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

from synthair_companion.core.airdata import pitot_eas
from synthair_companion.faults.spec import FaultSpec, parse_fault
from synthair_companion.faults.transforms import FaultInjector
from synthair_companion.mavlink.decode import ACCEL_UNIT_MPS2
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.mavlink.encode import is_signed, repack
from synthair_companion.mavlink.tlog import TlogStats, iter_tlog

if TYPE_CHECKING:  # pragma: no cover
    from synthair_companion.settings.profile import ChannelSource, InputsSection

#: ArduPilot AP_Airspeed default ARSPD_RATIO.
DEFAULT_RATIO = 1.9936
_RATIO_PARAMS = ("ARSPD_RATIO", "ARSPD1_RATIO")

_PITOT_TYPES = ("SCALED_PRESSURE", "AIRSPEED", "VFR_HUD")
_GNSS_TYPES = ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "GPS_RAW_INT")
_ESC_TYPES = ("ESC_TELEMETRY_1_TO_4", "ESC_TELEMETRY_5_TO_8", "ESC_TELEMETRY_9_TO_12")
_RPM_TYPES = (*_ESC_TYPES, "RPM", "RAW_RPM")
_SKEW_TYPES = ("NAMED_VALUE_FLOAT",)
_ACCEL_TYPES = tuple(ACCEL_UNIT_MPS2)
#: First global ESC index of each ESC_TELEMETRY message (the profile's numbering).
_ESC_BASE = {"ESC_TELEMETRY_1_TO_4": 0, "ESC_TELEMETRY_5_TO_8": 4, "ESC_TELEMETRY_9_TO_12": 8}
#: RPM source kinds (ChannelSource.message) the rewriter can change, and their messages.
_RPM_SOURCE_TYPES = {"ESC_TELEMETRY": _ESC_TYPES, "RPM": ("RPM",), "RAW_RPM": ("RAW_RPM",),
                     "SERVO_OUTPUT_RAW": ("SERVO_OUTPUT_RAW",)}
#: Fault target -> the profile input that carries it.
_RPM_INPUTS = {"rpm": "pusher_rpm", "hover_rpm": "hover_rpm"}
_RATIO_TYPES = ("AIRSPEED_AUTOCAL", "PARAM_VALUE")


def _ids(names: Sequence[str]) -> frozenset[int]:
    return frozenset(getattr(mavlink, f"MAVLINK_MSG_ID_{n}") for n in names)


@dataclass
class RewriteStats:
    """What :func:`rewrite_tlog` did."""

    faults: list[FaultSpec] = field(default_factory=list)
    #: Epoch time of the first record [s]: fault times are relative to it.
    t0_rx_s: float | None = None
    records_in: int = 0
    records_out: int = 0
    #: message type -> frames re-packed with a changed value
    changed: dict[str, int] = field(default_factory=dict)
    #: message type -> records dropped (gnss-loss)
    dropped: dict[str, int] = field(default_factory=dict)
    #: message type -> signed frames a fault would have changed, left unchanged
    signed_unchanged: dict[str, int] = field(default_factory=dict)
    #: bytes the reader skipped while resynchronising (copied verbatim)
    unparsed_bytes: int = 0
    ratio: float = DEFAULT_RATIO
    ratio_source: str = "default"
    #: first / last relative time [s] at which a record was changed or dropped
    first_change_rel_s: float | None = None
    last_change_rel_s: float | None = None
    tlog: TlogStats = field(default_factory=TlogStats)

    def _count(self, d: dict[str, int], mtype: str, rel: float) -> None:
        d[mtype] = d.get(mtype, 0) + 1
        if self.first_change_rel_s is None:
            self.first_change_rel_s = rel
        self.last_change_rel_s = rel

    def summary(self) -> str:
        lines = [f"faults: {', '.join(str(f) for f in self.faults) or 'none'}",
                 f"records: {self.records_in} in, {self.records_out} out",
                 f"pitot ratio: {self.ratio:.4f} ({self.ratio_source})"]
        for name, d in (("changed", self.changed), ("dropped", self.dropped),
                        ("signed, left unchanged", self.signed_unchanged)):
            if d:
                lines.append(f"{name}: " + ", ".join(f"{k} {v}" for k, v in sorted(d.items())))
        if self.first_change_rel_s is not None:
            lines.append(f"changes from {self.first_change_rel_s:.2f} s to "
                         f"{self.last_change_rel_s:.2f} s after the first record")
        else:
            lines.append("no record changed")
        return "\n".join(lines)


def _initial_ratio(buf: bytes) -> tuple[float, str]:
    """The log's pitot ratio: first valid AIRSPEED_AUTOCAL, else PARAM_VALUE ARSPD_RATIO."""
    param = None
    for rec in iter_tlog(buf, wanted_ids=_ids(_RATIO_TYPES)):
        m = rec.msg
        if m.get_type() == "AIRSPEED_AUTOCAL":
            if math.isfinite(m.ratio) and 0.5 < m.ratio < 10.0:
                return float(m.ratio), "AIRSPEED_AUTOCAL"
        elif m.get_type() == "PARAM_VALUE" and param is None:
            name = m.param_id.decode() if isinstance(m.param_id, bytes) else m.param_id
            if name in _RATIO_PARAMS and math.isfinite(m.param_value) and (
                0.5 < m.param_value < 10.0
            ):
                param = float(m.param_value)
    if param is not None:
        return param, "PARAM_VALUE"
    return DEFAULT_RATIO, "default"


#: (source kind, index) -> the (fault target, source) pairs that channel carries.
RpmChannels = dict[tuple[str, int], list[tuple[str, "ChannelSource"]]]


def rpm_channels(inputs: InputsSection, targets: set[str]) -> RpmChannels:
    """The channels of the profile's RPM inputs for the RPM fault ``targets``
    ("rpm", "hover_rpm"); ValueError for a target whose input has no source the
    rewriter can change."""
    out: RpmChannels = {}
    for target in sorted(targets & set(_RPM_INPUTS)):
        name = _RPM_INPUTS[target]
        srcs = [s for s in getattr(inputs, name) or () if s.message in _RPM_SOURCE_TYPES]
        if not srcs:
            raise ValueError(f"{target} faults: the profile's inputs.{name} has no ESC_TELEMETRY, "
                             "RPM, RAW_RPM or SERVO_OUTPUT_RAW source to rewrite")
        for src in srcs:
            for i in src.indices:
                out.setdefault((src.message, i), []).append((target, src))
    return out


def _servo_to_value(src: ChannelSource, raw: float) -> float:
    """A servo output [us] as its source's value (the decoder's clamped linear map)."""
    f = min(max((raw - src.raw_min) / (src.raw_max - src.raw_min), 0.0), 1.0)
    return src.value_min + f * (src.value_max - src.value_min)


def _value_to_servo(src: ChannelSource, value: float, raw: int) -> int:
    """The servo output [us] that reads as ``value`` (clamped to the raw range);
    ``raw`` when the source reads one value whatever the output."""
    if src.value_max == src.value_min:
        return raw
    f = (value - src.value_min) / (src.value_max - src.value_min)
    f = min(max(f, 0.0), 1.0)
    return max(0, min(65535, int(round(src.raw_min + f * (src.raw_max - src.raw_min)))))


class _Rewriter:
    def __init__(self, faults: list[FaultSpec], seed: int, ratio: float, fixed_ratio: bool,
                 skew_name: str, stats: RewriteStats, inputs: InputsSection | None = None):
        self.inj = FaultInjector(faults, seed)
        self.ratio = ratio
        self.fixed_ratio = fixed_ratio
        self.ratio_from_autocal = False
        self.skew_name = skew_name
        self.stats = stats
        targets = {f.target for f in faults}
        self.types: set[str] = set(_RATIO_TYPES)
        if "pitot" in targets:
            self.types.update(_PITOT_TYPES)
        if "gnss" in targets:
            self.types.update(_GNSS_TYPES)
        #: None: every ESC / RPM / RAW_RPM channel is the pusher's (no profile given)
        self.rpm_map: RpmChannels | None = None
        if "hover_rpm" in targets and inputs is None:
            raise ValueError("hover-rpm faults need the profile's inputs (which channels "
                             "carry the hover rotors' RPM)")
        if inputs is not None and targets & set(_RPM_INPUTS):
            self.rpm_map = rpm_channels(inputs, targets)
            for kind, _ in self.rpm_map:
                self.types.update(_RPM_SOURCE_TYPES[kind])
        elif "rpm" in targets:
            self.types.update(_RPM_TYPES)
        if "skew" in targets:
            self.types.update(_SKEW_TYPES)
        if "accel" in targets:
            self.types.update(_ACCEL_TYPES)
        self.wanted = _ids(sorted(self.types))

    def _rpm(self, t: float, value: float, kind: str, index: int, stream: str) -> float:
        """One RPM channel (source kind, index) after the RPM faults that act on it."""
        if self.rpm_map is None:
            return self.inj.rpm(t, value, stream)
        for target, _ in self.rpm_map.get((kind, index), ()):
            value = self.inj.scalar(t, value, target, stream)
        return value

    # -- ratio -------------------------------------------------------------------
    def _ratio_msg(self, m) -> None:
        if self.fixed_ratio:
            return
        if m.get_type() == "AIRSPEED_AUTOCAL":
            if math.isfinite(m.ratio) and 0.5 < m.ratio < 10.0:
                self.ratio = float(m.ratio)
                self.ratio_from_autocal = True
        elif not self.ratio_from_autocal:
            name = m.param_id.decode() if isinstance(m.param_id, bytes) else m.param_id
            if name in _RATIO_PARAMS and math.isfinite(m.param_value) and (
                0.5 < m.param_value < 10.0
            ):
                self.ratio = float(m.param_value)

    # -- per message: returns "keep", "changed" or "drop" ------------------------------
    def apply(self, m, t: float, key: str) -> str:
        mtype = m.get_type()
        inj = self.inj
        if mtype == "SCALED_PRESSURE":
            eas = pitot_eas(m.press_diff * 100.0, self.ratio)
            new = inj.airspeed(t, eas, key)
            if new == eas:
                return "keep"
            m.press_diff = new * new / self.ratio / 100.0
            return "changed"
        if mtype in ("AIRSPEED", "VFR_HUD"):
            eas = float(m.airspeed)
            new = inj.airspeed(t, eas, key)
            if new == eas:
                return "keep"
            if mtype == "AIRSPEED":
                if eas > 0.5:
                    m.raw_press = m.raw_press * (new / eas) ** 2
                else:
                    m.raw_press = new * new / self.ratio
            m.airspeed = new
            return "changed"
        if mtype in ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"):
            k = 0.01 if mtype == "GLOBAL_POSITION_INT" else 1.0
            vel = (m.vx * k, m.vy * k, m.vz * k)
            new = inj.velocity(t, vel, key)
            if new is None:
                return "drop"
            if new == vel:
                return "keep"
            if mtype == "GLOBAL_POSITION_INT":
                m.vx, m.vy, m.vz = (max(-32768, min(32767, int(round(c * 100.0)))) for c in new)
            else:
                m.vx, m.vy, m.vz = new
            return "changed"
        if mtype == "GPS_RAW_INT":
            known = m.vel != 65535 and m.cog != 65535
            spd = m.vel * 0.01
            cog = math.radians(m.cog * 0.01) if known else 0.0
            vel = (spd * math.cos(cog), spd * math.sin(cog), math.nan) if known else (
                math.nan, math.nan, math.nan)
            new = inj.velocity(t, vel, key)
            if new is None:
                return "drop"
            if not known or new is vel:
                return "keep"
            if not all(math.isfinite(c) for c in new[:2]):
                return "keep"
            nspd = math.hypot(new[0], new[1])
            nvel = max(0, min(65534, int(round(nspd * 100.0))))
            ncog = m.cog
            if nspd > 1e-6:
                ncog = int(round(math.degrees(math.atan2(new[1], new[0])) * 100.0)) % 36000
            if nvel == m.vel and ncog == m.cog:
                return "keep"
            m.vel, m.cog = nvel, ncog
            return "changed"
        if mtype.startswith("ESC_TELEMETRY_"):
            rpm = list(m.rpm)
            base = _ESC_BASE[mtype]
            new = [int(round(self._rpm(t, float(r), "ESC_TELEMETRY", base + i, f"{key}[{i}]")))
                   for i, r in enumerate(rpm)]
            new = [max(0, min(65535, r)) for r in new]
            if new == rpm:
                return "keep"
            m.rpm = new
            return "changed"
        if mtype == "RPM":
            changed = False
            for i, name in enumerate(("rpm1", "rpm2")):
                v = getattr(m, name)
                if not math.isfinite(v) or v < 0:
                    continue
                nv = self._rpm(t, float(v), "RPM", i, f"{key}[{i}]")
                if nv != v:
                    setattr(m, name, nv)
                    changed = True
            return "changed" if changed else "keep"
        if mtype == "RAW_RPM":
            v = m.frequency
            if not math.isfinite(v) or v < 0:
                return "keep"
            nv = self._rpm(t, float(v), "RAW_RPM", m.index, f"{key}[{m.index}]")
            if nv == v:
                return "keep"
            m.frequency = nv
            return "changed"
        if mtype == "SERVO_OUTPUT_RAW":
            return self._servo(m, t, key)
        if mtype in ACCEL_UNIT_MPS2:
            return self._accel(m, t, key)
        if mtype == "NAMED_VALUE_FLOAT":
            name = m.name.decode(errors="replace") if isinstance(m.name, bytes) else m.name
            if name.rstrip("\x00") != self.skew_name:
                return "keep"
            nv = inj.skew(t, float(m.value), key)
            if nv == m.value:
                return "keep"
            m.value = nv
            return "changed"
        return "keep"

    def _servo(self, m, t: float, key: str) -> str:
        """The servo outputs an RPM input reads, through the RPM faults in its units."""
        assert self.rpm_map is not None
        base = 16 if m.port == 1 else 0
        changed = False
        for (kind, ch), pairs in self.rpm_map.items():
            i = ch - base
            if kind != "SERVO_OUTPUT_RAW" or not 1 <= i <= 16:
                continue
            name = f"servo{i}_raw"
            raw = getattr(m, name, None)
            if raw is None or raw <= 0:  # not driven (the decoder skips it too)
                continue
            for target, src in pairs:
                v = _servo_to_value(src, float(raw))
                nv = self.inj.scalar(t, v, target, f"{key}[{ch}]")
                if nv != v:
                    raw = _value_to_servo(src, nv, raw)
            if raw != getattr(m, name):
                setattr(m, name, raw)
                changed = True
        return "changed" if changed else "keep"

    def _accel(self, m, t: float, key: str) -> str:
        """An IMU message's specific force through the accel faults, in its own units."""
        k = ACCEL_UNIT_MPS2[m.get_type()]
        raw = (m.xacc, m.yacc, m.zacc)
        if not all(math.isfinite(c) for c in raw):
            return "keep"
        acc = (raw[0] * k, raw[1] * k, raw[2] * k)
        new = self.inj.accel(t, acc, key)
        if new == acc:
            return "keep"
        if isinstance(raw[0], int):
            out = tuple(max(-32768, min(32767, int(round(c / k)))) for c in new)
        else:
            out = tuple(c / k for c in new)
        if out == raw:
            return "keep"
        m.xacc, m.yacc, m.zacc = out
        return "changed"


def rewrite_tlog(
    src: str | Path | bytes,
    dst: str | Path | BinaryIO,
    faults: Sequence[FaultSpec | str],
    seed: int = 0,
    ratio: float | None = None,
    skew_name: str = "SKEW",
    autopilot_component: int | None = 1,
    inputs: InputsSection | None = None,
) -> RewriteStats:
    """Write ``src`` to ``dst`` with ``faults`` applied (module docstring).

    ``faults`` may be :class:`FaultSpec` or spec strings; ``seed`` seeds the noise;
    ``ratio`` overrides the pitot ratio; ``autopilot_component`` None changes frames
    from every component; ``inputs`` (a profile's ``[inputs]``) says which channels
    carry the pusher and the hover-rotor RPM (needed by hover-rpm faults). Raises
    ValueError for a fault the log cannot be rewritten for."""
    specs = [f if isinstance(f, FaultSpec) else parse_fault(f) for f in faults]
    buf = src if isinstance(src, bytes | bytearray) else Path(src).read_bytes()
    buf = bytes(buf)
    stats = RewriteStats(faults=specs)
    if ratio is not None:
        if not (math.isfinite(ratio) and ratio > 0):
            raise ValueError(f"pitot ratio must be > 0, got {ratio}")
        stats.ratio, stats.ratio_source = float(ratio), "argument"
    else:
        stats.ratio, stats.ratio_source = _initial_ratio(buf)
    first = next(iter_tlog(buf, keep_unknown=True), None)
    stats.t0_rx_s = first.rx_s if first is not None else None
    rw = _Rewriter(specs, seed, stats.ratio, ratio is not None, skew_name, stats, inputs)

    chunks: list[bytes] = []
    pos = 0
    for rec in iter_tlog(buf, stats.tlog, keep_unknown=True, wanted_ids=rw.wanted):
        if rec.offset > pos:
            chunks.append(buf[pos : rec.offset])
        end = rec.offset + 8 + len(rec.raw)
        pos = end
        m = rec.msg
        mtype = m.get_type()
        hdr = m.get_header()
        verdict = "keep"
        if mtype in rw.types and (
            autopilot_component is None or hdr.srcComponent == autopilot_component
        ):
            if mtype in _RATIO_TYPES:
                rw._ratio_msg(m)
            else:
                rel = rec.rx_s - stats.t0_rx_s
                verdict = rw.apply(m, rel, f"{hdr.srcSystem}:{mtype}")
                if verdict == "drop":
                    stats._count(stats.dropped, mtype, rel)
                    continue
                if verdict == "changed":
                    if is_signed(rec.raw):
                        stats.signed_unchanged[mtype] = stats.signed_unchanged.get(mtype, 0) + 1
                        verdict = "keep"
                    else:
                        chunks.append(buf[rec.offset : rec.offset + 8])
                        chunks.append(repack(m, rec.raw))
                        stats._count(stats.changed, mtype, rel)
                        continue
        chunks.append(buf[rec.offset : end])
    if pos < len(buf):
        chunks.append(buf[pos:])
    out = b"".join(chunks)
    stats.records_in = stats.tlog.records
    stats.records_out = stats.records_in - sum(stats.dropped.values())
    stats.unparsed_bytes = stats.tlog.skipped_bytes
    if isinstance(dst, str | Path):
        Path(dst).write_bytes(out)
    else:
        dst.write(out)
    return stats
