"""``admbench table fast-samplers``: ADM against modern few-step samplers on one stage-1 denoiser.

Every row runs the *same* stage-1 weights on the *same* scenes (the stage-2 ADM row adds its trained
estimator and heads; the Gaussian prior adds the HiVT checkpoint; the student is distilled from these
weights): DDPM-1000 (the reference), DDIM with uniform and with trailing spacing, DPM-Solver++(2M) at
NFE 1, 2, 5, 10; ADM-5; the two priors without a learned estimator at NFE 1, 2, 5 (gamma = NFE DDPM
steps from x_{gamma-1}); the one-step student; HiVT's one pass for scale. NFE counts denoiser calls
(the encoder runs once per forecast in every row; the Gaussian prior's HiVT pass is extra and shows
in its latency).

Accuracy is the mean over ``seeds`` sampling seeds (batched over the scenes), with the standard
deviation of minFDE over those seeds beside it (the seed spread at fixed weights); latency is
``model.predict`` for one scene's AGENT at batch 1 on the named device, median and p90 after warm-up
(:func:`~admbench.inference.timing.time_predict_interleaved`: every row's calls interleaved scene by
scene, so the rows share the machine's load). The figure plots minFDE against median latency with
the Pareto front (no other row both faster and more accurate) marked.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from admbench.core.device import resolve_device
from admbench.inference.options import PredictOptions, SamplerOptions
from admbench.inference.timing import time_predict_interleaved
from admbench.models.base import ForecastModel
from admbench.reports import paper
from admbench.reports.common import FORECAST_NOTE, Table
from admbench.reports.scenes import dataset_notes, load, load_eval_scenes, run_metrics
from admbench.scene.contract import Scene

COLUMNS = ["method", "nfe", "weights", "scenes", "seeds", "minADE", "minFDE", "minFDE@1", "MR", "brier-minFDE",
           "minFDE_seed_sd", "diversity_m", "smooth_m", "smooth_gt_m", "ms", "ms_p90", "pareto"]
METRICS = ("minADE", "minFDE", "minFDE@1", "MR", "brier-minFDE", "diversity_m", "smooth_m", "smooth_gt_m")
DEFAULT_NFES = (1, 2, 5, 10)


@dataclasses.dataclass
class _Row:
    method: str
    nfe: int | None
    weights: str
    model: ForecastModel
    sampler: str | None
    steps: int | None


def measure(model: ForecastModel, scenes: list[Scene], *, k: int, sampler: str | None, steps: int | None,
            device: str, batch_size: int, seed: int) -> dict[str, float]:
    """Official metrics at K (focal AGENT), minFDE@1, and the diversity and smoothness of the K forecasts
    (:func:`admbench.reports.scenes.run_metrics`)."""
    return run_metrics(model, scenes, k=k, sampler=sampler, steps=steps, device=device, batch_size=batch_size,
                       seed=seed)


def _with_noise_scale(model: ForecastModel, noise_scale: float | None) -> ForecastModel:
    cfg = getattr(model, "config", None)
    if noise_scale is not None and hasattr(cfg, "sampler_noise_scale"):
        model.config = dataclasses.replace(cfg, sampler_noise_scale=float(noise_scale))
        if hasattr(model, "diffusion"):
            model.diffusion.config = model.config
    return model


def fast_samplers_table(
    stage1: str | Path,
    shards: str | Path,
    stage2: str | Path | None = None,
    hivt: str | Path | None = None,
    student: str | Path | None = None,
    split: str = "val",
    nfes: Sequence[int] = DEFAULT_NFES,
    seeds: Sequence[int] | None = None,
    timing_scenes: int = 20,
    warmup: int = 3,
    noise_scale: float | None = None,
    anchors_k: int = 6,
    with_ddpm: bool = True,
    opts: PredictOptions | None = None,
) -> Table:
    """Build the table (see the module docstring). ``seeds``: the sampling seeds (default ``[opts.seed]``);
    ``noise_scale`` overrides every stochastic sampler's
    injected-noise scale; anchors are read from (or computed into) ``<stage1 folder>/anchors.pt``."""
    from admbench.models.priors import AnchoredPrior, GaussianMarginalPrior, PriorForecaster, anchors_for

    opts = opts or PredictOptions()  # the evaluation's k, device, batch size, seed and scene cap
    k, batch_size, seed, max_scenes = opts.k, opts.batch_size, opts.seed, opts.max_scenes
    device = resolve_device(opts.device)
    seeds = [int(s) for s in seeds] if seeds else [int(seed)]
    scenes = load_eval_scenes(shards, split, max_scenes)
    timed = scenes[: max(1, min(timing_scenes, len(scenes)))]
    m1 = _with_noise_scale(load(stage1, device, shards)[0], noise_scale)
    gamma = int(getattr(m1.config, "gamma", 5))
    t_train = int(getattr(m1.config, "diffusion_steps", 1000))
    plan: list[_Row] = []
    if with_ddpm:
        plan.append(_Row("DDPM (reference)", t_train, "stage 1", m1, "ddpm", None))
    for label, sampler in (("DDIM uniform", "ddim"), ("DDIM trailing", "ddim-trailing"),
                           ("DPM-Solver++(2M)", "dpmsolver++")):
        plan += [_Row(label, n, "stage 1", m1, sampler, n) for n in nfes]
    if stage2 is not None:
        m2 = _with_noise_scale(load(stage2, device, shards)[0], noise_scale)
        plan.append(_Row("ADM", int(m2.config.gamma), "stage 2", m2, "adm", None))
    prior_nfes = [n for n in nfes if n <= gamma] or [gamma]
    if gamma not in prior_nfes:
        prior_nfes.append(gamma)
    priors: list[tuple[str, str, Any]] = []
    mh = load(hivt, device, shards)[0] if hivt is not None else None
    if mh is not None:
        priors.append(("Gaussian prior (HiVT moments)", "stage 1 + HiVT", GaussianMarginalPrior(mh)))
    priors.append((f"anchored prior ({anchors_k}-means)", "stage 1 + anchors",
                   AnchoredPrior(anchors_for(stage1, shards, anchors_k, num_future=m1.config.num_future),
                                 m1.config.num_future)))
    for label, weights, prior in priors:
        pm = PriorForecaster(m1, prior, gamma).to(device)
        plan += [_Row(label, n, weights, pm, None, n) for n in sorted(prior_nfes)]
    if student is not None:
        ms = _with_noise_scale(load(student, device, shards)[0], noise_scale)
        plan.append(_Row("one-step student (IMLE)", 1, "distilled from stage 1", ms, "student", None))
    if mh is not None:
        plan.append(_Row("HiVT (one pass)", None, "HiVT", mh, None, None))

    measured = [[measure(r.model, scenes, k=k, sampler=r.sampler, steps=r.steps, device=device,
                         batch_size=batch_size, seed=s) for s in seeds] for r in plan]
    timings = time_predict_interleaved([(r.model, SamplerOptions(k=k, sampler=r.sampler, steps=r.steps), len(timed))
                                        for r in plan], timed, device, warmup=warmup, seed=seeds[0])
    rows: list[dict[str, Any]] = []
    gt_values: list[float] = []
    for r, per_seed, ms in zip(plan, measured, timings, strict=True):
        fde = [m["minFDE"] for m in per_seed]
        gt_values = gt_values or [m["smooth_gt_m"] for m in per_seed if m.get("smooth_gt_m") is not None]
        rows.append({"method": r.method, "nfe": r.nfe, "weights": r.weights, "scenes": len(scenes),
                     "seeds": len(seeds),
                     **{c: float(np.mean([m[c] for m in per_seed])) if per_seed[0].get(c) is not None else None
                        for c in METRICS},
                     "minFDE_seed_sd": float(np.std(fde, ddof=1)) if len(fde) > 1 else None,
                     "ms": float(np.median(ms)), "ms_p90": float(np.percentile(ms, 90)),
                     "timed_scenes": len(timed)})
    # constant velocity costs next to nothing: a row no more accurate than it is dominated, never on the front
    cv = measure(load("cv", device, shards)[0], scenes, k=k, sampler=None, steps=None, device=device,
                 batch_size=batch_size, seed=seeds[0])["minFDE"]
    for i in pareto_front([(r["ms"], r["minFDE"]) for r in rows], worst=cv):
        rows[i]["pareto"] = True
    for r in rows:
        r.setdefault("pareto", False)
    scale = getattr(m1.config, "sampler_noise_scale", 1.0)
    gt_smooth = gt_values[0] if gt_values else float("nan")
    verdict = estimator_verdict(rows, gamma)
    notes = [*([f"**Estimator against the anchored prior.** {verdict}"] if verdict else []),
        f"{split} split of `{shards}`: {len(scenes)} scenes, focal AGENT, K={k} (official definitions, miss > 2 m); "
        f"every row on these scenes and the stage-1 weights `{Path(stage1).name}` of `{Path(stage1).parent.name}`.",
        f"accuracy: mean over sampling seeds {seeds}; minFDE_seed_sd: its standard deviation over them "
        "(same weights, new noise; training seeds are not varied here).",
        f"ms: `model.predict` for one scene's AGENT (batch 1, encoder included, on {device}), median and p90 over "
        f"{len(timed)} scenes after {warmup} warm-up calls, every row's calls interleaved scene by scene. "
        "NFE: denoiser calls.",
        f"injected-noise scale of the stochastic steps (DDPM, ADM, priors): {scale:g}.",
        "brier-minFDE uses each method's probabilities: ADM's g_prob and HiVT's pi; every sampler from noise or "
        "from a prior without ranking gives uniform 1/K, i.e. minFDE + (1 - 1/K)^2.",
        f"priors: gamma = NFE DDPM steps from x_(gamma-1) (ADM's tau at NFE {gamma}); anchors: K-means of the "
        "train split's focal-AGENT futures in the agent frame, stored beside the stage-1 checkpoint.",
        "pareto: no other row is both faster (median ms) and more accurate (minFDE), and the row is more accurate "
        f"than constant velocity (minFDE {cv:.3f} m on these scenes at next to no cost), which dominates any row "
        "that is not.",
        "DDIM uniform at NFE 1 visits t = 0 only (i * T // 1 = 0): it returns its starting noise, barely denoised "
        "(the leading-spacing flaw in its extreme form); DDIM trailing and DPM-Solver++ at NFE 1 are the same "
        "single step from t = T-1.",
        FORECAST_NOTE + f" The ground-truth futures of these scenes score {gt_smooth:.4f} m.",
        "Paper rows: its Table II (DDPM, DDIM uniform, ADM on its own weights and device), for scale only.",
        *dataset_notes(scenes),
    ]
    paper_rows = [{**p, "nfe": p.get("steps")} for p in [*paper.TABLE_II, paper.TABLE_II_HIVT]]
    return Table("fast-samplers", f"Few-step samplers on one stage-1 denoiser ({split}, K={k})", COLUMNS, rows,
                 notes=notes, paper_rows=paper_rows, paper_source=paper.TABLE_II_SOURCE,
                 figure=lambda path: plot(rows, path))


def estimator_verdict(rows: list[dict[str, Any]], gamma: int) -> str | None:
    """One sentence from the measured rows: does ADM's learned estimator beat the estimator-free anchored
    prior at ADM's own NFE, at K=6 and at K=1, and where the prior wins at K=6, the measured spread of
    the two (the prior's anchors are K-means of the train futures; it has no ranking, uniform 1/K)."""
    adm = next((r for r in rows if r["method"] == "ADM"), None)
    anchored = next((r for r in rows if r["method"].startswith("anchored prior") and r["nfe"] == gamma), None)
    if adm is None or anchored is None:
        return None
    a, p = adm["minFDE"], anchored["minFDE"]
    parts = [f"ADM's learned estimator against the estimator-free anchored prior, both at NFE {gamma}: minFDE "
             f"{a:.3f} against {p:.3f} m, so " + ("ADM is at least as good at K=6" if a <= p
                                                   else "the anchored prior is better at K=6")]
    ad, pd = adm.get("diversity_m"), anchored.get("diversity_m")
    if a > p and ad is not None and pd is not None and pd > ad:
        parts.append(f"its anchors end {pd:.2f} m apart on average, ADM's modes {ad:.2f} m")
    a1, p1 = adm.get("minFDE@1"), anchored.get("minFDE@1")
    if a1 is not None and p1 is not None:
        parts.append(f"at K=1 ADM's most probable forecast scores {a1:.3f} m against {p1:.3f} m for the prior's "
                     "first anchor (the prior has no ranking: uniform 1/K), so ADM is "
                     + ("better" if a1 < p1 else "not better") + " there")
    return "; ".join(parts) + "."


def pareto_front(points: Sequence[tuple[float, float]], worst: float | None = None) -> list[int]:
    """Indices of the points no other point dominates (lower-or-equal on both, lower on one); with
    ``worst``, the y of a free reference (cost 0), which dominates every point whose y is not below it."""
    out = []
    for i, (x, y) in enumerate(points):
        if worst is not None and not y < worst:  # NaN included
            continue
        if not any((x2 <= x and y2 <= y) and (x2 < x or y2 < y) for j, (x2, y2) in enumerate(points) if j != i):
            out.append(i)
    return out


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    """minFDE against median latency (log x), one marker per method family, the Pareto front joined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for method in dict.fromkeys(r["method"] for r in rows):
        pts = [r for r in rows if r["method"] == method]
        ax.plot([r["ms"] for r in pts], [r["minFDE"] for r in pts], marker="o", linestyle="-" if len(pts) > 1 else "",
                label=method)
        for r in pts:
            if r["nfe"] is not None:
                ax.annotate(str(r["nfe"]), (r["ms"], r["minFDE"]), textcoords="offset points", xytext=(4, 3),
                            fontsize=7)
    front = sorted((r for r in rows if r.get("pareto")), key=lambda r: r["ms"])
    ax.plot([r["ms"] for r in front], [r["minFDE"] for r in front], color="black", linewidth=2.5, alpha=0.35,
            zorder=0, label="Pareto front")
    ax.scatter([r["ms"] for r in front], [r["minFDE"] for r in front], s=140, facecolors="none",
               edgecolors="black", zorder=3)
    ax.set_xscale("log")
    fde = [r["minFDE"] for r in rows if r["minFDE"] and r["minFDE"] > 0]
    wide = bool(fde) and max(fde) / min(fde) > 20  # a collapsed sampler would flatten the rest
    if wide:
        ax.set_yscale("log")
    ax.set_xlabel("latency per agent, batch 1 (ms, median; log scale)")
    ax.set_ylabel("minFDE, K=6 (m" + ("; log scale)" if wide else ")"))
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="best")
    ax.set_title("Accuracy against latency (numbers: NFE)")
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=120)
    plt.close(fig)
