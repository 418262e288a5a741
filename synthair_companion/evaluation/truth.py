"""Reading a truth CSV (simulator or the shared SITL logs)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

PHASES = ("hover", "transition", "forward")


def read_truth(path: str | Path) -> dict[str, np.ndarray]:
    """Columns as arrays; ``phase`` stays text. Wind columns are accepted with or without
    the ``_mps`` suffix (the simulator writes ``wind_n_mps``, the SITL files ``wind_n``)."""
    try:
        with Path(path).open() as fh:
            rows = list(csv.DictReader(fh))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"{path}: not a truth CSV ({exc})") from exc
    if not rows or "t_s" not in rows[0] or "tas_true_mps" not in rows[0]:
        raise ValueError(f"{path}: not a truth CSV (needs t_s and tas_true_mps columns)")
    out: dict[str, np.ndarray] = {}
    for k in rows[0]:
        vals = [r[k] for r in rows]
        if k == "phase":
            out[k] = np.array(vals)
            continue
        try:
            out[k] = np.array([float(v) if v != "" else np.nan for v in vals])
        except ValueError:
            out[k] = np.array(vals)
    for c in ("n", "e", "d"):
        if f"wind_{c}_mps" not in out and f"wind_{c}" in out:
            out[f"wind_{c}_mps"] = out[f"wind_{c}"]
    return out


def at(truth: dict[str, np.ndarray], key: str, t: np.ndarray) -> np.ndarray:
    return np.interp(t, truth["t_s"], truth[key])


def phase_at(truth: dict[str, np.ndarray], t: np.ndarray) -> np.ndarray:
    if "phase" not in truth:
        return np.array(["forward"] * len(t))
    idx = np.clip(np.searchsorted(truth["t_s"], t), 0, len(truth["t_s"]) - 1)
    return truth["phase"][idx]
