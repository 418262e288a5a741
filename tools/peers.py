"""Re-implementations of ArduPilot's and PX4's published pitot checks, to compare
detection times with ours on the same (injected) logs.

Both are sans-I/O: feed one :class:`PeerStep` per pipeline step with
:meth:`update`, get a :class:`PeerVerdict` back (failed or not, since when, why).
Each class emulates its autopilot's scheduler on the step clock (ticks at the task
rate, every tick uses the latest step's inputs), because the published detection
times are counted in scheduler ticks. Behaviour and defaults follow
``../shared/reference/peers.md`` and the source it summarises.

Wind for a fair comparison
--------------------------
Both autopilots test the pitot against the wind triangle |v_ground - w|. Their own
wind estimators fuse the pitot, so a slowly failing pitot would drag their wind
along (an abrupt fault is mostly gated out by EKF3's 4-sigma TAS gate and
PX4's wind-estimator gate). To compare the *checks* rather than their wind
filters, :func:`peer_steps_from_run` feeds them by default the wind of our own
pitot-free estimator (``OfflineRun.results[i].wind_ned_mps`` and ``wind_var``,
horizontal part only: EKF3 and PX4's WindEstimator have no vertical wind state),
which the pitot fault cannot corrupt. ``wind="autopilot"`` uses the autopilot's WIND
message instead, optionally frozen at the fault onset (``freeze_wind_at_rel_s``),
which is what an autopilot whose wind stopped learning would see. While our
estimator reports ``converging`` no wind is given: the innovation tests then do
not run (PX4 resets its check; for ArduPilot an unavailable EKF innovation counts
as a good sample, as in the source).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

if TYPE_CHECKING:  # pragma: no cover
    from synthair_companion.offline import OfflineRun

Vec3 = tuple[float, float, float]
G = 9.81  # PX4 AirspeedValidator::check_load_factor divides by 9.81


@dataclass(frozen=True, slots=True)
class PeerStep:
    """One step's inputs (SI, NED). ``None`` = not available at this step."""

    t_s: float
    #: latest pitot reading as true airspeed [m/s] (None: no fresh reading)
    pitot_tas_mps: float | None
    #: measurement time of that reading [s] (None: ``t_s``); a new time = new data
    pitot_t_s: float | None = None
    #: the same reading as EAS/IAS [m/s] (ArduPilot get_airspeed(), PX4 IAS/CAS);
    #: None: ``pitot_tas_mps / eas2tas``
    pitot_eas_mps: float | None = None
    eas2tas: float = 1.0
    #: ground velocity NED [m/s]; a NaN vertical is taken as 0
    ground_vel_ned_mps: Vec3 | None = None
    #: wind estimate NED [m/s] (only N and E are used) and its per-axis variance
    wind_ned_mps: Vec3 | None = None
    wind_var: Vec3 | None = None
    #: body z specific force [m/s^2] (about -9.8 in level flight), for PX4's
    #: load-factor check
    accel_z_mps2: float | None = None
    in_air: bool = True


@dataclass
class PeerEvent:
    t_s: float
    state: Literal["warning", "detected", "cleared"]
    text: str


@dataclass
class PeerVerdict:
    name: str
    failed: bool
    #: when the sensor was (last) declared failed [s], None if never
    failed_at_s: float | None
    reason: str | None
    detail: dict[str, float] = field(default_factory=dict)


def _tas_pred(vel: Vec3, wind: Vec3) -> float:
    """|v - w| with w horizontal (EKF3 / PX4 WindEstimator have no vertical wind)."""
    vd = vel[2] if math.isfinite(vel[2]) else 0.0
    return math.sqrt((vel[0] - wind[0]) ** 2 + (vel[1] - wind[1]) ** 2 + vd * vd)


def _us(t_s: float) -> int:
    return int(round(t_s * 1e6))


class _Scheduled:
    """Runs ``_tick(now_us, step)`` at a fixed task rate on the step clock."""

    def __init__(self, task_hz: float):
        self._period_us = int(round(1e6 / task_hz))
        self._next_us: int | None = None
        self.events: list[PeerEvent] = []

    def _run_ticks(self, step: PeerStep) -> None:
        now = _us(step.t_s)
        if self._next_us is None:
            self._next_us = now
        if now < self._next_us - 10 * self._period_us:  # clock went back: restart
            self._next_us = now
        while self._next_us <= now:
            self._tick(self._next_us, step)
            self._next_us += self._period_us

    def _tick(self, now_us: int, step: PeerStep) -> None:  # pragma: no cover
        raise NotImplementedError


