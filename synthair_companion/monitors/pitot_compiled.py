"""The compiled pitot monitor's state (pitot_kernel.py) seen from Python.

* :func:`kernel_config` -- the configuration array;
* :func:`initial_state` -- a fresh state;
* :func:`detect_state` / :func:`clear_state` -- what ``PitotMonitor._detect`` and
  ``_clear`` do to it;
* :func:`make_room` -- a free column in the GLR window array (compact when the
  live part is at most half of it, else double it);
* the views ``res``, ``cusum``, ``lift`` and ``glr`` that give callers (``synthair
  thresholds``, the tests) the readings of those parts of the state;
* :func:`lift_reference` -- the lift reference alone, for tests and tools.
"""

from __future__ import annotations

import math

import numpy as np

from synthair_companion.core.butterworth import MAX_FRACTION
from synthair_companion.monitors import glr as GLR
from synthair_companion.monitors import lift as LIFT
from synthair_companion.monitors import pitot_kernel as K
from synthair_companion.monitors.config import PitotSection
from synthair_companion.monitors.criteria import SIGNAL_RMS_TAU_S, SIGNAL_WARMUP_S
from synthair_companion.monitors.glr import GlrState

#: the GLR window array's first capacity
GLR_COLUMNS = GLR.WINDOW_COLUMNS


def kernel_config(cfg: PitotSection, dev_rms_tau_s: float, dev_rms_warmup_s: float,
                  lift_baseline_tau_s: float, lift_hold_s: float,
                  lr_tau_s: float) -> np.ndarray:
    """The configuration array of ``cfg`` and the components' constants."""
    gc, cc, lc = cfg.glr, cfg.cusum, cfg.lift
    on = {True: 1.0, False: 0.0}
    values = {
        "stuck_tol": cfg.stuck_tolerance_mps, "min_airspeed": cfg.min_airspeed_mps,
        "stuck_time": cfg.stuck_time_s, "lowpass_hz": cfg.lowpass_hz,
        "max_fraction": MAX_FRACTION, "rms_tau_s": SIGNAL_RMS_TAU_S,
        "noise_warmup_s": SIGNAL_WARMUP_S,
        "glr_noise": gc.noise_mps, "glr_threshold": gc.threshold,
        "glr_enabled": on[gc.enabled], "glr_both": on[gc.direction == "both"],
        "glr_min_rate": gc.min_rate_mps2, "glr_min_error": gc.min_error_mps,
        "glr_window": gc.window_s, "glr_baseline_tau": GLR.BASELINE_TAU_S,
        "glr_period": GLR.EVAL_PERIOD_S, "glr_min_duration": GLR.MIN_DURATION_S,
        "cusum_k": cc.k_sigma, "cusum_h": cc.threshold, "cusum_tau": cc.baseline_tau_s,
        "cusum_two_sided": on[cc.direction == "both"], "cusum_enabled": on[cc.enabled],
        "high_threshold": cfg.high.threshold, "high_time": cfg.high.time_s,
        "high_enabled": on[cfg.high.enabled],
        "low_threshold": cfg.low.threshold, "low_time": cfg.low.time_s,
        "low_enabled": on[cfg.low.enabled],
        "der_threshold": cfg.derivative.threshold, "der_time": cfg.derivative.time_s,
        "der_enabled": on[cfg.derivative.enabled],
        "noise_gain": cfg.noise_gain, "high_noise_gain": cfg.high_noise_gain,
        "low_noise_gain": cfg.low_noise_gain, "sigma_gain": cfg.sigma_gain,
        "max_sigma": cfg.max_sigma_mps, "max_flow_angle": cfg.max_flow_angle_deg,
        "recovery_s": cfg.recovery_s,
        "lift_enabled": on[lc.enabled], "lift_lowpass_hz": lc.lowpass_hz,
        "lift_tau_s": lc.tau_s, "lift_min_fz": lc.min_load_g * LIFT.G0,
        "lift_warmup_s": lc.warmup_s, "lift_rms_tau_s": LIFT.RMS_TAU_S,
        "lift_max_hover_rpm": lc.max_hover_rpm, "lift_max_rms": lc.max_rms_mps,
        "lift_k_sigma": lc.k_sigma, "lift_min_mps": lc.min_mps, "lift_time": lc.time_s,
        "dev_rms_tau_s": dev_rms_tau_s, "dev_rms_warmup_s": dev_rms_warmup_s,
        "lift_baseline_tau_s": lift_baseline_tau_s, "lift_hold_s": lift_hold_s,
        "deg2rad": math.pi / 180.0, "two": 2.0, "lr_tau_s": lr_tau_s,
        "dead_enabled": on[cfg.dead.enabled], "dead_max_reading": cfg.dead.max_reading_mps,
        "recovery_lowpass_s": cfg.recovery_lowpass_s,
        "recovery_k_sigma": cfg.recovery_k_sigma,
    }
    assert sorted(values) == sorted(K.CONFIG), set(values) ^ set(K.CONFIG)
    out = np.zeros(K.N_CONFIG)
    for name, v in values.items():
        out[K.CONFIG[name]] = v
    return out


def initial_state() -> np.ndarray:
    """A fresh state: all None / zero but the GLR's next evaluation (now) and the lift
    fit's prior."""
    st = np.zeros(K.N_STATE)
    st[K.G_NEXT_EVAL] = -math.inf
    st[K.L_TH0], st[K.L_TH1] = LIFT.PRIOR_TH0, LIFT.PRIOR_TH1
    st[K.L_P00], st[K.L_P01], st[K.L_P11] = LIFT.PRIOR_P
    return st


