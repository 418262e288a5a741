"""Identification of the force model from a flight with a healthy pitot.

Each nonzero coefficient c_i of the template's model is scaled by a factor theta_i
(1 = the template), and theta is the maximum a posteriori estimate of the output-error
problem (flight-test system identification's output-error method, with a prior):

    J(theta) = sum_k (V_k(theta) - V_pitot,k)^2 / s^2 + sum_i (theta_i - 1)^2 / p^2

V_k(theta) is the force-model filter's airspeed at step k, run over the whole log
with those coefficients, V_pitot,k the pitot's; the prior theta_i ~ N(1, p^2) says the
template is good to about p (``prior``) and holds the terms the flight does not excite
(paper Section IV's coefficients are wind-tunnel values of one airframe; a user's is
within tens of percent). Why output error: regressing the measured specific force on
an air velocity has errors in the variables (nothing but the model itself sees the
angle of attack that turbulence moves by degrees), which biases the alpha terms
toward zero. The filter, run with each theta, is the estimator the service deploys,
so J measures what the fit is for.

* s^2 is the template run's residual variance times its integrated autocorrelation
  time in rows, so rows that move together count as the independent samples they are
  worth (n_eff); the uncertainty reported uses the fitted run's.
* Each coefficient keeps the template's sign (drag opposes the motion, thrust
  pushes, the wing lifts) and stays within a factor of 10 of it; a term the template
  has as zero stays off.
* A coefficient is *excited* where the flight holds at least as much information on
  it as the prior: its posterior 1-sigma at most p / sqrt 2 (EXCITED_SIGMA; covariance
  (J_r^T J_r / s^2 + I / p^2)^-1, J_r the Jacobian of the residuals). The others keep
  their template values and the excited ones are solved again without them.
* Hover, where the pitot reads less than MIN_FIT_AIRSPEED_MPS, adds rows of the
  filter's own a_z model innovation (measured minus modelled specific force) while the
  hover rotors run: there the filter de-weights its a_z row (it does not move the
  state to fit it) and the rotors carry the weight, so the innovation measures the
  hover thrust coefficient (Eq. 14) the airspeed rows hardly see. Weighted like the
  airspeed rows, by their own s^2.
* Every ``hold_out_every``-th block of ``block_s`` seconds is left out of J; the
  airspeed RMS against the pitot there (template, fitted, kinematic) is the fit's
  validation on data it was not fitted on (0: none held out; validate with
  ``synthair evaluate`` on another part or another flight).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from synthair_companion.core import samples as S
from synthair_companion.core.pipeline import Pipeline
from synthair_companion.mavlink.decode import Decoder
from synthair_companion.mavlink.tlog import TlogStats
from synthair_companion.offline import collector_paused, iter_samples
from synthair_companion.settings.profile import ModelSection, Profile

#: Rows where the pitot reads less are left out: its noise grows as 1/V at low q.
MIN_FIT_AIRSPEED_MPS = 5.0
#: At least this much flight with the pitot above MIN_FIT_AIRSPEED_MPS to fit on [s]:
#: two circuits of a small airplane.
MIN_FIT_DURATION_S = 30.0
#: One residual row per this many seconds (the filter itself runs on every sample).
ROW_SPACING_S = 0.2
#: Default prior 1-sigma of a coefficient relative to the template.
DEFAULT_PRIOR = 0.25
#: Each factor theta stays in [1/THETA_RANGE, THETA_RANGE] (the template's sign kept).
THETA_RANGE = 10.0
#: A coefficient is excited where its posterior 1-sigma is at most this fraction f of
#: the prior's: the flight holds at least 1 / f^2 - 1 times the prior's information
#: on it (1/sqrt 2: as much as the prior). A stricter f keeps more terms at the
#: template, and the excited ones then make up for them.
EXCITED_SIGMA = 1.0 / math.sqrt(2.0)
#: Finite-difference step of the Jacobian, relative to theta.
DIFF_STEP = 0.02
#: Residual of a step whose airspeed is not finite [m/s]: a diverged run is bad, not
#: an error.
NONFINITE_RESIDUAL_MPS = 30.0


class FitRefused(ValueError):
    """The log cannot support a fit (the message says why)."""


@dataclass(frozen=True)
class Coefficient:
    """One model coefficient: ``component.field`` or ``component.field[index]``."""

    component: str
    field: str
    index: int | None
    template: float

    @property
    def name(self) -> str:
        return f"{self.component}.{self.field}" + ("" if self.index is None
                                                   else f"[{self.index}]")


#: Fields of a model component that are thresholds, not force coefficients.
_NOT_COEFFICIENTS = frozenset({"min_rpm"})


def coefficients(model: ModelSection) -> list[Coefficient]:
    """The template's nonzero force coefficients, in component order."""
    out = []
    for comp in ("fuselage", "hover", "propeller", "wing"):
        sec = getattr(model, comp)
        if sec is None:
            continue
        for name, val in sec.model_dump().items():
            if name in _NOT_COEFFICIENTS:
                continue
            if isinstance(val, list):
                out += [Coefficient(comp, name, i, float(x)) for i, x in enumerate(val) if x]
            elif val:
                out.append(Coefficient(comp, name, None, float(val)))
    return out


