"""Robustness (the paper's Fig. 4): N(0, std²) metres on every observed city position, scenes framed
again by the converter's code, clean ground truth; minADE/minFDE/MR at K=6 per model and std, as a
table and a line plot. The same noise draws are used for every model (one seed per std)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from admbench.core.device import resolve_device
from admbench.core.paths import shown_path
from admbench.errors import AdmbenchError
from admbench.evaluation.evaluate import load_maps
from admbench.inference.options import PredictOptions
from admbench.reports import paper
from admbench.reports.common import FORECAST_NOTE, Table
from admbench.reports.scenes import dataset_notes, load, load_eval_scenes, run_metrics
from admbench.shards.shardset import ShardSet

COLUMNS = ["method", "noise_std", "scenes", "minADE", "minFDE", "minFDE@1", "MR", "diversity_m", "smooth_m",
           "smooth_gt_m"]
DEFAULT_STDS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


def robustness_table(
    checkpoints: Sequence[tuple[str, str | Path]],
    shards: str | Path,
    maps: str | Path,
    split: str = "val",
    stds: Sequence[float] = DEFAULT_STDS,
    opts: PredictOptions | None = None,
) -> Table:
    if maps is None:
        raise AdmbenchError("the robustness table needs --maps: noisy scenes are framed again with the map")
    opts = opts or PredictOptions()  # the evaluation's k, device, batch size, seed and scene cap
    k, batch_size, seed, max_scenes = opts.k, opts.batch_size, opts.seed, opts.max_scenes
    device = resolve_device(opts.device)
    scenes = load_eval_scenes(shards, split, max_scenes)
    built = ShardSet.open(shards).options
    dataset = built.dataset
    city_map = load_maps(maps, dataset, built.get("centerline", "json"))  # the dataset's own map reader
    rows = []
    for name, ck in checkpoints:
        model, _ = load(ck, device, shards)
        for std in stds:
            met = run_metrics(model, scenes, k=k, device=device, batch_size=batch_size, seed=seed,
                              noise_std=float(std), city_map=city_map if std > 0 else None, source=ck)
            rows.append({"method": name, "noise_std": float(std), "scenes": len(scenes),
                         **{m: met[m] for m in COLUMNS[3:]}})
    notes = [
        f"{split} split of `{shown_path(shards)}`: {len(scenes)} scenes, focal AGENT, K={k}; noise on all actors' "
        f"{scenes[0].spec.num_history} observed city positions (std in metres per coordinate), map and ground truth clean.",
        paper.ROBUSTNESS_NOTE,
        FORECAST_NOTE,
        *dataset_notes(scenes),
    ]
    return Table("robustness", f"Robustness to observation noise ({split}, K={k})", COLUMNS, rows, notes=notes,
                 paper_rows=[], paper_source="ADM paper, Fig. 4", figure=lambda path: plot(rows, path))


def plot(rows: list[dict], path: Path) -> None:
    """minADE and minFDE against noise std, one line per model (PNG, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, metric in zip(axes, ("minADE", "minFDE", "MR")):
        for name in dict.fromkeys(r["method"] for r in rows):
            pts = [(r["noise_std"], r[metric]) for r in rows if r["method"] == name]
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=name)
        ax.set_xlabel("noise std (m)")
        ax.set_ylabel(metric + (" (m)" if metric != "MR" else ""))
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle("Robustness to observation noise (K=6)")
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=120)
    plt.close(fig)
