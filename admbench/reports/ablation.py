"""Table III: what the estimator buys. No estimator (the stage-1 denoiser, DDIM from i.i.d. noise)
at K=6/20/40, then the MLP estimator and the ADM estimator at K=6, with the estimators' parameter
counts."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from admbench.core.device import resolve_device
from admbench.core.paths import shown_path
from admbench.reports import paper
from admbench.reports.common import FORECAST_NOTE, Table, parameter_count
from admbench.reports.scenes import dataset_notes, load, load_eval_scenes, run_metrics

COLUMNS = ["estimator", "params", "K", "sampler", "scenes", "minADE", "minFDE", "minFDE@1", "MR", "diversity_m",
           "smooth_m", "smooth_gt_m"]


def ablation_table(
    stage1: str | Path,
    mlp: str | Path | None,
    adm: str | Path | None,
    shards: str | Path,
    split: str = "val",
    ks: Sequence[int] = (6, 20, 40),
    ddim_steps: int = 30,
    max_scenes: int | None = None,
    device: str = "auto",
    batch_size: int = 32,
    seed: int = 2022,
) -> Table:
    device = resolve_device(device)
    scenes = load_eval_scenes(shards, split, max_scenes)
    rows = []
    m1, _ = load(stage1, device, shards)
    for k in ks:
        met = run_metrics(m1, scenes, k=k, sampler="ddim", steps=ddim_steps, device=device, batch_size=batch_size,
                          seed=seed, source=stage1)
        rows.append({"estimator": "none (DDIM from i.i.d. noise)", "params": None, "K": k,
                     "sampler": f"ddim-{ddim_steps}", "scenes": len(scenes), **_pick(met)})
    for label, ck in (("MLP", mlp), ("ADM", adm)):
        if ck is None:
            continue
        model, _ = load(ck, device, shards)
        met = run_metrics(model, scenes, k=6, sampler="adm", device=device, batch_size=batch_size, seed=seed,
                          source=ck)
        rows.append({"estimator": label, "params": parameter_count(getattr(model, "estimator", None)), "K": 6,
                     "sampler": "adm", "scenes": len(scenes), **_pick(met)})
    notes = [
        f"{split} split of `{shown_path(shards)}`: {len(scenes)} scenes, focal AGENT, official definitions.",
        "params: the estimator module's parameters only (the encoder and denoiser are shared).",
        FORECAST_NOTE,
        "The paper trains these on 20% of the training data; the rows here use whatever the checkpoints saw.",
        *dataset_notes(scenes),
    ]
    return Table("ablation", "Estimator ablation (ADM paper Table III)", COLUMNS, rows, notes=notes,
                 paper_rows=paper.TABLE_III, paper_source=paper.TABLE_III_SOURCE)


def _pick(met: dict[str, float]) -> dict[str, float]:
    return {k: met[k] for k in COLUMNS[5:]}
