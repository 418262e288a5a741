"""The outputs of a built-in simulation step: the truth row, the sensors' readings
(IMU, AHRS, navigation filter, pitot, ESC, servos) and the telemetry due, from the
state the dynamics (``engine.Simulation.step``) left.

:class:`SimulationOutputs` is the base of :class:`engine.Simulation` and reads its
state (``p``, ``v``, ``skew``, rotor speeds, sensor models, ``snap``, ``telemetry``).
"""

from __future__ import annotations

import math

from synthair_companion.core.airdata import eas2tas as eas2tas_of
from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.sim import sensors as sens
from synthair_companion.sim.atmosphere import isa_pressure_pa, isa_temperature_k
from synthair_companion.sim.config import EARTH_R, G0
from synthair_companion.sim.control import clip, wrap_pi
from synthair_companion.sim.faults_adapter import targets_active
from synthair_companion.sim.legs import Ground
from synthair_companion.sim.telemetry import esc_rpm


class SimulationOutputs:
    """Truth, sensors and telemetry of :class:`engine.Simulation` at a step."""

    def _phase(self, cmd) -> str:
        if self.spec.has_skew_actuator:
            # Paper Table 6: transition = skew between 30 and 80 deg.
            sk = math.degrees(self.skew)
            return "hover" if sk < 30.0 else ("transition" if sk < 80.0 else "forward")
        return cmd.phase

    def _truth_row(self, t, r, wm, tas, cmd) -> tuple:
        alpha, beta = sens.flow_angles_deg(r, self.v, wm, tas)
        k = self._eas2tas(-self.p[2])
        act = targets_active(self.faults, t)
        return (self.cfg.t0_epoch + t, tas, tas / k, wm[0], wm[1], wm[2], alpha, beta,
                math.degrees(self.skew), self._phase(cmd), int(not self.on_ground),
                int(act["pitot"]), int(act["gnss"]), int(act["rpm"]))

    def _eas2tas(self, h: float) -> float:
        return eas2tas_of(isa_pressure_pa(self.alt0 + h))

    def _sensors_and_telemetry(self, t, r, att, acc, gyro, uvw_inst, cmd, leg) -> list[bytes]:
        s = self.snap
        spec = self.spec
        inj = self.injector
        dt = self.dt
        s.t = t
        hm = sum(self.hover_rpm) * 0.25
        a_meas, g_meas = self.imu.sample(acc, gyro, hm, self.prop_rpm)
        s.acc, s.gyr = inj.accel(t, a_meas, "HIGHRES_IMU"), g_meas
        e = self.ahrs_err.step()
        s.att = (att[0] + e[0], att[1] + e[1], wrap_pi(att[2] + e[2]))
        # Navigation filter (GLOBAL_POSITION_INT): IMU propagation + delayed fixes.
        if self.on_ground and t < 1e-9:
            self.nav.reset(self.v)
        pos = self._latlon()
        lost = any(f.kind == "gnss-loss" and f.active(t) for f in self.faults)
        sens.navigation(s, r, a_meas, t, self.v, pos, self.gnss, self.nav, inj, lost, G0)
        s.lat_e7, s.lon_e7 = pos[0], pos[1]
        h = -self.p[2]
        s.alt_amsl_m = self.alt0 + h
        s.rel_alt_m = h
        s.static_pa = isa_pressure_pa(s.alt_amsl_m)
        s.temp_c = isa_temperature_k(s.alt_amsl_m) - 273.15
        if self.k % self.pitot_period == 0:
            self._pitot(t, uvw_inst)
        # State reporting.
        armed = not isinstance(leg, Ground) or leg.armed(self._ctx())
        s.armed = armed
        s.mode = leg.mode_name
        s.vtol_state = leg.vtol_state if spec.has_hover else 0
        if self.on_ground:
            s.landed_state = (mavlink.MAV_LANDED_STATE_LANDING
                              if leg.landing or t - self.ground_since < 1.0 and self.air_since
                              else mavlink.MAV_LANDED_STATE_ON_GROUND)
            if cmd.mode == "rail":
                s.landed_state = mavlink.MAV_LANDED_STATE_TAKEOFF
        elif leg.landing:
            s.landed_state = mavlink.MAV_LANDED_STATE_LANDING
        elif self.air_since is not None and t - self.air_since < 5.0:
            s.landed_state = mavlink.MAV_LANDED_STATE_TAKEOFF
        else:
            s.landed_state = mavlink.MAV_LANDED_STATE_IN_AIR
        s.throttle_pct = int(round(100.0 * self.prop_rpm / spec.prop_rpm_max))
        power = 4 * 180.0 * (hm / 4000.0) ** 3 + 250.0 * (self.prop_rpm / 8000.0) ** 3 + 10.0
        s.battery_v = 25.0 - 0.0004 * self.mah
        s.current_a = power / s.battery_v
        self.mah += s.current_a * dt / 3.6
        due = self.telemetry.due(t)
        out = []
        for name in due:
            if name.startswith("ESC_TELEMETRY"):
                self._esc(t)
            elif name == "NAMED_VALUE_FLOAT":
                n = self._misc_n.next()
                s.skew_deg = inj.skew(t, math.degrees(self.skew) + 0.2 * n[0], "SKEW")
            elif name == "SERVO_OUTPUT_RAW":
                self._servos(t)
            fr = self.telemetry.pack(name, s)
            if fr is not None:
                out.append(fr)
        return out

    def _latlon(self) -> tuple[int, int, float]:
        lat = self.lat0 + math.degrees(self.p[0] / EARTH_R)
        lon = self.lon0 + math.degrees(self.p[1] / (EARTH_R * math.cos(math.radians(self.lat0))))
        return int(round(lat * 1e7)), int(round(lon * 1e7)), self.alt0 - self.p[2]

    def _pitot(self, t: float, uvw) -> None:
        """Pitot sample (20 Hz): dp of the instantaneous flow, noise, faults."""
        s = self.snap
        k = self._eas2tas(-self.p[2])
        eas = sens.pitot_eas(uvw[0], uvw[1], uvw[2], k)
        s.dp_pa, s.eas_mps = sens.pitot_reading(eas, self._pitot_n.next()[0], self.injector,
                                                self.faults, t)

    def _esc(self, t: float) -> None:
        s = self.snap
        if self._esc_hold is not None and self._esc_hold[0] == self.k:
            return
        n = self._esc_n.next()
        hov = tuple(max(0.0, self.hover_rpm[i] + 10.0 * n[i]) if self.hover_rpm[i] > 100 else 0.0
                    for i in range(4))
        prop = max(0.0, self.prop_rpm + 15.0 * n[4]) if self.prop_rpm > 100 else 0.0
        prop = self.injector.rpm(t, prop, "pusher")
        hov = tuple(self.injector.hover_rpm(t, r, f"hover[{i}]") for i, r in enumerate(hov))
        s.esc_rpm = esc_rpm(self.esc_pusher, self.esc_hover, prop,
                            hov if self.spec.has_hover else ())
        self._esc_hold = (self.k,)

    def _servos(self, t: float) -> None:
        """ArduPlane-style outputs: 1 aileron, 2 elevator, 3 throttle, 4 rudder,
        5-8 VTOL motors, 9 wing skew (VSQP). The hover RPM faults act on the RPM the
        motor outputs stand for (config/quadplane.toml reads the hover RPM from them),
        unless the vehicle's profile names them the hover rotors' command
        (``hover_command``, the VSQP): a command, which a sensor fault leaves alone."""
        spec = self.spec
        g = self.gyro
        ail = 1500 + 400 * clip(g[0] / 1.5, -1, 1)
        ele = 1500 + 400 * clip(g[1] / 1.5, -1, 1)
        rud = 1500 + 400 * clip(g[2] / 1.0, -1, 1)
        thr = 1000 + 1000 * self.prop_rpm / spec.prop_rpm_max
        hov = self.hover_rpm
        if not spec.profile.inputs.hover_command:
            hov = [self.injector.hover_rpm(t, x, f"servo[{i}]") for i, x in enumerate(hov)]
        mot = tuple(1000 + 1000 * x / spec.hover_rpm_max if spec.has_hover else 0
                    for x in hov)
        skew = 1000 + 1000 * self.skew / (math.pi / 2) if spec.has_skew_actuator else 0
        self.snap.servo = (ail, ele, thr, rud, *mot, skew)