def apply(profile: Profile, coefs: list[Coefficient], theta: np.ndarray) -> Profile:
    """``profile`` with each coefficient set to template x theta."""
    d = profile.model.model_dump()  # type: ignore[union-attr]
    for c, t in zip(coefs, theta, strict=True):
        if c.index is None:
            d[c.component][c.field] = c.template * float(t)
        else:
            d[c.component][c.field][c.index] = c.template * float(t)
    return profile.model_copy(update={"model": ModelSection.model_validate(d)})


def load_samples(path: str | Path, profile: Profile, start_s: float | None = None,
                 end_s: float | None = None) -> tuple[list[S.Sample], TlogStats]:
    """The log's samples for the filter, decoded once (every run of the fit feeds them)."""
    stats = TlogStats()
    out = [s for _, s in iter_samples(path, Decoder(profile.inputs), stats, start_s, end_s)
           if not isinstance(s, S.ReferenceWindSample)]
    return out, stats


#: Columns of :func:`airspeed_run`.
RUN_COLUMNS = ("rx_s", "airspeed", "pitot", "valid", "innovation_az", "hover_rpm",
               "model_rows")


def airspeed_run(samples: list[S.Sample], profile: Profile, estimator: str) -> np.ndarray:
    """RUN_COLUMNS per filter step: the estimated airspeed, the pitot TAS (NaN without
    one), valid (0/1), the a_z model innovation [m/s^2] (NaN without), the hover RPM and
    whether any model row was fused (0/1)."""
    pipe = Pipeline(profile, estimator)
    feed = pipe.feed
    rows = []
    with collector_paused():
        for s in samples:
            r = feed(s)
            if r is not None:
                iz = r.innovations.get("accel_z")
                h = r.inputs.hover_rpm if r.inputs is not None else None
                rows.append((r.rx_s, r.airspeed_mps,
                             math.nan if r.pitot_tas_mps is None else r.pitot_tas_mps,
                             1.0 if r.valid else 0.0, math.nan if iz is None else iz[0],
                             0.0 if h is None else h,
                             1.0 if any(u.startswith("accel_") for u in r.used) else 0.0))
    return np.array(rows, dtype=float).reshape(-1, len(RUN_COLUMNS))


def _rms(run: np.ndarray, rows: np.ndarray) -> float:
    if len(rows) == 0:
        return math.nan
    e = _finite(run[rows, 1] - run[rows, 2])
    return float(np.sqrt(np.mean(e * e)))


def correlation_rows(residual: np.ndarray) -> float:
    """Integrated autocorrelation time of ``residual`` in rows (1 + 2 sum rho_k, summed
    up to the first negative rho_k; at least 1)."""
    r = residual - residual.mean()
    n = len(r)
    if n < 3 or not np.any(r):
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[:n]
    ac = ac / ac[0]
    neg = np.nonzero(ac < 0)[0]
    k = int(neg[0]) if len(neg) else n
    return max(1.0, 1.0 + 2.0 * float(ac[1:k].sum()))


