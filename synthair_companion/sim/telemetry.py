"""MAVLink telemetry of the simulated autopilot: ArduPilot's message set and rates.

Rates (what an ArduPilot companion link is typically configured for; the same as the
SITL flights in ``shared/data``): ATTITUDE and HIGHRES_IMU 50 Hz, SCALED_PRESSURE
20 Hz, GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD, AIRSPEED, SERVO_OUTPUT_RAW,
ESC_TELEMETRY_1_TO_4 / 5_TO_8 and NAMED_VALUE_FLOAT ``SKEW`` 10 Hz,
EXTENDED_SYS_STATE 2 Hz, HEARTBEAT, SYSTEM_TIME and SYS_STATUS 1 Hz. Intervals can be
changed per message (SET_MESSAGE_INTERVAL in live mode); the shortest possible
interval is the physics step.

Units on the wire are ArduPilot's: HIGHRES_IMU m/s^2, rad/s, hPa; SCALED_PRESSURE
hPa and cdegC; GLOBAL_POSITION_INT cm/s, mm, degE7, cdeg; GPS_RAW_INT cm/s, cdeg;
AIRSPEED m/s (EAS), raw_press Pa (as ArduPilot sends it); ESC rpm; servo us.
Sender: system 1, component 1 (MAV_COMP_ID_AUTOPILOT1), autopilot ARDUPILOTMEGA.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from synthair_companion.mavlink.dialect import mavlink, new_parser

M = mavlink
ID = {
    "HEARTBEAT": M.MAVLINK_MSG_ID_HEARTBEAT,
    "SYSTEM_TIME": M.MAVLINK_MSG_ID_SYSTEM_TIME,
    "SYS_STATUS": M.MAVLINK_MSG_ID_SYS_STATUS,
    "ATTITUDE": M.MAVLINK_MSG_ID_ATTITUDE,
    "HIGHRES_IMU": M.MAVLINK_MSG_ID_HIGHRES_IMU,
    "SCALED_PRESSURE": M.MAVLINK_MSG_ID_SCALED_PRESSURE,
    "GLOBAL_POSITION_INT": M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    "GPS_RAW_INT": M.MAVLINK_MSG_ID_GPS_RAW_INT,
    "VFR_HUD": M.MAVLINK_MSG_ID_VFR_HUD,
    "AIRSPEED": M.MAVLINK_MSG_ID_AIRSPEED,
    "SERVO_OUTPUT_RAW": M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
    "ESC_TELEMETRY_1_TO_4": M.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4,
    "ESC_TELEMETRY_5_TO_8": M.MAVLINK_MSG_ID_ESC_TELEMETRY_5_TO_8,
    "NAMED_VALUE_FLOAT": M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
    "EXTENDED_SYS_STATE": M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
}
NAME = {v: k for k, v in ID.items()}

#: Default rate [Hz] and first-send offset [s] of every message (offsets spread the
#: messages over the physics steps as an autopilot's scheduler does).
DEFAULT_RATES: dict[str, tuple[float, float]] = {
    "HIGHRES_IMU": (50.0, 0.0),
    "ATTITUDE": (50.0, 0.0),
    "SCALED_PRESSURE": (20.0, 0.02),
    "GLOBAL_POSITION_INT": (10.0, 0.02),
    "GPS_RAW_INT": (10.0, 0.04),
    "VFR_HUD": (10.0, 0.06),
    "AIRSPEED": (10.0, 0.06),
    "ESC_TELEMETRY_1_TO_4": (10.0, 0.08),
    "ESC_TELEMETRY_5_TO_8": (10.0, 0.08),
    "NAMED_VALUE_FLOAT": (10.0, 0.04),
    "SERVO_OUTPUT_RAW": (10.0, 0.06),
    "EXTENDED_SYS_STATE": (2.0, 0.1),
    "HEARTBEAT": (1.0, 0.0),
    "SYSTEM_TIME": (1.0, 0.12),
    "SYS_STATUS": (1.0, 0.14),
}

#: ArduPilot's legacy stream groups (REQUEST_DATA_STREAM), restricted to what we send.
STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    M.MAV_DATA_STREAM_RAW_SENSORS: ("HIGHRES_IMU", "SCALED_PRESSURE"),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "GPS_RAW_INT", "EXTENDED_SYS_STATE"),
    M.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT",),
    M.MAV_DATA_STREAM_RAW_CONTROLLER: ("SERVO_OUTPUT_RAW",),
    M.MAV_DATA_STREAM_RC_CHANNELS: ("SERVO_OUTPUT_RAW",),
    M.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
    M.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    M.MAV_DATA_STREAM_EXTRA3: ("AIRSPEED", "ESC_TELEMETRY_1_TO_4", "ESC_TELEMETRY_5_TO_8",
                               "NAMED_VALUE_FLOAT", "SYSTEM_TIME"),
}

#: ArduPlane custom modes reported in HEARTBEAT.
PLANE_MODE = {"AUTO": 10, "LOITER": 12, "TAKEOFF": 13, "QHOVER": 18, "QLOITER": 19,
              "QLAND": 20}


@dataclass
class Snapshot:
    """Everything the messages carry at one instant (set by the engine, SI units
    unless named otherwise)."""

    t: float = 0.0
    armed: bool = False
    mode: str = "QLOITER"
    acc: tuple = (0.0, 0.0, -9.80665)
    gyr: tuple = (0.0, 0.0, 0.0)
    att: tuple = (0.0, 0.0, 0.0)
    nav_vel: tuple | None = (0.0, 0.0, 0.0)
    lat_e7: int = 0
    lon_e7: int = 0
    alt_amsl_m: float = 0.0
    rel_alt_m: float = 0.0
    gps: tuple | None = None  # (t_fix, vel, (lat_e7, lon_e7, alt_m), fix_type)
    gps_vel: tuple | None = None  # faulted GNSS velocity of the latest fix
    static_pa: float = 101325.0
    temp_c: float = 15.0
    dp_pa: float = 0.0
    eas_mps: float = 0.0
    #: RPM of ESC 1-8 (ESC_TELEMETRY_1_TO_4, _5_TO_8), laid out by :func:`esc_layout`
    esc_rpm: tuple = (0.0,) * 8
    servo: tuple = (1500,) * 9
    skew_deg: float = 0.0
    landed_state: int = M.MAV_LANDED_STATE_ON_GROUND
    vtol_state: int = M.MAV_VTOL_STATE_MC
    throttle_pct: int = 0
    battery_v: float = 24.0
    current_a: float = 0.0
    mah: float = 0.0
    extra: dict = field(default_factory=dict)


#: ArduPlane's outputs: the forward motor is SERVO3 (ESC 3), the quad motors SERVO5-8.
ARDUPLANE_PUSHER_ESC = 2
ARDUPLANE_HOVER_ESCS = (4, 5, 6, 7)


def esc_layout(inputs) -> tuple[int, tuple[int, ...]]:
    """(pusher ESC index, hover-motor ESC indices) the vehicle profile reads: the
    simulated autopilot reports each motor where the profile expects it, and where the
    profile reads a motor from another message (servo PWM), where ArduPlane has it."""
    def esc(sources) -> list[int] | None:
        for src in sources or []:
            if src.message == "ESC_TELEMETRY":
                return list(src.indices)
        return None

    push = esc(inputs.pusher_rpm)
    hover = esc(inputs.hover_rpm)
    p = push[0] if push else ARDUPLANE_PUSHER_ESC
    h = tuple(hover) if hover else tuple(i for i in ARDUPLANE_HOVER_ESCS if i != p)
    return p, h


def esc_rpm(pusher_slot: int, hover_slots: tuple[int, ...], pusher_rpm: float,
            hover_rpm: tuple[float, ...] = ()) -> tuple[float, ...]:
    """The 8 ESC RPM values for :class:`Snapshot`."""
    out = [0.0] * 8
    for i, r in zip(hover_slots, hover_rpm, strict=False):
        out[i] = r
    out[pusher_slot] = pusher_rpm
    return tuple(out)


def _i16(x: float) -> int:
    return max(-32768, min(32767, int(round(x))))


def _u16(x: float) -> int:
    return max(0, min(65535, int(round(x))))


class Telemetry:
    """Message scheduler + packer. ``due(t)`` lists the messages to send at ``t`` in
    a fixed order; ``pack(name, snap)`` returns the frame bytes."""

    def __init__(self, mav_type: int, has_esc_5_8: bool, has_skew: bool, dt: float,
                 system_id: int = 1, component_id: int = 1):
        self.mav = new_parser(system_id, component_id)
        self.mav_type = mav_type
        self.dt = dt
        names = [n for n in DEFAULT_RATES
                 if (has_esc_5_8 or n != "ESC_TELEMETRY_5_TO_8")
                 and (has_skew or n != "NAMED_VALUE_FLOAT")]
        self.names = names
        self.interval: dict[str, float | None] = {n: 1.0 / DEFAULT_RATES[n][0] for n in names}
        self.next_due: dict[str, float] = {n: DEFAULT_RATES[n][1] for n in names}
        self.sent: dict[str, int] = dict.fromkeys(names, 0)

    # ------------------------------------------------------------------ rates
    def has(self, msg_id: int) -> bool:
        return NAME.get(msg_id) in self.interval

    def set_interval(self, msg_id: int, interval_us: float, now: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: -1 disables, 0 restores the default,
        otherwise the interval in microseconds (floored at the physics step). Returns
        False for a message this autopilot does not send."""
        name = NAME.get(msg_id)
        if name not in self.interval:
            return False
        if interval_us < 0:
            self.interval[name] = None
            return True
        iv = 1.0 / DEFAULT_RATES[name][0] if interval_us == 0 else interval_us * 1e-6
        self.interval[name] = max(iv, self.dt)
        self.next_due[name] = now + self.dt
        return True

    def get_interval_us(self, msg_id: int) -> float | None:
        name = NAME.get(msg_id)
        if name not in self.interval:
            return None
        iv = self.interval[name]
        return -1.0 if iv is None else iv * 1e6

    def set_stream_rate(self, stream_id: int, rate_hz: float, start: bool, now: float
                        ) -> list[str]:
        """REQUEST_DATA_STREAM: set every message of the group (all for stream 0)."""
        if stream_id == M.MAV_DATA_STREAM_ALL:
            group = tuple(self.interval)
        else:
            group = tuple(n for n in STREAM_GROUPS.get(stream_id, ()) if n in self.interval)
        for n in group:
            if not start or rate_hz <= 0:
                self.interval[n] = None
            else:
                self.interval[n] = max(1.0 / rate_hz, self.dt)
                self.next_due[n] = now + self.dt
        return list(group)

    def due(self, t: float) -> list[str]:
        out = []
        eps = 1e-6
        for n in self.names:
            iv = self.interval[n]
            if iv is None:
                continue
            nd = self.next_due[n]
            if t + eps >= nd:
                nd += iv
                if nd <= t + eps:
                    nd = t + iv
                self.next_due[n] = nd
                out.append(n)
        return out

    # ------------------------------------------------------------------ packing
    def frame(self, msg) -> bytes:
        """Pack a message with this sender's ids and the next sequence number."""
        b = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return b

    def pack(self, name: str, s: Snapshot) -> bytes | None:
        """Frame of one message, or None when the message is not sent now (e.g.
        GLOBAL_POSITION_INT during a GNSS loss)."""
        mav = self.mav
        tb = int(s.t * 1000.0)
        if name == "HIGHRES_IMU":
            a, g = s.acc, s.gyr
            msg = mav.highres_imu_encode(
                int(s.t * 1e6), a[0], a[1], a[2], g[0], g[1], g[2], 0.2, 0.0, 0.4,
                s.static_pa * 0.01, s.dp_pa * 0.01,
                s.alt_amsl_m, s.temp_c, 0x1FFF, 0)
        elif name == "ATTITUDE":
            at, g = s.att, s.gyr
            msg = mav.attitude_encode(tb, at[0], at[1], at[2], g[0], g[1], g[2])
        elif name == "SCALED_PRESSURE":
            msg = mav.scaled_pressure_encode(tb, s.static_pa * 0.01, s.dp_pa * 0.01,
                                             _i16(s.temp_c * 100.0), _i16(s.temp_c * 100.0))
        elif name == "GLOBAL_POSITION_INT":
            if s.nav_vel is None:
                return None
            v = s.nav_vel
            hdg = int(round(math.degrees(s.att[2]) * 100.0)) % 36000
            msg = mav.global_position_int_encode(
                tb, s.lat_e7, s.lon_e7, int(round(s.alt_amsl_m * 1000.0)),
                int(round(s.rel_alt_m * 1000.0)), _i16(v[0] * 100.0), _i16(v[1] * 100.0),
                _i16(v[2] * 100.0), hdg)
        elif name == "GPS_RAW_INT":
            if s.gps is None:
                return None
            t_fix, _v, pos, fix = s.gps
            v = s.gps_vel
            if fix >= 3 and v is not None:
                spd = math.hypot(v[0], v[1])
                vel = _u16(spd * 100.0)
                cog = _u16((math.degrees(math.atan2(v[1], v[0])) % 360.0) * 100.0) % 36000
                msg = mav.gps_raw_int_encode(
                    int(t_fix * 1e6), fix, pos[0], pos[1], int(round(pos[2] * 1000.0)),
                    70, 110, vel, cog, 16, int(round(pos[2] * 1000.0)), 500, 800, 150, 0, 0)
            else:
                msg = mav.gps_raw_int_encode(int(t_fix * 1e6), 1, 0, 0, 0, 65535, 65535,
                                             65535, 65535, 0, 0, 0, 0, 0, 0, 0)
        elif name == "VFR_HUD":
            v = s.nav_vel if s.nav_vel is not None else (0.0, 0.0, 0.0)
            hdg = int(round(math.degrees(s.att[2]))) % 360
            msg = mav.vfr_hud_encode(s.eas_mps, math.hypot(v[0], v[1]), hdg,
                                     int(s.throttle_pct), s.alt_amsl_m, -v[2])
        elif name == "AIRSPEED":
            msg = mav.airspeed_encode(0, s.eas_mps, _i16(s.temp_c * 100.0), s.dp_pa,
                                      M.AIRSPEED_SENSOR_USING)
        elif name == "ESC_TELEMETRY_1_TO_4":
            rpm = [_u16(r) for r in s.esc_rpm[:4]]
            cur = [_u16(s.current_a * 100.0 / 5.0)] * 4
            msg = mav.esc_telemetry_1_to_4_encode(
                [40, 40, 40, 40], [_u16(s.battery_v * 100.0)] * 4, cur,
                [_u16(s.mah / 5.0)] * 4, rpm, [0, 0, 0, 0])
        elif name == "ESC_TELEMETRY_5_TO_8":
            msg = mav.esc_telemetry_5_to_8_encode(
                [45, 0, 0, 0], [_u16(s.battery_v * 100.0), 0, 0, 0],
                [_u16(s.current_a * 100.0 / 5.0), 0, 0, 0], [_u16(s.mah / 5.0), 0, 0, 0],
                [_u16(r) for r in s.esc_rpm[4:8]], [0, 0, 0, 0])
        elif name == "NAMED_VALUE_FLOAT":
            msg = mav.named_value_float_encode(tb, b"SKEW", float(s.skew_deg))
        elif name == "SERVO_OUTPUT_RAW":
            sv = [_u16(x) for x in s.servo] + [0] * (16 - len(s.servo))
            msg = mav.servo_output_raw_encode(int(s.t * 1e6) & 0xFFFFFFFF, 0, *sv[:16])
        elif name == "EXTENDED_SYS_STATE":
            msg = mav.extended_sys_state_encode(s.vtol_state, s.landed_state)
        elif name == "HEARTBEAT":
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            if s.armed:
                base |= M.MAV_MODE_FLAG_SAFETY_ARMED
            status = M.MAV_STATE_ACTIVE if s.armed else M.MAV_STATE_STANDBY
            msg = mav.heartbeat_encode(self.mav_type, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                       PLANE_MODE.get(s.mode, 0), status, 3)
        elif name == "SYSTEM_TIME":
            msg = mav.system_time_encode(int(round(s.extra.get("epoch", 0.0) * 1e6)), tb)
        elif name == "SYS_STATUS":
            sensors = 0x0020FC2F
            msg = mav.sys_status_encode(sensors, sensors, sensors, 300,
                                        _u16(s.battery_v * 1000.0), _i16(s.current_a * 100.0),
                                        80, 0, 0, 0, 0, 0, 0)
        else:
            return None
        self.sent[name] += 1
        return self.frame(msg)
