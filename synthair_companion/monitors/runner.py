"""The monitored pipeline: the estimator pipeline plus every monitor, with fault
isolation (paper Table 4), measurement exclusion and recovery.

On a detected sensor fault the disturbed measurements are excluded from the update
(their innovation covariance is still reported, inflated) and, when the sensor is
healthy again for its recovery period, re-admitted with the state covariance
inflated so the filter accepts them. While a fault that degrades the synthetic
estimate is active (and for a settle period after it), pitot verdicts are suspended
so the pitot is not blamed for another sensor's fault; before any is detected, the
vote of pitot, estimate and held-wind reference (``model_vote``) withholds the pitot
verdict while it sides with the pitot, and names the input. Whether the IMU explains the
GNSS fixes (their re-admission, the Table 4 isolation of a GNSS alarm) is
``gnss_isolation``.
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.core import samples as S
from synthair_companion.core.ekf import GRAVITY_MPS2
from synthair_companion.core.frames import dcm_body_to_ned
from synthair_companion.core.pipeline import Pipeline, StepResult, plausible, substituted_inputs
from synthair_companion.core.synchroniser import StepInputs
from synthair_companion.models.force_model import ModelInputs
from synthair_companion.monitors.config import MonitorsSection
from synthair_companion.monitors.criteria import Persistence
from synthair_companion.monitors.events import KINDS, SUSPECT, Event
from synthair_companion.monitors.gnss_isolation import GnssIsolation
from synthair_companion.monitors.imu_gnss import ImuGnssConsistency
from synthair_companion.monitors.model_vote import ModelVote
from synthair_companion.monitors.pitot import PitotMonitor, SyntheticView
from synthair_companion.monitors.sensors import AxisMonitor, GnssMonitor
from synthair_companion.monitors.substitute import HOVER, PUSHER, SKEW, CommandFits
from synthair_companion.settings.profile import Profile

_AXES = ("accel_x", "accel_y", "accel_z")
#: the specific-force axes each model input drives (paper Table 4): pusher RPM a_x,
#: hover RPM a_y and a_z, skew all three
_DRIVES = ((0,), (1, 2), (0, 1, 2))
#: Time constant of the sideslip innovation's mean square [s] (_reference_sigma):
#: a minute holds several gust lengths (L / V about 10 s) and follows the turbulence
#: of a flight as it changes.
GUST_TAU_S = 60.0
_GNSS = ("gnss_n", "gnss_e", "gnss_d")
#: an RPM that fell below idle this long before the last agreement of pitot and
#: estimate still counts as fallen since [s]
_RPM_FELL_S = 2.0
#: hover rotors below this fraction of their idle are stopped
_HOVER_STOPPED_FRACTION = 0.1
#: hover rotors that read stopped while the vehicle hovers: the specific force still
#: carries the weight (f_z at most -_HOVER_LIFT_G g, low speed) this long [s]
_HOVER_LIFT_S = 0.5
_HOVER_LIFT_G = 0.7
#: a spinning pusher whose RPM reads the same value this long is frozen [s] (ESC
#: telemetry of a turning motor changes every sample; PX4's frozen-sensor check on the
#: pitot holds 2 s, PitotSection.stuck_time_s)
_RPM_FROZEN_S = 2.0


def _hover_stopped(inp, model) -> bool:
    """No hover rotor turns (or the model has none): the pusher is the only propulsion."""
    hover = model.hover
    return (hover is None or inp.hover_rpm is None
            or inp.hover_rpm < _HOVER_STOPPED_FRACTION * hover.min_rpm)


class MonitoredPipeline:
    """Drop-in for Pipeline (``feed`` / ``sync`` / ``last_result``) that also monitors."""

    def __init__(self, profile: Profile, estimator: str | None = None,
                 cfg: MonitorsSection | None = None):
        self.pipeline = Pipeline(profile, estimator)
        self.cfg = cfg or MonitorsSection()
        self.pitot = PitotMonitor(self.cfg.pitot)
        self.gnss = GnssMonitor(self.cfg.gnss)
        self.axes = [AxisMonitor(self.cfg.accel, i) for i in range(3)]
        self.state: dict[str, int] = {k: 0 for k in KINDS}
        self.criteria: dict[str, str] = {}
        self.events: list[Event] = []
        self.all_events = 0
        self._pending: list[Event] = []
        self._degraded_until = -math.inf
        self._gnss_consistent = Persistence(self.cfg.gnss.recovery_s)
        #: the fixes against the IMU (re-admission, Table 4 isolation)
        self.gnss_isolation = GnssIsolation(self.cfg.gnss)
        self._axis_fault_kind: dict[int, str] = {}
        #: each accelerometer axis against the GNSS, and the axes it named
        self.imu_gnss = ImuGnssConsistency(self.cfg.accel.gnss)
        self._imu_axes: set[int] = set()
        #: each axis' last reading and since when it has read it [s]
        self._accel_value = [math.nan] * 3
        self._accel_same_since = [math.inf] * 3
        self._accel_same_n = [0, 0, 0]
        #: filter steps (accelerometer samples) since the last fix
        self._imu_steps = 0
        self._rx_shift: float | None = None
        self._last_fix_t: float | None = None
        #: the latest fix the steps have seen, and the step time since [s] (GNSS loss)
        self._fix_seen_t: float | None = None
        self._no_fix_s = 0.0
        #: the mean square of the sideslip innovation [m^2/s^2] and the time it has
        #: learnt [s] (_reference_sigma)
        self._gust_ms = 0.0
        self._gust_n = 0.0
        #: pitot, estimate and held-wind reference: pitot or model input
        self.vote = ModelVote(self.cfg.model_vote)
        #: per input, the squared specific-force residuals with its reading and with
        #: its command while it reads off its command (_explain)
        self._explained = [[0.0, 0.0] for _ in range(3)]
        #: each model input fitted on its command: a failed one's stand-in
        self.fits = CommandFits(self.cfg.substitute, profile.inputs,
                                profile.model if self.pipeline.model is not None else None,
                                self.cfg.accel.recovery_s,
                                self.cfg.skew.recovery_s)
        #: the RPM input that failed ("pusher_rpm") and its recovery
        self._rpm_fault: str | None = None
        self._rpm_ok = Persistence(self.cfg.accel.recovery_s)
        self._skew_range_fault = False
        #: the last step time the pusher RPM read at or above idle, and the hover RPM
        #: above stopped
        self._pusher_on_t = -math.inf
        self._hover_on_t = -math.inf
        #: the last pitot sample time the hover rotors turned (``_glr_floor``)
        self._hovered_t = -math.inf
        #: the hover RPM reads stopped while something still carries the weight
        self._hover_lift = Persistence(_HOVER_LIFT_S)
        #: the last pitot reading [m/s], and the front's near_ground with it; the last
        #: plausible fix (the synchroniser's last_velocity). The monitors keep their own:
        #: the front may run in another process (offline/parallel.py), where
        #: ``pipeline.sync`` is never fed.
        self._pitot_mps: float | None = None
        self._near_ground = False
        self._last_vel: S.VelocitySample | None = None
        #: the pusher RPM's last value and since when it has read it [s]
        self._pusher_value: float | None = None
        self._pusher_same_since = math.inf
        #: model rows re-admitted: the axes are not judged until then (the state is
        #: the kinematic estimate's and the first innovations are its transient)
        self._axes_settle_until = -math.inf
        #: the x axis was not judged (the filter's first seconds): its low-pass restarts
        self._x_paused = False
        self._lateral_paused = True
        self._skew_bad = Persistence(0.5)
        self._skew_ok = Persistence(self.cfg.skew.recovery_s)
        #: GNSS innovation alarms withheld because the IMU vouched for the GNSS while
        #: the force model had just jolted the estimate (health counter)
        self.gnss_alarms_withheld = 0

    # -- Pipeline interface -------------------------------------------------------
    @property
    def sync(self):
        return self.pipeline.sync

    @property
    def last_result(self) -> StepResult | None:
        return self.pipeline.last_result

    @property
    def profile(self) -> Profile:
        return self.pipeline.profile

    @property
    def estimator(self) -> str:
        return self.pipeline.estimator

    def pop_events(self) -> list[Event]:
        ev, self._pending = self._pending, []
        return ev

    def feed(self, s: S.Sample) -> StepResult | None:
        if not self.cfg.enabled:
            return self.pipeline.feed(s)
        if not plausible(s):
            self.pipeline.counters.rejected_samples += 1
            return None
        t = type(s)
        if t is S.VelocitySample or (t is not S.ImuSample and isinstance(s, S.VelocitySample)):
            self._velocity(s)
        res = self.pipeline.feed_plausible(s)
        if t is S.PitotSample or (t is not S.ImuSample and isinstance(s, S.PitotSample)):
            self._pitot_sample(s, self.pipeline.front.takeoff.near_ground)
        if res is not None:
            self._step(res)
        return res

    # -- the filter side of feed, for a front run elsewhere (offline/parallel.py) -------
    # The pipeline's front (plausibility, synchroniser, takeoff) reads nothing of the
    # filter or the monitors, so the offline edge may run it in another process and
    # replay here, in order, what ``feed`` does on this side for each sample.
    def step(self, inputs: StepInputs, in_air: bool,
             last_velocity: S.VelocitySample | None) -> StepResult | None:
        """``feed`` of an IMU sample whose front produced ``inputs``."""
        res = self.pipeline.step(inputs, in_air, last_velocity)
        if res is not None and self.cfg.enabled:
            self._step(res)
        return res

    def velocity_seen(self, s: S.VelocitySample) -> None:
        """``feed``'s monitor side of a plausible velocity sample."""
        if self.cfg.enabled:
            self._velocity(s)

    def pitot_seen(self, s: S.PitotSample, near_ground: bool = False) -> None:
        """``feed``'s monitor side of a plausible pitot sample; ``near_ground`` the
        front's takeoff detector's, after the sample (``TakeoffDetector.near_ground``)."""
        if self.cfg.enabled:
            self._pitot_sample(s, near_ground)

    # -- events -------------------------------------------------------------------
    def _emit(self, ev: Event) -> None:
        """Sensor events carry step times on the sample clock: restamp them on the
        record/arrival time base of the step that produced them (pitot events come
        stamped already)."""
        if self._rx_shift is not None and ev.kind != "pitot_fault":
            ev = Event(ev.t_s + self._rx_shift, ev.kind, ev.state, ev.criterion,
                       dict(ev.detail, t_sample_s=ev.t_s), ev.stage)
        if ev.stage != SUSPECT:  # a suspect warns: the fault state and its actions stay
            self.state[ev.kind] = 1 if ev.state == "detected" else 0
            if ev.state == "detected":
                self.criteria[ev.kind] = ev.criterion
            else:
                self.criteria.pop(ev.kind, None)
        self._pending.append(ev)
        self.events.append(ev)
        self.all_events += 1

    def _degrading_fault(self) -> bool:
        st = self.state
        return bool(st["gnss_fault"] or st["accel_fault"] or st["rpm_fault"]
                    or st["skew_fault"])

    # -- pitot -------------------------------------------------------------------
    def _pitot_sample(self, s: S.PitotSample, near_ground: bool) -> None:
        res = self.pipeline.last_result
        self._pitot_mps, self._near_ground = s.tas_mps, near_ground
        syn = None
        if res is not None and self.pipeline.running:
            running_for = res.t_s - (self.pipeline.started_t_s or res.t_s)
            judgeable = (
                running_for >= self.cfg.min_filter_time_s
                and res.excited
                and not self._degrading_fault()
                and s.t_s >= self._degraded_until
            )
            inp = res.inputs
            if self.cfg.model_vote.enabled and self.pipeline.model is not None:
                vel = self._last_vel
                w, g = res.wind_ned_mps, res.gust_ned_mps
                if len(g) >= 2:
                    w = (w[0] + g[0], w[1] + g[1], w[2])
                suspect = (self._suspect_input(inp, self.pipeline.model)
                           if inp is not None else None)
                confirmed = self.vote.update(
                    s.t_s, s.tas_mps, res.airspeed_mps, w,
                    vel.vel_ned_mps if vel is not None else None,
                    judgeable and not near_ground and not self.state["pitot_fault"],
                    self._model_quiet(), suspect is not None)
                if self.vote.leaning:
                    judgeable = False  # the model, not the pitot, looks wrong
                if confirmed:
                    self._isolate_model(s, res, suspect)
            hovering = self._hovering(inp)
            if hovering:
                self._hovered_t = s.t_s
            syn = SyntheticView(res.airspeed_mps, res.airspeed_sigma_mps, res.alpha_deg,
                                res.beta_deg, res.converging, judgeable,
                                inp.accel[2] if inp is not None else None,
                                inp.hover_rpm if inp is not None else None,
                                # drift compares wing-borne levels only: hover and
                                # transition move the residual's level by the model's
                                # error there, not by the pitot's
                                0.0 if hovering else res.course_change_deg,
                                near_ground,
                                hover_blind=hovering and self.pipeline.model is None,
                                failed_sigma_mps=self._reference_sigma(res),
                                glr_floor=self._glr_floor(s.t_s))
        for ev in self.pitot.sample(s.t_s, s.tas_mps, syn, s.rx_s):
            self._emit(ev)

    def _glr_floor(self, t_s: float) -> bool:
        """The GLR keeps its noise floor (residual.glr_sigma): the force-model estimate's
        transients are not in the residual's long-run sigma (the hover rotors spinning up
        for the back transition step it 2-3 m/s off a healthy pitot within 0.7 s; a
        2 m/s^2 accelerometer bias walks it for the 1.8 s before the axis is named), nor
        are a hover's (the rotors turned within the GLR's window)."""
        return (self.pipeline.model is not None
                or t_s - self._hovered_t < self.cfg.pitot.glr.window_s)

    def _model_quiet(self) -> bool:
        """No judged model axis' filtered innovation is above half its threshold."""
        cfg = self.cfg.accel
        return all(not cfg.axes[i] or abs(ax.value) < 0.5 * ax.high.threshold
                   for i, ax in enumerate(self.axes))

    def _isolate_model(self, s: S.PitotSample, res: StepResult, name: str | None) -> None:
        """The vote found the model wrong while input ``name`` was suspect
        (``_suspect_input``): the input is named, its fault raised and the model rows
        excluded."""
        inp = res.inputs
        if self._degrading_fault() or inp is None or name is None:
            return
        detail = {"pitot_mps": s.tas_mps, "synthetic_mps": res.airspeed_mps,
                  "reference_mps": self.vote.reference_mps}
        if name == "skew":
            if self._axis_fault_kind.get(2) is None:
                self._skew_detect(res.t_s, "model_vote", math.degrees(inp.skew_rad), detail)
        elif name is not None:
            self._rpm_detect(res.t_s, name, "model_vote", detail)

    def _suspect_input(self, inp, model) -> str | None:
        """The model input the vote is asked about: "pusher_rpm" for a pusher RPM that
        fell below idle since the last agreement (``_failed_pusher``), "hover_rpm" for
        hover rotors that stopped since then with the pusher below idle
        (``_failed_hover``), or "skew" for a
        skew in the hover position (below SkewSection.hover_max_deg) while wing-borne
        (``_wing_borne``): nothing would carry the vehicle; or any of them reading off
        its command for SubstituteSection.suspect_s (``CommandFits.holding``)."""
        if (self._failed_pusher(inp, model, pusher_since=self.vote.agreed_t - _RPM_FELL_S)
                or self._frozen_pusher(inp, model) or self.fits.holding(PUSHER)):
            return "pusher_rpm"
        if self.fits.holding(HOVER):
            return "hover_rpm"
        if self.fits.holding(SKEW):
            return "skew"
        if self._failed_hover(inp, model, hover_since=self.vote.agreed_t - _RPM_FELL_S):
            return "hover_rpm"
        if (model.wing is not None and self.pipeline.has_skew_input
                and inp.skew_rad is not None and self._wing_borne(inp, model)
                and math.degrees(inp.skew_rad) < self.cfg.skew.hover_max_deg):
            return "skew"
        return None

    def _failed_pusher(self, inp, model, pusher_since: float = -math.inf) -> bool:
        """The pusher RPM reads below idle where the vehicle flies on it (Table 4: it
        drives a_x): the hover rotors are stopped, so it is the only propulsion, and
        it ran at or after ``pusher_since`` (a pusher stopped in hover, or cut for
        the transition back, is not a fault)."""
        prop = model.propeller
        return (prop is not None and inp.pusher_rpm is not None
                and inp.pusher_rpm < prop.min_rpm and _hover_stopped(inp, model)
                and self._pusher_on_t >= pusher_since)

    def _failed_hover(self, inp, model, hover_since: float = -math.inf) -> bool:
        """The hover RPM reads stopped with the pusher below idle (Table 4: it drives
        a_y, a_z), and the hover rotors turned at or after ``hover_since``: nothing
        reads as propelling the vehicle, which only a glide explains."""
        prop = model.propeller
        return (model.hover is not None and inp.hover_rpm is not None
                and _hover_stopped(inp, model)
                and (prop is None or inp.pusher_rpm is None or inp.pusher_rpm < prop.min_rpm)
                and self._hover_on_t >= hover_since)

    def _hover_carrying(self, res: StepResult) -> None:
        """Hover rotors that read stopped while the vehicle hovers: a glide needs the
        wing's airspeed, and stopped rotors at a low airspeed are a free fall (f_z near
        0). The specific force still carrying the weight (f_z <= -0.7 g) at a pitot
        airspeed below the wing-borne one (ModelVoteSection.min_airspeed_mps), held
        _HOVER_LIFT_S, names the hover RPM: the rotors turn. (Faster, the vote decides.)"""
        inp, model = res.inputs, self.pipeline.model
        if (self._rpm_fault is not None or inp is None or model is None
                or self._pitot_mps is None or self._near_ground):  # the ground carries it
            self._hover_lift.update(res.t_s, False)
            return
        carrying = (self._failed_hover(inp, model, hover_since=self.vote.agreed_t - _RPM_FELL_S)
                    and inp.accel[2] <= -_HOVER_LIFT_G * GRAVITY_MPS2
                    and self._pitot_mps < self.cfg.model_vote.min_airspeed_mps)
        if self._hover_lift.update(res.t_s, carrying):
            self._rpm_detect(res.t_s, "hover_rpm", "hover_lift", {
                "specific_force_z_mps2": inp.accel[2], "pitot_mps": self._pitot_mps})

    def _frozen_pusher(self, inp, model) -> bool:
        """The pusher RPM, at or above idle with the hover rotors stopped, has read the
        same value for _RPM_FROZEN_S (the step updates ``_pusher_same_since``)."""
        prop = model.propeller
        return (prop is not None and inp.pusher_rpm is not None
                and inp.pusher_rpm >= prop.min_rpm and _hover_stopped(inp, model)
                and inp.t_s - self._pusher_same_since >= _RPM_FROZEN_S)

    def _rpm_detect(self, t_s: float, name: str, criterion: str, detail: dict) -> None:
        """A failed RPM input (``name``: "pusher_rpm" or "hover_rpm"): taken from its
        command fit (``_stand_in``), or without a usable fit every model row excluded
        (without the thrust the force balance is unknown, and the remaining rows do not
        hold the along-track air speed against the gust states, so the estimate is
        kinematic until the input recovers, ``_rpm_recovery``); the wind restarted from
        the one held at the last agreement of pitot and estimate."""
        inp = self.pipeline.last_result.inputs if self.pipeline.last_result else None
        self._rpm_fault = name
        self._rpm_ok.reset()
        stand_in = self._stand_in(PUSHER if name == "pusher_rpm" else HOVER)
        if stand_in is None:
            self.pipeline.exclude.update(_AXES)
        self._restore_wind()
        self._emit(Event(t_s, "rpm_fault", "detected", criterion, {
            "input": name, "pusher_rpm": inp.pusher_rpm if inp else None,
            "hover_rpm": inp.hover_rpm if inp else None, "stand_in": stand_in, **detail}))

    def _skew_detect(self, t_s: float, criterion: str, skew_deg: float,
                     detail: dict) -> None:
        """A failed skew sensor (found by the vote or by its command): taken from its
        command fit, or without a usable one every model row excluded; the wind
        restarted as for an RPM (``_rpm_detect``)."""
        self._axis_fault_kind[2] = "skew_fault"
        stand_in = self._stand_in(SKEW)
        if stand_in is None:
            self.pipeline.exclude.update(_AXES)
        self._restore_wind()
        self._emit(Event(t_s, "skew_fault", "detected", criterion, {
            "input": "skew", "skew_deg": skew_deg, "stand_in": stand_in, **detail}))

    def _stand_in(self, i: int) -> dict | None:
        """Model input ``i`` taken from its command fit from now on (the pipeline's
        ``substitute``), if the fit is usable: its coefficients for the event; None
        (the input's model rows are to be excluded) otherwise."""
        fit = self.fits.usable(i)
        if fit is None:
            return None
        a, b = fit.coefficients
        self.pipeline.substitute[i] = (a, b)
        self.pipeline.ekf.reprime_prefilter()
        self.fits.ok[i].reset()
        return {"from": "command", "a": a, "b": b, "residual_rms": fit.residual_rms}

    def _restore_wind(self) -> None:
        """Restart the wind from the one the vote held while pitot and estimate last
        agreed, if it is fresh: the failed input had dragged it."""
        res = self.pipeline.last_result
        vel = self._last_vel
        if (res is None or vel is None or res.inputs is None or res.inputs.attitude is None
                or not self.vote.fresh(res.t_s) or self.vote.wind_ned_mps is None):
            return
        self.pipeline.ekf.restore_wind(self.vote.wind_ned_mps, vel.vel_ned_mps,
                                       dcm_body_to_ned(*res.inputs.attitude),
                                       self.pipeline.profile.filter.p0_velocity)

    def _held_rows(self) -> set[str]:
        """The model rows a still active innovation fault keeps out."""
        return {nm for k, ax in self._axis_fault_kind.items() for nm in self._disturbed(ax, k)}

    def _rpm_recovery(self, res: StepResult) -> None:
        inp, model = res.inputs, self.pipeline.model
        if inp is None or model is None:
            return
        name = self._rpm_fault
        prop = model.propeller
        pusher_on = (prop is not None and inp.pusher_rpm is not None
                     and inp.pusher_rpm >= prop.min_rpm)
        if name == "hover_rpm":
            # turning again, or stopped where the wing carries the vehicle (pusher on,
            # a wing-borne pitot airspeed)
            ok = not _hover_stopped(inp, model) or (
                pusher_on and self._pitot_mps is not None
                and self._pitot_mps >= self.cfg.model_vote.min_airspeed_mps)
        else:
            ok = pusher_on and not self._frozen_pusher(inp, model)
        i = PUSHER if name == "pusher_rpm" else HOVER
        if i in self.pipeline.substitute:
            # standing in: healthy again when it reads what its command says
            ok = self.fits.agrees(i, inp) and (i == HOVER or not self._frozen_pusher(inp, model))
        if self._rpm_ok.update(res.t_s, ok):
            self._rpm_fault = None
            self.pipeline.substitute.pop(i, None)
            self.pipeline.exclude.difference_update(set(_AXES) - self._held_rows())
            for ax in self.axes:
                ax.reset()
            self._degraded_until = res.t_s + self.cfg.pitot.settle_after_sensor_fault_s
            self._axes_settle_until = self._degraded_until
            self._emit(Event(res.t_s, "rpm_fault", "cleared", "recovered",
                             {"input": name, "healthy_for_s": self.cfg.accel.recovery_s}))

    # -- GNSS ------------------------------------------------------------------------
    def _velocity(self, s: S.VelocitySample) -> None:
        self._last_vel = s
        # Moving: the last trusted fix said so (a hovering vehicle legitimately
        # repeats 0 cm/s).
        iso = self.gnss_isolation
        prev = iso.prev
        moving = prev is not None and math.hypot(*prev.vel_ned_mps[:2]) >= (
            self.cfg.gnss.min_speed_for_frozen_mps)
        if self.state["gnss_fault"] and self.criteria.get("gnss_fault") == "frozen":
            moving = True
        frozen = self.gnss.velocity_sample(s.t_s, s.vel_ned_mps, moving)
        consistent = iso.fix(s, frozen)
        self._imu_gnss(s, prev)
        ok = self._gnss_consistent.update(s.t_s, consistent)
        if frozen and not self.state["gnss_fault"]:
            self._gnss_detect(s.t_s, "frozen", {"velocity_ned_mps": list(s.vel_ned_mps)})
        elif self.state["gnss_fault"] and ok:
            self._gnss_clear(s.t_s, s)

    def _imu_gnss(self, s: S.VelocitySample, prev: S.VelocitySample | None) -> None:
        """Each accelerometer axis against the GNSS (monitors/imu_gnss.py), in the air
        with a trusted GNSS once the filter has run min_filter_time_s: an axis the
        fixes contradict is named (``accel_fault``, criterion ``gnss_consistency``) and
        the filter takes its reading plus the GNSS's d_b,i, refreshed at every fix, in
        place of the raw one; its model row stays (without it the other rows let the
        air speed wander: docs/fault-detection.md). Re-admitted when the raw reading
        agrees with the GNSS again (and moves) for recovery_s."""
        res = self.pipeline.last_result
        mon = self.imu_gnss
        hist = self.gnss_isolation.unexplained
        start = self.pipeline.started_t_s
        if (not self.cfg.accel.gnss.enabled or prev is None or res is None
                or res.inputs is None or res.inputs.attitude is None or start is None
                or res.t_s - start < self.cfg.min_filter_time_s
                or self.state["gnss_fault"] or self._near_ground
                or not hist or hist[-1][0] != s.t_s):
            mon.reset()
            self._imu_steps = 0
            return
        steps, self._imu_steps = self._imu_steps, 0
        failed, healthy = mon.fix(s.t_s, s.t_s - prev.t_s, hist[-1][1:],
                                  self.pipeline.rotation(res.inputs), steps)
        d = mon.body_mps2
        corr = self.pipeline.accel_correction_mps2
        for i in range(3):
            if i in self._imu_axes and d is not None:
                # the failed axis reads d_b,i less than the GNSS says it should
                corr[i] = d[i]
            if failed[i]:
                self._name_axis(i, s.t_s, "gnss_consistency", {
                    "unexplained_mps2": d[i] if d else None, "threshold_mps2": mon.threshold(i)})
            elif healthy[i] and i in self._imu_axes and not self._accel_frozen(i, s.t_s):
                self._imu_axes.discard(i)
                corr[i] = 0.0
                if not self._imu_axes and "accel_fault" not in self._axis_fault_kind.values():
                    self._degraded_until = s.t_s + self.cfg.pitot.settle_after_sensor_fault_s
                    self._emit(Event(s.t_s, "accel_fault", "cleared", "recovered", {
                        "input": _AXES[i], "healthy_for_s": self.cfg.accel.gnss.recovery_s}))

    def _accel_frozen(self, i: int, t_s: float) -> bool:
        """Axis ``i`` has read the same value for frozen_s, on at least min_rate_hz
        samples a second (a coarse, slow telemetry stream repeats its readings)."""
        c = self.cfg.accel.gnss
        same_s = t_s - self._accel_same_since[i]
        return same_s >= c.frozen_s and self._accel_same_n[i] >= c.min_rate_hz * same_s

    def _accel_stuck(self, res: StepResult) -> None:
        """An accelerometer axis that reads the same value for frozen_s in the air is
        named (``accel_fault``, criterion ``frozen``) and corrected through the GNSS as
        a contradicted one is (``_imu_gnss``); it is re-admitted only once it moves."""
        inp = res.inputs
        if inp is None or not self.cfg.accel.gnss.enabled:
            return
        for i in range(3):
            x = inp.accel[i]
            if x != self._accel_value[i]:
                self._accel_value[i], self._accel_same_since[i] = x, inp.t_s
                self._accel_same_n[i] = 0
                continue
            self._accel_same_n[i] += 1
            if self._accel_frozen(i, inp.t_s) and not self._near_ground:
                self._name_axis(i, res.t_s, "frozen", {
                    "reading_mps2": x,
                    "same_for_s": round(inp.t_s - self._accel_same_since[i], 2)})

    def _name_axis(self, i: int, t_s: float, criterion: str, detail: dict) -> None:
        """Axis ``i`` failed (``_imu_gnss``, ``_accel_stuck``), unless already named: its
        event, and the filter takes its reading corrected by the GNSS's d_b,i."""
        if i in self._imu_axes or i in self._axis_fault_kind:
            return
        self._imu_axes.add(i)
        d = self.imu_gnss.body_mps2
        self.pipeline.accel_correction_mps2[i] = d[i] if d is not None else 0.0
        self._emit(Event(t_s, "accel_fault", "detected", criterion,
                         {"input": _AXES[i], **detail}))

    def _gust_learn(self, res: StepResult) -> None:
        """The running mean square of the zero-sideslip innovation, time constant
        GUST_TAU_S (a running mean over its first GUST_TAU_S)."""
        inn = res.innovations.get("sideslip")
        if inn is None or not 0.0 < res.dt_s < 1.0:
            return
        self._gust_n += res.dt_s
        self._gust_ms += res.dt_s / min(self._gust_n, GUST_TAU_S) * (
            inn[0] * inn[0] - self._gust_ms)

    def _reference_sigma(self, res: StepResult) -> float | None:
        """The sigma the pitot's failed stage reads, or None (the estimate's own).

        Without a force model nothing in the filter sees the along-track gust: GNSS and
        the accelerometer agree whatever the air does, and the pitot sees it at once.
        The filter's sigma (0.1-0.2 m/s once the wind is learnt) leaves it out, and in
        moderate turbulence the estimate is 2-5 m/s off a healthy pitot for tens of
        seconds (docs/fault-detection.md). The lateral gust is seen, in the
        zero-sideslip innovation, and Dryden turbulence at low altitude has the same
        sigma along and across the flow (MIL-F-8785C: sigma_u = sigma_v): its running
        RMS is considered as the along-track error the estimate cannot know,
        sigma_f^2 = sigma^2 + E[nu_beta^2]. A consider term: the state and the outputs
        are untouched."""
        if self.pipeline.model is not None or self._gust_n <= 0.0:
            return None
        return math.sqrt(res.airspeed_sigma_mps ** 2 + self._gust_ms)

    def _gnss_loss(self, res: StepResult) -> None:
        """GNSS lost: no new fix over ``loss_s`` of steps. The time counts steps (each
        at most 0.2 s), so a gap of the whole telemetry is not a GNSS loss."""
        vel = self._last_vel
        if vel is None:
            return
        if vel.t_s != self._fix_seen_t:
            self._fix_seen_t, self._no_fix_s = vel.t_s, 0.0
            return
        self._no_fix_s += min(res.dt_s, 0.2)
        if self._no_fix_s >= self.cfg.gnss.loss_s and not self.state["gnss_fault"]:
            self._gnss_detect(res.t_s, "lost", {"no_fix_for_s": round(self._no_fix_s, 2),
                                                "last_fix_t_s": vel.t_s})

    def _gnss_detect(self, t_s: float, criterion: str, detail: dict) -> None:
        self.pipeline.exclude.add("gnss")
        self._gnss_consistent.reset()  # re-admission needs a fresh healthy period
        self._emit(Event(t_s, "gnss_fault", "detected", criterion, detail))

    def _gnss_clear(self, t_s: float, vel: S.VelocitySample) -> None:
        self.pipeline.exclude.discard("gnss")
        # The body velocity has been dead-reckoned on the IMU alone while the wind was
        # held; the wind is still good, the velocity is not. Restart the velocity from
        # the fix through the held wind and forget its correlation with the wind.
        res = self.pipeline.last_result
        if res is not None and res.inputs is not None and res.inputs.attitude is not None:
            self.pipeline.ekf.restart_velocity(vel.vel_ned_mps,
                                               dcm_body_to_ned(*res.inputs.attitude),
                                               self.pipeline.profile.filter.p0_velocity)
        self.gnss.innov.reset()
        self._degraded_until = t_s + self.cfg.pitot.settle_after_sensor_fault_s
        self._emit(Event(t_s, "gnss_fault", "cleared", "recovered",
                         {"healthy_for_s": self.cfg.gnss.recovery_s}))

    # -- per step ------------------------------------------------------------------------
    def _step(self, res: StepResult) -> None:
        self._rx_shift = res.rx_s - res.t_s
        inp = res.inputs
        iso = self.gnss_isolation
        if inp is not None and inp.attitude is not None:
            iso.imu_step(self.pipeline.rotation(inp), inp.accel, res.dt_s)
        inn = res.innovations
        g = [inn[k] for k in _GNSS if k in inn]
        self._gnss_loss(res)
        self._imu_steps += 1
        self._accel_stuck(res)
        self._gust_learn(res)
        if res.gnss_gated:
            # An outlier fix was kept out of the state; let the estimate prove itself
            # before the pitot is judged against it.
            self._degraded_until = max(self._degraded_until, res.t_s + 1.0)
        if g:
            iso.sigma = math.sqrt(sum(sv for _, sv in g))
        running_for = res.t_s - (self.pipeline.started_t_s or res.t_s)
        # A filter that has just started (takeoff) has large innovations while it
        # converges: like the pitot, the GNSS is judged after min_filter_time_s.
        if g and not self.state["gnss_fault"] and running_for >= self.cfg.min_filter_time_s:
            norm = math.sqrt(sum(y * y for y, _ in g))
            sigma = iso.sigma
            interval = res.t_s - self._last_fix_t if self._last_fix_t is not None else 0.0
            self._last_fix_t = res.t_s
            fired, _ = self.gnss.innovation(res.t_s, norm, sigma, interval)
            if fired and iso.model_not_gnss(res.t_s):
                self.gnss_alarms_withheld += 1
                fired = None
            if fired:
                self._gnss_detect(res.t_s, f"innovation_{fired}",
                                  {"innovation_mps": self.gnss.innov.value,
                                   "innovation_sigma_mps": sigma})
        if self.pipeline.model is not None:  # else no model-axis innovations
            self._model_axes(res)
            if self.cfg.gnss.imu_isolation:
                iso.model_step(res.t_s, inn, res.used, _AXES)
        self._skew(res)
        self._command_fits(res)
        if inp is not None and inp.pusher_rpm != self._pusher_value:
            self._pusher_value = inp.pusher_rpm
            self._pusher_same_since = inp.t_s
        if self._rpm_fault is not None:
            self._rpm_recovery(res)
        model = self.pipeline.model
        if (inp is not None and inp.pusher_rpm is not None and model is not None
                and model.propeller is not None and inp.pusher_rpm >= model.propeller.min_rpm):
            self._pusher_on_t = res.t_s
        if inp is not None and model is not None and not _hover_stopped(inp, model):
            self._hover_on_t = res.t_s
        if model is not None and model.hover is not None:
            self._hover_carrying(res)
        flying = res.airspeed_mps >= self.cfg.pitot.min_airspeed_mps
        for ev in self.pitot.check_timeout(res.t_s, flying):
            self._emit(ev)
        res.faults = {
            "pitot_fault": self.state["pitot_fault"],
            "gnss_fault": self.state["gnss_fault"],
            "accel_fault": self.state["accel_fault"] | self.state["skew_fault"],
            "rpm_fault": self.state["rpm_fault"],
        }

    def _model_axes(self, res: StepResult) -> None:
        cfg = self.cfg.accel
        inn = res.innovations
        inp = res.inputs
        model = self.pipeline.model
        # y and z are judged wing-borne only (AccelSection.axes), and not while the
        # filter converges (its air velocity, so the lift, is not right yet); x, like the
        # GNSS, from min_filter_time_s after the start (the first innovations are the
        # unconverged filter's, and the 0.1 Hz low-pass would hold them for seconds)
        lateral = self._wing_borne(inp, model) and not res.converging
        running_for = res.t_s - (self.pipeline.started_t_s or res.t_s)
        if running_for < self.cfg.min_filter_time_s:
            self._x_paused = True
            return
        if self._x_paused:
            self.axes[0].reset()
            self._x_paused = False
        for i, name in enumerate(_AXES):
            if not cfg.axes[i] or name not in inn:
                continue
            if i > 0:
                # the low-pass restarts when they are judged again (the noise is kept)
                if not lateral:
                    self._lateral_paused = True
                    continue
                if self._lateral_paused:
                    self.axes[1].reset()
                    self.axes[2].reset()
                    self._lateral_paused = False
            fired, healthy = self.axes[i].update(res.t_s, inn[name][0])
            kind = self._axis_fault_kind.get(i)
            if (kind is None and fired and name not in self.pipeline.exclude
                    and res.t_s >= self._axes_settle_until):
                # (a row another fault excluded is not judged: its innovation is the
                # kinematic estimate's, reported for recovery)
                if (i == 0 and model is not None and inp is not None
                        and self._failed_pusher(inp, model)):
                    if self._rpm_fault is None:
                        self._rpm_detect(res.t_s, "pusher_rpm", f"{name}_innovation_{fired}",
                                         {"innovation_mps2": self.axes[i].value})
                    continue
                kind = self._isolate(i, inp, model)
                self._axis_fault_kind[i] = kind
                stand_in = self._stand_in(SKEW) if kind == "skew_fault" else None
                for nm in self._disturbed(kind, i):
                    self.pipeline.exclude.add(nm)
                if kind != "accel_fault":
                    self._restore_wind()
                self._emit(Event(res.t_s, kind, "detected", f"{name}_innovation_{fired}",
                                 {"input": "skew" if kind == "skew_fault" else name,
                                  "innovation_mps2": self.axes[i].value,
                                  "pusher_rpm": inp.pusher_rpm if inp else None,
                                  "hover_rpm": inp.hover_rpm if inp else None,
                                  "stand_in": stand_in}))
            elif kind == "skew_fault" and SKEW in self.pipeline.substitute:
                continue  # standing in: cleared when the skew reads its command (_step)
            elif kind is not None and healthy:
                del self._axis_fault_kind[i]
                if kind not in self._axis_fault_kind.values():
                    # (an RPM fault still active keeps every model row out)
                    back = set(self._disturbed(kind, i)) - self._held_rows()
                    if self._rpm_fault is not None:
                        back -= set(_AXES)
                    self.pipeline.exclude.difference_update(back)
                    if kind == "accel_fault" and self._imu_axes:
                        continue  # an axis the GNSS contradicts is still failed
                    self._degraded_until = res.t_s + self.cfg.pitot.settle_after_sensor_fault_s
                    self._emit(Event(res.t_s, kind, "cleared", "recovered",
                                     {"healthy_for_s": cfg.recovery_s}))

    def _command_fits(self, res: StepResult) -> None:
        """Each model input's fit on its command, learnt while the input is not failed;
        a skew standing in is healthy again when it reads its command for the skew's
        recovery time."""
        inp = res.inputs
        if inp is None or inp.commands is None:
            return
        failed = (self._rpm_fault == "pusher_rpm", self._rpm_fault == "hover_rpm",
                  self._axis_fault_kind.get(2) == "skew_fault" or self._skew_range_fault)
        self.fits.update(res.t_s, inp, failed)
        for i, name in ((PUSHER, "pusher_rpm"), (HOVER, "hover_rpm"), (SKEW, "skew")):
            if failed[i] or (i != SKEW and self._rpm_fault is not None):
                continue
            named = self.fits.mismatch(i, res.t_s, inp)
            ss = self._explained[i]
            if not self.fits.off_now(i):
                ss[0] = ss[1] = 0.0
            else:
                self._explain(i, res, ss)
            # the vehicle accelerates as the reading says, not as the command: the
            # actuator failed, not its sensor (the vote still judges the estimate)
            if named and ss[1] < ss[0]:
                fit = self.fits.fits[i]
                a, b = fit.coefficients
                x, y = inp.commands[i], self.fits.reading(i, inp)
                deg = math.degrees if i == SKEW else float
                detail = {"command": deg(x), "expected": deg(a + b * x), "reading": deg(y)}
                if i == SKEW:
                    self._skew_detect(res.t_s, "command", deg(y), detail)
                else:
                    self._rpm_detect(res.t_s, name, "command", detail)
        if SKEW in self.pipeline.substitute and self.fits.ok[SKEW].update(
                res.t_s, self.fits.agrees(SKEW, inp)):
            del self.pipeline.substitute[SKEW]
            self._axis_fault_kind.pop(2, None)
            self.pipeline.exclude.difference_update(set(_AXES) - self._held_rows())
            self.axes[2].reset()
            self._degraded_until = res.t_s + self.cfg.pitot.settle_after_sensor_fault_s
            self._emit(Event(res.t_s, "skew_fault", "cleared", "recovered",
                             {"input": "skew", "healthy_for_s": self.cfg.skew.recovery_s}))

    def _explain(self, i: int, res: StepResult, ss: list[float]) -> None:
        """Add to ``ss`` the squared specific-force residuals [m^2/s^4] of the axes
        input ``i`` drives (Table 4), the force model fed the reading and fed the
        command's fitted value, at the air velocity through the wind held at the
        last agreement of pitot and estimate (the filter's own air velocity follows
        the failed input within steps: model_vote.py); without a held wind (hover,
        where the vote holds none and the rotors' thrust, not the air velocity, makes
        the hover RPM's a_z), at the filter's."""
        inp, model = res.inputs, self.pipeline.model
        vel = self._last_vel
        if model is None:
            return
        air_body = res.vel_body_mps
        if inp.attitude is not None and vel is not None and self.vote.fresh(res.t_s):
            w = self.vote.wind_ned_mps
            air_ned = np.array([vel.vel_ned_mps[k] - w[k] for k in range(3)])
            air_body = tuple(dcm_body_to_ned(*inp.attitude).T @ air_ned)
        vals = [inp.pusher_rpm or 0.0, inp.hover_rpm or 0.0,
                inp.skew_rad if inp.skew_rad is not None else self.pipeline.fixed_skew]
        fitted = list(vals)
        fitted[i] = substituted_inputs({i: self.fits.fits[i].coefficients}, inp.commands,
                                       *vals)[i]
        f_read, _ = model.specific_force(air_body, ModelInputs(*vals))
        f_cmd, _ = model.specific_force(air_body, ModelInputs(*fitted))
        for k in _DRIVES[i]:
            ss[0] += (inp.accel[k] - f_read[k]) ** 2
            ss[1] += (inp.accel[k] - f_cmd[k]) ** 2

    def _hovering(self, inp) -> bool:
        """The hover rotors turn (``_hover_stopped`` on the profile's [model.hover],
        whatever the estimator); False without hover rotors in the profile or an RPM
        reading."""
        m = self.pipeline.profile.model
        return m is not None and inp is not None and not _hover_stopped(inp, m)

    @staticmethod
    def _wing_borne(inp, model) -> bool:
        """The hover rotors stopped (below _HOVER_STOPPED_FRACTION of idle) and the
        pusher at or above idle; a vehicle without hover rotors always."""
        if inp is None or model is None or model.hover is None:
            return True
        prop = model.propeller
        return (inp.hover_rpm is not None
                and inp.hover_rpm < _HOVER_STOPPED_FRACTION * model.hover.min_rpm
                and (prop is None or (inp.pusher_rpm is not None
                                      and inp.pusher_rpm >= prop.min_rpm)))

    def _skew(self, res: StepResult) -> None:
        """Skew-sensor plausibility: a reading outside the wing's mechanical range."""
        inp = res.inputs
        if inp is None or inp.skew_rad is None:
            return
        deg = math.degrees(inp.skew_rad)
        c = self.cfg.skew
        bad = not c.min_deg <= deg <= c.max_deg
        fired = self._skew_bad.update(res.t_s, bad)
        healthy = self._skew_ok.update(res.t_s, not bad)
        if fired and not self.state["skew_fault"]:
            self._skew_range_fault = True
            self.pipeline.exclude.update(_AXES)
            self._emit(Event(res.t_s, "skew_fault", "detected", "out_of_range",
                             {"skew_deg": deg}))
        elif self._skew_range_fault and healthy:
            self._skew_range_fault = False
            self.pipeline.exclude.difference_update(_AXES)
            self._emit(Event(res.t_s, "skew_fault", "cleared", "recovered", {"skew_deg": deg}))

    def _isolate(self, axis: int, inp, model) -> str:
        """Paper Table 4 for a fault the pusher RPM does not explain: the skew
        drives all three axes, so an a_y or a_z fault on a vehicle with a skew input is
        the skew's (the hover rotors are stopped in forward flight, where a lift
        deficit is the wing's). Otherwise the fault is put on the accelerometer/model
        axis itself."""
        if (axis in (1, 2) and model is not None and inp is not None
                and self.pipeline.has_skew_input and inp.skew_rad is not None):
            return "skew_fault"
        return "accel_fault"

    def _disturbed(self, kind: str, axis: int) -> tuple[str, ...]:
        if kind == "skew_fault":
            # a skew taken from its command disturbs nothing
            return () if SKEW in self.pipeline.substitute else _AXES
        return (_AXES[axis],)

    # -- reporting -------------------------------------------------------------------
    def summary_lines(self) -> list[str]:
        if not self.events:
            return ["faults: none detected"]
        out = [f"faults: {sum(e.state == 'detected' for e in self.events)} detected"]
        for e in self.events[:12]:
            out.append(f"  t={e.t_s:.2f} {e.kind} {e.state} ({e.criterion})")
        if len(self.events) > 12:
            out.append(f"  ... {len(self.events) - 12} more in the events file")
        return out