class ArduPilotAirspeedHealth(_Scheduled):
    """ArduPilot ``AP_Airspeed::check_sensor_ahrs_wind_max_failures``
    (libraries/AP_Airspeed/AP_Airspeed_Health.cpp), one sensor.

    * Runs from ``AP_Airspeed::update()``, which ArduPlane schedules at 10 Hz
      (``SCHED_TASK(read_airspeed, 10, ...)``: ``task_hz``); the body returns while
      ``now_ms - last_check_ms <= 200``, so at 10 Hz a check runs every 300 ms
      (every 201 ms with a fast scheduler).
    * Returns early, without touching the probability or the check time, when the
      airspeed is <= 0 (``skip_nonpositive``, as in the source: a pitot reading
      exactly 0 is never judged). The source also returns when AHRS_WIND_MAX <= 0
      and acts only with ARSPD_OPTIONS bits 0 (disable), 1 (re-enable) and 3 (EKF
      consistency) set: this class assumes the check is configured on.
    * Without a GNSS velocity no update (``gps.speed_accuracy()`` false).
    * Bad sample if ``test_ratio = |innovation| / sqrt(innovation_variance) >
      ARSPD_WIND_GATE`` (5, peers.md; EKF3 ``getAirSpdHealthData``, innovation no
      older than 1 s) or, if ``ARSPD_WIND_MAX`` > 0, |airspeed - ground speed| >
      ARSPD_WIND_MAX (off by default). Bad: p <- 0.90 p; good: p <- 0.98 p + 0.02.
    * p < 0.1: "Airspeed sensor 1 failure. Disabling" (22 bad checks: 4.4 s at
      200 ms, 6.6 s at ArduPlane's 300 ms, the 6.6 s peers.md measured in SITL);
      p < 0.5 once: a warning; disabled and p > 0.95 with re-enable allowed
      (ARSPD_OPTIONS bit 1): "Airspeed sensor 1 now OK. Re-enabled" (144 good
      checks from 0.0985: 29 s at 200 ms).

    Innovation and its variance, as EKF3 ``FuseAirspeed`` forms them with its wind
    states replaced by the wind estimate we feed: innovation = TAS_pitot -
    |v - w| and variance S = R_TAS + H P H^T with R_TAS = (EK3_EAS_M_NSE 1.4 m/s *
    EAS2TAS)^2 (EKF3 clamps the noise to [0.5, 5] and EAS2TAS to [0.9, 10]) and
    H P H^T = sum over N, E of (a_i/|a|)^2 (var_w_i + var_v_i) + (a_d/|a|)^2 var_v_d,
    a = v - w: the wind variance we are given, the GNSS velocity variance
    ``vel_var`` (EKF3's velocity states, (0.2 m/s)^2 by default); EKF3's cross
    covariances are dropped. R_TAS dominates: sqrt(S) ~ 1.5 m/s, so a sample is bad
    beyond ~7.4 m/s of innovation.
    """

    name = "ArduPilot"

    def __init__(
        self,
        wind_gate: float = 5.0,
        wind_max_mps: float = 0.0,
        eas_noise_mps: float = 1.4,
        vel_var: float = 0.04,
        task_hz: float = 10.0,
        skip_nonpositive: bool = True,
        allow_reenable: bool = True,
        max_innov_age_s: float = 1.0,
    ):
        super().__init__(task_hz)
        self.wind_gate = wind_gate
        self.wind_max_mps = wind_max_mps
        self.eas_noise_mps = eas_noise_mps
        self.vel_var = vel_var
        self.skip_nonpositive = skip_nonpositive
        self.allow_reenable = allow_reenable
        self.max_innov_age_us = _us(max_innov_age_s)
        self.p = 1.0
        self.enabled = True
        self.has_warned = False
        self.failed_at_s: float | None = None
        self.cleared_at_s: float | None = None
        self.test_ratio = 0.0
        self.checks = 0
        self.bad_checks = 0
        self._last_check_ms: int | None = None
        self._last_pitot_us: int | None = None

    def innovation(self, step: PeerStep) -> tuple[float, float] | None:
        """(innovation [m/s], innovation variance [(m/s)^2]) or None (see class doc)."""
        if step.pitot_tas_mps is None or step.ground_vel_ned_mps is None:
            return None
        if step.wind_ned_mps is None:
            return None
        v, w = step.ground_vel_ned_mps, step.wind_ned_mps
        pred = _tas_pred(v, w)
        innov = step.pitot_tas_mps - pred
        k = min(max(step.eas2tas, 0.9), 10.0)
        r = (min(max(self.eas_noise_mps, 0.5), 5.0) * k) ** 2
        hph = 0.0
        if pred > 0.1:
            wv = step.wind_var if step.wind_var is not None else (0.0, 0.0, 0.0)
            vd = v[2] if math.isfinite(v[2]) else 0.0
            a = (v[0] - w[0], v[1] - w[1], vd)
            hph = ((a[0] / pred) ** 2 * (wv[0] + self.vel_var)
                   + (a[1] / pred) ** 2 * (wv[1] + self.vel_var)
                   + (a[2] / pred) ** 2 * self.vel_var)
        return innov, r + hph

    def update(self, step: PeerStep) -> PeerVerdict:
        if step.pitot_tas_mps is not None:
            self._last_pitot_us = _us(step.pitot_t_s if step.pitot_t_s is not None
                                      else step.t_s)
        self._run_ticks(step)
        return self.verdict()

    def _tick(self, now_us: int, step: PeerStep) -> None:
        now_ms = now_us // 1000
        if self._last_check_ms is not None and now_ms - self._last_check_ms <= 200:
            return
        if step.pitot_tas_mps is None:
            return  # no airspeed: get_airspeed() has nothing new (treated as invalid)
        eas = step.pitot_eas_mps
        if eas is None:
            eas = step.pitot_tas_mps / step.eas2tas if step.eas2tas > 0 else step.pitot_tas_mps
        if self.skip_nonpositive and eas <= 0:
            return
        self._last_check_ms = now_ms
        vel = step.ground_vel_ned_mps
        if vel is None:
            return
        t_s = now_us * 1e-6
        inconsistent = False
        inn = self.innovation(step)
        fresh = self._last_pitot_us is not None and now_us - self._last_pitot_us <= (
            self.max_innov_age_us)
        if inn is not None and fresh and inn[1] > 0:
            self.test_ratio = abs(inn[0]) / math.sqrt(inn[1])
            inconsistent = self.test_ratio > self.wind_gate
        gnd = math.hypot(vel[0], vel[1])
        implausible = self.wind_max_mps > 0 and (
            eas > gnd + self.wind_max_mps or eas < gnd - self.wind_max_mps)
        self.checks += 1
        if inconsistent or implausible:
            self.bad_checks += 1
            self.p = 0.90 * self.p
        else:
            self.p = 0.98 * self.p + 0.02
        if self.enabled:
            if self.p < 0.1:
                self.enabled = False
                self.failed_at_s = t_s
                why = "EKF consistency" if inconsistent else "air to ground speed difference"
                self.events.append(PeerEvent(t_s, "detected",
                                             f"Airspeed sensor 1 failure. Disabling ({why})"))
            elif self.p < 0.5 and not self.has_warned:
                self.has_warned = True
                self.events.append(PeerEvent(t_s, "warning", "Airspeed sensor 1 warning"))
            elif self.p > 0.95:
                self.has_warned = False
        elif self.allow_reenable and self.p > 0.95:
            self.enabled = True
            self.has_warned = False
            self.cleared_at_s = t_s
            self.events.append(PeerEvent(t_s, "cleared", "Airspeed sensor 1 now OK. Re-enabled"))

    def verdict(self) -> PeerVerdict:
        return PeerVerdict(
            self.name, not self.enabled, self.failed_at_s if not self.enabled else None,
            "health probability below 0.1" if not self.enabled else None,
            {"health_probability": self.p, "test_ratio": self.test_ratio,
             "checks": float(self.checks), "bad_checks": float(self.bad_checks)},
        )


