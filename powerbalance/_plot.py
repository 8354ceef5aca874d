"""The paper's Figs. 7–9 for one result, as one PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._result import Result

__all__ = ["plot_result", "plot_validation"]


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


def plot_validation(validations, path: str | Path) -> Path:
    """Collision work per pair, the direct ensemble (bars, 95 % confidence interval) against the
    power balance (dots), one panel per :class:`powerbalance.Validation` (one, or a dict of
    them by name)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = validations if isinstance(validations, dict) else {validations.scene.name: validations}
    fig, axes = plt.subplots(1, len(runs), figsize=(3.2 * len(runs) + 0.6, 3.4), sharey=True, constrained_layout=True, squeeze=False)
    for ax, (name, v) in zip(axes[0], runs.items()):
        c = v.work["collision_work"]
        pairs = np.arange(1, c.mean.size + 1)
        ax.bar(pairs, c.mean, yerr=c.ci, color="0.75", capsize=3, label=f"direct ({v.realizations} runs, 95% CI)")
        ax.plot(pairs, c.model, "o", color="C3", label="power balance")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("pair")
        ax.set_xticks(pairs)
        ax.grid(alpha=0.3, axis="y")
    first = next(iter(runs.values()))
    axes[0][0].set_ylabel(f"collision work over {first.t1:g} s (J)")
    axes[0][0].legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
