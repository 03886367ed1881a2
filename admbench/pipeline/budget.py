"""Fit a pipeline run into a wall-clock budget: measure, then plan.

Calibration (a few seconds, on the run's own shards and machine, untrained weights, because a step's
cost does not depend on their values):

- training: seconds per optimiser step of ADM stage 1, ADM stage 2 and HiVT at the run's batch size
  (:func:`admbench.training.throughput.measure`, one untimed warm-up step, then one or two timed steps);
- inference: seconds per scene of the encoder and of one denoiser call, solved from two batched
  evaluations (ADM-5 and DDIM-15, best of two), the same at batch 1 for the one-by-one timing rows, and the
  cost of re-framing a noisy scene (constant velocity with noise, no network).

Two modes. *Pinned* (the default of a profile with ``pinned_epochs``: ``reproduce`` and ``demo``): the epochs
(and step caps) and
the table sizes are the profile's, whatever the machine, so a clean clone on a faster or slower machine
trains exactly the same runs and reproduces the committed tables (the calibration then only predicts the
run time for the report). *Budget* (``--budget-minutes``): the time left after calibration, minus the tables' predicted cost (their scene count
shrinks until it fits ``eval_share`` of it), goes to training, shared by :data:`TRAIN_SHARES`
and turned into the nearest whole number of epochs (down when rounding up would overshoot a run's
share by more than 20%), or a step cap when less than one epoch fits.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from admbench.pipeline.profiles import Profile

CALIBRATION_SCENES = 8
MARGIN = 0.92  # plan for 92% of the time left (model and loader set-up, checkpoints, reports)
MIN_EVAL_SCENES = 8


@dataclass
class Costs:
    """Measured seconds (see the module docstring)."""

    step_s: dict[str, float]  # adm-stage1, adm-stage2, hivt: seconds per optimiser step
    enc_s: float  # per scene, batched: encoder (+ heads)
    den_s: float  # per scene, batched: one denoiser call for K=6 modes
    enc1_s: float  # per call at batch 1
    den1_s: float
    reframe_s: float  # per noisy scene
    seconds: float = 0.0  # what the calibration itself took


@dataclass
class TrainPlan:
    """What :func:`admbench.training.train` is told for one model."""

    epochs: int
    max_steps: int | None
    steps: int
    predicted_s: float


@dataclass
class Plan:
    budget_s: float  # the stated budget ('budget' mode), or the predicted run time ('pinned' mode)
    left_s: float  # when planning (after data preparation and calibration)
    eval_scenes: int
    eval_predicted_s: float
    train: dict[str, TrainPlan]
    steps_per_epoch: int
    costs: Costs
    notes: list[str] = field(default_factory=list)
    mode: str = "budget"  # 'budget': epochs fitted to budget_s; 'pinned': the profile's fixed epochs
    seed: int | None = None  # the training seed the plan was made for (a resumed run must match it)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Plan:
        return cls(**{**d, "costs": Costs(**d["costs"]),
                      "train": {k: TrainPlan(**v) for k, v in d["train"].items()}})


def calibrate(shards: Path, maps: Path, profile: Profile, device: str = "cpu", quick: bool = False) -> Costs:
    """Measure training and inference costs on ``shards`` (see the module docstring). ``quick`` (smoke
    runs): one timed training step without warm-up and two scenes, one repeat: every measurement is
    still made, but the predicted times are rough."""
    from admbench.evaluation.evaluate import load_maps
    from admbench.inference.load import shard_lengths
    from admbench.inference.options import SamplerOptions
    from admbench.inference.timing import time_predict
    from admbench.models.checkpoint import build_model_from_dict
    from admbench.reports.scenes import load_eval_scenes, run_metrics
    from admbench.shards.shardset import ShardSet
    from admbench.training.throughput import measure

    t0 = time.perf_counter()
    shardset = ShardSet.open(shards)  # the lengths and the dataset, from one read of the manifest
    step_s = {}
    for key, name, stage, cfg, steps in (("adm-stage1", "adm", 1, profile.adm_config, 2),
                                         ("adm-stage2", "adm", 2, profile.adm_config, 1),
                                         ("hivt", "hivt", 1, profile.hivt_config, 2)):
        row = measure(shards, name, int(cfg["hidden"]), stage=stage, steps=1 if quick else steps,
                      warmup=0 if quick else 1,
                      batch_size=profile.batch_size, device=device, seed=profile.seed, model_config=cfg)
        step_s[key] = row["ms_per_step"] / 1000.0
    scenes = list(load_eval_scenes(shards, "val", 2 if quick else CALIBRATION_SCENES))
    repeats = 1 if quick else 2
    n = len(scenes)
    adm = build_model_from_dict("adm", {**shard_lengths(shardset), **profile.adm_config})

    def per_scene(model: Any, **kw: Any) -> float:
        """Best of ``repeats`` (the least disturbed by other load on the machine)."""
        best = math.inf
        for _ in range(repeats):
            t = time.perf_counter()
            run_metrics(model, scenes, device=device, seed=profile.seed, **kw)
            best = min(best, (time.perf_counter() - t) / n)
        return best

    run_metrics(adm, scenes[:2], sampler="adm", device=device)  # warm-up
    a, b = per_scene(adm, sampler="adm"), per_scene(adm, sampler="ddim", steps=15)
    den = max(b - a, 0.0) / 10
    enc = max(a - 5 * den, 0.0)
    one = scenes[:2]
    a1 = float(time_predict(adm, one, device, SamplerOptions(sampler="adm"), warmup=1).min()) / 1e3
    b1 = float(time_predict(adm, one, device, SamplerOptions(sampler="ddim", steps=15), warmup=0).min()) / 1e3
    den1 = max(b1 - a1, 0.0) / 10
    enc1 = max(a1 - 5 * den1, 0.0)
    city_map = load_maps(maps, shardset.options.dataset)
    cv = build_model_from_dict("cv", shard_lengths(shardset))
    reframe = per_scene(cv, noise_std=0.5, city_map=city_map)  # 1st loads the map
    return Costs(step_s, enc, den, enc1, den1, reframe, time.perf_counter() - t0)


def eval_cost(c: Costs, p: Profile, n: int, n_test: int) -> float:
    """Predicted seconds of the four tables on ``n`` val scenes, the submission and the renders."""
    ddim_calls = sum(p.ddim_steps)
    timed = min(p.timing_scenes, n)
    n_ddpm = min(p.ddpm_scenes, n)
    # inference-time: DDIM rows + ADM + HiVT batched; DDPM on a few; one-by-one timing (+ warm-up)
    infer = n * (len(p.ddim_steps) * c.enc_s + ddim_calls * c.den_s + 2 * c.enc_s + 5 * c.den_s)
    infer += n_ddpm * (c.enc_s + 1000 * c.den_s)
    rows1 = (len(p.ddim_steps) * c.enc1_s + ddim_calls * c.den1_s + 2 * c.enc1_s + 5 * c.den1_s)
    infer += (timed + p.timing_warmup) * rows1 + (min(timed, n_ddpm) + p.timing_warmup) * (c.enc1_s + 1000 * c.den1_s)
    accuracy = n * (3 * c.enc_s + 10 * c.den_s)
    ablation = n * sum(c.enc_s + 30 * c.den_s * k / 6 for k in p.ablation_ks) + n * 2 * (c.enc_s + 5 * c.den_s)
    s = len(p.robustness_stds)
    robust = n * s * (2 * c.enc_s + 5 * c.den_s) + n * sum(1 for x in p.robustness_stds if x > 0) * 3 * c.reframe_s
    submission = n_test * (c.enc_s + 5 * c.den_s)
    render = p.render_scenes * (c.enc1_s + 5 * c.den1_s) + p.render_scenes * 1.0  # matplotlib ~1 s a figure
    return infer + accuracy + ablation + robust + submission + render


def _asked_scenes(profile: Profile, n_val: int) -> int:
    """Val scenes the profile's tables ask for: ``eval_scenes`` (None: the whole split), at most ``n_val``."""
    return n_val if profile.eval_scenes is None else min(profile.eval_scenes, n_val)


