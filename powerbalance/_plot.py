"""The paper's Figs. 7–9 for one result, as one PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._result import Result

__all__ = ["plot_result"]


def plot_result(result: Result, path: str | Path) -> Path:
    """Write three panels: difference phases (Fig. 7), oscillator and difference energies
    (Fig. 8), internal and collision work (Fig. 9), against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(result.ts)
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 10), sharex=True, constrained_layout=True)
    ax = axes[0]
    for r in range(result.scene.n - 1):
        ax.plot(t, np.asarray(result.phase[:, r]), lw=2, label=f"pair {r + 1}")
    ax.set_ylabel("difference phase θ̂ (rad)")
    ax.set_title(f"{result.scene.name}: {result.solver}")
    ax = axes[1]
    for r in range(result.scene.n):
        ax.plot(t, np.asarray(result.energy[:, r]), lw=1, label=f"E{r + 1}")
    for r in range(result.scene.n - 1):
        ax.plot(t, np.asarray(result.difference_energy[:, r]), lw=2.2, ls="--", label=f"Ê{r + 1}")
    threshold = np.asarray(result.model.threshold)
    if threshold.size:
        ax.axhline(threshold[0], color="k", lw=0.8, ls=":", label="Ŝ₀ (pair 1)")
    ax.set_ylabel("energy (J)")
    ax = axes[2]
    for r in range(result.scene.n):
        ax.plot(t, np.asarray(result.internal_work[:, r]), lw=1, label=f"internal {r + 1}")
    for r in range(result.scene.n - 1):
        ax.plot(t, np.asarray(result.collision_work[:, r]), lw=2.2, ls="--", label=f"collision {r + 1}")
    ax.set_ylabel("work (J)")
    ax.set_xlabel("time (s)")
    for ax in axes:
        if result.scene.n <= 12:
            ax.legend(fontsize=7, ncol=3, loc="upper left")
        ax.grid(alpha=0.3)
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
