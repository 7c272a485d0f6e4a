"""The picture of a tracker benchmark run (`g1talk bench tracker --plot FILE.png`).

Top: per-joint RMSE on the scored clips, nominal physics, policy and baseline beside the paper's
Table 2. Bottom: each scored clip's falls under the three conditions, for both controllers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from control.joints import G1_JOINTS
from control.tracker.bench import PAPER_TABLE2, TrackerBenchResult

CONDITIONS = ("nominal", "randomized", "push")


def plot_tracker_bench(result: TrackerBenchResult, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = result.metrics
    rows = [r for r in result.per_clip if r["scored"]]
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(14, 9), gridspec_kw={"height_ratios": [3, 2]})
    x = np.arange(len(G1_JOINTS))
    series = [("policy", metrics.get("rmse_per_joint"), "tab:blue"),
              ("baseline", metrics.get("baseline_rmse_per_joint"), "tab:orange"),
              ("paper Table 2", dict(zip(G1_JOINTS, PAPER_TABLE2)), "tab:gray")]  # fmt: skip
    series = [s for s in series if s[1]]
    width = 0.8 / len(series)
    for i, (label, values, color) in enumerate(series):
        ax.bar(x + (i - (len(series) - 1) / 2) * width, [values[j] for j in G1_JOINTS], width,
               label=label, color=color)  # fmt: skip
    ax.set_xticks(x, [j.replace("_joint", "") for j in G1_JOINTS], rotation=70, fontsize=8)
    ax.set_ylabel("joint RMSE (rad)")
    ax.set_title(f"Tracking on {metrics['clips']} clips, nominal physics: policy "
                 f"{metrics['rmse_mean']:.4f} rad" + (f", baseline "
                 f"{metrics['baseline_rmse_mean']:.4f}" if "baseline_rmse_mean" in metrics
                 else ""))  # fmt: skip
    ax.legend(loc="upper left", fontsize=9)
    _falls(bx, rows)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _falls(ax, rows: list[dict]) -> None:
    """A grid: clips across, (condition, controller) down; a filled cell is a fall."""
    lines = [(c, k) for c in CONDITIONS for k in ("policy", "baseline")
             if rows and f"{c}/{k}" in rows[0]]  # fmt: skip
    grid = np.array([[row[f"{c}/{k}"]["fell"] for row in rows] for c, k in lines], dtype=float)
    ax.imshow(grid if grid.size else np.zeros((1, 1)), aspect="auto", cmap="Reds", vmin=0, vmax=1,
              interpolation="nearest")  # fmt: skip
    ax.set_yticks(range(len(lines)), [f"{c} {k} ({int(grid[i].sum())} falls)"
                                      for i, (c, k) in enumerate(lines)])  # fmt: skip
    ax.set_xticks(range(len(rows)), [r["name"].split("/")[-1] for r in rows], rotation=90,
                  fontsize=6)  # fmt: skip
    ax.set_title("falls per clip (red: fell)")
