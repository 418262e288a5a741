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
* ``rpm-zero``, ``rpm-frozen``, ``rpm-scaled`` --
  ``ESC_TELEMETRY_1_TO_4/5_TO_8/9_TO_12.rpm[]``, ``RPM.rpm1/rpm2`` (negative = not
  available, kept), ``RAW_RPM.frequency``.
* ``skew-stuck`` -- ``NAMED_VALUE_FLOAT`` named ``skew_name`` (default "SKEW").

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
from typing import BinaryIO

from synthair_companion.core.airdata import pitot_eas
from synthair_companion.faults.spec import FaultSpec, parse_fault
from synthair_companion.faults.transforms import FaultInjector
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.mavlink.encode import is_signed, repack
from synthair_companion.mavlink.tlog import TlogStats, iter_tlog

#: ArduPilot AP_Airspeed default ARSPD_RATIO.
DEFAULT_RATIO = 1.9936
_RATIO_PARAMS = ("ARSPD_RATIO", "ARSPD1_RATIO")

_PITOT_TYPES = ("SCALED_PRESSURE", "AIRSPEED", "VFR_HUD")
_GNSS_TYPES = ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "GPS_RAW_INT")
_RPM_TYPES = ("ESC_TELEMETRY_1_TO_4", "ESC_TELEMETRY_5_TO_8", "ESC_TELEMETRY_9_TO_12", "RPM",
              "RAW_RPM")
_SKEW_TYPES = ("NAMED_VALUE_FLOAT",)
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


class _Rewriter:
    def __init__(self, faults: list[FaultSpec], seed: int, ratio: float, fixed_ratio: bool,
                 skew_name: str, stats: RewriteStats):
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
        if "rpm" in targets:
            self.types.update(_RPM_TYPES)
        if "skew" in targets:
            self.types.update(_SKEW_TYPES)
        self.wanted = _ids(sorted(self.types))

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
            new = [int(round(inj.rpm(t, float(r), f"{key}[{i}]"))) for i, r in enumerate(rpm)]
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
                nv = inj.rpm(t, float(v), f"{key}[{i}]")
                if nv != v:
                    setattr(m, name, nv)
                    changed = True
            return "changed" if changed else "keep"
        if mtype == "RAW_RPM":
            v = m.frequency
            if not math.isfinite(v) or v < 0:
                return "keep"
            nv = inj.rpm(t, float(v), f"{key}[{m.index}]")
            if nv == v:
                return "keep"
            m.frequency = nv
            return "changed"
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


def rewrite_tlog(
    src: str | Path | bytes,
    dst: str | Path | BinaryIO,
    faults: Sequence[FaultSpec | str],
    seed: int = 0,
    ratio: float | None = None,
    skew_name: str = "SKEW",
    autopilot_component: int | None = 1,
) -> RewriteStats:
    """Write ``src`` to ``dst`` with ``faults`` applied (module docstring).

    ``faults`` may be :class:`FaultSpec` or spec strings; ``seed`` seeds the noise;
    ``ratio`` overrides the pitot ratio; ``autopilot_component`` None changes frames
    from every component."""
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
    rw = _Rewriter(specs, seed, stats.ratio, ratio is not None, skew_name, stats)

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
