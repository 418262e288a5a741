"""Pitot monitor: the pitot true airspeed against the synthetic one (paper VI.A).

Residual r = V_pitot - V_synthetic [m/s], low-passed (2nd-order Butterworth, 5 Hz).
Criteria, each with a persistence time (defaults from Table 3 / vsqp_model.md):

* ``high``: |r| >= max(5.5 m/s, k sigma, 5 rms) for 0.25 s      (abrupt faults)
* ``derivative``: |dr/dt| >= 25 m/s^2 for 0.12 s               (abrupt faults, fastest)
* ``low``: |r| >= max(3 m/s, k sigma, 3 rms) for 7 s, not during quick convergence
  (slow bias); rms: the flight's healthy residual RMS around its baseline (gusts)
* ``glr``: ramp GLR on r normalised by sqrt(sigma^2 + noise^2) (incipient: blockage,
  leak, icing), see glr.py; noise: the configured floor, the healthy residual RMS, or
  its long-run (autocorrelation-inflated) sigma, whichever is largest
  (pitot_kernel._lr_sigma_nb)
* ``lift``: the pitot low against both the synthetic and the lift-implied airspeed
  (lift.py): gusts move pitot and lift together, so a smaller drop is believed
* ``dead``: the raw reading near zero (<= 4 m/s) while the synthetic and the
  lift-implied airspeed both exceed it by the ``high`` threshold: one sample suffices
  (config.DeadSection)
* ``cusum``: two-sided CUSUM on r minus its long-term baseline (slow drift)
* ``drift``: r's slow level against its level 30 s before, in units of its healthy
  wander then (slow drift either way, where the CUSUM learns the drift as noise), drift.py
* ``stuck``: identical readings for 2 s (PX4's check), ``missing``: no data for 1 s

A verdict needs: the filter running long enough and converged (sigma below
``max_sigma_mps``), an airspeed where a pitot means something, flow angles inside
+-25 deg, and no active sensor fault that degrades the estimate. A detected fault
latches until the residual has been healthy for ``recovery_s``.

``sample``'s numeric core is one call of pitot_kernel.py on the monitor's state in one
array: compiled by numba where it can run, the same functions as plain Python where
it cannot. The views of pitot_compiled.py give its readings (``res``, ``cusum``,
``lift``, ``glr``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from synthair_companion.compiled import HAVE_NUMBA
from synthair_companion.monitors import pitot_compiled as PC
from synthair_companion.monitors import pitot_kernel as K
from synthair_companion.monitors.config import PitotSection
from synthair_companion.monitors.drift import (
    S_HAVE_SINCE,
    S_LATCHED,
    drift_config,
    drift_detail,
    drift_state,
)
from synthair_companion.monitors.events import Event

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
        cf = self._config = PC.kernel_config(cfg, DEV_RMS_TAU_S, DEV_RMS_WARMUP_S,
                                             LIFT_BASELINE_TAU_S, LIFT_HOLD_S, LR_TAU_S)
        st = self._state = PC.initial_state()
        self._buf = np.empty((3, PC.GLR_COLUMNS))
        # the drift criterion's state and configuration (drift.py)
        self._drift = drift_state()
        self._drift_cfg = drift_config(cfg.drift)
        if not HAVE_NUMBA:  # plain Python indexes a list twice as fast as an array
            self._state = st = st.tolist()
            self._config = cf = cf.tolist()
            self._drift, self._drift_cfg = self._drift.tolist(), self._drift_cfg.tolist()
        #: the readings of the residual, the CUSUM, the lift reference and the GLR
        self.res = PC.ResidualView(st, cf)
        self.cusum = PC.CusumView(st)
        self.lift = PC.LiftView(st, cf)
        self.glr = PC.GlrView(st)
        self.faulty = False
        self.criterion = ""
        self.detected_at: float | None = None
        self.residual_mps: float | None = None
        self.suspended_reason: str | None = "no estimate yet"
        self._last_sample_t: float | None = None
        self._rx = 0.0
        self.detections = 0
        #: run the kernel as plain Python even where numba compiles it (what runs
        #: without numba; tests/acceptance/test_compiled_paths.py compares the two)
        self.plain = False

    # -----------------------------------------------------------------------------
    def sample(self, t_s: float, pitot_tas: float, syn: SyntheticView | None,
               rx_s: float | None = None) -> list[Event]:
        """``t_s``: the sample's time (dynamics); ``rx_s``: its record/arrival time, which
        stamps the events (the time base of the ``process`` rows). The events are built
        here, when the kernel says one fired."""
        self._rx = rx_s if rx_s is not None else t_s
        self._last_sample_t = t_s
        st = self._state
        kernel = K.plain_sample_kernel if self.plain else K.sample_kernel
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
        # all float64: the kernel's one compiled signature (an int would compile another)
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

    @property
    def lift_score_sigma(self) -> float | None:
        """The lift test's joint score at the last sample in units of the healthy RMS
        (``k_sigma`` times its score, so the test fires at ``k_sigma``; where a
        threshold sits on its ``min_mps`` floor this reads low), or None where the test
        was not offered. For ``synthair thresholds``."""
        st = self._state
        k = self.cfg.lift.k_sigma
        return float(st[K.M_LIFT_C]) * k if st[K.M_LIFT_OFFERED] != 0.0 else None

    def _sigma_reason(self, syn: SyntheticView) -> str:
        return f"synthetic sigma {syn.sigma_mps:.1f} m/s above {self.cfg.max_sigma_mps:.1f}"

    def _detect(self, t_s: float, criterion: str, detail: dict) -> Event:
        self.faulty = True
        self.criterion = criterion
        self.detected_at = t_s
        self.detections += 1
        PC.detect_state(self._state, self.res.value - (self.cusum.baseline or 0.0))
        detail["t_sample_s"] = t_s
        return Event(self._rx, "pitot_fault", "detected", criterion, detail)

    def _clear(self, t_s: float, detail: dict) -> Event:
        self.faulty = False
        crit = self.criterion
        self.criterion = ""
        PC.clear_state(self._state)
        self._drift[S_HAVE_SINCE] = self._drift[S_LATCHED] = 0.0
        detail = dict(detail, fault_duration_s=t_s - (self.detected_at or t_s),
                      healthy_for_s=self.cfg.recovery_s, was=crit)
        detail["t_sample_s"] = t_s
        return Event(self._rx, "pitot_fault", "cleared", "recovered", detail)
