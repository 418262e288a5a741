"""Pitot monitor: the pitot true airspeed against the synthetic one (paper VI.A).

Residual r = V_pitot - V_synthetic [m/s], low-passed (2nd-order Butterworth, 5 Hz).
Criteria, each with a persistence time (defaults from Table 3 / vsqp_model.md):

* ``high``: |r| >= max(5.5 m/s, k sigma, 5 rms) for 0.25 s      (abrupt faults)
* ``derivative``: |dr/dt| >= 25 m/s^2 for 0.12 s               (abrupt faults, fastest)
* ``low``: |r| >= max(3 m/s, k sigma, 3 rms) for 7 s, not during quick convergence
  (slow bias); rms: the flight's healthy residual RMS around its baseline (gusts)
* ``glr``: ramp GLR on r normalised by sqrt(sigma^2 + noise^2) (incipient: blockage,
  leak, icing), see glr.py; noise: the residual's long-run (autocorrelation-inflated)
  sigma; before that is known, and on an estimate with transients it does not hold (a
  force model, a hover), the largest of it, the configured floor and the healthy
  residual RMS (residual.glr_sigma)
* ``lift``: the pitot low against both the synthetic and the lift-implied airspeed
  (lift.py): gusts move pitot and lift together, so a smaller drop is believed; a
  suspect at ``k_sigma``, failed at ``failed_k_sigma``
* ``dead``: the raw reading near zero (<= 4 m/s) while the synthetic and the
  lift-implied airspeed both exceed it by the ``high`` threshold: one sample suffices
  (config.DeadSection)
* ``jump``: any reading that both references put 1.25 high thresholds away on the
  same side, on one sample (a pitot blocked above zero)
* ``cusum``: CUSUM on r minus its long-term baseline (slow drift), a suspect only
* ``drift``: r's slow level against its level 30 s before, in units of its healthy
  wander then (slow drift either way, where the CUSUM learns the drift as noise), drift.py:
  a suspect at its threshold, failed at ``failed_gain`` times it
* ``stuck``: identical readings for 2 s (PX4's check), ``missing``: no data for 1 s

Two stages (design.md ``stage``): a ``suspect`` (the lower levels of the lift test and
of ``drift``, the CUSUM: the tests whose healthy alarms come by the hour) warns and
changes nothing; every other criterion, or those two tests' higher levels, makes it
``failed``, the confirmed fault with its action. Both latch and clear alike; while a
suspect is latched the failed criteria keep judging.

A verdict needs: the filter running long enough and converged (sigma below
``max_sigma_mps``), an airspeed where a pitot means something, flow angles inside
+-25 deg, and no active sensor fault that degrades the estimate. A detected fault
latches until the residual has been healthy for ``recovery_s``.

``sample``'s numeric core is one call of ``pitot_sample.sample``, which runs the
criterion units (each a module with its own configuration and state array) in one
documented order: compiled by numba where it can run, the same functions as plain
Python where it cannot. The units' views give its readings (``res``, ``cusum``,
``lift``, ``glr``).
"""

from __future__ import annotations

from typing import NamedTuple

from synthair_companion.compiled import HAVE_COMPILED
from synthair_companion.monitors import cusum as CUSUM
from synthair_companion.monitors import drift as DRIFT
from synthair_companion.monitors import glr as GLR
from synthair_companion.monitors import lift as LIFT
from synthair_companion.monitors import limits as LIM
from synthair_companion.monitors import pitot_sample as PS
from synthair_companion.monitors import recovery as REC
from synthair_companion.monitors.config import PitotSection
from synthair_companion.monitors.criteria import held_block
from synthair_companion.monitors.events import FAILED, SUSPECT, Event
from synthair_companion.monitors.residual import ResidualView

NO_ESTIMATE = "no synthetic estimate"
NOT_JUDGEABLE = "estimate not converged or degraded by a sensor fault"
TOO_SLOW = "airspeed too low for a pitot verdict"
FLOW_ANGLE = "flow angle outside the pitot's range"
ON_GROUND = "on or near the ground"
HOVER_BLIND = "hovering: the kinematic estimate cannot see the air"
#: the kernel's reason codes (the sigma's is formatted: ``_sigma_reason``)
_REASONS = {PS.NO_REASON: None, PS.NO_ESTIMATE: NO_ESTIMATE, PS.NOT_JUDGEABLE: NOT_JUDGEABLE,
            PS.TOO_SLOW: TOO_SLOW, PS.FLOW_ANGLE: FLOW_ANGLE, PS.ON_GROUND: ON_GROUND,
            PS.HOVER_BLIND: HOVER_BLIND}
#: the kernel's event codes: the criterion that fired
_CRITERIA = {PS.EV_DEAD: "dead", PS.EV_JUMP: "jump", PS.EV_DERIVATIVE: "derivative",
             PS.EV_HIGH: "high", PS.EV_LIFT: "lift", PS.EV_GLR: "glr", PS.EV_LOW: "low",
             PS.EV_CUSUM: "cusum", PS.EV_STUCK: "stuck", PS.EV_DRIFT: "drift"}

