"""Accuracy of every model given (Table I's metrics on our split): minADE, minFDE, MR and
brier-minFDE at K=6 for the focal AGENT, plus the constant-velocity baseline, which needs no
checkpoint."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from admbench.core.device import resolve_device
from admbench.core.paths import shown_path
from admbench.datasets.registry import get_dataset
from admbench.inference.options import PredictOptions
from admbench.reports import paper
from admbench.reports.common import FORECAST_NOTE, Table, parameter_count
from admbench.reports.scenes import dataset_notes, load, load_eval_scenes, run_metrics

FORECAST_COLUMNS = ["diversity_m", "smooth_m", "smooth_gt_m"]  # admbench.evaluation.forecast_stats
COLUMNS = ["method", "model", "params", "scenes", "minADE", "minFDE", "minFDE@1", "MR", "brier-minFDE", "p-minFDE",
           *FORECAST_COLUMNS]
# Argoverse 2 has no p-minFDE; both minADE readings are shown (minADE, the challenge's, is the default)
AV2_COLUMNS = ["method", "model", "params", "scenes", "minADE", "minADE@FDE", "minFDE", "minFDE@1", "MR",
               "brier-minFDE", *FORECAST_COLUMNS]

TABLE_COLUMNS = {"argoverse1": COLUMNS, "argoverse2": AV2_COLUMNS}  # by the adapter's metric definitions


def accuracy_table(
    checkpoints: Sequence[tuple[str, str | Path]],
    shards: str | Path,
    split: str = "val",
    include_cv: bool = True,
    opts: PredictOptions | None = None,
) -> Table:
    opts = opts or PredictOptions()  # the evaluation's k, device, batch size, seed and scene cap
    k, batch_size, seed, max_scenes = opts.k, opts.batch_size, opts.seed, opts.max_scenes
    device = resolve_device(opts.device)
    scenes = load_eval_scenes(shards, split, max_scenes)
    specs = list(checkpoints) + ([("constant velocity", "cv")] if include_cv else [])
    columns = TABLE_COLUMNS[get_dataset(scenes[0].dataset).metrics]  # the columns of its definitions
    rows = []
    for name, ck in specs:
        model, _ = load(ck, device, shards)
        met = run_metrics(model, scenes, k=k, device=device, batch_size=batch_size, seed=seed, source=ck)
        rows.append({"method": name, "model": model.name, "params": parameter_count(model), "scenes": len(scenes),
                     **{c: met.get(c) for c in columns[4:]}})
    notes = [
        f"{split} split of `{shown_path(shards)}`: {len(scenes)} scenes, focal AGENT, K={k}, each model's default sampler.",
        "brier-minFDE / p-minFDE need ranked forecasts; they are '–' for a model without probabilities.",
        FORECAST_NOTE,
        "The paper's Table I is the *test* leaderboard; its val numbers come from Table II (ADM) and the "
        "released HiVT-128 log. Different splits: compare with care.",
        *dataset_notes(scenes),
    ]
    paper_rows = [{**r, "method": f"{r['method']} (test)"} for r in paper.TABLE_I]
    paper_rows += [
        {"method": "ADM (val, Table II)", "minADE": 0.616, "minFDE": 0.875, "MR": 0.082},
        {"method": "HiVT-128 (val, released log)", "minADE": 0.6611, "minFDE": 0.9692, "MR": 0.0920},
    ]
    return Table("accuracy", f"Accuracy on {split} (K={k})", columns, rows, notes=notes, paper_rows=paper_rows,
                 paper_source=paper.TABLE_I_SOURCE + "; val rows from Table II and HiVT's log")
