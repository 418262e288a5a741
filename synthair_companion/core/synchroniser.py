"""Input synchroniser: turns asynchronous samples into filter steps.

The IMU is the step clock. The filter steps at ``rate_hz`` (default 25 Hz, paper
Section V) or at every IMU sample when the IMU is slower (the real shared flight has a
10 Hz IMU and 2.5 Hz attitude). Between steps IMU samples are averaged, which is the
decimation the prefilter then sees. Other inputs are held: attitude is propagated
from its last sample with the gyro (ZYX Euler kinematics), scalar inputs (RPM, skew)
are held, and anything older than ``staleness_s`` is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from synthair_companion.core import samples as S
from synthair_companion.core.frames import euler_rates


@dataclass(slots=True)
class StepInputs:
    t_s: float
    rx_s: float
    dt_s: float
    accel: tuple[float, float, float]
    gyro: tuple[float, float, float]
    attitude: tuple[float, float, float] | None
    velocity: S.VelocitySample | None  # a new velocity sample since the last step
    pusher_rpm: float | None
    hover_rpm: float | None
    skew_rad: float | None
    pitot: S.PitotSample | None
    #: the commanded (pusher RPM, hover RPM, skew [rad]), each None unless configured
    #: and fresh (InputsSection.*_command)
    commands: tuple[float | None, float | None, float | None] | None = None


@dataclass
class SyncCounters:
    steps: int = 0
    gaps: int = 0
    time_backwards: int = 0
    stale_attitude: int = 0
    stale_inputs: dict[str, int] = field(default_factory=dict)

    def stale(self, name: str) -> None:
        self.stale_inputs[name] = self.stale_inputs.get(name, 0) + 1


class Synchroniser:
    def __init__(self, rate_hz: float, staleness_s: float, max_gap_s: float):
        self.period_s = 1.0 / rate_hz
        self.staleness_s = staleness_s
        self.max_gap_s = max_gap_s
        self.counters = SyncCounters()
        self._last_step_t: float | None = None
        self._acc = [0.0, 0.0, 0.0]
        self._gyr = [0.0, 0.0, 0.0]
        self._n = 0
        self._att: list[float] | None = None
        self._att_t = -math.inf  # time of the last attitude sample
        self._prop_t = -math.inf  # time the propagated attitude refers to
        self._vel_new: S.VelocitySample | None = None
        self._last_vel: S.VelocitySample | None = None
        self._rpm: dict[str, tuple[float, float]] = {}
        self._has_commands = False
        self._skew: tuple[float, float] | None = None
        self._pitot: S.PitotSample | None = None
        self.gap_restarts = 0

    # -- held inputs ---------------------------------------------------------------
    def attitude_sample(self, s: S.AttitudeSample) -> None:
        if s.t_s + self.max_gap_s < self._att_t:
            self.counters.time_backwards += 1
        self._att = [s.roll_rad, s.pitch_rad, s.yaw_rad]
        self._att_t = s.t_s
        self._prop_t = s.t_s

    def velocity_sample(self, s: S.VelocitySample) -> None:
        self._vel_new = s
        self._last_vel = s

    def rpm_sample(self, s: S.RpmSample) -> None:
        self._rpm[s.group] = (s.t_s, s.rpm)
        if s.group.endswith("_cmd"):
            self._has_commands = True

    def skew_sample(self, s: S.SkewSample) -> None:
        self._skew = (s.t_s, s.skew_rad)

    def pitot_sample(self, s: S.PitotSample) -> None:
        self._pitot = s

    @property
    def last_velocity(self) -> S.VelocitySample | None:
        return self._last_vel

    def _fresh(self, t_sample: float, now: float) -> bool:
        return now - t_sample <= self.staleness_s

    # -- the clock ---------------------------------------------------------------------
    def imu_sample(self, s: S.ImuSample) -> StepInputs | None:
        """Returns the inputs of a filter step when this sample completes one."""
        t = s.t_s
        a, g = s.accel_frd_mps2, s.gyro_frd_radps
        # attitude propagation with this gyro sample (before the step uses it)
        att = self._att
        if att is not None and t > self._prop_t:
            h = t - self._prop_t
            if h <= self.staleness_s:
                dr, dp, dy = euler_rates(att[0], att[1], g)
                att[0] += dr * h
                att[1] += dp * h
                att[2] += dy * h
            self._prop_t = t
        last = self._last_step_t
        if last is None:
            self._last_step_t = t
            self._reset_accumulator()
            return None
        dt = t - last
        if dt <= 0.0:
            self.counters.time_backwards += 1
            if dt < -self.max_gap_s:  # the clock restarted (autopilot reboot)
                self._last_step_t = t
                self._reset_accumulator()
            return None
        if dt > self.max_gap_s:
            self.counters.gaps += 1
            self.gap_restarts += 1
            self._last_step_t = t
            self._reset_accumulator()
            return None
        acc, gyr = self._acc, self._gyr
        acc[0] += a[0]
        acc[1] += a[1]
        acc[2] += a[2]
        gyr[0] += g[0]
        gyr[1] += g[1]
        gyr[2] += g[2]
        self._n += 1
        if dt < 0.75 * self.period_s:
            return None
        return self._step_inputs(t, s.rx_s, dt)

    def _step_inputs(self, t: float, rx_s: float, dt: float) -> StepInputs:
        """The step the IMU sample at ``t`` completes: averaged IMU, held inputs."""
        n = self._n
        acc, gyr = self._acc, self._gyr
        accel = (acc[0] / n, acc[1] / n, acc[2] / n)
        gyro = (gyr[0] / n, gyr[1] / n, gyr[2] / n)
        self._reset_accumulator()
        self._last_step_t = t
        self.counters.steps += 1
        staleness = self.staleness_s
        att = self._att
        if att is not None and t - self._att_t <= staleness:
            att = (att[0], att[1], att[2])
        else:
            att = None
            self.counters.stale_attitude += 1
        vel = self._vel_new
        self._vel_new = None
        if vel is not None and not t - vel.t_s <= staleness:
            self.counters.stale("velocity")
            vel = None
        rpm_p = self._held_rpm("pusher", t)
        rpm_h = self._held_rpm("hover", t)
        skew = None
        if self._skew is not None:
            if t - self._skew[0] <= staleness:
                skew = self._skew[1]
            else:
                self.counters.stale("skew")
        pitot = self._pitot
        if pitot is not None and not t - pitot.t_s <= staleness:
            pitot = None
        cmd = None
        if self._has_commands:
            # (a stale command is not counted: it is no model input)
            cmd = (self._held_rpm("pusher_cmd", t, False), self._held_rpm("hover_cmd", t, False),
                   self._held_rpm("skew_cmd", t, False))
        return StepInputs(t, rx_s, dt, accel, gyro, att, vel, rpm_p, rpm_h, skew, pitot, cmd)

    def _held_rpm(self, group: str, t: float, count_stale: bool = True) -> float | None:
        v = self._rpm.get(group)
        if v is None:
            return None
        if self._fresh(v[0], t):
            return v[1]
        if count_stale:
            self.counters.stale(f"{group}_rpm")
        return None

    def _reset_accumulator(self) -> None:
        self._acc = [0.0, 0.0, 0.0]
        self._gyr = [0.0, 0.0, 0.0]
        self._n = 0
