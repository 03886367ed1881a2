"""Table II: samplers against time. DDPM-1000 and DDIM-50/30/20/5 run the stage-1 denoiser from
i.i.d. noise; ADM-5 runs the stage-2 model from its estimated prior (optionally HiVT beside them).

Accuracy is measured batched over the evaluation scenes; time is measured separately, one scene per
``predict`` call (the focal AGENT's K=6 trajectories, encoder included), median and p90 after
warm-up, because that is what "ms to infer one agent's trajectories" means. The rows' timed calls
are interleaved scene by scene (:func:`~admbench.inference.timing.time_predict_interleaved`), so
the rows are compared under the same machine load.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from admbench.core.device import resolve_device
from admbench.core.paths import shown_path
from admbench.inference.options import PredictOptions, SamplerOptions
from admbench.inference.timing import time_predict_interleaved
from admbench.reports import paper
from admbench.reports.common import Table
from admbench.reports.scenes import dataset_notes, load, load_eval_scenes, run_metrics

COLUMNS = ["method", "steps", "model", "scenes", "minADE", "minFDE", "MR", "ms", "ms_p90", "timed_scenes"]


def inference_time_table(
    stage1: str | Path,
    stage2: str | Path,
    shards: str | Path,
    split: str = "val",
    hivt: str | Path | None = None,
    ddpm_max_scenes: int | None = None,
    ddim_steps: Sequence[int] = (50, 30, 20, 5),
    adm_steps: int | None = None,
    timing_scenes: int = 20,
    warmup: int = 3,
    opts: PredictOptions | None = None,
) -> Table:
    opts = opts or PredictOptions()  # the evaluation's k, device, batch size, seed and scene cap
    k, batch_size, seed, max_scenes = opts.k, opts.batch_size, opts.seed, opts.max_scenes
    device = resolve_device(opts.device)
    scenes = load_eval_scenes(shards, split, max_scenes)
    n_ddpm = len(scenes) if ddpm_max_scenes is None else min(ddpm_max_scenes, len(scenes))
    timed = scenes[: max(1, min(timing_scenes, len(scenes)))]
    m1, _ = load(stage1, device, shards)
    m2, _ = load(stage2, device, shards)
    ddpm_steps = int(getattr(m1.config, "diffusion_steps", 1000))  # DDPM always runs the full chain
    plan = [("DDPM", None, m1, "stage 1", "ddpm", n_ddpm)]
    plan += [("DDIM", s, m1, "stage 1", "ddim", len(scenes)) for s in ddim_steps]
    plan += [("ADM", adm_steps, m2, "stage 2", "adm", len(scenes))]
    if hivt is not None:
        mh, _ = load(hivt, device, shards)
        plan.append(("HiVT", None, mh, "one pass", None, len(scenes)))
    metrics = [run_metrics(model, scenes[:n], k=k, sampler=sampler, steps=steps, device=device,
                           batch_size=batch_size, seed=seed) for _, steps, model, _, sampler, n in plan]
    timings = time_predict_interleaved(
        [(model, SamplerOptions(k=k, sampler=sampler, steps=steps), min(len(timed), n))
         for _, steps, model, _, sampler, n in plan], timed, device, warmup=warmup, seed=seed)
    rows = []
    for (method, steps, model, which, sampler, n), met, ms in zip(plan, metrics, timings, strict=True):
        shown = ddpm_steps if sampler == "ddpm" else steps if steps is not None else _default_steps(model, sampler)
        rows.append({"method": method, "steps": shown,
                     "model": which, "scenes": n, "minADE": met["minADE"], "minFDE": met["minFDE"],
                     "MR": met["MR"], "ms": float(np.median(ms)), "ms_p90": float(np.percentile(ms, 90)),
                     "timed_scenes": len(ms)})
    notes = [
        f"{split} split of `{shown_path(shards)}`: {len(scenes)} scenes, focal AGENT, K={k} (official definitions, miss > 2 m).",
        f"ms: `model.predict` for one scene's AGENT (batch 1, encoder included, on {device}), median and p90 "
        f"over the timed scenes after {warmup} warm-up calls, every row's calls interleaved scene by scene.",
        *dataset_notes(scenes),
    ]
    if n_ddpm < len(scenes):
        notes.append(f"DDPM-{ddpm_steps} is evaluated on the first {n_ddpm} scenes only (it is "
                     f"{ddpm_steps} denoiser calls per scene); its accuracy is not on the same scene set.")
    return Table("inference-time", "Inference time against accuracy (ADM paper Table II)", COLUMNS, rows,
                 notes=notes, paper_rows=[*paper.TABLE_II, paper.TABLE_II_HIVT], paper_source=paper.TABLE_II_SOURCE)


def _default_steps(model, sampler: str | None) -> int | None:
    cfg = getattr(model, "config", None)
    if sampler == "adm":
        return getattr(cfg, "gamma", None)
    return getattr(cfg, "sampler_steps", None)