@dataclass
class FitResult:
    profile: Profile
    coefficients: list[Coefficient]
    theta: np.ndarray
    sigma: np.ndarray  # posterior 1-sigma of theta
    excited: np.ndarray  # bool per coefficient
    prior: float
    n_eff: float
    fit_s: float  # seconds of fit rows
    held_s: float  # seconds of held-out rows
    hover_s: float  # seconds of hover a_z rows
    runs: int
    #: airspeed RMS against the pitot [m/s]: {"fit" | "held": {"template" | "fitted" |
    #: "kinematic": rms}}
    rms: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def scored(self) -> str:
        """The part the verdicts below judge: "held" (the held-out blocks), or "fit"
        where nothing was held out."""
        return "held" if self.held_s > 0 else "fit"

    @property
    def beats_template(self) -> bool:
        h = self.rms[self.scored]
        return not h["fitted"] > h["template"]

    @property
    def beats_kinematic(self) -> bool:
        h = self.rms[self.scored]
        return not h["fitted"] > h["kinematic"]

    def lines(self) -> list[str]:
        out = [f"{'coefficient':<18} {'template':>13} {'fitted':>13}  x template  1-sigma"]
        for c, t, s, e in zip(self.coefficients, self.theta, self.sigma, self.excited,
                              strict=True):
            fitted = f"{c.template * t:13.6g}  x{t:6.3f}    {s:.3f}" if e else \
                f"{'(kept)':>13}  not excited ({s:.3f} of prior {self.prior:.3f})"
            out.append(f"{c.name:<18} {c.template:13.6g} {fitted}")
        out.append("airspeed RMS against the pitot [m/s]   fitted part   held out")
        for k in ("kinematic", "template", "fitted"):
            name = {"kinematic": "kinematic estimator", "template": "template force model",
                    "fitted": "fitted force model"}[k]
            held = f"{self.rms['held'][k]:9.3f}" if self.held_s > 0 else f"{'-':>9}"
            out.append(f"  {name:<36} {self.rms['fit'][k]:9.3f}  {held}")
        return out


def fit(samples: list[S.Sample], template: Profile, prior: float = DEFAULT_PRIOR,
        block_s: float = 30.0, hold_out_every: int = 4,
        progress: Callable[[str], None] | None = None) -> FitResult:
    """Fit ``template``'s force model to a flight with a healthy pitot (module
    docstring). Raises FitRefused where the log cannot support a fit."""
    if template.model is None:
        raise FitRefused("the profile has no [model] section to fit")
    if not prior > 0:
        raise ValueError("prior must be > 0")
    if hold_out_every == 1 or hold_out_every < 0:
        raise ValueError("hold_out_every must be 0 (none) or >= 2")
    coefs = coefficients(template.model)
    if not coefs:
        raise FitRefused("the template's model has no nonzero coefficient to fit")
    say = progress or (lambda _m: None)
    base = airspeed_run(samples, template, "force-model")
    if not len(base):
        raise FitRefused("no filter step in the log")
    rows, held, hover = _rows(base, block_s, hold_out_every,
                              template.model.hover.min_rpm if template.model.hover else None)
    fit_s = len(rows) * ROW_SPACING_S
    if len(rows) and not base[rows, 6].any():
        raise FitRefused("the force model was never evaluated: the log lacks the inputs the "
                         "profile's [inputs] name for it (RPM, skew)")
    if fit_s < MIN_FIT_DURATION_S:
        raise FitRefused(
            f"only {fit_s:.0f} s of flight with the pitot above {MIN_FIT_AIRSPEED_MPS:g} m/s "
            f"outside the held-out blocks; at least {MIN_FIT_DURATION_S:.0f} s is needed")
    # the residual blocks: (rows of the base run, a run's residuals at those rows)
    blocks = [(rows, lambda run: run[rows, 1] - run[rows, 2])]
    if len(hover):
        blocks.append((hover, lambda run: run[hover, 4]))
    scales = [math.sqrt(_s2(f(base))) for _, f in blocks]
    n_eff = len(rows) / correlation_rows(blocks[0][1](base))
    runs = [1]

    def residuals(theta: np.ndarray, active: np.ndarray) -> np.ndarray:
        th = np.ones(len(coefs))
        th[active] = theta
        run = _aligned(airspeed_run(samples, apply(template, coefs, th), "force-model"), base)
        runs[0] += 1
        es = [_finite(f(run)) for _, f in blocks]
        if runs[0] % 10 == 0:
            say(f"run {runs[0]}: airspeed RMS {math.sqrt(float(np.mean(es[0] ** 2))):.3f} m/s")
        return np.concatenate([e / sc for e, sc in zip(es, scales, strict=True)]
                              + [(theta - 1.0) / prior])

    def solve(active: np.ndarray, x0: np.ndarray):
        sol = least_squares(residuals, x0, args=(active,),
                            bounds=(1.0 / THETA_RANGE, THETA_RANGE), diff_step=DIFF_STEP,
                            x_scale=prior, max_nfev=40 * (int(active.sum()) + 1))
        return sol, _posterior_sigma(sol, [len(r) for r, _ in blocks], scales, prior)

    sol, sigma = solve(np.ones(len(coefs), dtype=bool), np.ones(len(coefs)))
    excited = sigma <= EXCITED_SIGMA * prior
    if not excited.any():
        raise FitRefused(
            "the flight excites no coefficient (each posterior 1-sigma is above "
            f"{EXCITED_SIGMA * prior:.3f}, {EXCITED_SIGMA:.3f} of the prior's): fly turns, "
            "speed changes and transitions")
    theta = np.ones(len(coefs))
    if excited.all():
        theta[:] = sol.x
    else:
        say(f"{int((~excited).sum())} coefficients not excited, kept; solving again")
        sol, sigma[excited] = solve(excited, sol.x[excited])
        theta[excited] = sol.x
    fitted = apply(template, coefs, theta)
    kin = _aligned(airspeed_run(samples, template, "kinematic"), base)
    fit_run = _aligned(airspeed_run(samples, fitted, "force-model"), base)
    rms = {part: {"template": _rms(base, r), "fitted": _rms(fit_run, r),
                  "kinematic": _rms(kin, r)}
           for part, r in (("fit", rows), ("held", held))}
    return FitResult(fitted, coefs, theta, sigma, excited, prior, n_eff,
                     fit_s, len(held) * ROW_SPACING_S, len(hover) * ROW_SPACING_S,
                     runs[0] + 2, rms)