class Px4AirspeedValidator(_Scheduled):
    """PX4 ``airspeed_selector`` / ``AirspeedValidator`` for one sensor.

    * Task at 10 Hz (``SCHEDULE_INTERVAL 100_ms``): ``task_hz``.
    * Data missing: no new reading for more than 1 s -> invalid at once
      (``reset_airspeed_to_invalid``; peers.md "data missing > 1 s").
    * Data stuck (ASPD_DO_CHECKS bit 1): the IAS has not changed by more than
      FLT_EPSILON for more than 2 s, in fixed-wing flight -> invalid at once.
    * Innovation (bit 2): in fixed-wing flight and at least 5 s after the wind
      estimate became available, with GNSS velocity valid:
      e = |TAS - |v - w_2d||; while e > ASPD_FS_INNOV (5 m/s) the integrator
      accumulates dt (e - 5) (dt clamped to [0.01, 0.2] s), else it resets to 0;
      the check fails while the integral exceeds ASPD_FS_INTEG (10 m).
    * Load factor (bit 3, off in PX4's default ASPD_DO_CHECKS = 7; ``load_factor``):
      r <- 0.95 r + 0.05 (|a_z|/g) / (max(CAS, 0.7)/max(V_stall, 1))^2, r in
      [0.25, 2], fails while r > 1.1; r = 0.5 outside fixed-wing flight.
    * A failing innovation or load-factor check must persist: invalid once
      ``now - last time all checks passed > ASPD_FS_T_STOP`` (1 s), or at once when
      both fail together. Re-enabled after ASPD_FS_T_START s without a failing check
      only if that is positive (default -1: never in flight).
    * "Fixed-wing flight" = in air and past the takeoff situation (IAS or
      ground-minus-wind EAS once above the stall speed).

    Not reproduced: PX4 suspends the innovation test while its EKF's velocity or
    heading test ratio exceeds 1 (a GNSS fault), which we do not feed.

    A pitot reading 0 at 20 m/s with a still wind: e = 20, the integral passes 10 m
    at the 7th tick (0.7 s), the check has last passed at the 6th, so the sensor is
    invalid at the 17th tick: 1.7 s (peers.md). The "first principle" (icing) check
    needs TECS trim throttle and is not reproduced.
    """

    name = "PX4"

    def __init__(
        self,
        innov_threshold_mps: float = 5.0,
        innov_integ_threshold_m: float = 10.0,
        fail_delay_s: float = 1.0,
        clear_delay_s: float = -1.0,
        stall_mps: float = 10.0,
        data_stuck: bool = True,
        innovation: bool = True,
        load_factor: bool = False,
        task_hz: float = 10.0,
        data_timeout_s: float = 1.0,
        stuck_timeout_s: float = 2.0,
        wind_init_s: float = 5.0,
    ):
        super().__init__(task_hz)
        self.innov_threshold = innov_threshold_mps
        self.integ_threshold = innov_integ_threshold_m
        self.fail_delay_us = _us(fail_delay_s)
        self.clear_delay_s = clear_delay_s
        self.stall_mps = stall_mps
        self.check_stuck = data_stuck
        self.check_innovation = innovation
        self.check_load_factor = load_factor
        self.data_timeout_us = _us(data_timeout_s)
        self.stuck_timeout_us = _us(stuck_timeout_s)
        self.wind_init_us = _us(wind_init_s)
        self.valid = True
        self.failed_at_s: float | None = None
        self.cleared_at_s: float | None = None
        self.reason: str | None = None
        self.integ = 0.0
        self.load_factor_ratio = 0.5
        self.innov_failed = False
        self.lf_failed = False
        self.stuck_failed = False
        self.missing_failed = False
        self._takeoff = True
        self._last_pitot_us: int | None = None
        self._ias_prev: float | None = None
        self._last_unequal_us: int | None = None
        self._wind_since_us: int | None = None
        self._last_innov_check_us: int | None = None
        self._checks_passed_us: int | None = None
        self._checks_failed_us: int | None = None
        self.max_innovation = 0.0

    def update(self, step: PeerStep) -> PeerVerdict:
        if step.pitot_tas_mps is not None:
            self._last_pitot_us = _us(step.pitot_t_s if step.pitot_t_s is not None
                                      else step.t_s)
        if step.wind_ned_mps is None:
            self._wind_since_us = None
        elif self._wind_since_us is None:
            self._wind_since_us = _us(step.t_s)
        self._run_ticks(step)
        return self.verdict()

    def _declare(self, now_us: int, reason: str) -> None:
        if self.valid:
            self.valid = False
            self.failed_at_s = now_us * 1e-6
            self.reason = reason
            self.events.append(PeerEvent(self.failed_at_s, "detected",
                                         "Airspeed sensor failure detected. Return to launch "
                                         f"(RTL) is advised. ({reason})"))

    def _tick(self, now_us: int, step: PeerStep) -> None:
        tas = step.pitot_tas_mps
        ias = step.pitot_eas_mps
        if ias is None and tas is not None:
            ias = tas / step.eas2tas if step.eas2tas > 0 else tas
        vel = step.ground_vel_ned_mps
        wind = step.wind_ned_mps
        # in_fixed_wing_flight: takeoff situation ends once IAS or ground-minus-wind EAS
        # exceeds the stall speed; reset on the ground.
        if not step.in_air:
            self._takeoff = True
        else:
            gmw = None
            if vel is not None and wind is not None:
                gmw = _tas_pred(vel, wind) / (step.eas2tas if step.eas2tas > 0 else 1.0)
            if (ias is not None and ias > self.stall_mps) or (gmw is not None
                                                               and gmw > self.stall_mps):
                self._takeoff = False
        in_fw = step.in_air and not self._takeoff

        # data missing (> 1 s without a new reading)
        if self._last_pitot_us is None or now_us - self._last_pitot_us > self.data_timeout_us:
            self.missing_failed = self._last_pitot_us is not None
            if self.missing_failed:
                self._checks_failed_us = now_us
                self._declare(now_us, "data missing")
            return
        self.missing_failed = False
        if ias is None or tas is None:
            return

        # data stuck
        if self.check_stuck:
            if self._ias_prev is None or abs(ias - self._ias_prev) > 1.1920929e-07:
                self._last_unequal_us = now_us
                self._ias_prev = ias
            assert self._last_unequal_us is not None
            self.stuck_failed = in_fw and now_us - self._last_unequal_us > self.stuck_timeout_us
        else:
            self.stuck_failed = False

        # innovation
        wind_ready = (self._wind_since_us is not None
                      and now_us - self._wind_since_us >= self.wind_init_us)
        if not self.check_innovation or not in_fw or not wind_ready:
            self.innov_failed = False
            self.integ = 0.0
        elif vel is None:
            self.integ = 0.0  # nav velocity not good: no test, failure kept
        else:
            assert wind is not None
            last = self._last_innov_check_us if self._last_innov_check_us is not None else now_us
            dt = min(max((now_us - last) * 1e-6, 0.01), 0.2)
            e = abs(tas - _tas_pred(vel, wind))
            self.max_innovation = max(self.max_innovation, e)
            if e > self.innov_threshold:
                self.integ += dt * (e - self.innov_threshold)
            else:
                self.integ = 0.0
            self.innov_failed = self.integ > self.integ_threshold
        self._last_innov_check_us = now_us

        # load factor
        if self.check_load_factor and step.accel_z_mps2 is not None and in_fw:
            lift = (max(ias, 0.7) / max(self.stall_mps, 1.0)) ** 2
            r = 0.95 * self.load_factor_ratio + 0.05 * (abs(step.accel_z_mps2) / G) / lift
            self.load_factor_ratio = min(max(r, 0.25), 2.0)
            self.lf_failed = self.load_factor_ratio > 1.1
        else:
            self.load_factor_ratio = 0.5
            self.lf_failed = False

        # valid status
        failing = self.stuck_failed or self.innov_failed or self.lf_failed
        if failing:
            self._checks_failed_us = now_us
        else:
            self._checks_passed_us = now_us
        if self._checks_passed_us is None:
            self._checks_passed_us = now_us
        if self.valid:
            if self.stuck_failed:
                self._declare(now_us, "data stuck")
            elif self.innov_failed and self.lf_failed:
                self._declare(now_us, "innovation and load factor")
            elif now_us - self._checks_passed_us > self.fail_delay_us:
                self._declare(now_us, "innovation" if self.innov_failed else "load factor")
        elif self.clear_delay_s > 0 and self._checks_failed_us is not None and (
            now_us - self._checks_failed_us > _us(self.clear_delay_s)
        ):
            self.valid = True
            self.cleared_at_s = now_us * 1e-6
            self.events.append(PeerEvent(self.cleared_at_s, "cleared", "airspeed valid again"))

    def verdict(self) -> PeerVerdict:
        return PeerVerdict(
            self.name, not self.valid, self.failed_at_s if not self.valid else None,
            self.reason if not self.valid else None,
            {"innovation_integral_m": self.integ, "load_factor_ratio": self.load_factor_ratio,
             "max_innovation_mps": self.max_innovation},
        )


