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
    from matplotlib.ticker import MaxNLocator

    # one panel per curve: the runs' losses are different objectives (eps-MSE, NLL, distillation MSE)
    # whose scales differ by orders of magnitude, so a shared axis would flatten all but the largest
    cols = min(3, len(found))
    rows_n = -(-len(found) // cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(3.9 * cols, 2.9 * rows_n), squeeze=False)
    for ax, (label, rows) in zip(axes.flat, found.items()):
        epochs = [int(r["epoch"]) + 1 for r in rows]
        ax.plot(epochs, [float(r["loss"]) for r in rows], marker="o", markersize=3, color="tab:blue")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("epoch")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel("training loss (epoch mean)", color="tab:blue", fontsize=8)
        ax.grid(alpha=0.3)
        val = [(e, float(r["val_minFDE"])) for e, r in zip(epochs, rows) if "val_minFDE" in r]
        if val:
            twin = ax.twinx()
            twin.plot([v[0] for v in val], [v[1] for v in val], marker="s", markersize=3, color="tab:red")
            twin.set_ylabel("val minFDE (m)", color="tab:red", fontsize=8)
    for ax in list(axes.flat)[len(found):]:
        ax.set_visible(False)
    fig.suptitle("Learning curves (each run's metrics-stage{k}.jsonl)")
    fig.tight_layout()
    write_atomic(Path(path), lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)
    return True
