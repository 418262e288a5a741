"""The pitot messages of one autopilot -> samples in SI units, for the decoder
(:mod:`synthair_companion.mavlink.decode`):

- differential pressure [hPa -> Pa] (SCALED_PRESSURE/SCALED_PRESSURE2 ``press_diff``,
  PX4's HIGHRES_IMU ``diff_pressure``) -> PitotSample, EAS = sqrt(ratio * dp)
  (:func:`~synthair_companion.core.airdata.pitot_eas`) and TAS = EAS * EAS2TAS;
- the airspeed the autopilot reports [m/s] (AIRSPEED of the profile's sensor id,
  VFR_HUD) -> PitotSample, taken as EAS or TAS as the profile says;
- the static pressure [hPa -> Pa] (``press_abs``, ``abs_pressure``) -> AirSample.

The factors in force, kept here: the pitot ratio is AIRSPEED_AUTOCAL's ``ratio`` once
one came, else the latest PARAM_VALUE ARSPD_RATIO / ARSPD1_RATIO, else the profile's
``pitot_ratio``; EAS -> TAS is AIRSPEED_AUTOCAL's ``EAS2TAS`` for 30 s after it came,
else ISA from the static pressure, else 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from math import isfinite

from synthair_companion.core import samples as S
from synthair_companion.core.airdata import eas2tas, pitot_eas
from synthair_companion.mavlink.timebase import TimeBase
from synthair_companion.settings.profile import InputsSection


class PitotDecoder:
    """The pitot part of a decoder. ``use(kind, priority, mtype, t)``: the decoder's
    failover between the sources of an input; ``reject(why)``: count a rejected
    sample."""

    def __init__(self, inputs: InputsSection, time: TimeBase,
                 use: Callable[[str, list[str], str, float], bool],
                 reject: Callable[[str], None]) -> None:
        self.inputs = inputs
        self._time = time
        self._use = use
        self._reject = reject
        self._ratio = inputs.pitot_ratio
        self._ratio_from_autocal = False
        self._eas2tas: float | None = None
        self._eas2tas_t = -math.inf
        self._static_pa: float | None = None

    @property
    def ratio(self) -> float:
        """The pitot ratio in force."""
        return self._ratio

    def eas2tas_at(self, t: float) -> float:
        """The EAS -> TAS factor in force at ``t`` [s]."""
        if self._eas2tas is not None and t - self._eas2tas_t < 30.0:
            return self._eas2tas
        if self._static_pa is not None and self._static_pa > 1000.0:
            return eas2tas(self._static_pa)
        return 1.0

    def _from_dp(self, t, rx_s, dp_pa, src):
        if not isfinite(dp_pa) or abs(dp_pa) > 20_000.0:
            self._reject(f"{src}: invalid differential pressure")
            return []
        eas = pitot_eas(dp_pa, self._ratio)
        return [S.PitotSample(t, rx_s, eas * self.eas2tas_at(t), eas, src)]

    def _reported(self, t, rx_s, value, src):
        if not isfinite(value) or not 0.0 <= value < 150.0:
            self._reject(f"{src}: invalid airspeed")
            return []
        k = self.eas2tas_at(t)
        if self.inputs.reported_airspeed_is_eas:
            return [S.PitotSample(t, rx_s, value * k, value, src)]
        return [S.PitotSample(t, rx_s, value, value / k, src)]

    # ------------------------------------------------------------------ messages
    def highres_imu(self, m, t, rx_s):
        """PX4 reports the pitot differential pressure in HIGHRES_IMU (the decoder
        reads its IMU; ``t``: its stamp)."""
        if ("HIGHRES_IMU" in self.inputs.pitot and isfinite(m.diff_pressure)
                and isfinite(m.abs_pressure)):
            if m.abs_pressure > 0:
                self._static_pa = m.abs_pressure * 100.0
            if self._use("pitot", self.inputs.pitot, "HIGHRES_IMU", t):
                return self._from_dp(t, rx_s, m.diff_pressure * 100.0, "HIGHRES_IMU")
        return []

    def scaled_pressure(self, m, rx_s):
        mtype = m.get_type()
        t = self._time.stamp_message(m, mtype, rx_s)
        if t is None:  # off the autopilot's clock (timebase.BootClock)
            self._reject("time jump")
            return []
        out: list[S.Sample] = []
        if isfinite(m.press_abs) and m.press_abs > 10.0:
            self._static_pa = m.press_abs * 100.0
            out.append(S.AirSample(t, rx_s, self._static_pa, None, mtype))
        if self._use("pitot", self.inputs.pitot, mtype, t):
            out += self._from_dp(t, rx_s, m.press_diff * 100.0, mtype)
        return out

    def airspeed(self, m, rx_s):
        if m.id != self.inputs.pitot_airspeed_id:  # another sensor: not the pitot
            return []
        t = self._time.now(rx_s)
        if not self._use("pitot", self.inputs.pitot, "AIRSPEED", t):
            return []
        return self._reported(t, rx_s, m.airspeed, "AIRSPEED")

    def vfr_hud(self, m, t, rx_s):
        """VFR_HUD's airspeed (the decoder reads its throttle; ``t``: its stamp)."""
        if self._use("pitot", self.inputs.pitot, "VFR_HUD", t):
            return self._reported(t, rx_s, m.airspeed, "VFR_HUD")
        return []

    def autocal(self, m, rx_s):
        t = self._time.now(rx_s)
        if (isfinite(m.ratio) and isfinite(m.EAS2TAS) and 0.5 < m.ratio < 10.0
                and 0.5 < m.EAS2TAS < 3.0):
            self._ratio = m.ratio
            self._ratio_from_autocal = True
            self._eas2tas = m.EAS2TAS
            self._eas2tas_t = t
        return []

    def param(self, m, rx_s):
        name = m.param_id.decode() if isinstance(m.param_id, bytes) else m.param_id
        if name in ("ARSPD_RATIO", "ARSPD1_RATIO") and not self._ratio_from_autocal:
            if isfinite(m.param_value) and 0.5 < m.param_value < 10.0:
                self._ratio = m.param_value
        return []