# ---------------------------------------------------------------------- harness
def peer_steps_from_run(
    run: OfflineRun,
    wind: Literal["estimator", "autopilot"] = "estimator",
    freeze_wind_at_rel_s: float | None = None,
    autopilot_wind_var: float = 1.0,
) -> Iterator[PeerStep]:
    """One :class:`PeerStep` per result of a processed log (module doc: wind choice).

    ``freeze_wind_at_rel_s``: hold the wind given at that time (seconds from
    ``run.log_start_rx_s``) from then on. ``autopilot_wind_var``: variance [(m/s)^2]
    assumed for the WIND message, which carries none. Times are the tlog record
    times (``rx_s``), the time base of fault onsets."""
    t0 = run.log_start_rx_s or 0.0
    frozen: tuple[Vec3, Vec3 | None] | None = None
    for i, r in enumerate(run.results):
        inp = r.inputs
        pitot = inp.pitot if inp is not None else None
        vel = run.ground_velocity[i] if i < len(run.ground_velocity) else None
        w: Vec3 | None
        wv: Vec3 | None
        if wind == "estimator":
            w, wv = (None, None) if r.converging else (r.wind_ned_mps, r.wind_var)
        else:
            w = run.reference_wind[i] if i < len(run.reference_wind) else None
            wv = (autopilot_wind_var,) * 3 if w is not None else None
        rel = r.rx_s - t0
        if freeze_wind_at_rel_s is not None and rel >= freeze_wind_at_rel_s and w is not None:
            if frozen is None:
                frozen = (w, wv)
            w, wv = frozen
        k = 1.0
        if pitot is not None and pitot.eas_mps > 0.1:
            k = pitot.tas_mps / pitot.eas_mps
        yield PeerStep(
            t_s=r.rx_s,
            pitot_tas_mps=pitot.tas_mps if pitot is not None else None,
            pitot_t_s=(pitot.t_s - r.t_s + r.rx_s) if pitot is not None else None,
            pitot_eas_mps=pitot.eas_mps if pitot is not None else None,
            eas2tas=k,
            ground_vel_ned_mps=vel,
            wind_ned_mps=w,
            wind_var=wv,
            accel_z_mps2=inp.accel[2] if inp is not None else None,
            in_air=True,  # the pipeline steps only once airborne
        )


