"""Accuracy tables and the report plot: airspeed (truth / pitot / synthetic with its
2-sigma band), the pitot residual against the detection thresholds, and the wind, with
every fault transition marked."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from synthair_companion.core.pipeline import StepResult
from synthair_companion.evaluation.metrics import error_stats
from synthair_companion.evaluation.truth import PHASES, at, phase_at
from synthair_companion.monitors.config import PitotSection
from synthair_companion.monitors.events import Event


def phase_table(results: Sequence[StepResult], truth: dict) -> dict[str, object]:
    """RMS against truth per phase, valid outputs in the air only."""
    t = np.array([r.rx_s for r in results])
    est = np.array([r.airspeed_mps for r in results])
    valid = np.array([r.valid for r in results], dtype=bool)
    tas = at(truth, "tas_true_mps", t)
    ph = phase_at(truth, t)
    in_air = at(truth, "in_air", t) > 0.5 if "in_air" in truth else np.ones(len(t), bool)
    table = {}
    for name in (*PHASES, "overall"):
        sel = valid & in_air & ((ph == name) if name != "overall" else True)
        table[name] = error_stats(est[sel], tas[sel])
    return table


def plot(results: Sequence[StepResult], events: Sequence[Event], path: Path,
         truth: dict | None = None, pitot_cfg: PitotSection | None = None,
         title: str = "", t0_s: float | None = None,
         t0_label: str = "the log's first record") -> Path:
    """``t0_s``: the time axis origin on the results' time base (the log's first
    record, the simulation's start), so the plot's times are the ones the summary and
    the fault specs use; None: the first result."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - matplotlib is in the report extra
        raise RuntimeError("plots need matplotlib: pip install 'synthair-companion[report]'"
                           ) from exc
    cfg = pitot_cfg or PitotSection()
    t_abs = np.array([r.rx_s for r in results])
    t0 = t_abs[0] if t0_s is None else t0_s
    t = t_abs - t0
    est = np.array([r.airspeed_mps for r in results])
    sig = np.array([r.airspeed_sigma_mps for r in results])
    pit = np.array([np.nan if r.pitot_tas_mps is None else r.pitot_tas_mps for r in results])
    wind = np.array([r.wind_ned_mps for r in results])
    fig, ax = plt.subplots(3, 1, figsize=(12, 9), sharex=True,
                           gridspec_kw={"height_ratios": [3, 2, 2]})
    a = ax[0]
    if truth is not None:
        a.plot(t, at(truth, "tas_true_mps", t_abs), color="k", lw=1.2, label="true airspeed")
    a.plot(t, pit, color="tab:orange", lw=0.8, alpha=0.8, label="pitot")
    a.plot(t, est, color="tab:blue", lw=1.2, label="synthetic (no pitot)")
    a.fill_between(t, est - 2 * sig, est + 2 * sig, color="tab:blue", alpha=0.2,
                   label="synthetic +-2 sigma")
    a.set_ylabel("airspeed [m/s]")
    a.legend(loc="upper left", fontsize=8, ncol=4)
    a.set_title(title or "synthair-companion")
    b = ax[1]
    b.plot(t, pit - est, color="tab:purple", lw=0.8, label="pitot - synthetic")
    for z, style, lab in ((cfg.high.threshold, "--", f"high {cfg.high.threshold:g} m/s"),
                          (cfg.low.threshold, ":", f"low {cfg.low.threshold:g} m/s")):
        b.axhline(z, color="tab:red", ls=style, lw=0.8, label=lab)
        b.axhline(-z, color="tab:red", ls=style, lw=0.8)
    b.set_ylabel("residual [m/s]")
    b.legend(loc="upper left", fontsize=8, ncol=3)
    c = ax[2]
    for i, (lab, col) in enumerate((("north", "tab:green"), ("east", "tab:brown"))):
        c.plot(t, wind[:, i], color=col, lw=1.0, label=f"wind {lab} (estimate)")
        key = ("wind_n_mps", "wind_e_mps")[i]
        if truth is not None and key in truth:
            c.plot(t, at(truth, key, t_abs), color=col, lw=0.8, ls="--", label=f"{lab} (true)")
    c.set_ylabel("wind [m/s]")
    c.set_xlabel(f"time [s] from {t0_label}" if t0_s is not None
                 else f"time [s] after {t0:.1f}")
    c.legend(loc="upper left", fontsize=8, ncol=4)
    for e in events:
        x = e.t_s - t0
        col = "tab:red" if e.state == "detected" else "tab:green"
        for axis in ax:
            axis.axvline(x, color=col, lw=0.8, alpha=0.7)
        # on a white box just inside the top edge: over the curves it would be unreadable
        ax[0].annotate(f"{e.kind.replace('_fault', '')} {e.state}", (x, 0.98),
                       xycoords=("data", "axes fraction"), fontsize=7, rotation=90,
                       va="top", ha="right", color=col,
                       bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none",
                             "alpha": 0.85})
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
