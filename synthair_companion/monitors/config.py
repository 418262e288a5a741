"""Monitor configuration: every threshold, time, cutoff and hysteresis, with defaults.

Defaults are the paper's Table 3 and the authors' settings (vsqp_model.md, "Fault
detection settings"), unless noted. A criterion fires once it has held continuously
for its time threshold.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Criterion(_Strict):
    """|x| >= threshold held for time_s. ``enabled = false`` turns it off."""

    threshold: Pos
    time_s: NonNeg
    enabled: bool = True


class GlrSection(_Strict):
    """Generalized likelihood ratio test for a ramp of unknown onset in the pitot
    residual (paper Section VII.B.2 recommends GLR tests [24], Hansen & Blanke 2010).

    The residual, normalised by sqrt(sigma_synthetic^2 + noise^2), noise its long-run
    sigma (autocorrelation-inflated: gusts correlated over tens of seconds), or the
    largest of that, ``noise_mps`` and the flight's healthy residual RMS before the
    long-run sigma is known and on an estimate with transients it does not hold (a
    force model; the hover rotors turned within ``window_s``: residual.glr_sigma), is
    tested for a ramp starting at any time within ``window_s``; the test fires when the
    log-likelihood ratio exceeds ``threshold`` and the fitted ramp is both fast and
    large enough to matter (``min_rate_mps2``, ``min_error_mps``).
    """

    enabled: bool = True
    #: "both": a falling pitot (blockage by water, icing) and a rising one (a leak on
    #: the static side, water in the static port) are tested; "low": only a falling
    #: one. Two-sided cost no alarm in 15 h of healthy flight and no time on the real
    #: flight's low faults (docs/fault-detection.md).
    direction: Literal["low", "both"] = "both"
    window_s: Pos = 6.0
    #: Healthy residual noise [m/s] beyond the estimate's own sigma: the pitot noise
    #: and the estimator's slow errors; a floor of the CUSUM's and the recovery test's
    #: noise, and of the GLR's where its long-run sigma does not stand (above).
    #: `synthair thresholds` measures it.
    noise_mps: Pos = 1.2
    #: The healthy statistic, every other gate (rate, error, the residual's own drop)
    #: aside, reaches 2.4 on the real flight (3.9 after a 5 s zeroed or frozen GNSS),
    #: 4.5 and 3.2 on the SITL plane and quadplane, 3.6 in the simulated VSQP's back
    #: transition (seed 121, tests/data). Fast ramps are the lift test's (LiftSection); 12
    #: leaves the drift detection times unchanged but for one onset (24 -> 32.6 s, still
    #: before a 4 m/s error; the lift test now takes that onset at 24.0 s).
    threshold: Pos = 12.0
    min_rate_mps2: Pos = 1.5
    min_error_mps: Pos = 2.5


class CusumSection(_Strict):
    """Two-sided CUSUM for slow drifts (leaks, creeping blockage, icing) on the
    residual minus its long-term baseline (the estimator's own bias, learnt while
    healthy), normalised by sqrt(sigma_synthetic^2 + noise^2), noise the largest of
    ``glr.noise_mps``, the healthy residual RMS and its long-run sigma, each read as it
    was 30 s before where that was lower (residual.cusum_sigma):

        g+ <- max(0, g+ + (d / sigma - k) dt),  g- likewise with -d; fire at g >= h.
    """

    enabled: bool = True
    #: "low": only a pitot reading low is accumulated; "both": two-sided. Two-sided,
    #: g+ keeps the statistic from quiet more often, so the residual's noise (learnt
    #: only while it is quiet) is learnt less and the magnitude thresholds sit lower:
    #: a healthy SITL quadplane then raised `high` at the transition (2 of 6 live runs
    #: against 0 of 4). A high drift is the GLR's and the drift criterion's.
    direction: Literal["low", "both"] = "low"
    baseline_tau_s: Pos = 60.0
    #: Allowance k in sigma: drifts smaller than k sigma are not accumulated.
    k_sigma: Pos = 1.0
    #: Decision threshold h [sigma * s].
    threshold: Pos = 15.0


class LiftSection(_Strict):
    """Lift-confirmed pitot drop (lift.py; Wenz & Johansen Eq. 8): the pitot reads low
    against both the synthetic airspeed and the lift-implied airspeed. A gust moves
    the pitot away from the synthetic airspeed but not from the lift-implied one (the
    wing sees it too); a fault moves it away from both. Requiring both lets this test
    believe a smaller drop than the residual alone allows (the GLR must wait out
    gust-sized excursions).

    Fires when ``-(r - baseline) >= max(min_mps, k_sigma dev_rms)`` and
    ``gap >= max(min_mps, k_sigma gap_rms)`` hold together for ``time_s``, with the
    healthy RMS of each learnt on this flight: ``dev_rms`` of ``r - baseline`` itself
    (the baseline a 10 s mean of the residual), ``gap_rms`` of the gap.
    """

    enabled: bool = True
    lowpass_hz: Pos = 2.0
    #: Forgetting time constant of the lift-coefficient fit [s].
    tau_s: Pos = 20.0
    #: Wing-borne: lift at least this load factor, and hover rotors (where the profile
    #: has them) at or below max_hover_rpm.
    min_load_g: Pos = 0.3
    max_hover_rpm: NonNeg = 300.0
    #: Healthy time before the reference is offered [s]: half to fit the lift
    #: coefficients, half to learn the healthy gap RMS.
    warmup_s: Pos = 20.0
    #: No lift reference when its healthy gap RMS exceeds this [m/s]: the SITL logs'
    #: accelerometers carry 25 m/s^2 of vibration (gap RMS 5-6 m/s); the real flight's
    #: gap RMS is 0.8 m/s.
    max_rms_mps: Pos = 1.5
    #: The joint score's threshold in sigmas for a ``suspect`` (a warning): the real
    #: flight's largest healthy score stays at 0.70 of it; the false-alarm and
    #: detection trade-off of other values is in docs/fault-detection.md.
    k_sigma: Pos = 2.5
    min_mps: Pos = 1.5
    #: [s]; the gap's noise is fast (0.1-0.3 s spikes), a fault's gap lasts: 0.1 s
    #: raised 27 suspects in 22 h of healthy flight with the test offered, over the
    #: 0.5 per hour budget (docs/fault-detection.md)
    time_s: NonNeg = 0.2
    #: The same score for ``failed`` (the action): a -2.5 m/s^2 ramp on the real flight
    #: within 2.5 s at every onset (the paper's figure), at a rate of healthy alarms
    #: the counted budget allows (docs/fault-detection.md).
    failed_k_sigma: Pos = 3.4
    failed_time_s: NonNeg = 0.3


class DeadSection(_Strict):
    """A dead pitot in wing-borne flight, on one sample: the reading is at most
    ``max_reading_mps`` while the synthetic airspeed and the lift-implied airspeed
    (LiftSection's reference, offered only where it is quiet) both exceed it by the
    ``high`` criterion's threshold (5.5 m/s, or more in gusty air).

    A blocked or disconnected tube leaves the sensor its offset noise, a few pascal
    (2 dp / rho at 1.225 kg/m^3: 5 Pa reads 2.9 m/s, 10 Pa 4.0 m/s); a wing that
    still carries the vehicle says the air is moving. The other criteria confirm on a
    second sample (``derivative``: 0.12 s), which at a 10 Hz pitot is 0.1-0.14 s after
    the first faulty one; this criterion needs no second sample because two independent
    references (GNSS/inertia and the wing's lift) agree on the same sample that the
    reading cannot be. Where there is no lift reference (hover, a vibrating
    accelerometer) it does not run and the other criteria stand.
    """

    enabled: bool = True
    max_reading_mps: Pos = 4.0
    #: ``jump``, the same two references for any reading: both put it at least this
    #: many ``high`` thresholds away (6.9 m/s at the paper's 5.5), on the same side, on
    #: one sample. A pitot that blocks above zero (the real flight's constant 8 m/s at
    #: 16.6 m/s: an 8.2 m/s step, 7.1 below the lift-implied airspeed) is as clear as a
    #: dead one, and ``derivative`` needs a second sample. 0: off.
    jump_gain: NonNeg = 1.25


class DriftSection(_Strict):
    """The ``drift`` criterion (drift.py): the residual's slow level against its level
    ``delay_s`` ago, in units of its healthy wander then, in either direction:

        z = max(k_sigma max(s(t - D), noise_floor_mps), sigma_gain lowpass(sigma_f))
    fire when |lowpass(r) - b(t - D)| >= max(min(g z, noise_ceiling min_error_mps),
        min_error_mps) for time_s

    g is 1 for the suspect stage, ``failed_gain`` for the failed one.

    Where the lift reference is quiet enough it must agree. What it catches and what
    it leaves alone: docs/fault-detection.md.
    """

    enabled: bool = True
    #: Time constant of the residual's low-pass [s]: gusts and pitot noise averaged out
    #: (SITL's pitot: 0.8 m/s RMS; its 5 s low-pass wanders 0.5 m/s).
    lowpass_s: Pos = 5.0
    #: The baseline and the wander are read as they were this long ago [s]: a drift
    #: does not teach the judge before it is caught (4 m/s at 0.13 m/s^2 is 30 s).
    delay_s: Pos = 30.0
    #: The residual's baseline: a running mean, then an EMA of this time constant [s].
    baseline_tau_s: Pos = 60.0
    #: The wander's mean square: a running mean, then an EMA of this time constant [s].
    noise_tau_s: Pos = 180.0
    #: Learnt for this long (at the delayed snapshot) before the first verdict [s].
    warmup_s: Pos = 30.0
    #: The healthy wander of the 5 s low-pass: 0.12-0.32 m/s on healthy SITL flights,
    #: 0.49 on the real flight, 0.57-0.74 in light Dryden turbulence (an hour of
    #: fixedwing-straight, seed 3), where 4 sigma fired once.
    k_sigma: Pos = 5.0
    #: [m/s]: the wander is at least this (a very quiet flight would judge on noise)
    noise_floor_mps: Pos = 0.3
    #: [m/s]: never a smaller error (the smallest drift worth replacing the pitot for)
    min_error_mps: Pos = 1.5
    #: ... and never smaller than this many of the failed stage's sigma of the estimate
    #: (sigma_f: with the kinematic estimator's gusts considered, 1.0 m/s on the real
    #: flight, 0.7 on the SITL plane, 2-2.5 in moderate turbulence): the wander is
    #: learnt on the flight's first minutes, the turbulence may grow after them.
    sigma_gain: NonNeg = 2.0
    #: The failed stage's threshold is this many times the suspect's (both its terms,
    #: up to the same ceiling): on a straight leg the kinematic estimate cannot see an
    #: along-track wind change, and in light Dryden turbulence it was 1.1-1.2 times the
    #: suspect's threshold off a healthy pitot for 3 s and more (fixedwing-straight,
    #: docs/fault-detection.md).
    failed_gain: Annotated[float, Field(ge=1)] = 1.5
    #: The wander and sigma_f raise the threshold to at most this many min_error_mps
    #: (4.5 m/s): as ``low``'s ceiling (PitotSection.low_noise_ceiling), a slow
    #: criterion sees the slow part of the estimate's error.
    noise_ceiling: Annotated[float, Field(ge=1)] = 3.0
    time_s: NonNeg = 3.0
    #: No verdict before the filter's ground course has swept this much [deg]: the wind
    #: seen from every side (a healthy SITL circuit: 2.4 m/s of residual shift between
    #: 180 and 270 deg, none after 360).
    min_course_change_deg: NonNeg = 360.0
    #: The lift reference takes part where its healthy gap RMS is at most this [m/s]
    #: (moderate Dryden turbulence: 2.0; SITL's vibrating accelerometers: 5-6).
    lift_max_rms_mps: Pos = 3.0
    #: ... and then the gap must have moved at least this fraction of the residual's
    #: change, the same way (the lift fit itself follows the pitot over 20 s, so a real
    #: drift shows in the gap only in part).
    lift_agreement: NonNeg = 0.3
    #: A fault this criterion latched is not healthy again while |e| is at least this
    #: fraction of the threshold (with the monitor's own recovery test).
    recovery_fraction: Annotated[float, Field(gt=0, le=1)] = 0.75


class PitotSection(_Strict):
    lowpass_hz: Pos = 5.0
    #: Table 3: residual 5.5 m/s for 0.25 s. Both magnitudes blame the pitot only if
    #: its reading moved at least as far as the estimate since the two last agreed
    #: (limits.pitot_moved, Table 4's logic).
    high: Criterion = Criterion(threshold=5.5, time_s=0.25)
    #: vsqp_model.md: 3 m/s for 7 s, suspended during quick convergence.
    low: Criterion = Criterion(threshold=3.0, time_s=7.0)
    #: Table 3: derivative of the filtered residual 25 m/s^2 for 0.12 s.
    derivative: Criterion = Criterion(threshold=25.0, time_s=0.12)
    glr: GlrSection = GlrSection()
    cusum: CusumSection = CusumSection()
    lift: LiftSection = LiftSection()
    dead: DeadSection = DeadSection()
    drift: DriftSection = DriftSection()
    #: The derivative threshold is at least this many times the running RMS of the
    #: healthy residual derivative (pitot noise differs by airframe and sensor).
    noise_gain: Pos = 6.0
    #: The high / low magnitude thresholds are at least these multiples of the flight's
    #: healthy residual RMS (learnt around its baseline after 10 s): gusts the estimate
    #: cannot follow stay in the residual. The real flight's 0.9 m/s leaves the paper's
    #: 5.5 and 3 m/s in force; moderate Dryden turbulence (1.9-2.2 m/s) raises them.
    high_noise_gain: Pos = 5.0
    low_noise_gain: Pos = 3.0
    #: The noise raises the high and derivative thresholds to at most this many times
    #: their configured values (11 m/s, 50 m/s^2): one flight's derivative
    #: threshold had grown to 71 m/s^2, and a pitot 12 m/s high went unjudged.
    noise_ceiling: Annotated[float, Field(ge=1)] = 2.0
    #: The ceiling of the low threshold alone (9 m/s). Held for 7 s, it sees the slow
    #: part of the estimate's error, correlated over tens of seconds: the kinematic
    #: estimate in moderate turbulence (healthy residual RMS 2-3.3 m/s) stayed 6 m/s
    #: off for 7 s 6 times in 32 healthy flight hours (docs/fault-detection.md).
    low_noise_ceiling: Annotated[float, Field(ge=1)] = 3.0
    #: Magnitude thresholds are at least this many sigma of the synthetic estimate, so
    #: a poorly observed estimate cannot blame a healthy pitot.
    sigma_gain: Pos = 4.0
    #: No verdict while the synthetic airspeed's sigma is above this [m/s].
    max_sigma_mps: Pos = 2.0
    #: No verdict below this airspeed (pitot and estimate both) [m/s]: a pitot reads
    #: noise near zero (ground, hover). INAV judges above 7 m/s.
    min_airspeed_mps: NonNeg = 7.0
    #: No verdict outside +-this angle of attack / sideslip [deg]: the paper's +-25 deg
    #: range where a pitot is insensitive to flow angle.
    max_flow_angle_deg: Pos = 25.0
    #: Identical readings (within stuck_tolerance_mps) for this long = frozen pitot.
    #: PX4: identical value for 2 s.
    stuck_time_s: Pos = 2.0
    stuck_tolerance_mps: NonNeg = 1e-4
    #: No pitot sample for this long = missing. PX4: 1 s.
    timeout_s: Pos = 1.0
    #: Sustained healthy period before a detected fault clears (and is reported).
    recovery_s: Pos = 5.0
    #: Healthy means: the residual's low-pass over recovery_lowpass_s [s], on the side
    #: the fault read, within half the residual at detection but at least
    #: recovery_k_sigma times the healthy residual's RMS around its baseline (the GLR's
    #: noise_mps until that is learnt), and on either side never beyond the low
    #: threshold; the residual itself below the high threshold and its rate below the
    #: derivative one (both as detection has them). The low-pass keeps brief
    #: excursions of a noisy but healthy pitot from restarting the period. Healthy
    #: flights keep it within 1.1 RMS (SITL plane and quadplane) and 2.3 RMS (the
    #: real flight).
    recovery_lowpass_s: Pos = 1.0
    recovery_k_sigma: Pos = 2.0
    #: After a sensor fault that degrades the estimate clears, pitot verdicts wait this
    #: long so the estimate can re-converge.
    settle_after_sensor_fault_s: NonNeg = 5.0


class GnssSection(_Strict):
    """Table 3: V^E innovation norm 2.5 m/s for 0.08 s, derivative 30 m/s^2 for 0.08 s,
    5 Hz low-pass; plus a frozen-velocity test. The norm threshold is at least
    ``sigma_gain`` times the innovation's own sigma (sqrt(trace S)): a vehicle whose
    IMU is noisy (rotor vibration, turbulence) has larger healthy innovations than
    the VSQP the 2.5 m/s was set for."""

    lowpass_hz: Pos = 5.0
    high: Criterion = Criterion(threshold=2.5, time_s=0.08)
    derivative: Criterion = Criterion(threshold=30.0, time_s=0.08)
    sigma_gain: Pos = 5.0
    #: Derivative threshold floor in multiples of the healthy derivative RMS.
    noise_gain: Pos = 6.0
    #: A moving vehicle's velocity never repeats exactly: this long identical = frozen.
    frozen_time_s: Pos = 0.5
    min_speed_for_frozen_mps: NonNeg = 3.0
    #: No fix for this long [s] of filter steps (IMU still arriving) = GNSS lost: the
    #: estimate coasts on the IMU (issue 18: "GNSS loss longer than 1 s is an event").
    loss_s: Pos = 1.0
    recovery_s: Pos = 5.0
    #: Table 4 isolation (gnss_isolation.GnssIsolation.model_not_gnss): an innovation
    #: alarm is withheld when a fused model axis's innovation exceeded model_jolt_sigma
    #: within isolation_window_s and the IMU explains the GNSS velocity over that window.
    imu_isolation: bool = True
    #: [s] from the model's jolt to the GNSS alarm it causes: the drag, the next fixes
    #: (5-10 Hz), the 5 Hz low-pass and the 0.08 s persistence; 0.45 s on the simulated
    #: VSQP transition. Longer lets a jolt excuse more; the IMU test still must pass.
    isolation_window_s: Pos = 1.0
    #: [sigma] of the model innovation that counts as a jolt: a Gaussian innovation
    #: passes 4 sigma in 6e-5 of the steps (about once per 11 min per axis at 25 Hz).
    #: The model is not that good against the perturbed simulated VSQP: 3676 jolt steps
    #: in an hour of vsqp-transition seed 3, within 1 s of 32 % of its forward flight
    #: (which is why the pitot's derivative criterion isolates by the pitot's own
    #: movement, pitot._der_isolated, rather than by these jolts).
    model_jolt_sigma: Pos = 4.0


class ImuGnssSection(_Strict):
    """An accelerometer axis the GNSS contradicts (monitors/imu_gnss.py): the body-frame
    acceleration the IMU leaves unexplained between fixes, averaged over ``window_s``,
    at or above max(floor, gain x its quiet RMS), at most ``ceiling``, for ``time_s``.
    Healthy simulated flights: at most 0.3-0.8 m/s^2 on any axis (p99.9 0.2-0.3); the
    shared real flight 0.86 (x, 1 s window); the ArduPilot SITL plane's z 2.3-2.6 with
    an RMS of 0.4-0.5 (its GNSS vertical velocity), hence the noise term."""

    enabled: bool = True
    window_s: Pos = 2.0
    floor_mps2: Pos = 1.5
    gain: Pos = 6.0
    ceiling_mps2: Pos = 4.0
    #: the threshold is the ceiling until the axis has learnt its noise this long [s]
    warmup_s: NonNeg = 10.0
    time_s: NonNeg = 0.3
    #: a longer interval between fixes gives no verdict (a choppy link) [s]
    max_gap_s: Pos = 0.5
    #: nor fewer accelerometer samples per second than this over the window [Hz]: a
    #: sampled specific force integrated at a few Hz is not the velocity change (the
    #: shared 4 Hz SITL VTOL log: 1.7 m/s^2 on z, healthy), and the same rate is
    #: needed over a frozen run (its 1 mg telemetry repeats for up to 20 samples)
    min_rate_hz: Pos = 8.0
    recovery_s: Pos = 5.0
    #: an axis that reads exactly the same value this long in the air is stuck [s]
    #: (a flying vehicle's accelerometer never repeats: vibration and turbulence; PX4's
    #: frozen-pitot check holds 2 s, the GNSS one here 0.5 s)
    frozen_s: Pos = 1.0


class AccelSection(_Strict):
    """Table 3: a_x model innovation 1.25 m/s^2 for 2 s, derivative 250 m/s^3 for 0.12 s,
    0.1 Hz low-pass (the innovation must be filtered hard: accelerometer noise)."""

    lowpass_hz: Pos = 0.1
    high: Criterion = Criterion(threshold=1.25, time_s=2.0)
    derivative: Criterion = Criterion(threshold=250.0, time_s=0.12)
    noise_gain: Pos = 6.0
    #: The paper implemented the x axis only. The z axis is judged too, wing-borne
    #: only (hover rotors stopped, pusher running: runner._wing_borne) and not while
    #: the filter converges after its start: a skew sensor
    #: stuck in the hover position is a 1 g lift deficit there (Table 4), while in
    #: hover and sustained skew the z model's own error is larger than that test's
    #: threshold (1.6 m/s^2 of steady offset in hover on vsqp-transition seed 17; 4+
    #: on vsqp-skewed). y uses the x law when enabled.
    axes: Annotated[list[bool], Field(min_length=3, max_length=3)] = Field(
        default_factory=lambda: [True, False, True]
    )
    #: The z innovation carries the Eq. 38 schedule's transition error: 1.5 m/s^2 at
    #: most on healthy simulated flights (0.1 Hz low-pass), so its threshold is higher;
    #: that margin lets it hold for 1 s rather than the x axis' 2.
    high_z: Criterion = Criterion(threshold=4.0, time_s=1.0)
    recovery_s: Pos = 5.0
    #: each axis against the GNSS, with or without a force model
    gnss: ImuGnssSection = ImuGnssSection()


class SkewSection(_Strict):
    """Skew-sensor plausibility: the reading must lie in the wing's mechanical range."""

    min_deg: float = -5.0
    max_deg: float = 95.0
    #: below this the wing is in the hover position (paper Table 6: the transition is
    #: 30-80 deg); read so while wing-borne, the skew is suspect (runner._suspect_input)
    hover_max_deg: float = 30.0
    recovery_s: Pos = 5.0


class ModelVoteSection(_Strict):
    """The pitot, the estimate and the airspeed through the wind held when they last
    agreed (monitors/model_vote.py): which of pitot and model input is wrong."""

    enabled: bool = True
    #: pitot and estimate agree: the held wind is refreshed [m/s]
    agree_mps: Pos = 1.5
    #: the held wind is refreshed only at a wing-borne airspeed [m/s]
    min_airspeed_mps: NonNeg = 7.0
    #: the vote is asked only of a disagreement at least this large [m/s]; the pitot
    #: monitor's abrupt criteria start at 5.5 (paper Table 3)
    min_disagreement_mps: Pos = 3.0
    #: the pitot is at most this fraction as far from the reference as the estimate
    side_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.5
    #: the held wind averages the estimate's over this time constant [s]
    wind_tau_s: Pos = 5.0
    #: a held wind older than this is not a reference [s]
    max_age_s: Pos = 60.0
    #: leaning to the model this long is a model fault [s] (it need not beat the
    #: pitot's 0.25 s high criterion: no pitot verdict is made while it leans)
    time_s: NonNeg = 0.3


class SubstituteSection(_Strict):
    """A failed model input's stand-in, fitted on its command (monitors/substitute.py;
    the profile's [inputs] *_command sources)."""

    enabled: bool = True
    #: the fit forgets over this time constant [s]: the RPM for a throttle drifts
    #: with the battery's voltage over minutes
    tau_s: Pos = 60.0
    #: seconds of healthy samples before the fit may stand in
    min_fit_s: Pos = 20.0
    #: the slope prior (the profile's map) weighs as much as a command spread of this
    #: fraction of the input's range
    prior_spread_fraction: Pos = 0.02
    #: the fit stands in only if its residual RMS is within this fraction of the range
    max_residual_fraction: Pos = 0.05
    #: the sensor reads the fitted value again: within max(agree_sigmas x residual
    #: RMS, agree_fraction x range)
    agree_sigmas: Pos = 4.0
    agree_fraction: Pos = 0.03
    #: an input that reads outside the fitted values of all its commands of the last
    #: settle_s (criterion ``command``) for this long is named [s] (a motor or a servo
    #: follows its command within tenths of a second), judged only where those
    #: commands lie within the ones the fit has seen (its mean +- 3 sigma +
    #: extrapolate_fraction x range)
    mismatch_s: Pos = 1.0
    #: off its command this long, the input is a suspect for the vote [s]: longer than
    #: one period of 10 Hz ESC telemetry, whose held reading lags a moving command
    suspect_s: NonNeg = 0.12
    settle_s: NonNeg = 0.5
    extrapolate_fraction: NonNeg = 0.05


class MonitorsSection(_Strict):
    enabled: bool = True
    #: A filter that has not run this long since takeoff gives no verdict [s].
    min_filter_time_s: NonNeg = 3.0
    pitot: PitotSection = PitotSection()
    gnss: GnssSection = GnssSection()
    accel: AccelSection = AccelSection()
    skew: SkewSection = SkewSection()
    model_vote: ModelVoteSection = ModelVoteSection()
    substitute: SubstituteSection = SubstituteSection()