def lift_reference(st: np.ndarray, cf: np.ndarray, t_s: float, pitot_tas: float,
                   fz_mps2: float, alpha_rad: float, wingborne: bool,
                   learn: bool) -> float | None:
    """One step of the kernel's lift reference alone (lift.py): V_lift - V_pitot [m/s],
    or None where there is none at this sample. For tests and tools."""
    K.plain_lift_reference(st, cf, float(t_s), float(pitot_tas), float(fz_mps2),
                           float(alpha_rad), bool(wingborne), bool(learn))
    return _optional(st, K.L_HAVE_GAP, K.L_GAP)


def detect_state(st: np.ndarray, d0: float) -> None:
    """``_detect``: latched, and the healthy period starts afresh (``d0``: the
    residual around the CUSUM baseline when the fault was detected)."""
    st[K.M_FAULTY] = 1.0
    st[K.P_HEALTHY + K.PS_HAVE_SINCE] = 0.0
    st[K.M_HAVE_REC_Y] = 0.0
    st[K.M_REC_D0] = d0


def clear_state(st: np.ndarray) -> None:
    """``_clear``: not latched, the criteria and the GLR start afresh, the CUSUM sums
    restart (its baseline is kept)."""
    st[K.M_FAULTY] = 0.0
    for o in (K.P_HIGH, K.P_LOW, K.P_DER, K.P_STUCK, K.P_LIFT):
        st[o + K.PS_HAVE_SINCE] = 0.0
    K.glr_reset(st)
    st[K.C_G_POS] = st[K.C_G_NEG] = 0.0


def make_room(st: np.ndarray, buf: np.ndarray) -> np.ndarray:
    """The window array with its live columns moved to the front and at least one
    free column after them (a new, doubled array when more than half is live)."""
    i0, i1 = int(st[K.G_I0]), int(st[K.G_I1])
    live = i1 - i0
    if i0 < buf.shape[1] // 2:
        grown = np.empty((3, 2 * buf.shape[1]))
        grown[:, :live] = buf[:, i0:i1]
        buf = grown
    else:
        buf[:, :live] = buf[:, i0:i1].copy()
    st[K.G_I0], st[K.G_I1] = 0.0, float(live)
    return buf


def window(st: np.ndarray, buf: np.ndarray) -> np.ndarray:
    """The GLR window: rows t [s], d [m/s], dt [s] of the last ``window_s``."""
    return buf[:, int(st[K.G_I0]):int(st[K.G_I1])]


def _optional(st: np.ndarray, have: int, at: int) -> float | None:
    """``st[at]``, or None where its flag ``st[have]`` says the object held None."""
    return float(st[at]) if st[have] else None


class ResidualView:
    """The filtered residual's readings (read-only)."""

    __slots__ = ("_st", "_cfg")

    def __init__(self, st: np.ndarray, cfg: np.ndarray):
        self._st, self._cfg = st, cfg

    @property
    def value(self) -> float:
        return float(self._st[K.R_VALUE])

    @property
    def derivative(self) -> float:
        return float(self._st[K.R_DERIVATIVE])

    @property
    def noise_known(self) -> bool:
        return bool(self._st[K.R_LEARNT_S] >= self._cfg[K.K_NOISE_WARMUP_S])

    @property
    def derivative_rms(self) -> float:
        return math.sqrt(self._st[K.R_MS])

    @property
    def value_rms(self) -> float:
        return math.sqrt(self._st[K.R_VS]) if self.noise_known else 0.0


class CusumView:
    """The CUSUM's readings (read-only)."""

    __slots__ = ("_st",)

    def __init__(self, st: np.ndarray):
        self._st = st

    @property
    def baseline(self) -> float | None:
        return _optional(self._st, K.C_HAVE_BASELINE, K.C_BASELINE)

    @property
    def g_pos(self) -> float:
        return float(self._st[K.C_G_POS])

    @property
    def g_neg(self) -> float:
        return float(self._st[K.C_G_NEG])

    @property
    def statistic(self) -> float:
        return max(self.g_pos, self.g_neg)


class LiftView:
    """The lift reference's readings (read-only)."""

    __slots__ = ("_st", "_cfg")

    def __init__(self, st: np.ndarray, cfg: np.ndarray):
        self._st, self._cfg = st, cfg

    @property
    def gap_mps(self) -> float | None:
        return _optional(self._st, K.L_HAVE_GAP, K.L_GAP)

    @property
    def v_lift_mps(self) -> float | None:
        return _optional(self._st, K.L_HAVE_GAP, K.L_VLIFT)

    @property
    def gap_rms_mps(self) -> float | None:
        st = self._st
        if st[K.L_MS_N] >= self._cfg[K.K_LIFT_WARMUP_S] / 2:
            return math.sqrt(st[K.L_MS])
        return None


class GlrView:
    """The ramp GLR's readings (read-only)."""

    __slots__ = ("_st",)

    def __init__(self, st: np.ndarray):
        self._st = st

    @property
    def baseline(self) -> float | None:
        return _optional(self._st, K.G_HAVE_BASELINE, K.G_BASELINE)

    @property
    def last(self) -> GlrState:
        st = self._st
        return GlrState(float(st[K.G_STATISTIC]), float(st[K.G_SLOPE]),
                        float(st[K.G_ERROR]), float(st[K.G_ONSET]))
