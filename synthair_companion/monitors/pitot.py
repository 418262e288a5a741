"""Pitot monitor: the pitot true airspeed against the synthetic one (paper VI.A).

Residual r = V_pitot - V_synthetic [m/s], low-passed (2nd-order Butterworth, 5 Hz).
Criteria, each with a persistence time (defaults from Table 3 / vsqp_model.md):

* ``high``: |r| >= max(5.5 m/s, k sigma, 5 rms) for 0.25 s      (abrupt faults)
* ``derivative``: |dr/dt| >= 25 m/s^2 for 0.12 s               (abrupt faults, fastest)
* ``low``: |r| >= max(3 m/s, k sigma, 3 rms) for 7 s, not during quick convergence
  (slow bias); rms: the flight's healthy residual RMS around its baseline (gusts)
* ``glr``: ramp GLR on r normalised by sqrt(sigma^2 + noise^2) (incipient: blockage,
  leak, icing), see glr.py; noise: the configured floor, the healthy residual RMS, or
  its long-run (autocorrelation-inflated) sigma, whichever is largest (``_lr_sigma``)
* ``lift``: the pitot low against both the synthetic and the lift-implied airspeed
  (lift.py): gusts move pitot and lift together, so a smaller drop is believed
* ``dead``: the raw reading near zero (<= 4 m/s) while the synthetic and the
  lift-implied airspeed both exceed it by the ``high`` threshold: one sample suffices
  (config.DeadSection)
* ``cusum``: two-sided CUSUM on r minus its long-term baseline (slow drift), cusum.py
* ``drift``: r's slow level against its level 30 s before, in units of its healthy
  wander then (slow drift either way, where the CUSUM learns the drift as noise), drift.py
* ``stuck``: identical readings for 2 s (PX4's check), ``missing``: no data for 1 s

A verdict needs: the filter running long enough and converged (sigma below
``max_sigma_mps``), an airspeed where a pitot means something, flow angles inside
+-25 deg, and no active sensor fault that degrades the estimate. A detected fault
latches until the residual has been healthy for ``recovery_s``.

With numba, ``sample``'s numeric core is one compiled call on the same state in one
array (pitot_kernel.py; the objects' readings through pitot_compiled.py's views), with
the same numbers as the objects below, which stay the implementation without numba
(tests/acceptance/test_compiled_paths.py holds the two to the bit, state and events).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from synthair_companion.compiled import direct
from synthair_companion.monitors import pitot_compiled as PC
from synthair_companion.monitors import pitot_kernel as K
from synthair_companion.monitors.config import PitotSection
from synthair_companion.monitors.criteria import FilteredSignal, Persistence
from synthair_companion.monitors.cusum import Cusum
from synthair_companion.monitors.drift import (
    S_HAVE_SINCE,
    S_HELD,
    S_LATCHED,
    drift_config,
    drift_detail,
    drift_settled,
    drift_state,
    drift_step,
)
from synthair_companion.monitors.events import Event
from synthair_companion.monitors.glr import RampGlr
from synthair_companion.monitors.lift import LiftReference

#: Time constant and warm-up of the healthy residual-deviation RMS [s].
DEV_RMS_TAU_S = 60.0
DEV_RMS_WARMUP_S = 10.0
#: Residual baseline of the lift test [s] (as the GLR's), and its longest hold [s].
LIFT_BASELINE_TAU_S = 10.0
LIFT_HOLD_S = 3.0
#: Time constant of the low-pass whose healthy variance gives the residual's long-run
#: variance (``_lr_sigma``) [s]. For a residual with an exponential autocorrelation of
#: time constant T, 2 tau Var(EMA_tau) = 2 T s^2 tau / (tau + T): the long-run variance
#: 2 T s^2 times tau / (tau + T). 10 s is long against the real flight's residual
#: correlation (about 1 s, 4.4 s integral time around the flight's mean: 0.7-0.9 of the
#: long-run variance) and short enough to be learnt within the first 20 s of verdicts.
#: Measured over the 12 simulated healthy flights (tests/acceptance/test_sim_no_false_alarms.py)
#: and the real one: 5 s under-reads Dryden gusts (T 5-14 s; quadplane-mission seed 1
#: still alarms, cusum 171.5 s), 20 s learns too late (seed 2, cusum 161.6 s).
LR_TAU_S = 10.0

NO_ESTIMATE = "no synthetic estimate"
NOT_JUDGEABLE = "estimate not converged or degraded by a sensor fault"
TOO_SLOW = "airspeed too low for a pitot verdict"
FLOW_ANGLE = "flow angle outside the pitot's range"
#: the kernel's reason codes (the sigma's is formatted: ``_sigma_reason``)
_REASONS = {K.NO_REASON: None, K.NO_ESTIMATE: NO_ESTIMATE, K.NOT_JUDGEABLE: NOT_JUDGEABLE,
            K.TOO_SLOW: TOO_SLOW, K.FLOW_ANGLE: FLOW_ANGLE}
#: the kernel's event codes: the criterion that fired
_CRITERIA = {K.EV_DEAD: "dead", K.EV_DERIVATIVE: "derivative", K.EV_HIGH: "high", K.EV_LIFT: "lift",
             K.EV_GLR: "glr", K.EV_LOW: "low", K.EV_CUSUM: "cusum", K.EV_STUCK: "stuck",
             K.EV_DRIFT: "drift"}


class SyntheticView(NamedTuple):
    """What the pitot monitor needs from the latest estimate (a named tuple: made for
    every pitot sample, where a frozen dataclass' construction cost 2.6 us)."""

    airspeed_mps: float
    sigma_mps: float
    alpha_deg: float
    beta_deg: float
    converging: bool
    judgeable: bool  # running long enough, converged, no degrading sensor fault
    #: body-z specific force of the step [m/s^2] and hover-rotor speed [rpm] (None:
    #: the profile has no hover rotors), for the lift reference
    fz_mps2: float | None = None
    hover_rpm: float | None = None
    #: how far the filter's ground course has swept [deg] (the ``drift`` criterion
    #: judges from DriftSection.min_course_change_deg; 0: not known, never judged)
    course_span_deg: float = 0.0


class PitotMonitor:
    def __init__(self, cfg: PitotSection):
        self.cfg = cfg
        self.res = FilteredSignal(cfg.lowpass_hz)
        self.glr = RampGlr(cfg.glr.window_s)
        self.cusum = Cusum(cfg.cusum.k_sigma, cfg.cusum.threshold, cfg.cusum.baseline_tau_s,
                           two_sided=cfg.cusum.direction == "both")
        self.p_high = Persistence(cfg.high.time_s)
        self.p_low = Persistence(cfg.low.time_s)
        self.p_der = Persistence(cfg.derivative.time_s)
        self.p_stuck = Persistence(cfg.stuck_time_s)
        lc = cfg.lift
        self.lift = LiftReference(lc.lowpass_hz, lc.tau_s, lc.min_load_g, lc.warmup_s)
        self.p_lift = Persistence(lc.time_s)
        self._lift_c = 0.0
        self._lift_offered = False
        self._lift_t: float | None = None
        # the recovery test's low-pass of the residual (around the CUSUM baseline)
        # [m/s]; None until a latched sample starts it
        self._rec_y: float | None = None
        # the residual (around the CUSUM baseline) when the fault was detected [m/s]
        self._rec_d0 = 0.0
        self._lift_base: float | None = None
        self._lift_hold_s = 0.0
        # healthy mean square of the lift test's residual drop (around its own baseline)
        # [m^2/s^2], and the healthy time it has learnt from [s]
        self._lift_dev_ms = 0.0
        self._lift_dev_n = 0.0
        self.p_healthy = Persistence(cfg.recovery_s)
        self.faulty = False
        self.criterion = ""
        self.detected_at: float | None = None
        self.residual_mps: float | None = None
        self.suspended_reason: str | None = "no estimate yet"
        self._last_reading: float | None = None
        # the synthetic airspeed at the previous sample [m/s], and the pitot reading and
        # synthetic airspeed before the derivative condition started (``_der_isolated``)
        self._prev_airspeed: float | None = None
        self._der_p0 = 0.0
        self._der_s0 = 0.0
        self._last_sample_t: float | None = None
        self._prev_t: float | None = None
        self._rx = 0.0
        self._dev_ms = 0.0
        self._dev_n = 0.0
        # the long-run variance of the healthy residual: its LR_TAU_S low-pass [m/s],
        # the time it has run [s], its mean square [m^2/s^2] and the time that has
        # learnt from [s]
        self._lr_y = 0.0
        self._lr_n = 0.0
        self._lr_ms = 0.0
        self._lr_m = 0.0
        self.detections = 0
        # the drift criterion's state and configuration (drift.py), on both paths
        self._drift = drift_state()
        self._drift_cfg = drift_config(cfg.drift)
        self._state = None
        if K.sample_kernel is not None:
            self._compile()

    def _compile(self) -> None:
        """Move the state into the kernel's arrays; the objects' readings become views
        (the objects themselves are dropped: nothing updates them any more)."""
        cfg = self._config = PC.kernel_config(
            self.cfg, self.glr, self.lift, self.res._lp.max_fraction,
            self.lift._lp_fz.max_fraction, DEV_RMS_TAU_S, DEV_RMS_WARMUP_S,
            LIFT_BASELINE_TAU_S, LIFT_HOLD_S, LR_TAU_S)
        st = self._state = PC.initial_state(self.lift)
        self._buf = np.empty((3, PC.GLR_COLUMNS))
        self.res = PC.ResidualView(st, cfg)
        self.cusum = PC.CusumView(st)
        self.lift = PC.LiftView(st, cfg)
        self.glr = PC.GlrView(st)
        for name in ("p_high", "p_low", "p_der", "p_stuck", "p_lift", "p_healthy"):
            delattr(self, name)

    # -----------------------------------------------------------------------------
    def sample(self, t_s: float, pitot_tas: float, syn: SyntheticView | None,
               rx_s: float | None = None) -> list[Event]:
        """``t_s``: the sample's time (dynamics); ``rx_s``: its record/arrival time, which
        stamps the events (the time base of the ``process`` rows)."""
        if self._state is not None:
            return self._sample_compiled(t_s, pitot_tas, syn, rx_s)
        cfg = self.cfg
        self._rx = rx_s if rx_s is not None else t_s
        stuck = False
        prev_reading = self._last_reading
        if prev_reading is not None:
            same = abs(pitot_tas - prev_reading) <= cfg.stuck_tolerance_mps
            flying = syn is not None and syn.airspeed_mps >= cfg.min_airspeed_mps
            stuck = self.p_stuck.update(t_s, same and flying)
        self._last_reading = pitot_tas
        self._last_sample_t = t_s
        if syn is None:
            self.suspended_reason = NO_ESTIMATE
            return []
        r = pitot_tas - syn.airspeed_mps
        self.residual_mps = r
        prev_airspeed = self._prev_airspeed
        self._prev_airspeed = syn.airspeed_mps
        rf = self.res.update(t_s, r)
        drf = self.res.derivative
        reason = self._suspension(pitot_tas, syn)
        self.suspended_reason = reason
        # residual noise: the configured floor, what this flight's healthy residual
        # shows around its baseline, or its long-run sigma (gusts correlated over tens
        # of seconds: the CUSUM and GLR sums treat the normalised residual as white)
        noise = max(cfg.glr.noise_mps, self._dev_rms(), self._lr_sigma())
        sigma_total = math.sqrt(syn.sigma_mps**2 + noise**2)
        g = self.glr.update(t_s, rf, sigma_total, freeze_baseline=reason is not None
                            or self.faulty or self.glr.last.statistic > cfg.glr.threshold / 3)
        cs = self.cusum.update(t_s, r, sigma_total, learn=reason is None and not self.faulty)
        dt_prev = t_s - self._prev_t if self._prev_t is not None else 0.0
        if reason is not None and not self.faulty:
            self._lift_update(t_s, pitot_tas, syn, learn=False)
            self.p_lift.reset()
            for p in (self.p_high, self.p_low, self.p_der):
                p.reset()
            # the change detectors start afresh when verdicts become possible: their
            # windows must not hold data the estimate could not be trusted on
            self.glr.reset()
            self.cusum.reset()
            drift_step(self._drift, self._drift_cfg, t_s, rf, False, False, False, 0.0)
            if syn.airspeed_mps >= cfg.min_airspeed_mps:
                self.res.learn_noise(dt_prev)
            self._prev_t = t_s
            return []
        # Gusts: an estimator that cannot follow them (GNSS and inertia only) leaves the
        # along-flow gust in the residual; where this flight's healthy residual is
        # rougher than the paper's conditions, the magnitude thresholds rise with it.
        dev_rms = self._dev_rms()
        z_high = max(cfg.high.threshold, cfg.sigma_gain * syn.sigma_mps,
                     cfg.high_noise_gain * dev_rms)
        z_low = max(cfg.low.threshold, cfg.sigma_gain * syn.sigma_mps,
                    cfg.low_noise_gain * dev_rms)
        hit_high = cfg.high.enabled and self.p_high.update(t_s, abs(rf) >= z_high)
        z_der = max(cfg.derivative.threshold, cfg.noise_gain * self.res.derivative_rms)
        der = abs(drf) >= z_der and self.res.noise_known
        if der and not self.p_der.holding:  # it starts: the readings before it
            self._der_p0 = pitot_tas if prev_reading is None else prev_reading
            self._der_s0 = syn.airspeed_mps if prev_airspeed is None else prev_airspeed
        hit_der = (cfg.derivative.enabled and self.p_der.update(t_s, der)
                   and self._der_isolated(pitot_tas, syn.airspeed_mps))
        hit_low = (cfg.low.enabled and not syn.converging
                   and self.p_low.update(t_s, abs(rf) >= z_low))
        gc = cfg.glr
        # Gusts: where the residual is rougher than the conditions the paper's 25 m/s^2
        # derivative threshold was set for (its learnt floor is higher), gusts also make
        # ramps; the ramp test's threshold rises by the same ratio (no false alarms in
        # strong turbulence, peers.md), and is the configured one in calm air.
        h_glr = gc.threshold * max(1.0, z_der / cfg.derivative.threshold)
        # the ramp must also be visible in the residual now: same sign, large enough
        dev = rf - (self.glr.baseline if self.glr.baseline is not None else rf)
        hit_glr = (
            gc.enabled and not syn.converging and self._noise_known and g.statistic >= h_glr
            and abs(g.slope_mps2) >= gc.min_rate_mps2 and abs(g.error_mps) >= gc.min_error_mps
            and dev * g.slope_mps2 > 0 and abs(dev) >= gc.min_error_mps
            and (gc.direction == "both" or g.slope_mps2 < 0)
        )
        hit_cusum = (cfg.cusum.enabled and not syn.converging and self._noise_known
                     and cs >= cfg.cusum.threshold)
        hit_lift, lift_detail = self._lift_test(t_s, pitot_tas, rf, syn)
        hit_dead = self._dead_test(pitot_tas, syn, z_high)
        gap, gap_rms = self.lift.gap_mps, self.lift.gap_rms_mps
        lift_ok = (gap is not None and gap_rms is not None
                   and gap_rms <= cfg.drift.lift_max_rms_mps)
        hit_drift = drift_step(
            self._drift, self._drift_cfg, t_s, rf,
            reason is None and syn.course_span_deg >= cfg.drift.min_course_change_deg,
            not self.faulty, lift_ok, gap if lift_ok else 0.0)
        if not self.faulty and not hit_der and not hit_high and not hit_dead:
            self.res.learn_noise(dt_prev)
            # learnt while the CUSUM's sum is below a quarter of its threshold, as its
            # baseline is: a slow fault is not learnt away. (Gating on the GLR statistic,
            # normalised by this very RMS, excluded the largest healthy excursions of a
            # correlated residual and biased it low: 0.49 m/s on quadplane-mission seed
            # 2, whose residual's standard deviation is 1.0 m/s.)
            if (self.cusum.baseline is not None and 0 < dt_prev < 1.0
                    and cs < cfg.cusum.threshold / 4):
                dev = rf - self.cusum.baseline
                self._dev_n += dt_prev
                self._dev_ms += dt_prev / min(self._dev_n, DEV_RMS_TAU_S) * (
                    dev * dev - self._dev_ms)
                self._lr_n += dt_prev
                self._lr_y += min(dt_prev / LR_TAU_S, 1.0) * (dev - self._lr_y)
                if self._lr_n >= LR_TAU_S:  # the low-pass has forgotten its start at 0
                    self._lr_m += dt_prev
                    self._lr_ms += dt_prev / min(self._lr_m, DEV_RMS_TAU_S) * (
                        self._lr_y * self._lr_y - self._lr_ms)
        self._prev_t = t_s
        if not self.faulty:
            crit = None
            extra: dict = {}
            if hit_dead:
                crit, held = "dead", 0.0
                extra = dict(lift_airspeed_mps=self.lift.v_lift_mps, dead_margin_mps=z_high)
            elif hit_der:
                crit, held = "derivative", self.p_der.held_s
            elif hit_high:
                crit, held = "high", self.p_high.held_s
            elif hit_lift:
                crit, held = "lift", self.p_lift.held_s
                extra = lift_detail
            elif hit_glr:
                crit, held = "glr", -g.onset_s
                extra = dict(glr_statistic=g.statistic, glr_threshold=h_glr,
                             ramp_rate_mps2=g.slope_mps2,
                             ramp_error_mps=g.error_mps)
            elif hit_drift:
                crit, held = "drift", float(self._drift[S_HELD])
                self._drift[S_LATCHED] = 1.0
                extra = drift_detail(self._drift)
            elif hit_low:
                crit, held = "low", self.p_low.held_s
            elif hit_cusum:
                crit, held = "cusum", 0.0
                extra = dict(cusum_statistic=cs, baseline_mps=self.cusum.baseline)
            elif stuck:
                crit, held = "stuck", self.p_stuck.held_s
            if crit is None:
                return []
            detail = dict(self._detail(rf, drf, z_der, pitot_tas, syn), **extra)
            detail["held_s"] = held
            return [self._detect(t_s, crit, detail)]
        # latched: recover after a sustained healthy period (the change detectors'
        # windows still hold the fault; they restart). Healthy is judged on the
        # residual's low-pass (recovery_lowpass_s), restarted at every sample beyond the
        # high threshold so that it holds the healthy readings, not the fault's level: a
        # noisy but healthy pitot (the SITL plane's passes the low threshold in 5-10 % of
        # its samples) would otherwise restart the period at every excursion (a 5 s
        # fault stayed latched 60 s). Toward the side the fault read, the bound is half
        # the residual at detection, at least recovery_k_sigma healthy RMS (the
        # configured noise until that is learnt), at most the low threshold: a drift
        # the lift test caught at 1.9 m/s is not healthy while it grows, while after a
        # 10-20 m/s drop a gust may move the healthy residual a few m/s that way. Away
        # from it the bound is the low threshold: the estimator's bias wanders while
        # the baseline is frozen (SITL plane: 2.3 m/s in the 12 s of a ramp fault).
        d0 = self._rec_d0
        side = 1.0 if d0 > 0.0 else -1.0 if d0 < 0.0 else 0.0
        rec_noise = dev_rms if self._noise_known else cfg.glr.noise_mps
        rec_bound = min(z_low, max(0.5 * abs(d0), cfg.recovery_k_sigma * rec_noise))
        d = rf - (self.cusum.baseline or 0.0)
        if self._rec_y is None or not 0.0 < dt_prev < 1.0 or abs(d) >= z_high:
            self._rec_y = d
        else:
            self._rec_y += min(dt_prev / cfg.recovery_lowpass_s, 1.0) * (d - self._rec_y)
        y = self._rec_y
        toward = side * y if side != 0.0 else abs(y)
        healthy = (
            toward < rec_bound and -side * y < z_low and abs(d) < z_high
            and abs(drf) < z_der and not stuck and reason is None
            and drift_settled(self._drift, self._drift_cfg)
        )
        if self.p_healthy.update(t_s, healthy):
            return [self._clear(t_s, self._detail(rf, drf, z_der, pitot_tas, syn))]
        return []

    def _sample_compiled(self, t_s: float, pitot_tas: float, syn: SyntheticView | None,
                         rx_s: float | None) -> list[Event]:
        """``sample`` by the kernel; the events are built here, when one fires."""
        self._rx = rx_s if rx_s is not None else t_s
        self._last_sample_t = t_s
        st = self._state
        kernel = direct(K.sample_kernel)
        if syn is None:
            args = (t_s, pitot_tas, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                    0.0)
        else:
            fz, hover = syn.fz_mps2, syn.hover_rpm
            args = (t_s, pitot_tas, 1.0, syn.airspeed_mps, syn.sigma_mps, syn.alpha_deg,
                    syn.beta_deg, 1.0 if syn.converging else 0.0,
                    1.0 if syn.judgeable else 0.0, 0.0 if fz is None else fz,
                    0.0 if fz is None else 1.0, 0.0 if hover is None else hover,
                    0.0 if hover is None else 1.0, syn.course_span_deg)
            self.residual_mps = pitot_tas - syn.airspeed_mps
        if kernel is K.sample_kernel:
            # the dispatcher: this call compiles (or loads) the kernel's one signature,
            # which must be all float64 (the entry point ``direct`` gives from then on
            # converts ints and numpy scalars; compiled for an int, it would truncate)
            args = tuple(float(a) for a in args)
        code = kernel(st, self._config, self._buf, self._drift, self._drift_cfg, *args)
        if code < 0:
            if code != K.NEED_ROOM:
                raise ValueError("pitot monitor: a low-pass cutoff that the sample rate "
                                 "cannot have (butter2_coefficients)")
            self._buf = PC.make_room(st, self._buf)
            code = kernel(st, self._config, self._buf, self._drift, self._drift_cfg, *args)
        reason = code & K.REASON_MASK
        self.suspended_reason = (_REASONS[reason] if reason != K.SIGMA_HIGH
                                 else self._sigma_reason(syn))
        event = code >> K.EVENT_SHIFT
        if not event:
            return []
        detail = self._detail(float(st[K.E_RF]), float(st[K.E_DRF]), float(st[K.E_Z_DER]),
                              pitot_tas, syn)
        if event == K.EV_CLEARED:
            return [self._clear(t_s, detail)]
        if event == K.EV_DEAD:  # the keys of sample's detail for it, in its order
            detail.update(lift_airspeed_mps=float(st[K.L_VLIFT]),
                          dead_margin_mps=float(st[K.E_DEAD_MARGIN]))
        elif event == K.EV_LIFT:  # the keys of _lift_test's detail, in its order
            detail.update(
                lift_gap_mps=float(st[K.L_GAP]), lift_gap_rms_mps=float(st[K.E_LIFT_GAP_RMS]),
                lift_score=float(st[K.E_LIFT_SCORE]),
                lift_gap_threshold_mps=float(st[K.E_LIFT_GAP_THRESHOLD]),
                lift_residual_drop_mps=float(st[K.E_LIFT_DROP]),
                lift_residual_threshold_mps=float(st[K.E_LIFT_DEV_THRESHOLD]),
                lift_residual_rms_mps=float(st[K.E_LIFT_DEV_RMS]))
        elif event == K.EV_GLR:
            detail.update(glr_statistic=float(st[K.G_STATISTIC]),
                          glr_threshold=float(st[K.E_GLR_THRESHOLD]),
                          ramp_rate_mps2=float(st[K.G_SLOPE]),
                          ramp_error_mps=float(st[K.G_ERROR]))
        elif event == K.EV_DRIFT:
            detail.update(drift_detail(self._drift))
        elif event == K.EV_CUSUM:
            detail.update(cusum_statistic=float(st[K.E_CUSUM]),
                          baseline_mps=float(st[K.C_BASELINE]))
        detail["held_s"] = float(st[K.E_HELD])
        return [self._detect(t_s, _CRITERIA[event], detail)]

    @staticmethod
    def _detail(rf: float, drf: float, z_der: float, pitot_tas: float,
                syn: SyntheticView) -> dict:
        """What every pitot event reports (built only when an event is made)."""
        return {
            "residual_mps": rf, "residual_rate_mps2": drf, "rate_threshold_mps2": z_der,
            "pitot_mps": pitot_tas,
            "synthetic_mps": syn.airspeed_mps, "synthetic_sigma_mps": syn.sigma_mps,
        }

    def check_timeout(self, t_s: float, flying: bool) -> list[Event]:
        """Called every filter step: a pitot that stopped reporting is a fault."""
        if self._last_sample_t is None or not flying:
            return []
        silent = t_s - self._last_sample_t
        if silent >= self.cfg.timeout_s and not self.faulty:
            self._rx = self._rx + silent
            return [self._detect(t_s, "missing", {"silent_s": silent})]
        return []

    def _lift_update(self, t_s: float, pitot_tas: float, syn: SyntheticView,
                     learn: bool) -> float | None:
        lc = self.cfg.lift
        if not lc.enabled or syn.fz_mps2 is None:
            return None
        wingborne = syn.hover_rpm is None or syn.hover_rpm <= lc.max_hover_rpm
        return self.lift.update(t_s, pitot_tas, syn.fz_mps2, math.radians(syn.alpha_deg),
                                wingborne, learn)

    def _lift_test(self, t_s: float, pitot_tas: float, rf: float,
                   syn: SyntheticView) -> tuple[bool, dict]:
        """The ``lift`` criterion (LiftSection): both references say the pitot is low.

        Its residual baseline (the estimator's slow bias, time constant
        LIFT_BASELINE_TAU_S) and the lift fit hold still while a drop builds up, so a
        fault is not absorbed into them, but for LIFT_HOLD_S at most: this test is for
        fast faults, and a hold that never ends would make its own drop. The drop's
        threshold is ``k_sigma`` times the healthy RMS of the drop itself (residual
        minus this baseline), learnt on the samples the lift fit learns from."""
        lc = self.cfg.lift
        dt = t_s - self._lift_t if self._lift_t is not None else 0.0
        self._lift_t = t_s
        if self._lift_base is None or not 0.0 < dt < 1.0:
            self._lift_base = rf
        dev = rf - self._lift_base
        building = self._lift_c >= 0.5
        if building:
            self._lift_hold_s += dt
        else:
            self._lift_hold_s = 0.0
        hold = building and self._lift_hold_s < LIFT_HOLD_S
        if not hold and not self.faulty:
            self._lift_base += min(dt / LIFT_BASELINE_TAU_S, 1.0) * (rf - self._lift_base)
        learn = not self.faulty and not hold and abs(dev) < self.cfg.low.threshold
        if learn and 0.0 < dt < 1.0:
            # the spread of the very quantity the test thresholds (dev, around the 10 s
            # baseline), learnt on the samples the lift fit learns from, as gap_rms is
            self._lift_dev_n += dt
            w = dt / min(self._lift_dev_n, DEV_RMS_TAU_S)
            self._lift_dev_ms += w * (dev * dev - self._lift_dev_ms)
        gap = self._lift_update(t_s, pitot_tas, syn, learn)
        gap_rms = self.lift.gap_rms_mps
        if (gap is None or gap_rms is None or gap_rms > lc.max_rms_mps
                or not self._noise_known or self._lift_dev_n < DEV_RMS_WARMUP_S
                or syn.converging):
            self._lift_c = 0.0
            self._lift_offered = False
            self.p_lift.update(t_s, False)
            return False, {}
        self._lift_offered = True
        # each reference on its own: the pitot below the synthetic airspeed by z_dev
        # (a gust does that too) and below the lift-implied airspeed by z_gap (a gust
        # does not: the wing sees it). A fault is the one thing that does both.
        # Each threshold is k_sigma times the healthy RMS of the quantity it is compared
        # with: dev is taken around a 10 s baseline, so its spread is that of the
        # residual around a 10 s mean, not _dev_rms() (around the CUSUM's 60 s
        # baseline, which also holds the 10-60 s wander that the 10 s baseline takes out:
        # 0.93 against 1.20 m/s at 105 s of the real flight).
        dev_rms = math.sqrt(self._lift_dev_ms)
        z_dev = max(lc.min_mps, lc.k_sigma * dev_rms)
        z_gap = max(lc.min_mps, lc.k_sigma * gap_rms)
        c = min(-dev / z_dev, gap / z_gap)
        self._lift_c = c
        hit = self.p_lift.update(t_s, c >= 1.0)
        if not hit:  # the event's numbers are wanted only with an event
            return False, {}
        return hit, {"lift_gap_mps": gap, "lift_gap_rms_mps": gap_rms, "lift_score": c,
                     "lift_gap_threshold_mps": z_gap, "lift_residual_drop_mps": -dev,
                     "lift_residual_threshold_mps": z_dev, "lift_residual_rms_mps": dev_rms}

    def _der_isolated(self, pitot_tas: float, airspeed_mps: float) -> bool:
        """The ``derivative`` criterion's isolation: the residual's jump is the pitot's.

        r = V_pitot - V_synthetic jumps when either side does. Since the derivative
        condition started, the pitot reading must have moved at least as far as the
        synthetic airspeed (paper Table 4's logic: a failed sensor disturbs its own
        signal). A blocked tube moves the reading by 10-20 m/s and leaves the estimate;
        a force model that is wrong for a moment moves the estimate and leaves the
        pitot: on the simulated VSQP's back-transition (vsqp-transition seed 3, 3516 s)
        the hover rotors spinning up stepped the force-model estimate 16.7 -> 18.4 ->
        13.0 m/s in 0.4 s, the pitot moving 1 m/s, and the residual's rate passed
        37 m/s^2 (threshold 27): a pitot alarm on a healthy pitot."""
        return abs(pitot_tas - self._der_p0) >= abs(airspeed_mps - self._der_s0)

    def _dead_test(self, pitot_tas: float, syn: SyntheticView, z_high: float) -> bool:
        """The ``dead`` criterion (DeadSection) on this sample: a reading near zero that
        both references, the synthetic airspeed and the lift-implied one, put at least
        ``z_high`` (the ``high`` criterion's threshold) below them. The lift reference
        must have been offered at this sample (``_lift_test``: fitted, quiet, the
        filter converged), so this runs only in wing-borne flight."""
        dc = self.cfg.dead
        v_lift = self.lift.v_lift_mps
        return (dc.enabled and self._lift_offered and v_lift is not None
                and pitot_tas <= dc.max_reading_mps
                and syn.airspeed_mps - pitot_tas >= z_high and v_lift - pitot_tas >= z_high)

    @property
    def lift_score_sigma(self) -> float | None:
        """The lift test's joint score at the last sample in units of the healthy RMS
        (``k_sigma`` times its score, so the test fires at ``k_sigma``; where a
        threshold sits on its ``min_mps`` floor this reads low), or None where the test
        was not offered. For ``synthair thresholds``."""
        k = self.cfg.lift.k_sigma
        if self._state is not None:
            st = self._state
            return float(st[K.M_LIFT_C]) * k if st[K.M_LIFT_OFFERED] != 0.0 else None
        return self._lift_c * k if self._lift_offered else None

    @property
    def _noise_known(self) -> bool:
        """The statistical tests need the residual's noise: they wait for its warm-up."""
        return self._dev_n >= DEV_RMS_WARMUP_S

    def _lr_sigma(self) -> float:
        """Long-run sigma of the healthy residual around its baseline [m/s], once known.

        The CUSUM and GLR weight each sample by its interval, so they read sigma^2 as
        the residual's variance per second (its spectral density at zero frequency,
        glr.py): a white residual of that density has the statistics' healthy
        distribution. A residual correlated over T seconds has the density 2 T s^2
        (s its RMS), not s^2: with gusts correlated over tens of seconds its sums grow
        like a drift. The density is measured as 2 tau Var(low-pass_tau(residual))
        (LR_TAU_S)."""
        if self._lr_m < DEV_RMS_WARMUP_S:
            return 0.0
        return math.sqrt(2.0 * LR_TAU_S * self._lr_ms)

    def _dev_rms(self) -> float:
        """RMS of the healthy filtered residual around its baseline [m/s], once known."""
        return math.sqrt(self._dev_ms) if self._dev_n >= DEV_RMS_WARMUP_S else 0.0

    # -----------------------------------------------------------------------------
    def _suspension(self, pitot_tas: float, syn: SyntheticView) -> str | None:
        cfg = self.cfg
        if not syn.judgeable:
            return NOT_JUDGEABLE
        if syn.sigma_mps > cfg.max_sigma_mps:
            return self._sigma_reason(syn)
        if max(pitot_tas, syn.airspeed_mps) < cfg.min_airspeed_mps:
            return TOO_SLOW
        if (abs(syn.alpha_deg) > cfg.max_flow_angle_deg
                or abs(syn.beta_deg) > cfg.max_flow_angle_deg):
            return FLOW_ANGLE
        return None

    def _sigma_reason(self, syn: SyntheticView) -> str:
        return f"synthetic sigma {syn.sigma_mps:.1f} m/s above {self.cfg.max_sigma_mps:.1f}"

    def _detect(self, t_s: float, criterion: str, detail: dict) -> Event:
        self.faulty = True
        self.criterion = criterion
        self.detected_at = t_s
        self.detections += 1
        d0 = self.res.value - (self.cusum.baseline or 0.0)
        if self._state is not None:
            PC.detect_state(self._state, d0)
        else:
            self.p_healthy.reset()
            self._rec_y, self._rec_d0 = None, d0
        detail["t_sample_s"] = t_s
        return Event(self._rx, "pitot_fault", "detected", criterion, detail)

    def _clear(self, t_s: float, detail: dict) -> Event:
        self.faulty = False
        crit = self.criterion
        self.criterion = ""
        if self._state is not None:
            PC.clear_state(self._state)
        else:
            for p in (self.p_high, self.p_low, self.p_der, self.p_stuck, self.p_lift):
                p.reset()
            self.glr.reset()
            self.cusum.g_pos = self.cusum.g_neg = 0.0
        self._drift[S_HAVE_SINCE] = self._drift[S_LATCHED] = 0.0
        detail = dict(detail, fault_duration_s=t_s - (self.detected_at or t_s),
                      healthy_for_s=self.cfg.recovery_s, was=crit)
        detail["t_sample_s"] = t_s
        return Event(self._rx, "pitot_fault", "cleared", "recovered", detail)
