"""The learning curve of a training run: ``learning_curve.csv`` and ``learning_curve.png``
(matplotlib's Figure API and Agg canvas; pyplot is not used)."""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

COLUMNS = ("policy_steps", "env_steps", "wall_time_s", "sae_m", "mean_tip_error_mm", "max_episode_error_mm",
           "crashed", "episodes", "steps_mean")
"""One row per evaluation: training progress (policy steps, 1 ms env steps, wall time in
s, evaluations included), then over the evaluation episodes the mean SAE (m), the mean of
their mean tip errors and the largest one (mm), how many left the workspace, how many
there were and their mean length (env steps)."""

CSV_FILE = "learning_curve.csv"
PNG_FILE = "learning_curve.png"


def write_csv(folder: Path, rows: Sequence[dict]) -> Path:
    """Write ``rows`` (dicts with the keys of :data:`COLUMNS`) to ``folder/learning_curve.csv``, atomically."""
    path = Path(folder) / CSV_FILE
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows({key: row[key] for key in COLUMNS} for row in rows)
    os.replace(tmp, path)
    return path


def plot(folder: Path, rows: Sequence[dict], title: str) -> Path:
    """``folder/learning_curve.png``: SAE (m) and mean tip error (mm), log scale, against
    env steps (left) and wall time (right); evaluations where an episode left the
    workspace are marked with a red cross."""
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharey="row")
    crashed = np.array([row["crashed"] > 0 for row in rows], dtype=bool)
    for col, (x_key, x_label) in enumerate((("env_steps", "env steps (1 ms)"), ("wall_time_s", "wall time (s)"))):
        x = np.array([row[x_key] for row in rows], dtype=float)
        for line, (y_key, y_label) in enumerate((("sae_m", "SAE (m)"), ("mean_tip_error_mm", "mean tip error (mm)"))):
            ax = axes[line, col]
            y = np.array([row[y_key] for row in rows], dtype=float)
            ax.plot(x, y, "o-", ms=3, lw=1)
            ax.plot(x[crashed], y[crashed], "rx", ms=7, label="an episode left the workspace")
            ax.set(xlabel=x_label, ylabel=y_label, yscale="log")
            ax.grid(True, which="both", alpha=0.3)
    if crashed.any():
        axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    path = Path(folder) / PNG_FILE
    tmp = path.with_suffix(".png.tmp")
    fig.savefig(tmp, format="png", dpi=100)
    os.replace(tmp, path)
    return path