def _step_cost(costs: Costs, key: str) -> float:
    """Seconds per optimiser step of a run (ADM-MLP's stage 2 costs what ADM's does: same denoiser)."""
    return costs.step_s["adm-stage2" if key == "adm-mlp-stage2" else key]


def pinned_plan(costs: Costs, profile: Profile, elapsed_s: float, n_train: int, n_val: int, n_test: int) -> Plan:
    """The profile's fixed epochs and table sizes; predicted times from ``costs`` (informational)."""
    if not profile.pinned_epochs:
        raise ValueError(f"profile {profile.name} pins no epochs")
    n = max(_asked_scenes(profile, n_val), 1)
    ev = eval_cost(costs, profile, n, n_test)
    spe = max(1, math.ceil(n_train / profile.batch_size))
    caps = profile.pinned_step_caps or {}
    plans = {}
    for key in profile.shares:
        per_step = _step_cost(costs, key)
        epochs, cap = profile.pinned_epochs[key], caps.get(key)
        steps = epochs * spe if cap is None else min(cap, epochs * spe)
        plans[key] = TrainPlan(epochs=epochs, max_steps=cap, steps=steps, predicted_s=steps * per_step)
    predicted = elapsed_s + ev + sum(tp.predicted_s for tp in plans.values())
    return Plan(predicted, predicted - elapsed_s, n, ev, plans, spe, costs, mode="pinned", seed=profile.seed)


def make_plan(costs: Costs, profile: Profile, budget_s: float, elapsed_s: float, n_train: int, n_val: int,
              n_test: int) -> Plan:
    """Share the time left between the tables and the four trainings (see the module docstring)."""
    left = max(budget_s - elapsed_s, 0.0) * MARGIN
    notes = []
    n = max(_asked_scenes(profile, n_val), 1)
    while n > MIN_EVAL_SCENES and eval_cost(costs, profile, n, n_test) > profile.eval_share * left:
        n = max(MIN_EVAL_SCENES, int(n * 0.8))
    n = min(n, n_val)
    ev = eval_cost(costs, profile, n, n_test)
    if n < _asked_scenes(profile, n_val):
        notes.append(f"tables evaluate {n} val scenes (the profile asks {profile.eval_scenes}; the budget allows {n})")
    train_s = max(left - ev, 0.0)
    spe = max(1, math.ceil(n_train / profile.batch_size))
    plans = {}
    for key, share in profile.shares.items():
        per_step = _step_cost(costs, key)
        steps = max(profile.min_steps, int(share * train_s / per_step))
        if steps < spe:
            plans[key] = TrainPlan(epochs=1, max_steps=steps, steps=steps, predicted_s=steps * per_step)
        else:
            # the nearest whole number of epochs, unless rounding up overshoots this run's share by > 20%
            epochs = max(1, round(steps / spe))
            if epochs * spe > 1.2 * steps:
                epochs = steps // spe
            plans[key] = TrainPlan(epochs=epochs, max_steps=None, steps=epochs * spe,
                                   predicted_s=epochs * spe * per_step)
    if any(p.max_steps is not None for p in plans.values()):
        notes.append("some runs get less than one epoch (a step cap; the cosine schedule is planned for one epoch)")
    return Plan(budget_s, left / MARGIN, n, ev, plans, spe, costs, notes, mode="budget", seed=profile.seed)
