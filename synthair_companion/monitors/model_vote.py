"""Who is wrong when the pitot and the synthetic airspeed disagree: the pitot, or a
model input? (Paper Section VI.B: "The drop in precision might be attributed to a
pitot tube failure while the failure may lie within the filter itself.")

A failed model input, such as a pusher RPM that reads 0 (Table 4), drags the
force-model estimate within a few steps: the filter explains the missing thrust with
less drag, through the gust states, faster than the 0.1 Hz a_x innovation test can see
(the innovation is absorbed). The pitot is not in the filter, so it cannot do that to
the estimate. A third, model-free opinion settles it: the airspeed through the wind
the filter held while the pitot and the estimate last agreed,

    V_ref = |V_gnss - W_c|     (the norm of the air velocity needs no attitude)

with W_c the estimate's wind (mean plus gust) averaged over the agreement
(|pitot - V_syn| < agree_mps). Each opinion is taken from its own offset to V_ref over
the agreement (the pitot may read 1 m/s under the estimate in healthy flight, and the
averaged wind is not the instantaneous one):

    e_p = pitot - V_ref - <pitot - V_ref>_c,   e_s = V_syn - V_ref - <V_syn - V_ref>_c.

The vote leans to the model being wrong when the two disagree by at least
``min_disagreement_mps`` and the pitot is at most ``side_fraction`` as far from the
reference as the estimate is:

    |e_p - e_s| >= d_min   and   |e_p| <= side_fraction |e_s|.

A pitot fault leaves the estimate and the reference together (e_s stays small), so it
never leans that way. The vote is asked only while a model input is suspect (the
runner passes ``suspect``: an RPM below idle where the vehicle flies on it); while it
leans no pitot verdict is made, and held for ``time_s`` it is a model fault, which the
runner isolates and excludes. A held wind older than ``max_age_s`` is no reference
(the wind moves).
"""

from __future__ import annotations

import math

from synthair_companion.monitors.config import ModelVoteSection


class ModelVote:
    """The 2-of-3 vote of pitot, synthetic estimate and held-wind reference."""

    def __init__(self, cfg: ModelVoteSection):
        self.cfg = cfg
        #: the wind (mean plus gust, NED) held while pitot and estimate agreed, and the
        #: last time they did
        self.wind_ned_mps: tuple[float, float, float] | None = None
        self.agreed_t: float = -math.inf
        #: <pitot - V_ref> and <V_syn - V_ref> over the agreement [m/s]
        self.pitot_offset_mps = 0.0
        self.synthetic_offset_mps = 0.0
        self.reference_mps: float | None = None
        self.leaning = False
        self._since: float | None = None
        #: pitot samples on which the verdict was withheld for the model (health)
        self.withheld = 0

    def fresh(self, t_s: float) -> bool:
        """A held wind no older than max_age_s."""
        return self.wind_ned_mps is not None and t_s - self.agreed_t <= self.cfg.max_age_s

    def update(self, t_s: float, pitot_mps: float, airspeed_mps: float,
               wind_ned_mps: tuple[float, float, float],
               vel_ned_mps: tuple[float, float, float] | None, trusted: bool,
               model_quiet: bool = True, suspect: bool = True) -> bool:
        """One pitot sample against the latest estimate, whose wind (mean plus any
        gust) is ``wind_ned_mps``. ``trusted``: the estimate may be judged at all;
        ``model_quiet``: no model innovation is elevated (the held wind is refreshed
        only then: an input failing slowly drags the estimate while it still agrees
        with the pitot); ``suspect``: a model input is suspect, so the vote is asked.
        Returns whether the model is confirmed wrong (leaning that way for
        ``time_s``); ``leaning`` says whether it leans now."""
        c = self.cfg
        self.leaning, self.reference_mps = False, None
        if not c.enabled or not trusted or vel_ned_mps is None or not all(
                math.isfinite(v) for v in vel_ned_mps[:2]):
            self._since = None
            return False
        agree = (abs(pitot_mps - airspeed_mps) < c.agree_mps
                 and airspeed_mps >= c.min_airspeed_mps and model_quiet)
        restart = False
        if agree:
            # first order over wind_tau_s; restarted after a gap longer than that
            held, dt = self.wind_ned_mps, t_s - self.agreed_t
            restart = held is None or not dt < c.wind_tau_s
            if restart:
                self.wind_ned_mps = wind_ned_mps
            else:
                a = dt / c.wind_tau_s
                self.wind_ned_mps = tuple(h + a * (x - h)
                                          for h, x in zip(held, wind_ned_mps, strict=True))
            self.agreed_t = t_s
        if not self.fresh(t_s):
            self._since = None
            return False
        w = self.wind_ned_mps
        vd = vel_ned_mps[2] if math.isfinite(vel_ned_mps[2]) else w[2]
        ref = math.sqrt((vel_ned_mps[0] - w[0]) ** 2 + (vel_ned_mps[1] - w[1]) ** 2
                        + (vd - w[2]) ** 2)
        self.reference_mps = ref
        if agree:
            if restart:
                self.pitot_offset_mps = pitot_mps - ref
                self.synthetic_offset_mps = airspeed_mps - ref
            else:
                self.pitot_offset_mps += a * (pitot_mps - ref - self.pitot_offset_mps)
                self.synthetic_offset_mps += a * (airspeed_mps - ref
                                                  - self.synthetic_offset_mps)
        if not suspect:
            self._since = None
            return False
        e_p = pitot_mps - ref - self.pitot_offset_mps
        e_s = airspeed_mps - ref - self.synthetic_offset_mps
        self.leaning = (abs(e_p - e_s) >= c.min_disagreement_mps
                        and abs(e_p) <= c.side_fraction * abs(e_s))
        if not self.leaning:
            self._since = None
            return False
        self.withheld += 1
        if self._since is None:
            self._since = t_s
        return t_s - self._since >= c.time_s
