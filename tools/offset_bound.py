#!/usr/bin/env python3
"""How well can a GNSS/IMU estimator learn a constant airspeed offset in gusty air?
(issue 4: why the forward-flight target is not met on every perturbed airframe)

A force model whose coefficients are off by +-15 % gives an airspeed biased by a
nearly constant offset delta in forward flight (1.1-1.9 m/s on the failing seeds of
``tools/sim_accuracy.py``). The only absolute airspeed reference without a pitot is
the GNSS ground velocity over turns: with the model's air velocity a + delta d (d the
unit air-velocity direction, horizontal), the implied wind

    z(t) = v_ground(t) - (a(t) + delta d(t)) = w_mean + g(t) - delta d(t)

is a constant plus the gust g(t) minus delta along the flight direction. Turns make
delta observable against w_mean, but the gust is correlated over L/V (about 12 s at
17 m/s), so a 140 s forward leg holds only a dozen independent gust samples.

For each seed this takes the simulator's exact truth (ground velocity, mean wind,
gust), samples the forward phase at 1 Hz and computes the generalized least-squares
estimate of (w_mean, delta) with the gust's own first-order Gauss-Markov covariance
(sigma_g, L_g: the Dryden values of the ``vsqp`` profile) plus white model noise: what
a Kalman filter with a constant offset state beside the gust states converges to,
given perfect sensors and everything else known. Two numbers per seed:

* the Cramer-Rao sigma: the floor the gust statistics set on any unbiased learner of
  delta, if the flight directions did not depend on the gusts;
* the GLS error on this very air: what the gust realisation leaves on the learnt
  offset. It comes out with the same sign on every seed, far beyond the Cramer-Rao
  sigma. Our reading: the vehicle holds its ground path, so its heading (the
  air-velocity direction d) answers each gust, d and g are correlated, and the
  filter's model (like this fit) assumes they are not. With the ground track as d
  instead the sign turns (seeds 2-6: -0.84 to -1.26 m/s), which fits that reading.

    .venv/bin/python tools/offset_bound.py [--seeds 1 2 ... 12] [--white 0.3]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from synthair_companion.settings.profile import load_profile
from synthair_companion.sim import SimConfig
from synthair_companion.sim.engine import RECORD_COLUMNS, Simulation

COL = {c: i for i, c in enumerate(RECORD_COLUMNS)}
#: Forward flight as in the truth's phases (skew >= 80 deg, paper Table 6), airborne.
FORWARD_SKEW_DEG = 80.0
SAMPLE_S = 1.0


def offset_bound(seed: int, scenario: str, sigma_g: float, length_m: float,
                 white_mps: float) -> tuple[float, float, int]:
    """(GLS error of the learnt offset [m/s], Cramer-Rao sigma [m/s], samples)."""
    sim = Simulation(SimConfig(scenario, seed=seed, record=True))
    for _ in sim.steps():
        pass
    r = np.array(sim.record)
    fwd = ((np.degrees(r[:, COL["skew"]]) >= FORWARD_SKEW_DEG) & (r[:, COL["on_ground"]] < 0.5)
           & (r[:, COL["tas_true"]] > 5.0))
    step = max(int(round(SAMPLE_S / sim.dt)), 1)
    i = np.flatnonzero(fwd)[::step]
    # the true horizontal air velocity and its direction (record: wm mean, wt gust)
    an = r[i, COL["vn"]] - r[i, COL["wmn"]] - r[i, COL["wtn"]]
    ae = r[i, COL["ve"]] - r[i, COL["wme"]] - r[i, COL["wte"]]
    va = np.hypot(an, ae)
    dn, de = an / va, ae / va
    t = r[i, COL["t"]]
    n = len(t)
    tau = length_m / float(np.mean(va))
    k = sigma_g**2 * np.exp(-np.abs(t[:, None] - t[None, :]) / tau) + white_mps**2 * np.eye(n)
    k_inv = np.linalg.inv(k)
    # z = [z_n; z_e] = A (w_n, w_e, delta) + [g_n; g_e]; gusts independent per axis
    a = np.zeros((2 * n, 3))
    a[:n, 0], a[n:, 1] = 1.0, 1.0
    a[:n, 2], a[n:, 2] = -dn, -de
    info = np.zeros((3, 3))
    rhs = np.zeros(3)
    for rows, g in ((slice(0, n), r[i, COL["wtn"]]), (slice(n, 2 * n), r[i, COL["wte"]])):
        info += a[rows].T @ k_inv @ a[rows]
        rhs += a[rows].T @ k_inv @ g
    cov = np.linalg.inv(info)
    err = cov @ rhs  # the estimate's error: what the gusts alone put into it
    return float(err[2]), float(np.sqrt(cov[2, 2])), n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="vsqp-transition")
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(1, 13)))
    ap.add_argument("--white", type=float, default=0.3,
                    help="white model/sensor noise of the implied wind at 1 Hz [m/s]")
    args = ap.parse_args(argv)
    noise = load_profile("vsqp").noise
    sg, lg = noise.gust_sigma_mps, noise.gust_length_m
    print(f"{args.scenario}: GLS estimate of a constant airspeed offset over the forward "
          f"phase, gusts as Gauss-Markov sigma {sg} m/s, L {lg} m, white {args.white} m/s")
    print(f"{'seed':>4}  {'samples':>7}  {'error [m/s]':>11}  {'CRB sigma [m/s]':>15}")
    errs = []
    for seed in args.seeds:
        e, s, n = offset_bound(seed, args.scenario, sg, lg, args.white)
        errs.append(e)
        print(f"{seed:>4}  {n:>7}  {e:>+11.2f}  {s:>15.2f}", flush=True)
    e = np.array(errs)
    print(f"GLS error RMS {np.sqrt(np.mean(e**2)):.2f} m/s, |error| {np.min(np.abs(e)):.2f}-"
          f"{np.max(np.abs(e)):.2f} m/s; {int(np.sum(np.abs(e) > 0.9))} of {len(e)} seeds "
          "above the 0.9 m/s forward target from the learnt offset alone")
    return 0


if __name__ == "__main__":
    sys.exit(main())
