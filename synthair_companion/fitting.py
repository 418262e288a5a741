"""Identification of force-model coefficients from a flight with a healthy pitot.

Every model term of Section IV is linear in its coefficients once the wing's
skew term (sin^2 L + K3) is held at the template's K3, so each body axis is one
linear least-squares problem (paper Appendix A fits the same forms to wind-tunnel
data):

    m a_x = Kx_fus u|u| + Kx_hov u [hover on] + K1 w^2 + K2 w u + K3 u [prop on]
            + S_x u|u| (Kx0 + Kx1 a + Kx2 a^2)
    m a_z = Kz_hov w_h^2 + S_z Va^2 (Kz0 + Kz1 a + Kz2 a^2)
    m a_y = Ky_beta beta Va^2 + Ky_hov v [hover on] + Ky_w cos^2 L sin L u|u|

The air velocity is the pitot's true airspeed along the direction of the kinematic
estimate (its angle of attack and sideslip); the measured specific force and every
regressor are low-passed with the same zero-phase filter, so the pitot's turbulence
noise does not bias the fit more than it must. Only the components the template
profile has are fitted; where two terms cannot be told apart (fuselage and wing
drag are both u|u|), the fuselage keeps its template value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, filtfilt

from synthair_companion.offline import OfflineRun
from synthair_companion.settings.profile import Profile

#: Rows below this pitot airspeed are left out: a pitot reads noise near zero.
MIN_FIT_AIRSPEED_MPS = 8.0
#: Zero-phase low-pass cutoff of the fit data [Hz].
FIT_LOWPASS_HZ = 1.0


@dataclass
class AxisFit:
    names: list[str]
    coefficients: list[float]
    rms_before: float  # m/s^2: the template model's residual
    rms_after: float  # m/s^2: the fitted model's residual
    n: int


@dataclass
class FitReport:
    rows: int
    axes: dict[str, AxisFit] = field(default_factory=dict)

    def lines(self) -> list[str]:
        out = [f"rows used: {self.rows}"]
        for ax, f in self.axes.items():
            cs = ", ".join(f"{n}={c:.6g}" for n, c in zip(f.names, f.coefficients, strict=True))
            out.append(f"  a_{ax}: RMS {f.rms_before:.3f} -> {f.rms_after:.3f} m/s^2 ({cs})")
        return out


def collect(run: OfflineRun, profile: Profile) -> dict[str, np.ndarray]:
    """Time series for the fit from a kinematic run over the log
    (``process_tlog(log, profile, "kinematic")``)."""
    rows = []
    for r in run.results:
        inp = r.inputs
        if not r.valid or r.pitot_tas_mps is None or r.pitot_tas_mps < MIN_FIT_AIRSPEED_MPS:
            continue
        if inp is None:
            continue
        va_est = math.sqrt(sum(x * x for x in r.vel_body_mps))
        if va_est < 1.0:
            continue
        k = r.pitot_tas_mps / va_est
        rows.append((
            r.t_s, *(x * k for x in r.vel_body_mps), *inp.accel,
            inp.pusher_rpm if inp.pusher_rpm is not None else 0.0,
            inp.hover_rpm if inp.hover_rpm is not None else 0.0,
            inp.skew_rad if inp.skew_rad is not None else profile.fixed_skew_rad(),
        ))
    if len(rows) < 50:
        raise ValueError(f"only {len(rows)} usable rows (in flight, converged, pitot above "
                         f"{MIN_FIT_AIRSPEED_MPS:.0f} m/s): not enough to fit a model")
    a = np.array(rows)
    names = ("t", "u", "v", "w", "ax", "ay", "az", "rpm_p", "rpm_h", "skew")
    return {n: a[:, i] for i, n in enumerate(names)}


def _lowpass(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    fs = 1.0 / float(np.median(np.diff(t)))
    fc = min(FIT_LOWPASS_HZ, 0.4 * fs)
    b, a = butter(2, fc, fs=fs)
    return filtfilt(b, a, x) if len(x) > 3 * max(len(a), len(b)) else x


def fit(data: dict[str, np.ndarray], profile: Profile) -> tuple[Profile, FitReport]:
    m = profile.model
    if m is None:
        raise ValueError("the profile has no [model] section to fit")
    mass = profile.vehicle.mass_kg
    t = data["t"]
    u, v, w = data["u"], data["v"], data["w"]
    va2 = u * u + v * v + w * w
    va = np.sqrt(va2)
    alpha = np.clip(np.arctan2(w, u), -math.radians(m.alpha_limit_deg),
                    math.radians(m.alpha_limit_deg))
    beta = np.arcsin(np.clip(v / np.maximum(va, 1e-3), -1, 1))
    uu = u * np.abs(u)
    rp, rh, sk = data["rpm_p"], data["rpm_h"], data["skew"]
    s2 = np.sin(sk) ** 2
    lp = lambda x: _lowpass(x, t)  # noqa: E731
    target = {ax: lp(data[f"a{ax}"]) * mass for ax in "xyz"}
    upd: dict = {k: (getattr(m, k).model_dump() if getattr(m, k) else None)
                 for k in ("fuselage", "hover", "propeller", "wing")}
    report = FitReport(rows=len(t))

    def solve(ax: str, cols: list[tuple[str, np.ndarray]], fixed: np.ndarray, template):
        y = target[ax] - lp(fixed)
        x = np.column_stack([lp(c) for _, c in cols])
        coef, *_ = np.linalg.lstsq(x, y, rcond=None)
        before = target[ax] - lp(fixed) - x @ np.array(template)
        after = y - x @ coef
        report.axes[ax] = AxisFit([n for n, _ in cols], [float(c) for c in coef],
                                  float(np.sqrt(np.mean(before**2))) / mass,
                                  float(np.sqrt(np.mean(after**2))) / mass, len(y))
        return coef

    # x axis
    cols, tmpl = [], []
    fixed = np.zeros_like(u)
    if upd["fuselage"]:
        fixed = fixed + upd["fuselage"]["kx"] * uu
    if upd["hover"]:
        on = (rh >= upd["hover"]["min_rpm"]).astype(float)
        cols.append(("hover.kx", u * on))
        tmpl.append(upd["hover"]["kx"])
    if upd["propeller"]:
        on = (rp >= upd["propeller"]["min_rpm"]).astype(float)
        cols += [("propeller.k1", rp * rp * on), ("propeller.k2", rp * u * on),
                 ("propeller.k3", u * on)]
        tmpl += [upd["propeller"][k] for k in ("k1", "k2", "k3")]
    if upd["wing"]:
        sx = s2 + upd["wing"]["kx"][3]
        cols += [("wing.kx0", uu * sx), ("wing.kx1", uu * sx * alpha),
                 ("wing.kx2", uu * sx * alpha**2)]
        tmpl += list(upd["wing"]["kx"][:3])
    if cols and m.fuse_axes[0]:
        c = solve("x", cols, fixed, tmpl)
        _store(upd, cols, c)
    # z axis
    cols, tmpl = [], []
    if upd["hover"]:
        cols.append(("hover.kz", rh * rh))
        tmpl.append(upd["hover"]["kz"])
    if upd["wing"]:
        sz = s2 + upd["wing"]["kz"][3]
        cols += [("wing.kz0", va2 * sz), ("wing.kz1", va2 * sz * alpha),
                 ("wing.kz2", va2 * sz * alpha**2)]
        tmpl += list(upd["wing"]["kz"][:3])
    if cols and m.fuse_axes[2]:
        c = solve("z", cols, np.zeros_like(u), tmpl)
        _store(upd, cols, c)
    # y axis
    cols, tmpl = [], []
    if upd["fuselage"]:
        cols.append(("fuselage.ky_beta", beta * va2))
        tmpl.append(upd["fuselage"]["ky_beta"])
    if upd["hover"]:
        on = (rh >= upd["hover"]["min_rpm"]).astype(float)
        cols.append(("hover.ky", v * on))
        tmpl.append(upd["hover"]["ky"])
    if cols and m.fuse_axes[1]:
        c = solve("y", cols, np.zeros_like(u), tmpl)
        _store(upd, cols, c)
    model = m.model_copy(update={k: (type(getattr(m, k)).model_validate(val) if val else None)
                                 for k, val in upd.items()})
    # The fitted model's residual scatter is its measurement noise (paper V.B: sensor
    # plus modelling noise), in (m/s^2)^2 per axis.
    r = list(profile.noise.r_accel_model)
    for i, ax in enumerate("xyz"):
        if ax in report.axes:
            r[i] = max(report.axes[ax].rms_after ** 2, 1e-4)
    noise = profile.noise.model_copy(update={"r_accel_model": r})
    return profile.model_copy(update={"model": model, "noise": noise}), report


def _store(upd: dict, cols, coef) -> None:
    for (name, _), c in zip(cols, coef, strict=True):
        comp, key = name.split(".")
        if comp == "wing":
            arr, i = ("kx", int(key[2])) if key.startswith("kx") else ("kz", int(key[2]))
            upd["wing"][arr][i] = float(c)
        else:
            upd[comp][key] = float(c)
