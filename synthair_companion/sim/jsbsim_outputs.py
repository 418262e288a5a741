"""The outputs of a JSBSim frame: the truth row, the sensors' readings (IMU, AHRS,
navigation filter, pitot, ESC, servos) and the telemetry due, from the JSBSim
instant ``jsbsim_flight.JsbsimFlight`` read.

:class:`JsbsimOutputs` is the base of :class:`jsbsim_flight.JsbsimFlight` and reads its
state (``v``, ``uvw``, ``rates``, ``rpm``, position, sensor models, ``snap``,
``telemetry``).
"""

from __future__ import annotations

from synthair_companion.mavlink.dialect import mavlink
from synthair_companion.sim import sensors as sens
from synthair_companion.sim.config import G0
from synthair_companion.sim.control import wrap_pi
from synthair_companion.sim.faults_adapter import targets_active
from synthair_companion.sim.telemetry import ARDUPLANE_PUSHER_ESC, esc_rpm


class JsbsimOutputs:
    """Truth, sensors and telemetry of :class:`jsbsim_flight.JsbsimFlight` at a frame."""

    def _truth_row(self, t, r, wind, tas, k_e2t) -> tuple:
        alpha, beta = sens.flow_angles_deg(r, self.v, wind, tas)
        act = targets_active(self.faults, t)
        return (self.cfg.t0_epoch + t, tas, tas / k_e2t, wind[0], wind[1], wind[2], alpha,
                beta, 90.0, "forward", 1, int(act["pitot"]), int(act["gnss"]),
                int(act["rpm"]))

    def _sensors_and_telemetry(self, t, r, att, acc, k_e2t) -> list[bytes]:
        s = self.snap
        inj = self.injector
        s.t = t
        a_meas, g_meas = self.imu.sample(acc, self.rates, 0.0, self.rpm)
        s.acc, s.gyr = inj.accel(t, a_meas, "HIGHRES_IMU"), g_meas
        e = self.ahrs_err.step()
        s.att = (att[0] + e[0], att[1] + e[1], wrap_pi(att[2] + e[2]))
        # Navigation filter (GLOBAL_POSITION_INT): IMU propagation + delayed fixes.
        pos = (int(round(self.lat * 1e7)), int(round(self.lon * 1e7)), self.alt)
        lost = any(f.kind == "gnss-loss" and f.active(t) for f in self.faults)
        sens.navigation(s, r, a_meas, t, self.v, pos, self.gnss, self.nav, inj, lost, G0)
        s.lat_e7, s.lon_e7 = pos[0], pos[1]
        s.alt_amsl_m = self.alt
        s.rel_alt_m = self.h_agl
        s.static_pa = self.static_pa
        s.temp_c = self.temp_k - 273.15
        if self.k % self.pitot_period == 0:
            self._pitot(t, k_e2t)
        s.armed = True
        s.mode = self.plan.mode_name
        s.vtol_state = 0
        s.landed_state = mavlink.MAV_LANDED_STATE_IN_AIR
        thr = self._g_thr_pos()
        s.throttle_pct = int(round(100.0 * thr))
        s.battery_v = 28.0 - 0.0002 * self.mah
        s.current_a = 12.0
        self.mah += s.current_a * self.dt / 3.6
        out = []
        for name in self.telemetry.due(t):
            if name == "ESC_TELEMETRY_1_TO_4":
                self._esc(t)
            elif name == "SERVO_OUTPUT_RAW":
                c = self._ctl
                # ArduPlane outputs: 1 aileron, 2 elevator, 3 throttle, 4 rudder.
                s.servo = (1500 + 400 * c.aileron, 1500 + 400 * c.elevator,
                           1000 + 1000 * c.throttle, 1500 + 400 * c.rudder, 0, 0, 0, 0, 0)
            fr = self.telemetry.pack(name, s)
            if fr is not None:
                out.append(fr)
        return out

    def _pitot(self, t: float, k_e2t: float) -> None:
        """Pitot sample (20 Hz): EAS of the instantaneous body air velocity with JSBSim's
        density, ``dp = EAS^2 / ratio`` (ArduPilot's convention) + 1 Pa noise, faults."""
        s = self.snap
        u, v, w = self.uvw
        eas = sens.pitot_eas(u, v, w, k_e2t)
        s.dp_pa, s.eas_mps = sens.pitot_reading(eas, self._pitot_n.next()[0], self.injector,
                                                self.faults, t)

    def _esc(self, t: float) -> None:
        """The engine's RPM as ESC 3 (ArduPlane's throttle output SERVO3), as the
        built-in fixed wing reports its motor."""
        n = self._esc_n.next()
        rpm = max(0.0, self.rpm + 15.0 * n[0]) if self.rpm > 100 else 0.0
        rpm = self.injector.rpm(t, rpm, "pusher")
        self.snap.esc_rpm = esc_rpm(ARDUPLANE_PUSHER_ESC, (), rpm)
