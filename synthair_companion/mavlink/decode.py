"""MAVLink messages -> typed samples in SI units (body FRD, NED).

Units are converted in the decoder and nowhere else: mG -> m/s^2, mrad/s -> rad/s,
cm/s -> m/s, hPa -> Pa, cdegC -> K, cdeg -> rad, mm -> m. :class:`Decoder` is the entry
point: it keeps to one autopilot, dispatches by message type, chooses between the
sources of an input (failover) and converts the attitude, IMU, velocity, altitude,
landed-state and wind messages itself; two parts keep their own state, the pitot
(:mod:`synthair_companion.mavlink.pitot`: pitot ratio, EAS -> TAS) and the RPM and
skew channels (:mod:`synthair_companion.mavlink.channels`).

Time base (:class:`~synthair_companion.mavlink.timebase.TimeBase`): samples are
stamped with the autopilot's own clock shifted onto the epoch, restarted when it
reboots (the session's rule too). The record (arrival) time is kept as ``rx_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from synthair_companion.core import samples as S
from synthair_companion.mavlink.channels import ChannelDecoder
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.mavlink.fastdecode import TupleMessage
from synthair_companion.mavlink.pitot import PitotDecoder
from synthair_companion.mavlink.timebase import TimeBase
from synthair_companion.settings.profile import InputsSection

G0 = 9.80665
MG_TO_MPS2 = G0 / 1000.0
#: m/s^2 per unit of the ``xacc``/``yacc``/``zacc`` of each IMU message the decoder reads
#: (RAW_IMU as ArduPilot scales it, like SCALED_IMU), for code that rewrites them.
ACCEL_UNIT_MPS2: dict[str, float] = {
    "HIGHRES_IMU": 1.0, "SCALED_IMU": MG_TO_MPS2, "SCALED_IMU2": MG_TO_MPS2,
    "SCALED_IMU3": MG_TO_MPS2, "RAW_IMU": MG_TO_MPS2,
}

#: MAV_AUTOPILOT_INVALID: heartbeats from GCSs, companions and peripherals.
_AUTOPILOT_INVALID = mavlink.MAV_AUTOPILOT_INVALID
_MAV_TYPE_GCS = mavlink.MAV_TYPE_GCS
#: EXTENDED_SYS_STATE.landed_state: 1 on ground, 2 in air, 3 takeoff, 4 landing.
_LANDED_ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
_LANDED_TAKEOFF_OR_LANDING = (mavlink.MAV_LANDED_STATE_TAKEOFF, mavlink.MAV_LANDED_STATE_LANDING)
#: Plausibility limits of the decoded inputs (see the handlers).
_MAX_ACCEL = 16 * G0
_MAX_GYRO = 35.0
_MAX_VEL = 150.0
isfinite = math.isfinite


@dataclass
class DecodeStats:
    rejected: dict[str, int] = field(default_factory=dict)
    foreign_system: int = 0

    def reject(self, why: str) -> None:
        self.rejected[why] = self.rejected.get(why, 0) + 1


#: Every message type a decoder can read.
_ALL_TYPES = (
    "HEARTBEAT", "ATTITUDE", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "SCALED_IMU",
    "SCALED_IMU2", "SCALED_IMU3", "RAW_IMU", "GLOBAL_POSITION_INT",
    "LOCAL_POSITION_NED", "GPS_RAW_INT", "SCALED_PRESSURE", "SCALED_PRESSURE2",
    "AIRSPEED", "VFR_HUD", "AIRSPEED_AUTOCAL", "PARAM_VALUE", "ESC_TELEMETRY_1_TO_4",
    "ESC_TELEMETRY_5_TO_8", "ESC_TELEMETRY_9_TO_12", "RPM", "RAW_RPM",
    "SERVO_OUTPUT_RAW", "NAMED_VALUE_FLOAT", "EXTENDED_SYS_STATE", "WIND", "SYSTEM_TIME",
)


def _used_types(inputs: InputsSection) -> set[str]:
    """Message types the profile names as a source of some input."""
    used = {*inputs.imu, *inputs.attitude, *inputs.velocity, *inputs.pitot}
    for sources in (inputs.pusher_rpm, inputs.hover_rpm, inputs.skew_deg,
                    inputs.pusher_command, inputs.hover_command, inputs.skew_command):
        for src in sources or ():
            if src.message == "ESC_TELEMETRY":
                used.update(("ESC_TELEMETRY_1_TO_4", "ESC_TELEMETRY_5_TO_8",
                             "ESC_TELEMETRY_9_TO_12"))
            elif src.message == "THROTTLE":
                used.add("VFR_HUD")
            else:
                used.add(src.message)
    return used


class Decoder:
    """Stateful decoder for one autopilot (the first one that sends a HEARTBEAT)."""

    #: Message ids any decoder reads (an instance reads ``wanted_ids``, a subset).
    WANTED = frozenset(getattr(mavlink, f"MAVLINK_MSG_ID_{n}") for n in _ALL_TYPES)

    #: Messages without a time field whose only effect is samples of the inputs that
    #: name them (``_used_types``): where the profile names none of their inputs, they
    #: can have none and are not read at all (SERVO_OUTPUT_RAW, 16 channels, is 3-4 % of
    #: the offline decoding where the profile reads ESC telemetry).
    _OPTIONAL = ("AIRSPEED", "VFR_HUD", "GPS_RAW_INT", "ESC_TELEMETRY_1_TO_4",
                 "ESC_TELEMETRY_5_TO_8", "ESC_TELEMETRY_9_TO_12", "RPM", "RAW_RPM",
                 "SERVO_OUTPUT_RAW", "NAMED_VALUE_FLOAT")

    def __init__(self, inputs: InputsSection, system_id: int | None = None):
        self.inputs = inputs
        used = _used_types(inputs)
        #: the message types this decoder reads (the rest decode to nothing) and their
        #: ids, which the offline reader scans for
        self.types = frozenset(n for n in _ALL_TYPES if n not in self._OPTIONAL or n in used)
        self.wanted_ids = frozenset(getattr(mavlink, f"MAVLINK_MSG_ID_{n}") for n in self.types)
        self.system_id = system_id
        self.stats = DecodeStats()
        self._time = TimeBase()
        self._last_seen: dict[tuple[str, str], float] = {}
        self._pitot = PitotDecoder(inputs, self._time, self._use, self.stats.reject)
        self._channels = ChannelDecoder(inputs, self._time, self._use, self.stats.reject)
        self._bind()

    def __getstate__(self) -> dict:
        # the dispatch table holds bound methods: rebuilt on unpickling (offline/
        # ships a decoder's final state back from its worker process)
        state = self.__dict__.copy()
        del state["_dispatch"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._bind()

    def _bind(self) -> None:
        pitot, channels = self._pitot, self._channels
        handlers = {
            "HEARTBEAT": self._heartbeat,
            "ATTITUDE": self._attitude,
            "ATTITUDE_QUATERNION": self._attitude_q,
            "HIGHRES_IMU": self._highres_imu,
            "SCALED_IMU": self._scaled_imu,
            "SCALED_IMU2": self._scaled_imu,
            "SCALED_IMU3": self._scaled_imu,
            "RAW_IMU": self._raw_imu,
            "GLOBAL_POSITION_INT": self._global_pos,
            "LOCAL_POSITION_NED": self._local_pos,
            "GPS_RAW_INT": self._gps_raw,
            "SCALED_PRESSURE": pitot.scaled_pressure,
            "SCALED_PRESSURE2": pitot.scaled_pressure,
            "AIRSPEED": pitot.airspeed,
            "VFR_HUD": self._vfr_hud,
            "AIRSPEED_AUTOCAL": pitot.autocal,
            "PARAM_VALUE": pitot.param,
            "ESC_TELEMETRY_1_TO_4": channels.esc,
            "ESC_TELEMETRY_5_TO_8": channels.esc,
            "ESC_TELEMETRY_9_TO_12": channels.esc,
            "RPM": channels.rpm,
            "RAW_RPM": channels.raw_rpm,
            "SERVO_OUTPUT_RAW": channels.servo_raw,
            "NAMED_VALUE_FLOAT": channels.named_float,
            "EXTENDED_SYS_STATE": self._ext_sys_state,
            "WIND": self._wind,
            "SYSTEM_TIME": self._system_time,
        }
        self._dispatch = {n: h for n, h in handlers.items() if n in self.types}

    # ------------------------------------------------------------------ entry point
    def decode(self, msg, rx_s: float) -> list[S.Sample]:
        """Samples carried by one message (often none). Never raises on bad content:
        non-finite or out-of-range fields are rejected and counted."""
        if isinstance(msg, TupleMessage):
            # the offline fast path (fastdecode.BatchDecoder): type and source are
            # plain reads of the tuple
            mtype = msg._type
            handler = self._dispatch.get(mtype)  # (only the types read: see _bind)
            if handler is None:
                return []
            if mtype == "HEARTBEAT":
                return handler(msg, rx_s, msg.get_header())
            src_sys, src_comp = msg[-3], msg[-2]
        else:
            mtype = msg.get_type()
            handler = self._dispatch.get(mtype)
            if handler is None:
                return []
            if mtype == "HEARTBEAT":
                return handler(msg, rx_s, msg.get_header())
            h = msg.get_header()
            src_sys, src_comp = h.srcSystem, h.srcComponent
        if self.system_id is not None and src_sys != self.system_id:
            self.stats.foreign_system += 1
            return []
        if self.system_id is None and src_comp != 1:
            # Before the autopilot has identified itself, trust only component 1.
            return []
        try:
            return handler(msg, rx_s)
        except (ValueError, OverflowError, ZeroDivisionError, TypeError, AttributeError):
            self.stats.reject(f"{mtype}: malformed")
            return []

    # ------------------------------------------------------------------ state
    @property
    def time_offset_s(self) -> float | None:
        """Epoch minus the autopilot's boot clock [s] (None before a timed message)."""
        return self._time.offset_s

    def eas2tas_at(self, t: float) -> float:
        """The EAS -> TAS factor in force at ``t``: the autopilot's (AIRSPEED_AUTOCAL,
        30 s), else ISA from the static pressure, else 1."""
        return self._pitot.eas2tas_at(t)

    @property
    def pitot_ratio(self) -> float:
        return self._pitot.ratio

    def _use(self, kind: str, priority: list[str], mtype: str, t: float) -> bool:
        """Failover between sources of the same input (see InputsSection). A source is
        seen per input (``kind``): HIGHRES_IMU arriving as the IMU says nothing of
        whether it still carries the pitot."""
        if priority and priority[0] == mtype:  # the preferred source: always used
            self._last_seen[(kind, mtype)] = t
            return True
        if mtype not in priority:
            return False
        self._last_seen[(kind, mtype)] = t
        fo = self.inputs.failover_s
        for higher in priority:
            if higher == mtype:
                return True
            seen = self._last_seen.get((kind, higher))
            if seen is not None and t - seen <= fo:
                return False
        return True

    # ------------------------------------------------------------------ handlers
    def _heartbeat(self, m, rx_s, hdr):
        if m.autopilot == _AUTOPILOT_INVALID or m.type == _MAV_TYPE_GCS:
            return []
        if self.system_id is None:
            self.system_id = hdr.srcSystem
        if hdr.srcSystem == self.system_id:
            self._time.clock.heartbeat()
        return []

    def _system_time(self, m, rx_s):
        if self._time.stamp_message(m, "SYSTEM_TIME", rx_s) is None:
            return self._held_out()
        return []

    def _held_out(self) -> list[S.Sample]:
        """A timed message off the autopilot's clock (timebase.BootClock): no samples."""
        self.stats.reject("time jump")
        return []

    def _attitude(self, m, rx_s):
        t = self._time.stamp_message(m, "ATTITUDE", rx_s)
        if t is None:
            return self._held_out()
        if not self._use("attitude", self.inputs.attitude, "ATTITUDE", t):
            return []
        roll, pitch, yaw = m.roll, m.pitch, m.yaw
        if not (isfinite(roll) and isfinite(pitch) and isfinite(yaw)):
            self.stats.reject("ATTITUDE: non-finite")
            return []
        return [S.AttitudeSample(t, rx_s, roll, pitch, yaw, "ATTITUDE")]

    def _attitude_q(self, m, rx_s):
        t = self._time.stamp_message(m, "ATTITUDE_QUATERNION", rx_s)
        if t is None:
            return self._held_out()
        if not self._use("attitude", self.inputs.attitude, "ATTITUDE_QUATERNION", t):
            return []
        qw, qx, qy, qz = m.q1, m.q2, m.q3, m.q4
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if not isfinite(n) or n < 0.5:
            self.stats.reject("ATTITUDE_QUATERNION: invalid")
            return []
        qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
        roll = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (qw * qy - qz * qx))))
        yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        return [S.AttitudeSample(t, rx_s, roll, pitch, yaw, "ATTITUDE_QUATERNION")]

    def _imu(self, mtype, t, rx_s, acc, gyr):
        if not self._use("imu", self.inputs.imu, mtype, t):
            return []
        a0, a1, a2 = acc
        g0, g1, g2 = gyr
        if not (isfinite(a0) and isfinite(a1) and isfinite(a2)
                and isfinite(g0) and isfinite(g1) and isfinite(g2)):
            self.stats.reject(f"{mtype}: non-finite")
            return []
        # 16 g / 35 rad/s are beyond any airframe we fly; larger values are corruption.
        if (abs(a0) > _MAX_ACCEL or abs(a1) > _MAX_ACCEL or abs(a2) > _MAX_ACCEL
                or abs(g0) > _MAX_GYRO or abs(g1) > _MAX_GYRO or abs(g2) > _MAX_GYRO):
            self.stats.reject(f"{mtype}: out of range")
            return []
        return [S.ImuSample(t, rx_s, acc, gyr, mtype)]

    def _highres_imu(self, m, rx_s):
        t = self._time.stamp_message(m, "HIGHRES_IMU", rx_s)
        if t is None:
            return self._held_out()
        out = self._imu(
            "HIGHRES_IMU", t, rx_s, (m.xacc, m.yacc, m.zacc), (m.xgyro, m.ygyro, m.zgyro)
        )
        out += self._pitot.highres_imu(m, t, rx_s)  # PX4's pitot
        return out

    def _scaled_imu(self, m, rx_s):
        t = self._time.stamp_message(m, m.get_type(), rx_s)
        if t is None:
            return self._held_out()
        return self._imu(
            m.get_type(), t, rx_s,
            (m.xacc * MG_TO_MPS2, m.yacc * MG_TO_MPS2, m.zacc * MG_TO_MPS2),
            (m.xgyro * 1e-3, m.ygyro * 1e-3, m.zgyro * 1e-3),
        )

    def _raw_imu(self, m, rx_s):
        # ArduPilot scales RAW_IMU like SCALED_IMU (mG, mrad/s) -- integration_notes.md.
        t = self._time.stamp_message(m, "RAW_IMU", rx_s)
        if t is None:
            return self._held_out()
        return self._imu(
            "RAW_IMU", t, rx_s,
            (m.xacc * MG_TO_MPS2, m.yacc * MG_TO_MPS2, m.zacc * MG_TO_MPS2),
            (m.xgyro * 1e-3, m.ygyro * 1e-3, m.zgyro * 1e-3),
        )

    def _velocity_ok(self, mtype, vel) -> bool:
        """A finite velocity within _MAX_VEL on every axis (else counted rejected)."""
        v0, v1, v2 = vel
        if not (isfinite(v0) and isfinite(v1) and isfinite(v2)) or (
                abs(v0) > _MAX_VEL or abs(v1) > _MAX_VEL or abs(v2) > _MAX_VEL):
            self.stats.reject(f"{mtype}: invalid velocity")
            return False
        return True

    def _velocity(self, mtype, t, rx_s, vel, acc=None):
        if not self._use("velocity", self.inputs.velocity, mtype, t):
            return []
        if not self._velocity_ok(mtype, vel):
            return []
        return [S.VelocitySample(t, rx_s, vel, mtype, acc)]

    def _global_pos(self, m, rx_s):
        t = self._time.stamp_message(m, "GLOBAL_POSITION_INT", rx_s)
        if t is None:
            return self._held_out()
        vel = (m.vx * 1e-2, m.vy * 1e-2, m.vz * 1e-2)
        if not self._velocity_ok("GLOBAL_POSITION_INT", vel):
            return []  # a frame with an impossible velocity: its altitude is not trusted
        out: list[S.Sample] = [S.AltitudeSample(t, rx_s, m.alt * 1e-3, m.relative_alt * 1e-3,
                                                "GLOBAL_POSITION_INT")]
        if self._use("velocity", self.inputs.velocity, "GLOBAL_POSITION_INT", t):
            out.append(S.VelocitySample(t, rx_s, vel, "GLOBAL_POSITION_INT"))
        return out

    def _local_pos(self, m, rx_s):
        t = self._time.stamp_message(m, "LOCAL_POSITION_NED", rx_s)
        if t is None:
            return self._held_out()
        return self._velocity("LOCAL_POSITION_NED", t, rx_s, (m.vx, m.vy, m.vz))

    def _gps_raw(self, m, rx_s):
        t = self._time.now(rx_s)
        # GPS_RAW_INT has ground speed and course only: no vertical velocity, so it
        # cannot stand in for a 3-axis velocity source. It is used only when it is
        # the sole source, with vertical velocity taken as unknown (NaN is never
        # fused: the pipeline drops that row).
        if m.fix_type < 3 or m.vel == 65535 or m.cog == 65535:
            if "GPS_RAW_INT" in self.inputs.velocity:
                self.stats.reject("GPS_RAW_INT: no 3D fix")
            return []
        if not self._use("velocity", self.inputs.velocity, "GPS_RAW_INT", t):
            return []
        spd, cog = m.vel * 1e-2, math.radians(m.cog * 1e-2)
        acc = m.vel_acc * 1e-3 if getattr(m, "vel_acc", 0) else None
        return [S.VelocitySample(t, rx_s, (spd * math.cos(cog), spd * math.sin(cog), math.nan),
                                 "GPS_RAW_INT", acc)]

    def _vfr_hud(self, m, rx_s):
        t = self._time.now(rx_s)
        return self._channels.throttle(m, t, rx_s) + self._pitot.vfr_hud(m, t, rx_s)

    # -- state and references ------------------------------------------------------------
    def _ext_sys_state(self, m, rx_s):
        if m.landed_state == 0:  # MAV_LANDED_STATE_UNDEFINED
            return []
        return [S.LandedSample(self._time.now(rx_s), rx_s, m.landed_state == _LANDED_ON_GROUND,
                               "EXTENDED_SYS_STATE",
                               m.landed_state in _LANDED_TAKEOFF_OR_LANDING)]

    def _wind(self, m, rx_s):
        # ArduPilot: direction = degrees(atan2(-wind.y, -wind.x)), i.e. where the wind
        # comes FROM; speed = |wind| (3D); speed_z = wind.z (NED, down positive).
        if not (isfinite(m.direction) and isfinite(m.speed) and isfinite(m.speed_z)):
            return []
        d = math.radians(m.direction)
        h = math.sqrt(max(m.speed * m.speed - m.speed_z * m.speed_z, 0.0))
        return [S.ReferenceWindSample(self._time.now(rx_s), rx_s,
                                      (-h * math.cos(d), -h * math.sin(d), m.speed_z), "WIND")]
