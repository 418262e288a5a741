"""A failed model input's stand-in: the input fitted on what the autopilot commands it to.

Paper Table 4 isolates a failed pusher RPM, hover RPM or skew sensor, and the filter
then runs without the rows that input drives. Without them the estimate is kinematic:
the wind is held, and a gust of a few m/s becomes an airspeed error of a few m/s
(docs/fault-detection.md). The autopilot's own command to the same actuator (its
throttle or motor output, its skew servo) still says what the input is doing: the
paper's older prototype had no RPM feedback and modelled the motor RPM from its PWM
command (Section VII.D). Here the relation is learnt in healthy flight, per input,

    y = a + b x        (x: the command mapped by the profile's *_command source,
                        y: the sensor reading, in the input's units)

by exponentially weighted least squares over ``tau_s`` with a prior on the slope:
b = 1 (the profile's map) weighted as a command spread of ``prior_spread_fraction`` of
the input's range, so a command that hardly moved (a skew held in cruise) keeps the
profile's slope and learns only the offset,

    b = (C_xy + lambda) / (C_xx + lambda),  a = <y> - b <x>,  lambda = (f_p R)^2,

with C the weighted (co)variances and R the input's range. An RPM is fitted only while
its motor runs (y at or above its idle): below, it is off, not on the line. The fit
stands in once it has ``min_fit_s`` of samples and its residual RMS is within
``max_residual_fraction`` R. While it stands in, the sensor is judged healthy again
only when it reads the fitted value (within max(``agree_sigmas`` x residual RMS,
``agree_fraction`` R)) for the input's recovery time.

The same agreement names a failing input directly (criterion ``command``): a usable
fit, the commands of the last ``settle_s`` within the commands the fit has seen, and a
reading outside the fitted values of all of them (by the agreement's tolerance) for
``mismatch_s``. A motor or a servo reaches its command within ``settle_s``, so a
healthy reading lies among the fitted values of the commands it was given meanwhile,
however fast they move (a throttle in turbulence moves by more than the tolerance
every few tenths of a second; judged only on a command held still, a pusher RPM at 0
went unjudged for 5.8 s on vsqp-transition seed 1). A sensor that reads half, holds
its value or drops to 0 while its command says otherwise is named whatever the force
model makes of it (the vote needs the estimate to have left the pitot first).
"""

from __future__ import annotations

import math
from collections import deque

from synthair_companion.core.synchroniser import StepInputs
from synthair_companion.monitors.config import SubstituteSection
from synthair_companion.monitors.criteria import Persistence
from synthair_companion.settings.profile import InputsSection, ModelSection

#: StepInputs.commands / Pipeline.substitute index of each input
PUSHER, HOVER, SKEW = 0, 1, 2


class CommandFit:
    """y = a + b x over the last ``tau_s`` (module docstring)."""

    def __init__(self, cfg: SubstituteSection, range_: float):
        self.cfg = cfg
        self.range = range_
        self._lam = (cfg.prior_spread_fraction * range_) ** 2
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self.fitted_s = 0.0  #: seconds of samples (capped at tau_s)
        self._mx = self._my = 0.0
        self._cxx = self._cxy = self._cyy = 0.0

    def update(self, t_s: float, x: float, y: float) -> None:
        """One healthy (command, reading) pair; a gap longer than tau_s restarts."""
        if not (math.isfinite(x) and math.isfinite(y)):
            return
        tau = self.cfg.tau_s
        if self._t is None or not 0.0 <= t_s - self._t < tau:
            self.reset()
            self._t = t_s
            self._mx, self._my = x, y
            return
        dt = t_s - self._t
        self._t = t_s
        self.fitted_s = min(self.fitted_s + dt, tau)
        # weight of the new sample: dt / (time the window holds), so the first seconds
        # are a plain mean and later samples are forgotten over tau_s
        w = dt / max(self.fitted_s, dt)
        dx, dy = x - self._mx, y - self._my
        self._mx += w * dx
        self._my += w * dy
        k = 1.0 - w
        self._cxx = k * (self._cxx + w * dx * dx)
        self._cxy = k * (self._cxy + w * dx * dy)
        self._cyy = k * (self._cyy + w * dy * dy)

    @property
    def slope(self) -> float:
        return (self._cxy + self._lam) / (self._cxx + self._lam)

    @property
    def coefficients(self) -> tuple[float, float]:
        """(a, b)."""
        b = self.slope
        return self._my - b * self._mx, b

    @property
    def residual_rms(self) -> float:
        b = self.slope
        return math.sqrt(max(self._cyy - 2.0 * b * self._cxy + b * b * self._cxx, 0.0))

    def within(self, x: float) -> bool:
        """``x`` lies among the commands the fit has seen."""
        c = self.cfg
        return abs(x - self._mx) <= 3.0 * math.sqrt(self._cxx) + c.extrapolate_fraction * self.range

    def usable(self) -> bool:
        """Learnt long enough, and the line explains the reading."""
        return (self.fitted_s >= self.cfg.min_fit_s
                and self.residual_rms <= self.cfg.max_residual_fraction * self.range)

    @property
    def tolerance(self) -> float:
        """How far a healthy reading may lie from the fitted value."""
        return max(self.cfg.agree_sigmas * self.residual_rms,
                   self.cfg.agree_fraction * self.range)

    def agrees(self, x: float | None, y: float | None) -> bool:
        """The reading ``y`` is the fitted value of the command ``x``."""
        if x is None or y is None:
            return False
        a, b = self.coefficients
        return abs(y - (a + b * x)) <= self.tolerance


