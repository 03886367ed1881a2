"""Learning curves: each run's per-epoch training loss (and val minFDE where it validated), one PNG.

The numbers are the runs' own ``metrics-stage{k}.jsonl`` records (written by every ``train``), so a
reader of a report sees whether the losses were still falling when training stopped, that is,
whether more epochs would have helped.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from admbench.core.atomic import write_atomic
from admbench.training.metrics_log import MetricsLog


def curves(runs: Mapping[str, Path]) -> dict[str, list[dict]]:
    """``{label (stage k): rows}`` for every stage log found in each run folder, epochs in order."""
    out: dict[str, list[dict]] = {}
    for label, run in runs.items():
        for stage in (1, 2):
            rows = MetricsLog(Path(run), stage, csv=False).rows()
            if rows:
                out[f"{label} (stage {stage})"] = sorted(rows, key=lambda r: int(r["epoch"]))
    return out


def plot_learning_curves(runs: Mapping[str, Path], path: Path) -> bool:
    """Draw every run's curves into ``path`` (PNG, written atomically); False when no run has logged
    an epoch (nothing is written then)."""
    found = curves(runs)
    if not found:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with_val = any("val_minFDE" in r for rows in found.values() for r in rows)
    fig, axes = plt.subplots(1, 2 if with_val else 1, figsize=(11 if with_val else 6.5, 3.8), squeeze=False)
    for label, rows in found.items():
        epochs = [int(r["epoch"]) + 1 for r in rows]
        axes[0, 0].plot(epochs, [float(r["loss"]) for r in rows], marker="o", markersize=3, label=label)
        if with_val:
            val = [(e, float(r["val_minFDE"])) for e, r in zip(epochs, rows) if "val_minFDE" in r]
            if val:
                axes[0, 1].plot([v[0] for v in val], [v[1] for v in val], marker="o", markersize=3, label=label)
    axes[0, 0].set_ylabel("training loss (epoch mean)")
    axes[0, 0].legend(fontsize=7)
    if with_val:
        axes[0, 1].set_ylabel("val minFDE (m, K from the run's config)")
    for ax in axes[0]:
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
    fig.suptitle("Learning curves (each run's metrics-stage{k}.jsonl)")
    fig.tight_layout()
    write_atomic(Path(path), lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)
    return True