@dataclass
class PeerRun:
    """What the peers' checks declared over a log."""

    verdicts: dict[str, PeerVerdict]
    events: dict[str, list[PeerEvent]]
    #: first "detected" time per check [s, rx time], None if none
    first_detection_s: dict[str, float | None]

    def first_detection_rel(self, t0_s: float) -> dict[str, float | None]:
        return {k: (v - t0_s if v is not None else None)
                for k, v in self.first_detection_s.items()}


def default_peers() -> list[ArduPilotAirspeedHealth | Px4AirspeedValidator]:
    return [ArduPilotAirspeedHealth(), Px4AirspeedValidator()]


def run_peers(
    steps: Iterable[PeerStep],
    checks: Sequence[ArduPilotAirspeedHealth | Px4AirspeedValidator] | None = None,
) -> PeerRun:
    """Feed every step to every check; report final verdicts and events."""
    checks = list(checks) if checks is not None else default_peers()
    names = [f"{c.name}" if [d.name for d in checks].count(c.name) == 1 else f"{c.name}#{i}"
             for i, c in enumerate(checks)]
    verdicts: dict[str, PeerVerdict] = {}
    for s in steps:
        for n, c in zip(names, checks, strict=True):
            verdicts[n] = c.update(s)
    first = {n: next((e.t_s for e in c.events if e.state == "detected"), None)
             for n, c in zip(names, checks, strict=True)}
    return PeerRun(verdicts, {n: list(c.events) for n, c in zip(names, checks, strict=True)},
                   first)