def _aligned(run: np.ndarray, base: np.ndarray) -> np.ndarray:
    """``run``'s rows at ``base``'s steps (by rx_s), NaN where it has none: a run whose
    filter restarted on a non-finite state skips steps."""
    if len(run) == len(base) and np.array_equal(run[:, 0], base[:, 0]):
        return run
    out = np.full_like(base, np.nan)
    i = np.clip(np.searchsorted(run[:, 0], base[:, 0]), 0, max(len(run) - 1, 0))
    hit = (run[i, 0] == base[:, 0]) if len(run) else np.zeros(len(base), dtype=bool)
    out[hit] = run[i[hit]]
    return out


def _finite(e: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(e), e, NONFINITE_RESIDUAL_MPS)


def _s2(e: np.ndarray) -> float:
    """A residual block's variance per row times its correlation time in rows."""
    e = _finite(e)
    return max(float(np.mean(e * e)), 1e-6) * correlation_rows(e)


def _rows(base: np.ndarray, block_s: float, hold_out_every: int, hover_min_rpm: float | None
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residual rows (one per ROW_SPACING_S) of valid steps: with the pitot above
    MIN_FIT_AIRSPEED_MPS, for the fit and in the held-out blocks; and, in the fit's
    blocks, hover (the pitot below that, the hover rotors at least at ``hover_min_rpm``)
    with an a_z innovation."""
    t = base[:, 0] - base[0, 0]
    tick = np.floor(t / ROW_SPACING_S)
    first = np.ones(len(t), dtype=bool)
    first[1:] = tick[1:] != tick[:-1]
    ok = first & (base[:, 3] > 0)
    fast = base[:, 2] >= MIN_FIT_AIRSPEED_MPS
    held = (np.floor(t / block_s).astype(int) % hold_out_every) == hold_out_every - 1 \
        if hold_out_every else np.zeros(len(t), dtype=bool)
    slow = ~fast & np.isfinite(base[:, 4]) & ~held
    slow &= (base[:, 5] >= hover_min_rpm) if hover_min_rpm is not None else False
    return (np.nonzero(ok & fast & ~held)[0], np.nonzero(ok & fast & held)[0],
            np.nonzero(ok & slow)[0])


def _posterior_sigma(sol, sizes: list[int], scales: list[float], prior: float
                     ) -> np.ndarray:
    """1-sigma of theta at ``sol``: (sum_b J_b^T J_b / s_b^2 + I / p^2)^-1 over the
    residual blocks b, each s_b^2 re-estimated from the solution's residuals (``_s2``)
    and J_b the Jacobian of its raw residuals."""
    n = sol.jac.shape[1]
    info = np.eye(n) / prior**2
    at = 0
    for size, sc in zip(sizes, scales, strict=True):
        jac = sol.jac[at: at + size] * sc
        info += jac.T @ jac / _s2(sol.fun[at: at + size] * sc)
        at += size
    return np.sqrt(np.diag(np.linalg.inv(info)))
