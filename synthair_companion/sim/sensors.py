"""Sensor models of the simulated autopilot (SI units, body FRD, NED).

* IMU (HIGHRES_IMU): true specific force ``F/m`` and body rates plus a constant
  bias, white noise with the at-rest variances of paper Table 2 (accel
  1.2e-4 / 6.2e-4 / 3.0e-4 (m/s^2)^2, gyro 3.1e-9 / 1.2e-9 / 1.3e-9 (rad/s)^2) and
  rotor vibration: white noise of ``vib (RPM / RPM_ref)^2`` rms (hover rotors
  RPM_ref = 4000, propeller 8000; what is left after the autopilot's IMU low-pass)
  plus 10 % of it as a slow (0.3 s) aliased component that the estimator's 5 Hz
  prefilter cannot remove. The paper attributes its larger hover error to this.
* Attitude (ATTITUDE): truth plus a slowly wandering AHRS error (first-order, 20 s,
  0.3 deg roll/pitch, 1.0 deg yaw rms).
* GNSS receiver (GPS_RAW_INT): fixes at ``rate_hz`` of the velocity at the fix
  time plus white noise (0.05 m/s horizontal, 0.08 m/s vertical) and a slow error
  (5 s, 0.02 m/s), delivered ``latency_s`` (0.12 s) later.
* Navigation velocity (GLOBAL_POSITION_INT): the autopilot's own filter, IMU
  propagated with the measured specific force and attitude (``v += (R a + g) dt``)
  and corrected by each delayed fix against its history at the fix time (latency
  compensated), gain 0.2 per fix.
* Pitot: EAS of the instantaneous air velocity (turbulence included) with a flow
  angle loss (cos(angle) / cos(20 deg) beyond 20 deg off the nose), turned into the
  differential pressure ArduPilot reports, ``dp = EAS^2 / ratio`` (AP_Airspeed,
  ratio 1.9936), plus 1 Pa noise.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from synthair_companion.sim.control import clip

G0 = 9.80665
ACCEL_VAR = (1.2e-4, 6.2e-4, 3.0e-4)
GYRO_VAR = (3.1e-9, 1.2e-9, 1.3e-9)


class NoiseBlock:
    """Standard normal draws in blocks (numpy is fast per block, slow per draw)."""

    def __init__(self, rng: np.random.Generator, width: int, block: int = 2048):
        self.rng, self.width, self.block = rng, width, block
        self._rows: list[list[float]] = []
        self._i = 0

    def next(self) -> list[float]:
        if self._i >= len(self._rows):
            self._rows = self.rng.standard_normal((self.block, self.width)).tolist()
            self._i = 0
        r = self._rows[self._i]
        self._i += 1
        return r


class Imu:
    """Accelerometer + gyro (see module docstring). ``sample`` is called at the
    IMU message rate."""

    def __init__(self, rng: np.random.Generator, rate_hz: float, vib_hover, vib_prop,
                 bias_accel_sigma: float = 0.02, bias_gyro_sigma: float = 0.002):
        self._n = NoiseBlock(rng, 12)
        self.acc_sigma = tuple(math.sqrt(v) for v in ACCEL_VAR)
        self.gyr_sigma = tuple(math.sqrt(v) for v in GYRO_VAR)
        b = rng.standard_normal(6)
        self.acc_bias = tuple(float(x) * bias_accel_sigma for x in b[:3])
        self.gyr_bias = tuple(float(x) * bias_gyro_sigma for x in b[3:])
        self.vib_hover = vib_hover
        self.vib_prop = vib_prop
        self._slow = [0.0, 0.0, 0.0]
        self._a_slow = math.exp(-1.0 / (rate_hz * 0.3))
        self._b_slow = math.sqrt(1.0 - self._a_slow**2)

    def sample(self, acc, gyr, hover_rpm: float, prop_rpm: float):
        n = self._n.next()
        kh = (hover_rpm / 4000.0) ** 2
        kp = (prop_rpm / 8000.0) ** 2
        out_a = []
        for i in range(3):
            vib = kh * self.vib_hover[i] + kp * self.vib_prop[i]
            self._slow[i] = self._a_slow * self._slow[i] + self._b_slow * 0.1 * vib * n[6 + i]
            out_a.append(acc[i] + self.acc_bias[i] + self.acc_sigma[i] * n[i] + vib * n[9 + i]
                         + self._slow[i])
        # Rotor vibration on the gyro: 0.02 rad/s rms at hover RPM.
        gv = 0.02 * kh + 0.005 * kp
        out_g = [gyr[i] + self.gyr_bias[i] + self.gyr_sigma[i] * n[3 + i] + gv * n[6 + i]
                 for i in range(3)]
        return out_a, out_g


class FirstOrder3:
    """Three independent stationary first-order (AR(1)) processes."""

    def __init__(self, rng: np.random.Generator, dt: float, tau: float, sigma):
        self._n = NoiseBlock(rng, 3)
        self.a = math.exp(-dt / tau)
        self.b = [s * math.sqrt(1.0 - self.a * self.a) for s in sigma]
        n0 = rng.standard_normal(3)
        self.x = [float(n0[i]) * sigma[i] for i in range(3)]

    def step(self) -> list[float]:
        n = self._n.next()
        x, a, b = self.x, self.a, self.b
        x[0] = a * x[0] + b[0] * n[0]
        x[1] = a * x[1] + b[1] * n[1]
        x[2] = a * x[2] + b[2] * n[2]
        return x


class Gnss:
    """GNSS receiver: velocity fixes with noise, delivered after a latency."""

    def __init__(self, rng: np.random.Generator, rate_hz: float, latency_s: float = 0.12,
                 sigma_h: float = 0.05, sigma_v: float = 0.08):
        self.period = 1.0 / rate_hz
        self.latency = latency_s
        self._n = NoiseBlock(rng, 3)
        self._slow = FirstOrder3(rng, self.period, 5.0, (0.02, 0.02, 0.03))
        self.sigma = (sigma_h, sigma_h, sigma_v)
        self.next_fix_t = 0.0
        self._pending: deque = deque()
        #: The latest delivered fix: (t_fix, vel, pos) or None.
        self.latest = None

    def step(self, t: float, vel, pos) -> tuple | None:
        """Call every physics step; returns a fix when one is delivered at ``t``."""
        if t + 1e-9 >= self.next_fix_t:
            self.next_fix_t += self.period
            n = self._n.next()
            s = self._slow.step()
            v = (vel[0] + self.sigma[0] * n[0] + s[0], vel[1] + self.sigma[1] * n[1] + s[1],
                 vel[2] + self.sigma[2] * n[2] + s[2])
            self._pending.append((t, v, tuple(pos)))
        if self._pending and t + 1e-9 >= self._pending[0][0] + self.latency:
            self.latest = self._pending.popleft()
            return self.latest
        return None


class NavFilter:
    """The autopilot's navigation velocity (GLOBAL_POSITION_INT): IMU-propagated,
    corrected by delayed GNSS fixes at their own time (see module docstring)."""

    def __init__(self, dt: float, latency_s: float, gain: float = 0.2):
        self.v = [0.0, 0.0, 0.0]
        self.gain = gain
        self.dt = dt
        n = int(math.ceil((latency_s + 0.5) / dt)) + 2
        self._hist: deque = deque(maxlen=n)
        self._t = 0.0

    def reset(self, v) -> None:
        self.v = list(v)

    def predict(self, t: float, acc_ned_meas) -> None:
        """acc_ned_meas = R_Eb a_meas + g [m/s^2], the measured kinematic acceleration."""
        self._hist.append((t, self.v[0], self.v[1], self.v[2]))
        dt = self.dt
        self.v[0] += acc_ned_meas[0] * dt
        self.v[1] += acc_ned_meas[1] * dt
        self.v[2] += acc_ned_meas[2] * dt
        self._t = t

    def correct(self, t_fix: float, vel_fix) -> None:
        past = None
        for h in self._hist:
            if h[0] >= t_fix - 1e-9:
                past = h
                break
        if past is None:
            past = (t_fix, *self.v)
        k = self.gain
        for i in range(3):
            self.v[i] += k * (vel_fix[i] - past[1 + i])
        # Shift the history too, so the next fix compares against corrected values.
        corr = [k * (vel_fix[i] - past[1 + i]) for i in range(3)]
        self._hist = deque(((h[0], h[1] + corr[0], h[2] + corr[1], h[3] + corr[2])
                            for h in self._hist), maxlen=self._hist.maxlen)


#: ArduPilot's default ARSPD_RATIO (AP_Airspeed).
ARSPD_RATIO = 1.9936
#: Flow angle [deg] beyond which the pitot reads low (cosine law).
PITOT_FLOW_LIMIT_DEG = 20.0


def pitot_eas(u: float, v: float, w: float, eas2tas: float) -> float:
    """Healthy pitot EAS [m/s] of the body air velocity (u, v, w) [m/s]: full reading
    within 20 deg of the nose, cos(angle)/cos(20 deg) beyond (clamped at 0)."""
    va = math.sqrt(u * u + v * v + w * w)
    if va < 1e-6:
        return 0.0
    c = u / va
    climit = math.cos(math.radians(PITOT_FLOW_LIMIT_DEG))
    k = 1.0 if c >= climit else max(c / climit, 0.0)
    return va * k / eas2tas


def flow_angles_deg(r, v, wind, tas: float) -> tuple[float, float]:
    """True angle of attack and sideslip [deg] of the ground velocity ``v`` in the
    ``wind`` (NED) [m/s], with ``r`` the body-to-NED rotation (row-major 9) and ``tas``
    |v - wind|: the body air velocity (u, v, w) = R^T (v - wind)."""
    an, ae, ad = v[0] - wind[0], v[1] - wind[1], v[2] - wind[2]
    u = r[0] * an + r[3] * ae + r[6] * ad
    vb = r[1] * an + r[4] * ae + r[7] * ad
    w = r[2] * an + r[5] * ae + r[8] * ad
    alpha = math.degrees(math.atan2(w, u)) if u * u + w * w > 1e-6 else 0.0
    beta = math.degrees(math.asin(clip(vb / tas, -1.0, 1.0))) if tas > 1e-6 else 0.0
    return alpha, beta


def pitot_reading(eas: float, noise_pa: float, injector, faults, t: float
                  ) -> tuple[float, float]:
    """The pitot as the autopilot reads it: (differential pressure [Pa], EAS [m/s]).
    The healthy EAS through ArduPilot's ratio (dp = EAS^2 / ARSPD_RATIO) plus the
    pressure noise; then the injected faults at ``t``, whose EAS sets the pressure."""
    ratio = ARSPD_RATIO
    dp = eas * eas / ratio + 1.0 * noise_pa
    eas_meas = math.sqrt(ratio * dp) if dp > 0 else 0.0
    eas_f = injector.airspeed(t, eas_meas, "pitot")
    if eas_f != eas_meas or any(f.target == "pitot" and f.active(t) for f in faults):
        dp = eas_f * eas_f / ratio
    return dp, eas_f


def navigation(snap, r, a_meas, t: float, v_true, pos, gnss: Gnss, nav: NavFilter,
               injector, gnss_lost: bool, g0: float = 9.80665) -> None:
    """The autopilot's velocity outputs at ``t`` into ``snap``: its navigation filter
    (GLOBAL_POSITION_INT) propagated with the measured specific force rotated to NED
    plus gravity, ``a_ned = R_Eb a_meas + g``, and corrected by the delayed GNSS fixes
    (GPS_RAW_INT), both through the fault injector. ``r``: R_Eb row-major (9)."""
    an = r[0] * a_meas[0] + r[1] * a_meas[1] + r[2] * a_meas[2]
    ae = r[3] * a_meas[0] + r[4] * a_meas[1] + r[5] * a_meas[2]
    ad = r[6] * a_meas[0] + r[7] * a_meas[1] + r[8] * a_meas[2] + g0
    nav.predict(t, (an, ae, ad))
    fix = gnss.step(t, v_true, pos)
    if fix is not None:
        if not gnss_lost:
            nav.correct(fix[0], fix[1])
        gv = injector.velocity(t, fix[1], "GPS_RAW_INT")
        snap.gps = (fix[0], fix[1], fix[2], 3 if gv is not None else 1)
        snap.gps_vel = gv
    nv = nav.v
    snap.nav_vel = injector.velocity(t, (nv[0], nv[1], nv[2]), "GLOBAL_POSITION_INT")
