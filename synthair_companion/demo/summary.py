"""The demo's end: numbers against the simulator's truth, the detection of each
injected fault, what the ground station and the Zenoh subscriber received, the plot.
Every number comes from the run just made (:class:`synthair_companion.demo.runner.
DemoRun`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from synthair_companion.demo.runner import DemoRun, severity_name
from synthair_companion.evaluation.metrics import error_stats
from synthair_companion.evaluation.truth import PHASES, at, phase_at
from synthair_companion.monitors.config import PitotSection
from synthair_companion.sim.config import TRUTH_COLUMNS

#: Below this fraction of the simulator's frames received, the summary warns (at 1x
#: and on a quiet machine the daemon takes them all; UDP drops the rest).
LOSS_WARN_FRACTION = 0.95
#: Fault target of the simulator -> event kind of the monitors.
EVENT_KIND = {"pitot": "pitot_fault", "gnss": "gnss_fault", "rpm": "rpm_fault",
              "hover_rpm": "rpm_fault", "skew": "skew_fault", "accel": "accel_fault"}


def truth_arrays(rows: list[tuple]) -> dict[str, np.ndarray]:
    """The collected truth rows as :func:`synthair_companion.evaluation.truth.read_truth`
    returns a truth CSV (``phase`` as text)."""
    out: dict[str, np.ndarray] = {}
    for i, name in enumerate(TRUTH_COLUMNS):
        col = [r[i] for r in rows]
        out[name] = np.array(col) if name == "phase" else np.array(col, dtype=float)
    return out


def _stats(x: np.ndarray, ref: np.ndarray) -> dict[str, Any]:
    s = error_stats(x, ref)
    return {"n": s.n, "rms_mps": s.rms, "mean_mps": s.mean, "max_abs_mps": s.max_abs}


def compute(run: DemoRun, faults: list, t0_epoch: float) -> dict[str, Any]:
    """The summary as a JSON-ready dict (``summary.json``)."""
    out: dict[str, Any] = {"sim_duration_s": run.sim_duration_s,
                           "sim_time_reached_s": run.sim_stats.sim_time_s,
                           "interrupted": run.interrupted, "steps": len(run.results)}
    truth = truth_arrays(run.truth_rows) if len(run.truth_rows) > 1 else None
    phases: dict[str, Any] = {}
    fault_window: dict[str, Any] = {}
    if truth is not None and run.results:
        t = np.array([r.rx_s for r in run.results])
        est = np.array([r.airspeed_mps for r in run.results])
        pit = np.array([np.nan if r.pitot_tas_mps is None else r.pitot_tas_mps
                        for r in run.results])
        valid = np.array([r.valid for r in run.results], dtype=bool)
        inside = t <= truth["t_s"][-1] + 0.1
        tas = at(truth, "tas_true_mps", t)
        ph = phase_at(truth, t)
        in_air = at(truth, "in_air", t) > 0.5
        pitot_bad = at(truth, "pitot_fault", t) > 0.5
        base = valid & in_air & inside
        for name in (*PHASES, "overall"):
            sel = base & ((ph == name) if name != "overall" else True)
            phases[name] = {"synthetic": _stats(est[sel], tas[sel]),
                            "pitot": _stats(pit[sel], tas[sel])}
        if pitot_bad.any():
            sel = base & pitot_bad
            fault_window = {"synthetic": _stats(est[sel], tas[sel]),
                            "pitot": _stats(pit[sel], tas[sel])}
    out["phases"] = phases
    out["pitot_fault_window"] = fault_window
    det = []
    for f in faults:
        kind = EVENT_KIND.get(f.target, f"{f.target}_fault")
        start = float(f.t_start_s)
        end = None if f.t_end_s is None or not math.isfinite(f.t_end_s) else float(f.t_end_s)
        reached = run.sim_stats.sim_time_s >= start
        evs = [(e.t_s - t0_epoch, e) for e in run.events if e.kind == kind]
        # the failure (the action); the first warning of either stage before it
        hit = next(((t, e) for t, e in evs if e.state == "detected" and e.stage == "failed"
                    and t >= start - 1.0), None)
        warn = next(((t, e) for t, e in evs if e.state == "detected" and t >= start - 1.0),
                    None)
        cleared = None
        if hit is not None:
            cleared = next(((t, e) for t, e in evs if e.state == "cleared" and t > hit[0]),
                           None)
        det.append({
            "fault": str(f), "kind": kind, "onset_s": start, "end_s": end,
            "reached": reached,
            "detected_s": None if hit is None else hit[0],
            "detection_delay_s": None if hit is None else hit[0] - start,
            "criterion": None if hit is None else hit[1].criterion,
            "suspect_s": (None if warn is None or warn[1].stage != "suspect"
                          else warn[0]),
            "suspect_criterion": (None if warn is None or warn[1].stage != "suspect"
                                  else warn[1].criterion),
            "cleared_s": None if cleared is None else cleared[0],
            "cleared_after_end_s": (None if cleared is None or end is None
                                    else cleared[0] - end),
        })
    out["faults"] = det
    out["events"] = [{"t_s": e.t_s - t0_epoch, "kind": e.kind, "state": e.state,
                      "stage": e.stage, "criterion": e.criterion} for e in run.events]
    out["statustext"] = [{"sim_t_s": s.sim_t_s, "severity": severity_name(s.severity),
                          "text": s.text} for s in run.statustexts]
    out["zenoh"] = {"samples": sum(run.zenoh_counts.values()), "by_topic": run.zenoh_counts,
                    "events": len(run.zenoh_events), "error": run.zenoh_error}
    out["daemon"] = run.daemon_counters
    out["gcs_messages"] = run.gcs_messages
    out["sim"] = {"frames_sent": run.sim_stats.frames_sent,
                  "commands": {str(k): v for k, v in run.sim_stats.commands.items()},
                  "acks_sent": run.sim_stats.acks_sent}
    out["startup_s"] = run.startup_s
    out["flight_wall_s"] = run.flight_wall_s
    return out


def make_plot(run: DemoRun, path: Path, pitot_cfg: PitotSection, title: str,
              t0_epoch: float | None = None) -> Path | None:
    """The report plot (airspeed true / pitot / synthetic +-2 sigma, residual with the
    thresholds, wind, fault markers), its time axis from ``t0_epoch`` (the simulated
    flight's start: the summary's and the fault specs' times); None when there is
    nothing to plot."""
    from synthair_companion.evaluation.report import plot

    if len(run.results) < 2 or len(run.truth_rows) < 2:
        return None
    return plot(run.results, run.events, path, truth_arrays(run.truth_rows), pitot_cfg, title,
                t0_s=t0_epoch, t0_label="the start of the simulated flight")


def _num(x: float | None, fmt: str = ".2f") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, fmt)


def format_summary(s: dict[str, Any], files: dict[str, Path | None], wall_s: float,
                   speed: float) -> str:
    """The text printed at the end of the demo."""
    lines = ["", "=" * 78, "synthair demo: summary of this run", "=" * 78]
    reached = s["sim_time_reached_s"]
    flight_wall = s["flight_wall_s"]
    eff = reached / flight_wall if flight_wall > 0 else float("nan")
    lines.append(f"flight: {reached:.1f} of {s['sim_duration_s']:.0f} s simulated in "
                 f"{flight_wall:.1f} s ({eff:.1f}x, asked {speed:g}x)"
                 + ("  ** interrupted **" if s["interrupted"] else ""))
    d = s["daemon"]
    if d:
        lines.append(f"daemon: {d.get('messages', 0)} MAVLink messages in, {d.get('steps', 0)} "
                     f"filter steps, {d.get('airspeed_sent', 0)} AIRSPEED / "
                     f"{d.get('wind_sent', 0)} WIND_COV / {d.get('statustext_sent', 0)} "
                     f"STATUSTEXT sent, {d.get('handler_errors', 0)} errors")
        sent = s.get("sim", {}).get("frames_sent", 0)
        got = d.get("messages", 0)
        if sent and got < LOSS_WARN_FRACTION * sent:
            # UDP drops what the daemon cannot take in time: the estimate then runs on
            # gaps, which no real autopilot link at 1x would have
            lines.append(f"  ** the daemon received {got} of the {sent} frames the simulator "
                         f"sent ({100 * (1 - got / sent):.0f} % lost): this machine could not "
                         f"keep up with {speed:g}x; try a lower --speed **")
    lines += ["", "airspeed error against truth (valid estimates, in the air):",
              f"  {'phase':<11}{'n':>6}  {'synthetic RMS':>13} {'mean':>7} {'max':>6}"
              f"   {'pitot RMS':>9} {'max':>6}"]
    for name, row in s["phases"].items():
        sy, pi = row["synthetic"], row["pitot"]
        lines.append(f"  {name:<11}{sy['n']:>6}  {_num(sy['rms_mps']):>11} m/s "
                     f"{_num(sy['mean_mps'], '+.2f'):>7} {_num(sy['max_abs_mps']):>6}"
                     f"   {_num(pi['rms_mps']):>9} {_num(pi['max_abs_mps']):>6}")
    fw = s["pitot_fault_window"]
    if fw:
        lines.append(f"  while the injected pitot fault was active: synthetic RMS "
                     f"{_num(fw['synthetic']['rms_mps'])} m/s, pitot RMS "
                     f"{_num(fw['pitot']['rms_mps'])} m/s (max {_num(fw['pitot']['max_abs_mps'])}"
                     ")")
    lines += ["", "injected faults:"]
    if not s["faults"]:
        lines.append("  none (--no-fault)")
    for f in s["faults"]:
        if not f["reached"]:
            lines.append(f"  {f['fault']}: not reached (the flight stopped before "
                         f"{f['onset_s']:g} s)")
        elif f["detected_s"] is None:
            sus = ("" if f.get("suspect_s") is None else
                   f" (suspect at {f['suspect_s']:.2f} s, {f['suspect_criterion']})")
            lines.append(f"  {f['fault']}: onset {f['onset_s']:g} s, NOT failed{sus}")
        else:
            if f.get("suspect_s") is not None:
                lines.append(f"  {f['fault']}: suspect at {f['suspect_s']:.2f} s "
                             f"({f['suspect_criterion']}, a warning)")
            txt = (f"  {f['fault']}: onset {f['onset_s']:g} s, failed at "
                   f"{f['detected_s']:.2f} s -> detection time {f['detection_delay_s']:.2f} s "
                   f"({f['criterion']})")
            if f["cleared_s"] is not None:
                txt += f"; cleared at {f['cleared_s']:.2f} s"
                if f["cleared_after_end_s"] is not None:
                    txt += f" ({f['cleared_after_end_s']:.1f} s after the fault ended)"
            lines.append(txt)
    others = [e for e in s["events"]
              if not any(e["kind"] == f["kind"] for f in s["faults"])]
    for e in others:
        lines.append(f"  (also: {e['kind']} {e['state']} at {e['t_s']:.2f} s, {e['criterion']})")
    lines += ["", f"STATUSTEXT received by the ground station link ({len(s['statustext'])}):"]
    for st in s["statustext"]:
        lines.append(f"  t={st['sim_t_s']:6.1f} s  {st['severity']:<8} {st['text']}")
    if not s["statustext"]:
        lines.append("  none")
    z = s["zenoh"]
    lines.append("")
    if z["error"]:
        lines.append(f"Zenoh: {z['error']}")
    elif z["by_topic"] or z["samples"]:
        topics = ", ".join(f"{k} {v}" for k, v in sorted(z["by_topic"].items()))
        lines.append(f"Zenoh subscriber: {z['samples']} samples ({topics})")
    else:
        lines.append("Zenoh: off (--no-zenoh)" if z.get("off") else "Zenoh subscriber: 0 samples")
    lines += ["", "files:"]
    for label, p in files.items():
        lines.append(f"  {label:<10} {p if p is not None else '(not written)'}")
    lines.append(f"\nwall time {wall_s:.1f} s (start-up {s['startup_s']:.1f} s)")
    return "\n".join(lines)
