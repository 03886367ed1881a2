"""Model configs: flat dataclasses of JSON types with the paper's defaults.

Flat (inheritance, not nesting) so a checkpoint stores ``asdict(config)`` as a plain dict that
``torch.load(weights_only=True)`` accepts, and ``config_from_dict`` can check keys in one place.
"""

from __future__ import annotations

from dataclasses import dataclass

from admbench.scene.contract import NUM_FUTURE, NUM_HISTORY, RADIUS


@dataclass
class EncoderConfig:
    """HiVT-128 encoder (argoverse1.md §4, adm-paper.md §7).

    ``num_history``/``num_future``: the time axis the model is built for (observed steps it encodes,
    future steps it forecasts). The defaults are Argoverse 1's 20 / 30, so every checkpoint written
    before these keys existed rebuilds as it was trained; ``admbench train`` sets them from the shards
    it trains on (50 / 60 on Argoverse 2), and :meth:`~admbench.shards.shardset.ShardSet.check_model`
    refuses a model whose lengths are not its shards'."""

    hidden: int = 128
    num_heads: int = 8
    num_aa_layers: int = 1
    num_temporal_layers: int = 4
    num_al_layers: int = 1
    num_global_layers: int = 3
    radius: float = RADIUS
    dropout: float = 0.1
    num_modes: int = 6
    num_history: int = NUM_HISTORY
    num_future: int = NUM_FUTURE


@dataclass
class DiffusionConfig(EncoderConfig):
    """ADM / DDPM / DDIM models: encoder + denoiser (+ estimator) + heads.

    ``estimator``: 'adm' (LED-style, ~1.6M), 'mlp' (~230k) or 'none' (ddpm/ddim baselines).
    ``sampler``/``sampler_steps``: what ``predict`` uses when the caller names none;
    ``sampler_noise_scale`` multiplies the noise of every stochastic step (DDPM, ADM, DDIM eta > 0).
    ``trajectory_scale``: metres per unit of the normalised space the diffusion runs in.
    Stage 1 (reading 7): ``stage1_eps_weight`` * eps-MSE + ``stage1_nll_weight`` * best-of-S Laplace
    NLL of x0 rebuilt from eps, S = ``stage1_samples`` noised copies per actor, only copies with
    t < ``stage1_nll_max_t`` count for the NLL (x0 from eps is meaningless when alpha_bar ~ 0).
    Stage 2 (reading 8): NLL + ``stage2_cls_weight`` * soft CE; ``stage2_train_encoder`` unfreezes
    the encoder (default frozen: only estimator, g_prob, g_proj and g_laplace train);
    ``stage2_wta_epsilon`` relaxes winner-takes-all (the other modes' NLL weighs epsilon) and
    ``stage2_central_weight`` adds mode 0's NLL against every future. ``estimator_anchor``: 'none'
    (the paper's priors) or 'cv' (priors offset from the actor's constant-velocity future);
    ``estimator_increments``: the estimator's outputs are per-step displacements, summed into positions.
    ``ranking``: what g_prob scores, 'actor' (the paper's: the actor's features alone) or
    'trajectory' (them and each mode's own trajectory, :class:`~admbench.models.heads.TrajectoryScorer`).
    """

    diffusion_steps: int = 1000
    beta_schedule: str = "linear"
    beta_start: float = 1e-4
    beta_end: float = 0.02
    prediction_type: str = "epsilon"
    trajectory_scale: float = 1.0  # chosen on train scenes over 10 m (docs/models.md, "End of the chain")
    denoiser_layers: int = 3
    denoiser_heads: int = 4
    estimator: str = "adm"
    estimator_anchor: str = "none"
    estimator_increments: bool = False
    estimator_enc_width: int = 256
    estimator_dec_width: int = 664
    mlp_estimator_width: int = 344
    gamma: int = 5
    sampler: str = "adm"
    sampler_steps: int | None = None
    ddim_eta: float = 0.0
    ddim_spacing: str = "uniform"
    ddpm_variance: str = "beta"
    sampler_noise_scale: float = 1.0  # multiplies the noise stochastic steps inject (LED: 1e-5)
    clip_sample_range: float | None = None  # clip every sampler's x0 estimate to +-this (normalised units)
    stage1_eps_weight: float = 1.0
    stage1_nll_weight: float = 1.0
    stage1_nll_max_t: int = 250
    stage1_samples: int = 1
    stage2_train_encoder: bool = False
    stage2_cls_weight: float = 1.0
    stage2_wta_epsilon: float = 0.0
    stage2_central_weight: float = 0.0
    ranking: str = "actor"


@dataclass
class HiVTConfig(EncoderConfig):
    """HiVT-128 one-pass baseline (encoder + HiVT's MLP decoder)."""


@dataclass
class CVConfig:
    """Constant velocity: K identical copies of the last observed velocity, uniform probabilities
    (``num_history``/``num_future`` as :class:`EncoderConfig`'s)."""

    num_modes: int = 6
    num_history: int = NUM_HISTORY
    num_future: int = NUM_FUTURE