class SyntheticView(NamedTuple):
    """What the pitot monitor needs from the latest estimate (a named tuple: one is made
    for every pitot sample, and it is cheaper to build than a frozen dataclass)."""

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
    #: the vehicle on or near the ground (core/takeoff.py ``near_ground``): no verdict
    near_ground: bool = False
    #: the estimate cannot see the air here (runner: the kinematic estimator while the
    #: hover rotors turn, so the wind it holds is the one learnt before): no verdict
    hover_blind: bool = False
    #: the sigma the failed stage's criteria read [m/s]: ``sigma_mps`` with what the
    #: estimate leaves unmodelled considered (runner: the kinematic estimator's gusts);
    #: None: ``sigma_mps``
    failed_sigma_mps: float | None = None
    #: the GLR keeps its noise floor (residual.glr_sigma): the estimate has transients
    #: that the residual's long-run sigma does not hold (runner)
    glr_floor: bool = False


class PitotMonitor:
    def __init__(self, cfg: PitotSection):
        self.cfg = cfg
        states, configs = PS.pitot_arrays(cfg)
        if not HAVE_COMPILED:  # plain Python indexes a list twice as fast as an array
            states = tuple(x.tolist() for x in states)
            configs = tuple(x.tolist() for x in configs)
        self._states, self._configs = states, configs
        self._buf = GLR.glr_window_array(not HAVE_COMPILED)
        (_, self._residual, self._limits, self._glr, self._cusum, self._lift, self._drift,
         self._recovery) = states
        #: the readings of the residual, the CUSUM, the lift reference and the GLR
        self.res = ResidualView(self._residual, configs[1])
        self.cusum = CUSUM.CusumView(self._cusum)
        self.lift = LIFT.LiftView(self._lift, configs[5])
        self.glr = GLR.GlrView(self._glr)
        #: failed (the action) / suspect (a warning only): at most one is True
        self.faulty = False
        self.suspect = False
        self.suspect_since: float | None = None
        self.criterion = ""
        self.detected_at: float | None = None
        self.residual_mps: float | None = None
        self.suspended_reason: str | None = "no estimate yet"
        self._last_sample_t: float | None = None
        self._rx = 0.0
        self.detections = 0  # failed
        #: run the units as plain Python even where numba compiles them (what runs
        #: without numba; tests/acceptance/test_compiled_paths.py compares the two)
        self.plain = False

    # -----------------------------------------------------------------------------
    def sample(self, t_s: float, pitot_tas: float, syn: SyntheticView | None,
               rx_s: float | None = None) -> list[Event]:
        """``t_s``: the sample's time (dynamics); ``rx_s``: its record/arrival time, which
        stamps the events (the time base of the ``process`` rows). The events are built
        here, when ``pitot_sample.sample`` says one fired."""
        self._rx = rx_s if rx_s is not None else t_s
        self._last_sample_t = t_s
        kernel = PS.sample if self.plain else PS.sample_kernel
        if syn is None:
            args = (t_s, pitot_tas, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                    0.0, 0.0, 0.0, 0.0, 0.0)
        else:
            fz, hover = syn.fz_mps2, syn.hover_rpm
            sigma_f = syn.sigma_mps if syn.failed_sigma_mps is None else syn.failed_sigma_mps
            args = (t_s, pitot_tas, 1.0, syn.airspeed_mps, syn.sigma_mps, sigma_f,
                    syn.alpha_deg,
                    syn.beta_deg, 1.0 if syn.converging else 0.0,
                    1.0 if syn.judgeable else 0.0, 0.0 if fz is None else fz,
                    0.0 if fz is None else 1.0, 0.0 if hover is None else hover,
                    0.0 if hover is None else 1.0, syn.course_span_deg,
                    1.0 if syn.near_ground else 0.0, 1.0 if syn.hover_blind else 0.0,
                    1.0 if syn.glr_floor else 0.0)
            self.residual_mps = pitot_tas - syn.airspeed_mps
        # all float64: the kernel's one compiled signature (an int would compile another)
        args = tuple(float(a) for a in args)
        code = kernel(self._states, self._configs, self._buf, *args)
        if code == PS.NEED_ROOM:
            self._buf = GLR.make_room(self._glr, self._buf)
            code = kernel(self._states, self._configs, self._buf, *args)
        if PS.bad_cutoff(self._states):
            raise ValueError("pitot monitor: a low-pass cutoff that the sample rate "
                             "cannot have (butter2_coefficients)")
        reason = code & PS.REASON_MASK
        self.suspended_reason = (_REASONS[reason] if reason != PS.SIGMA_HIGH
                                 else self._sigma_reason(syn))
        event = code >> PS.EVENT_SHIFT
        if not event:
            return []
        stage = FAILED if code & PS.FAILED_BIT else SUSPECT
        detail = self._detail(self.res.value, self.res.derivative,
                              LIM.rate_threshold(self._limits), pitot_tas, syn)
        if event == PS.EV_CLEARED:
            return [self._clear(t_s, detail)]
        held = 0.0
        ks = self._limits
        if event == PS.EV_DEAD:
            detail.update(LIM.dead_detail(ks, self._lift[LIFT.S_VLIFT]))
        elif event == PS.EV_JUMP:
            detail.update(LIM.jump_detail(ks, self._configs[2], self._lift[LIFT.S_VLIFT]))
        elif event == PS.EV_DERIVATIVE:
            held = held_block(ks, LIM.P_DER)
        elif event == PS.EV_HIGH:
            held = held_block(ks, LIM.P_HIGH)
        elif event == PS.EV_LIFT:
            detail.update(LIFT.lift_detail(self._lift))
            held = LIFT.lift_held(self._lift, stage == FAILED)
        elif event == PS.EV_GLR:
            detail.update(GLR.glr_detail(self._glr))
            held = GLR.glr_held(self._glr)
        elif event == PS.EV_DRIFT:
            detail.update(DRIFT.drift_detail(self._drift))
            held = DRIFT.drift_latch(self._drift)
        elif event == PS.EV_LOW:
            held = held_block(ks, LIM.P_LOW)
        elif event == PS.EV_CUSUM:
            detail.update(CUSUM.cusum_detail(self._cusum))
        elif event == PS.EV_STUCK:
            held = held_block(ks, LIM.P_STUCK)
        detail["held_s"] = float(held)
        return [self._detect(t_s, _CRITERIA[event], detail, stage)]

    @staticmethod
    def _detail(rf: float, drf: float, z_der: float, pitot_tas: float,
                syn: SyntheticView) -> dict:
        """What every pitot event reports (built only when an event is made)."""
        d = {
            "residual_mps": rf, "residual_rate_mps2": drf, "rate_threshold_mps2": z_der,
            "pitot_mps": pitot_tas,
            "synthetic_mps": syn.airspeed_mps, "synthetic_sigma_mps": syn.sigma_mps,
        }
        if syn.failed_sigma_mps is not None:
            d["failed_sigma_mps"] = syn.failed_sigma_mps
        return d

    def check_timeout(self, t_s: float, flying: bool) -> list[Event]:
        """Called every filter step: a pitot that stopped reporting is a fault."""
        if self._last_sample_t is None or not flying:
            return []
        silent = t_s - self._last_sample_t
        if silent >= self.cfg.timeout_s and not self.faulty:  # a suspect escalates
            self._rx = self._rx + silent
            return [self._detect(t_s, "missing", {"silent_s": silent})]
        return []

    @property
    def lift_score_sigma(self) -> float | None:
        """The lift test's joint score at the last sample in units of the healthy RMS
        (``k_sigma`` times its score, so the test fires at ``k_sigma``; where a
        threshold sits on its ``min_mps`` floor this reads low), or None where the test
        was not offered. For ``synthair thresholds``."""
        score = LIFT.lift_score(self._lift)
        return score * self.cfg.lift.k_sigma if score is not None else None

    def _sigma_reason(self, syn: SyntheticView) -> str:
        return f"synthetic sigma {syn.sigma_mps:.1f} m/s above {self.cfg.max_sigma_mps:.1f}"

    def _detect(self, t_s: float, criterion: str, detail: dict,
                stage: str = FAILED) -> Event:
        if stage == FAILED:
            self.faulty, self.suspect = True, False
            self.detections += 1
        else:
            self.suspect = True
        if self.suspect_since is not None:  # a suspect confirmed
            detail["suspect_for_s"] = t_s - self.suspect_since
        self.suspect_since = t_s if self.suspect else None
        self.criterion = criterion
        self.detected_at = t_s
        REC.recovery_detect(self._recovery, self.res.value - (self.cusum.baseline or 0.0),
                            stage == SUSPECT)
        detail["t_sample_s"] = t_s
        return Event(self._rx, "pitot_fault", "detected", criterion, detail, stage)

    def _clear(self, t_s: float, detail: dict) -> Event:
        stage = FAILED if self.faulty else SUSPECT
        self.faulty = self.suspect = False
        self.suspect_since = None
        crit = self.criterion
        self.criterion = ""
        # the criteria and the GLR start afresh, the CUSUM's sums restart (its baseline
        # is kept)
        REC.recovery_clear(self._recovery)
        LIM.limits_interrupt(self._limits, True)
        LIFT.lift_interrupt(self._lift)
        GLR.glr_reset(self._glr)
        CUSUM.cusum_restart(self._cusum)
        DRIFT.drift_release(self._drift)
        detail = dict(detail, fault_duration_s=t_s - (self.detected_at or t_s),
                      healthy_for_s=self.cfg.recovery_s, was=crit)
        detail["t_sample_s"] = t_s
        return Event(self._rx, "pitot_fault", "cleared", "recovered", detail, stage)