class CommandFits:
    """The fit of each model input the profile gives a command for (None where it
    gives none, or the filter's ``model`` has no such part: the kinematic estimator
    uses no input), and the persistence of each one's agreement with its command while
    it stands in (``ok``)."""

    def __init__(self, cfg: SubstituteSection, inputs: InputsSection, model: ModelSection | None,
                 rpm_recovery_s: float, skew_recovery_s: float):
        self.cfg = cfg
        self.fits: list[CommandFit | None] = [None, None, None]
        #: the idle RPM below which a motor is off (not on the line)
        self.idle = [0.0, 0.0, -math.inf]
        parts = (model.propeller if model else None, model.hover if model else None,
                 model.wing if model else None)
        sources = (inputs.pusher_command, inputs.hover_command, inputs.skew_command)
        for i, (part, src) in enumerate(zip(parts, sources, strict=True)):
            if not cfg.enabled or part is None or not src:
                continue
            span = abs(src[0].value_max - src[0].value_min)
            if i == SKEW:
                span = math.radians(span)
            else:
                self.idle[i] = part.min_rpm
            if span > 0:
                self.fits[i] = CommandFit(cfg, span)
        self.ok = [Persistence(rpm_recovery_s), Persistence(rpm_recovery_s),
                   Persistence(skew_recovery_s)]
        #: the reading off its command (criterion ``command``); each input's commands
        #: of the last settle_s, (time, value), oldest first
        self.off = [Persistence(cfg.mismatch_s) for _ in range(3)]
        self._off_since: list[float | None] = [None, None, None]
        self._last_t = -math.inf
        self._recent: list[deque[tuple[float, float]]] = [deque(), deque(), deque()]

    @staticmethod
    def reading(i: int, inp: StepInputs) -> float | None:
        return (inp.pusher_rpm, inp.hover_rpm, inp.skew_rad)[i]

    def update(self, t_s: float, inp: StepInputs, failed: tuple[bool, bool, bool]) -> None:
        """Learn from a step's inputs: each input not ``failed``, with a fresh command,
        a running motor (RPM), and, once the fit is usable, a reading that agrees with
        it (a failing sensor not yet detected is not learnt; a relation that really
        moved restarts the fit after tau_s without agreement)."""
        for i, fit in enumerate(self.fits):
            if fit is None or failed[i]:
                continue
            x, y = inp.commands[i], self.reading(i, inp)
            if x is None or y is None or (i != SKEW and (y < self.idle[i] or x <= 0.0)):
                continue
            if fit.usable() and not fit.agrees(x, y):
                continue
            fit.update(t_s, x, y)

    def usable(self, i: int) -> CommandFit | None:
        """Input ``i``'s fit if it may stand in."""
        fit = self.fits[i]
        return fit if fit is not None and fit.usable() else None

    def agrees(self, i: int, inp: StepInputs) -> bool:
        """Input ``i`` reads what its command says (a motor off reads below idle)."""
        fit = self.fits[i]
        if fit is None or inp.commands is None:
            return False
        x, y = inp.commands[i], self.reading(i, inp)
        if x is not None and y is not None and i != SKEW and x <= 0.0:
            return y < self.idle[i]
        return fit.agrees(x, y)

    def mismatch(self, i: int, t_s: float, inp: StepInputs) -> bool:
        """Input ``i`` has read off every command of the last settle_s for mismatch_s:
        named."""
        fit = self.fits[i]
        x = inp.commands[i] if fit is not None and inp.commands is not None else None
        recent = self._recent[i]
        if x is None or not math.isfinite(x):
            recent.clear()
            self._off_since[i] = None
            self.off[i].update(t_s, False)
            return False
        if not recent or t_s > recent[-1][0]:
            recent.append((t_s, x))
        # keep the newest command at least settle_s old: the window then spans settle_s
        while len(recent) > 1 and recent[1][0] <= t_s - self.cfg.settle_s:
            recent.popleft()
        y = self.reading(i, inp)
        judged = (fit is not None and fit.usable() and y is not None
                  and recent[0][0] <= t_s - self.cfg.settle_s)
        off = False
        if judged:
            lo = min(c for _, c in recent)
            hi = max(c for _, c in recent)
            judged = fit.within(lo) and fit.within(hi)
            if judged and i != SKEW and lo <= 0.0:
                # a motor commanded off reads below idle; between off and on, no verdict
                off = hi <= 0.0 and y >= self.idle[i]
            elif judged:
                a, b = fit.coefficients
                y_lo, y_hi = sorted((a + b * lo, a + b * hi))
                off = not y_lo - fit.tolerance <= y <= y_hi + fit.tolerance
        if not off:
            self._off_since[i] = None
        elif self._off_since[i] is None:
            self._off_since[i] = t_s
        self._last_t = t_s
        return self.off[i].update(t_s, off)

    def off_now(self, i: int) -> bool:
        """Input ``i`` read off its recent commands at the last ``mismatch``."""
        return self._off_since[i] is not None

    def holding(self, i: int) -> bool:
        """Input ``i`` has read off its command for suspect_s: a suspect for the vote."""
        since = self._off_since[i]
        return since is not None and self._last_t - since >= self.cfg.suspect_s
