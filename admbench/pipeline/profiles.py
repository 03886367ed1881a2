"""The fixed settings of the three pipeline runs (demo --quick, demo, reproduce): model sizes, batch size,
how many scenes each table evaluates, and how the time budget is shared between the models.

Nothing here is tuned on a reported split of real data: the settings are fixed before any run (small
HiVT-style encoders so that CPU training fits minutes, the paper's optimiser and schedule), and the
checkpoints the tables use are the *last* of each run, never the best on val. The one departure from
the paper, the learning rate, was chosen on synthetic data: with a few hundred steps instead of the
paper's ~400k, HiVT at 5e-4 had barely moved after 12 epochs of a 252-scene synthetic city (val
minFDE 18.2 -> 17.5 m, constant velocity 7.5 m) while 5e-3 passed constant velocity at epoch 12 (6.4 m). Checked for ADM on an independent synthetic city
(seed 99, 840 train scenes): 6 stage-1 + 2 stage-2 epochs at 5e-3 gave val minFDE 3.58 m against
constant velocity's 6.53 m.

``reproduce`` pins its epochs (:data:`PINNED_REAL_EPOCHS`) instead of fitting them to a budget, so that a
clean clone on another machine trains the same runs. Why these: the first real-data run (a 35-minute
budget: 5 stage-1 epochs, 3 stage-2 epochs, 95 steps of ADM-MLP) left the stage-1 denoiser undertrained,
judged on train alone: its training loss still fell 15% in the last epoch, and on 40 *train* scenes
DDPM-1000 from it scored minFDE 9.7 m while DDIM got worse with more steps (5: 7.7 m, 50: 10.8 m), the
signature of a learned distribution wider than the data (the samplers themselves are checked exactly on
Gaussian data with the closed-form denoiser, tests/test_models_diffusion.py). So stage 1 gets 10 epochs;
HiVT the same 10 (same encoder size, same passes over the data); ADM-MLP the same 3 stage-2 epochs as ADM
(the ablation compares estimators, not budgets). With the fast-samplers table, 104 min a run on a 2-core AMD EPYC
(three seeds side by side, one thread each).

``demo`` pins its work the same way (:data:`PINNED_DEMO_EPOCHS`, :data:`PINNED_DEMO_STEP_CAPS`) and its
torch threads (1, :attr:`Profile.pinned_threads`), so that its verdict does not depend on the machine:
fitted to a 9-minute budget, a fresh clone on a busy 2-core machine once planned 31 stage-1 steps and
reported ADM 8.86 m against constant velocity's 7.33 m (and DDPM-1000 at 1000.7 m). The pinned counts
are those of the good budget-fitted run at revision 47d8514 (9.0 min on a faster 2-core VM, 1 thread:
ADM 4.71 m, constant velocity 7.36 m): ADM stage 1 6 epochs (264 steps of the 700-scene train split at
batch 16), ADM stage 2 3 epochs, ADM-MLP stage 2 22 steps, HiVT 6 epochs. On an idle 2-core Intel Xeon VM
they take 23.4 min and give ADM 4.820 m against 7.359 m; shorter pinned settings lost the verdict
(stage 2 at 44 steps: ADM 10.15 m against 7.00 m; at 88: 6.54 m against 7.00 m; docs/demo.md). One thread, because torch splits
reductions by thread: runs with 1 and with 2 threads differ in the last bits, and after hundreds of steps
in the weights. On a loaded machine 1 thread is also the faster (:func:`admbench.pipeline.runner.default_threads`).

ADM stage 1 of ``reproduce`` trains at 1e-3, not 5e-3 (``stage1_lr``): with 5e-3 the stage-1 denoiser
of seed 2023 collapsed (eps-MSE stayed at 1.0, i.e. it predicted zero noise, for all 10 epochs) while
seed 2022's learned. Checked on train only: the first 163 steps at 5e-3 reproduce the collapse to every
digit of the logged loss, and at 1e-3 the same seed learns (eps-MSE 0.40 after one epoch, seed 2022 at
5e-3: 0.47). Stage 2 and HiVT keep 5e-3 (neither collapsed in either seed).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from admbench.core.seeds import DEFAULT_SEED
from admbench.scene.contract import RADIUS

# A small encoder/denoiser shared by the diffusion models and HiVT (CPU budgets of minutes).
_SMALL: dict[str, Any] = {
    "hidden": 32, "num_heads": 4, "num_temporal_layers": 2, "num_global_layers": 1, "dropout": 0.0,
}
_DIFFUSION: dict[str, Any] = {
    "denoiser_layers": 2, "denoiser_heads": 4, "estimator_enc_width": 64, "estimator_dec_width": 128,
    "mlp_estimator_width": 48,
}

# ADM's recipe in every pipeline profile, chosen on the train splits of the demos' synthetic cities
# (docs/training.md, "What was tried"): the estimator's K priors as offsets from the actor's
# constant-velocity future (estimator_anchor), emitted as per-step displacements (estimator_increments),
# and diffusion in 0.1 m units. With the paper's free priors in 10 m units the probability head learned
# one constant ranking (its first forecast 2.3x constant velocity's error on the AV1 city) and the
# forecasts zig-zagged; with the anchor the first forecast beats constant velocity, and at 0.1 m the
# estimator's per-step noise no longer roughens them. On the AV1 demo city's train split, training
# seeds 2022 / 2023: minFDE@6 3.914 / 3.913 m, minFDE@1 7.238 / 7.369 m (constant velocity 7.719 m),
# smoothness 0.112 / 0.121 m (ground truth 0.229 m); at 1 m seed 2023 gave 4.775 m and 0.749 m.
RECIPE: dict[str, Any] = {"trajectory_scale": 0.1, "estimator_anchor": "cv", "estimator_increments": True}
# ADM and ADM-MLP of the demo profiles: the small sizes, the diffusion parts, the recipe
_ADM: dict[str, Any] = {**_SMALL, **_DIFFUSION, **RECIPE}
# ADM's recipe on real scenes, chosen on the real mini pack's train scenes (docs/training.md, "Ranking
# from the trajectories", row R6): diffusion in 1 m units, the priors as offsets from constant velocity
# emitted as positions (not increments), and the trajectory ranking. On the first 200 train scenes,
# three training seeds: minFDE@1 8.590 m mean against the demo recipe's 10.078 m (constant velocity
# 9.956 m), minFDE@6 4.450-5.010 m against 4.769-5.166 m. On the synthetic cities the same ranking did
# not help (same section), so the demos keep RECIPE.
REAL_RECIPE: dict[str, Any] = {
    "trajectory_scale": 1.0, "estimator_anchor": "cv", "estimator_increments": False, "ranking": "trajectory",
}
_ADM_REAL: dict[str, Any] = {**_SMALL, **_DIFFUSION, **REAL_RECIPE}

# Share of the training time of each run (the stage-1 denoiser is shared by ADM and ADM-MLP).
TRAIN_SHARES: dict[str, float] = {"adm-stage1": 0.22, "adm-stage2": 0.50, "adm-mlp-stage2": 0.10, "hivt": 0.18}


@dataclass(frozen=True)
class Profile:
    """Everything about a pipeline run except the data and the budget."""

    name: str
    budget_minutes: float  # default wall-clock budget of the whole run
    synth_scenes: int | None  # scenes of the synthetic city (None: real data)
    adm_config: dict[str, Any]
    hivt_config: dict[str, Any]
    batch_size: int = 16
    lr: float = 5e-3  # 10x the paper's 5e-4, for schedules of a few hundred steps (see the module docstring)
    seed: int = DEFAULT_SEED
    stage1_lr: float | None = None  # ADM stage 1 only (None: ``lr``)
    eval_scenes: int | None = 64  # val scenes every table evaluates (fewer if the split is smaller; None: all)
    eval_share: float = 0.30  # at most this share of the time left after calibration goes to the tables
    ddpm_scenes: int = 2  # DDPM-1000 runs 1000 denoiser calls per scene
    timing_scenes: int = 5  # scenes timed one by one in the inference-time table
    timing_warmup: int = 1
    ddim_steps: tuple[int, ...] = (50, 30, 20, 5)
    ablation_ks: tuple[int, ...] = (6, 20, 40)
    robustness_stds: tuple[float, ...] = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
    render_scenes: int = 3
    # fast-samplers table: its scenes (the first of the eval scenes, DDPM-1000 included), NFEs,
    # sampling seeds (the seed spread), and the one-step student's distillation (epochs, optional step cap)
    fast_scenes: int = 24
    fast_nfes: tuple[int, ...] = (1, 2, 5, 10)
    fast_seeds: tuple[int, ...] = (DEFAULT_SEED, DEFAULT_SEED + 1)
    distill_epochs: int = 1
    distill_max_steps: int | None = None
    render_mcap: bool = True  # also write one scene as MCAP (Foxglove) beside the PNGs
    min_steps: int = 4  # every model trains at least this many optimiser steps
    shares: dict[str, float] = field(default_factory=lambda: dict(TRAIN_SHARES))
    # fixed epochs per run (keys of TRAIN_SHARES): used unless a budget is given, so that the run does
    # not depend on the speed of the machine at hand (None: always fit epochs to the budget)
    pinned_epochs: dict[str, int] | None = None
    # step caps on top of pinned epochs (a run of less than one epoch: epochs 1, max_steps N)
    pinned_step_caps: dict[str, int] | None = None
    # torch threads of a pinned run unless --num-threads says otherwise (None: chosen from the load)
    pinned_threads: int | None = None
    checkpoint_every: int = 0  # training steps between mid-epoch checkpoints (0: epoch ends only)
    dataset: str = "argoverse1"  # the synthetic city's format and the shards' dataset (a key of scene.spec.SPECS)
    smoke: bool = False  # a smoke test of the pipeline: its report says its numbers are not results

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


QUICK = Profile(
    name="demo-quick", budget_minutes=1.5, synth_scenes=360,
    adm_config=dict(_ADM), hivt_config=dict(_SMALL),
    eval_scenes=24, ddpm_scenes=1, timing_scenes=3, ablation_ks=(6, 20), robustness_stds=(0.0, 0.5, 1.0),
    render_scenes=2, min_steps=3, fast_scenes=4, fast_nfes=(1, 5), fast_seeds=(DEFAULT_SEED,), distill_max_steps=3,
    smoke=True,
)
# demo: pinned steps (see the module docstring); budget_minutes applies to --budget-minutes runs only
PINNED_DEMO_EPOCHS: dict[str, int] = {"adm-stage1": 6, "adm-stage2": 3, "adm-mlp-stage2": 1, "hivt": 6}
PINNED_DEMO_STEP_CAPS: dict[str, int] = {"adm-mlp-stage2": 22}
DEMO = Profile(
    name="demo", budget_minutes=9.0, synth_scenes=1000,
    adm_config=dict(_ADM), hivt_config=dict(_SMALL),
    eval_scenes=96, ddpm_scenes=2, timing_scenes=5, render_scenes=3, fast_scenes=16, distill_max_steps=30,
    pinned_epochs=dict(PINNED_DEMO_EPOCHS), pinned_step_caps=dict(PINNED_DEMO_STEP_CAPS), pinned_threads=1,
)
# demo --dataset av2: the synthetic city in Argoverse 2's format (50 observed + 60 future steps at 10 Hz). A
# step costs more than AV1's (attention over 50 observed and 60 future steps, more actors per scene; on a
# 2-core AMD EPYC, 1 thread: ADM stage 1 0.4 s, stage 2 3.3 s per step at batch 16), so a smaller city (300
# scenes: 210 train, 14 steps an epoch at batch 16) and fewer pinned steps than the AV1 demo: ADM stage 1 70
# (5 epochs), stage 2 42 (3 epochs), ADM-MLP 4, HiVT 56 (4 epochs), and fewer table scenes.
# ADM's recipe is the AV1 demo's (RECIPE), measured on the train split of this city too (docs/training.md,
# "What was tried: the Argoverse 2 demo"): over a 6 s horizon the estimator's per-step output noise is in
# the diffusion's units, and on 64 train scenes smoothness was 1.14 m at 1 m, 0.60 m at 0.5 m, 0.26 m at
# 0.25 m and 0.19 m at 0.1 m (ground truth 0.22 m); at 0.1 m minFDE@6 was 10.3 m and minFDE@1 20.3 m,
# against constant velocity's 22.2 m (training seed 2023: 11.7 m, 20.1 m, 0.16 m). Same model sizes,
# learning rate and thread pinning as the AV1 demo.
PINNED_DEMO_AV2_EPOCHS: dict[str, int] = {"adm-stage1": 5, "adm-stage2": 3, "adm-mlp-stage2": 1, "hivt": 4}
PINNED_DEMO_AV2_STEP_CAPS: dict[str, int] = {"adm-mlp-stage2": 4}
DEMO_AV2 = Profile(
    name="demo-av2", budget_minutes=9.0, synth_scenes=300, dataset="argoverse2",
    adm_config=dict(_ADM), hivt_config=dict(_SMALL),
    eval_scenes=32, ddpm_scenes=1, timing_scenes=3, ablation_ks=(6, 20), robustness_stds=(0.0, 0.5, 1.0),
    render_scenes=2, fast_scenes=6, fast_nfes=(1, 5, 10), fast_seeds=(DEFAULT_SEED,), distill_max_steps=8,
    pinned_epochs=dict(PINNED_DEMO_AV2_EPOCHS), pinned_step_caps=dict(PINNED_DEMO_AV2_STEP_CAPS), pinned_threads=1,
)
QUICK_AV2 = dataclasses.replace(
    QUICK, name="demo-av2-quick", synth_scenes=160, dataset="argoverse2", eval_scenes=12, fast_scenes=3,
    ablation_ks=(6,), robustness_stds=(0.0, 1.0), distill_max_steps=2,
)
# reproduce: pinned epochs (see PINNED_REAL_EPOCHS); budget_minutes only applies to --budget-minutes runs
# that give none, i.e. never by default.
PINNED_REAL_EPOCHS: dict[str, int] = {"adm-stage1": 10, "adm-stage2": 3, "adm-mlp-stage2": 3, "hivt": 10}
REAL = Profile(
    name="real-mini", budget_minutes=60.0, synth_scenes=None,
    adm_config=dict(_ADM_REAL), hivt_config=dict(_SMALL),
    eval_scenes=None, ddpm_scenes=200, timing_scenes=10, render_scenes=4, render_mcap=False,
    pinned_epochs=dict(PINNED_REAL_EPOCHS), stage1_lr=1e-3,
    fast_scenes=100, fast_seeds=(DEFAULT_SEED, DEFAULT_SEED + 1, DEFAULT_SEED + 2), distill_epochs=3,
)
PROFILES: dict[str, Profile] = {p.name: p for p in (QUICK, DEMO, REAL, QUICK_AV2, DEMO_AV2)}


# -- paper: the paper's own run ----------------------------------------------------------------
# Every value is sourced; the departures are named in docs/scale.md ("The paper profile").
# Encoder: HiVT-128 (adm-paper.md s.7 "Encoder": 1 AA/AL layer, 4 temporal, 3 global, 8 heads, 50 m,
# D = 128; dropout 0.1 and 6 modes from HiVT's released hparams). Denoiser: MID-style, hidden 128,
# 3 layers (admbench's reading, models.md); estimator 1.6M (widths 256 / 664), MLP ablation 230k
# (width 344): the paper's parameter counts (Table 3).
PAPER_ENCODER: dict[str, Any] = {
    "hidden": 128, "num_heads": 8, "num_aa_layers": 1, "num_al_layers": 1, "num_temporal_layers": 4,
    "num_global_layers": 3, "radius": RADIUS, "dropout": 0.1, "num_modes": 6,
}
PAPER_DIFFUSION: dict[str, Any] = {
    "denoiser_layers": 3, "denoiser_heads": 4, "estimator_enc_width": 256, "estimator_dec_width": 664,
    "mlp_estimator_width": 344, "diffusion_steps": 1000, "gamma": 5,
}
# 64 epochs (adm-paper.md s.7 "Training": stage II, and HiVT's max_epochs 64); stage I's epochs are not
# given: 64 like everything else; ADM-MLP (Table 3) the same as ADM's stage II.
PAPER_EPOCHS: dict[str, int] = {"adm-stage1": 64, "adm-stage2": 64, "adm-mlp-stage2": 64, "hivt": 64}
PAPER_TRAIN: dict[str, Any] = {  # AdamW, lr 5e-4, weight decay 1e-4, batch 32, cosine over the run (HiVT)
    "epochs": 64, "batch_size": 32, "lr": 5e-4, "weight_decay": 1e-4,
}
PAPER = Profile(
    name="paper", budget_minutes=60.0 * 24 * 7, synth_scenes=None,
    adm_config={**PAPER_ENCODER, **PAPER_DIFFUSION}, hivt_config=dict(PAPER_ENCODER),
    batch_size=PAPER_TRAIN["batch_size"], lr=PAPER_TRAIN["lr"],
    eval_scenes=None,  # the whole val split (39,472 scenes on Argoverse 1), in batches
    ddpm_scenes=1000,  # DDPM-1000 on the first 1,000 val scenes in seq-id order, seed 2022
    timing_scenes=100, timing_warmup=10, render_scenes=4, render_mcap=False,
    pinned_epochs=dict(PAPER_EPOCHS),
    checkpoint_every=1000,  # a paper epoch is 6,436 steps on one GPU: an interruption loses < 1,000
)
PROFILES[PAPER.name] = PAPER


def paper_train_settings(model: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(model config, train config)`` of the paper profile for zoo model ``model`` (``train --profile``)."""
    cfg = PAPER.hivt_config if model == "hivt" else PAPER.adm_config
    return dict(cfg), dict(PAPER_TRAIN)
