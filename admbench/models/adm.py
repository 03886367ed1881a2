"""The diffusion forecasters: ADM (estimator + 5 steps), its MLP-estimator ablation, and the
DDPM/DDIM baselines (same network without estimator, sampled from i.i.d. noise).

One class covers all four, switched by ``DiffusionConfig.estimator``; a stage-1 checkpoint of ADM
is therefore also a valid DDPM/DDIM model (Table 2 runs DDPM-1000 and DDIM-S from the stage-1
weights and ADM-5 from stage 2).

Components (``count_parameters`` reports them by these names): ``encoder`` (HiVT), ``aggregator``
(phi_agg), ``denoiser``, ``estimator``, ``heads`` (g_proj, g_prob, g_laplace).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from admbench.data.batch import Batch
from admbench.errors import AdmbenchError
from admbench.models.base import Forecast, ForecastModel
from admbench.models.config import DiffusionConfig
from admbench.models.cv import constant_velocity
from admbench.models.denoiser import Aggregator, Conditioning, TransformerDenoiser
from admbench.models.diffusion import NoiseSchedule
from admbench.models.encoder import HiVTEncoder
from admbench.models.estimator import MLPEstimator, MotionEstimator
from admbench.models.heads import ModeHeads
from admbench.models.losses import (
    best_of_k,
    laplace_nll,
    masked_mean,
    other_modes_nll,
    soft_target_ce,
    summed_l2,
)
from admbench.models.samplers import ADMSampler, Sampler, make_sampler
from admbench.models.targets import local_future

CONDITION_ROWS = 8192  # rows of denoiser conditioning computed in one batch


def build_encoder(c) -> HiVTEncoder:  # noqa: ANN001 - any EncoderConfig
    return HiVTEncoder(c.hidden, c.num_heads, c.num_aa_layers, c.num_temporal_layers, c.num_al_layers,
                       c.num_global_layers, c.radius, c.dropout, c.num_history)


class DiffusionForecaster(ForecastModel):
    def __init__(self, config: DiffusionConfig, name: str = "adm") -> None:
        super().__init__()
        self.name, self.config = name, config
        c = config
        if c.prediction_type not in ("epsilon", "sample"):
            raise AdmbenchError(f"model {name}: prediction_type must be epsilon or sample, got {c.prediction_type!r}")
        self.schedule = NoiseSchedule(c.diffusion_steps, c.beta_schedule, c.beta_start, c.beta_end)
        self.encoder = build_encoder(c)
        self.aggregator = Aggregator(c.hidden)
        self.denoiser = TransformerDenoiser(c.hidden, c.denoiser_layers, c.denoiser_heads, c.dropout, c.num_future)
        if c.estimator_anchor not in ("none", "cv"):
            raise AdmbenchError(f"model {name}: estimator_anchor must be none or cv, got {c.estimator_anchor!r}")
        if c.estimator == "adm":
            self.estimator: nn.Module | None = MotionEstimator(c.hidden, c.num_modes, c.estimator_enc_width,
                                                               c.estimator_dec_width, c.num_future)
        elif c.estimator == "mlp":
            self.estimator = MLPEstimator(c.hidden, c.num_modes, c.mlp_estimator_width, c.num_future)
        elif c.estimator == "none":
            self.estimator = None
        else:
            raise AdmbenchError(f"model {name}: estimator must be adm, mlp or none, got {c.estimator!r}")
        try:
            self.heads = ModeHeads(c.hidden, c.num_modes, c.num_future, c.ranking)
        except ValueError as exc:  # an unknown ranking
            raise AdmbenchError(f"model {name}: {exc}") from None
        self.stages = (1, 2) if self.estimator is not None else (1,)
        self._frozen: list[nn.Module] = []

    # ------------------------------------------------------------------ stages
    def configure_stage(self, stage: int) -> list[nn.Parameter]:
        """Stage 1: encoder + aggregator + denoiser, and g_proj + g_laplace when the stage-1 NLL is on.
        Stage 2: estimator + g_proj + g_laplace + g_prob; denoiser and aggregator frozen, encoder
        frozen unless ``stage2_train_encoder``. Only modules that receive a gradient are returned
        (DDP needs no ``find_unused_parameters``); frozen modules stay in eval mode."""
        if stage not in self.stages:
            raise AdmbenchError(f"model {self.name} has stages {self.stages}, not {stage}")
        c, h = self.config, self.heads
        if stage == 1:
            train = [self.encoder, self.aggregator, self.denoiser]
            train += [h.proj, h.laplace] if c.stage1_nll_weight > 0 else []
        else:
            train = [self.estimator, h.proj, h.laplace] + ([h.prob] if c.stage2_cls_weight > 0 else [])
            train += [self.encoder] if c.stage2_train_encoder else []
        train_ids = {id(m) for m in train}
        parts = [self.encoder, self.aggregator, self.denoiser, h.proj, h.prob, h.laplace]
        parts += [self.estimator] if self.estimator is not None else []
        self._frozen = [m for m in parts if id(m) not in train_ids]
        for m in parts:
            m.requires_grad_(id(m) in train_ids)
        self.train(self.training)
        return [p for m in train for p in m.parameters()]

    def from_earlier_stage(self, state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Stage 2 may switch ``ranking`` over a stage-1 checkpoint: g_prob is not trained in stage 1,
        so when the stored g_prob is not this model's (other tensor names or shapes) it starts from
        this model's own initialisation. Every other tensor is taken as stored."""
        mine = {k: v for k, v in self.state_dict().items() if k.startswith("heads.prob.")}
        theirs = {k: v for k, v in state.items() if k.startswith("heads.prob.")}
        if mine.keys() == theirs.keys() and all(mine[k].shape == theirs[k].shape for k in mine):
            return state
        return {**{k: v for k, v in state.items() if k not in theirs}, **mine}

    def _components(self) -> dict[str, nn.Module]:
        comps = {"encoder": self.encoder, "aggregator": self.aggregator, "denoiser": self.denoiser}
        if self.estimator is not None:
            comps["estimator"] = self.estimator
        comps["heads"] = self.heads
        return comps

    def train(self, mode: bool = True) -> DiffusionForecaster:
        """Frozen components stay in eval mode (no dropout) while the rest trains."""
        super().train(mode)
        for m in self._frozen:
            m.eval()
        return self

    # ------------------------------------------------------------------ pieces
    def encode(self, batch: Batch, targets: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(local, global, phi_agg) of all actors [N, D], or of ``targets`` only [A, D] (the encoder
        then computes just what those actors depend on)."""
        out = self.encoder(batch, targets)
        if targets is None:
            return out.local, out.global_, self.aggregator(out.local, out.global_)
        local, glob = out.local[targets], out.global_[targets]
        return local, glob, self.aggregator(local, glob)

    def denoise_fn(self, phi: torch.Tensor, k: int, timesteps: list[int]):  # noqa: ANN201 - closure for run_sampler
        """model_fn(x_t [A*K, 30, 2], t) for actors with context phi [A, D], K samples each, at the
        steps ``timesteps``. Their conditioning does not depend on x_t: it is computed per actor (not
        per sample) for blocks of steps at once (all 5 of ADM in one batch; ~8k rows per block, so
        DDPM-1000 over many actors stays small), then sliced per call."""
        a = phi.shape[0]
        block = max(1, CONDITION_ROWS // max(a, 1))
        row = {t: i for i, t in enumerate(timesteps)}
        cache: dict[int, Conditioning] = {}

        def fn(x_t: torch.Tensor, t: int) -> torch.Tensor:
            i = row[t]
            first = i - i % block
            if first not in cache:
                cache.clear()
                ts = timesteps[first:first + block]
                steps = torch.tensor(ts, dtype=torch.long, device=phi.device).repeat_interleave(a)
                cache[first] = self.denoiser.condition(steps, phi.repeat(len(ts), 1))
            j = i - first
            return self.denoiser.denoise(x_t, cache[first].rows(slice(j * a, (j + 1) * a), k))

        return fn

    def prior(self, batch: Batch, actors: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
        """The estimator's K priors [A, K, F, 2] (normalised) for ``actors`` with contexts phi [A, D]; with
        ``estimator_anchor = "cv"`` they are offsets from the actors' constant-velocity futures, so an
        estimator that has learned little still starts its modes where the actor is heading. With
        ``estimator_increments`` the estimator's outputs are per-step displacements, summed over the
        future: an error in one output then shifts the rest of the path instead of one point of it."""
        prior = self.estimator(phi).prior  # type: ignore[misc]
        if self.config.estimator_increments:  # per-step displacements -> positions
            prior = prior.cumsum(dim=2)
        if self.config.estimator_anchor == "cv":
            cv = constant_velocity(batch, actors, self.config.num_future) / self.config.trajectory_scale
            prior = prior + cv[:, None].to(prior.dtype)
        return prior

    def sampler(self, name: str | None = None, steps: int | None = None) -> Sampler:
        c = self.config
        name = name or c.sampler
        if name == "adm" and self.estimator is None:
            raise AdmbenchError(f"model {self.name} has no estimator: use sampler ddpm or ddim, not adm")
        if steps is None and name == c.sampler:
            steps = c.sampler_steps
        try:
            return make_sampler(name, self.schedule, c.prediction_type, steps, c.gamma, c.ddim_eta, c.ddim_spacing,
                                c.ddpm_variance, c.clip_sample_range, c.sampler_noise_scale)
        except ValueError as exc:
            raise AdmbenchError(f"model {self.name}: {exc}") from None

    def run(self, sampler: Sampler, phi: torch.Tensor, k: int, start: torch.Tensor | None = None,
            generator: torch.Generator | None = None) -> torch.Tensor:
        """[A, K, F, 2] samples in metres; ``start`` [A, K, F, 2] (normalised) or noise."""
        a, f = phi.shape[0], self.config.num_future
        if start is None:
            dev = generator.device if generator is not None else phi.device
            start = torch.randn((a * k, f, 2), generator=generator, device=dev, dtype=phi.dtype)
            start = start.to(phi.device)
        x = start.reshape(a * k, f, 2)
        fn = self.denoise_fn(phi, k, list(sampler.timesteps))
        for t in sampler.timesteps:
            x = sampler.step(fn(x, t), t, x, generator).prev_sample
        return x.view(a, k, f, 2) * self.config.trajectory_scale

    # ------------------------------------------------------------------ training
    def losses(self, batch: Batch, stage: int) -> dict[str, torch.Tensor]:
        if stage not in self.stages:
            raise AdmbenchError(f"model {self.name} has stages {self.stages}, not {stage}")
        y, mask = local_future(batch)
        sel = mask.any(-1).nonzero(as_tuple=True)[0]
        # padded future steps are zeroed (HiVT stores 0 there already): the denoiser attends over all
        # 30 steps, so whatever a padded step holds must not reach the valid ones
        y, mask = y[sel].masked_fill(~mask[sel][..., None], 0.0), mask[sel]
        return self._stage1(batch, sel, y, mask) if stage == 1 else self._stage2(batch, sel, y, mask)

    def _stage1(self, batch: Batch, sel: torch.Tensor, y: torch.Tensor, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        c, s = self.config, self.schedule
        local, global_, phi = self.encode(batch)
        a, n_s = sel.shape[0], c.stage1_samples
        x0 = (y / c.trajectory_scale).repeat_interleave(n_s, 0)  # [A*S, 30, 2]
        m = mask.repeat_interleave(n_s, 0)
        t = torch.randint(0, s.num_steps, (a * n_s,), device=x0.device)
        noise = torch.randn_like(x0)
        x_t = s.q_sample(x0, t, noise)
        out = self.denoiser(x_t, t, phi[sel].repeat_interleave(n_s, 0))
        eps_hat, x0_hat = s.split_output(out, x_t, t, c.prediction_type)
        target = noise if c.prediction_type == "epsilon" else x0
        pred = eps_hat if c.prediction_type == "epsilon" else x0_hat
        mse = masked_mean((pred - target).square(), m[..., None].expand_as(pred))
        result = {"eps_mse" if c.prediction_type == "epsilon" else "x0_mse": mse}
        loss = c.stage1_eps_weight * mse
        if c.stage1_nll_weight > 0:
            traj = (x0_hat * c.trajectory_scale).view(a, n_s, c.num_future, 2)
            l2 = summed_l2(traj, y, mask)
            l2 = l2.masked_fill((t >= c.stage1_nll_max_t).view(a, n_s), float("inf"))
            ok = torch.isfinite(l2).any(-1)
            best, _ = best_of_k(traj[ok], y[ok], mask[ok], l2[ok])
            scale = self.heads.scale(self.heads.features(local[sel[ok]], global_[sel[ok]]))
            nll = laplace_nll(best, scale, y[ok], mask[ok])
            result["nll"] = nll
            loss = loss + c.stage1_nll_weight * nll
        result["loss"] = loss
        return result

    def _stage2(self, batch: Batch, sel: torch.Tensor, y: torch.Tensor, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        c = self.config
        with torch.set_grad_enabled(torch.is_grad_enabled() and c.stage2_train_encoder):
            local, global_, phi = self.encode(batch)
        local, global_, phi = local[sel], global_[sel], phi[sel]
        prior = self.prior(batch, sel, phi)
        sampler = ADMSampler(self.schedule, c.prediction_type, c.gamma, c.ddpm_variance, c.clip_sample_range,
                             c.sampler_noise_scale)
        traj = self.run(sampler, phi, c.num_modes, start=prior)
        best, l2 = best_of_k(traj, y, mask)
        feats = self.heads.features(local, global_)
        scale = self.heads.scale(feats)
        nll = laplace_nll(best, scale, y, mask)
        if c.stage2_wta_epsilon > 0:
            nll = (1 - c.stage2_wta_epsilon) * nll + c.stage2_wta_epsilon * other_modes_nll(traj, l2, scale, y, mask)
        if c.stage2_central_weight > 0:  # mode 0 also regresses to every future: the central forecast
            nll = nll + c.stage2_central_weight * laplace_nll(traj[:, 0], scale, y, mask)
        ce = soft_target_ce(self.heads.logits(feats, traj), l2, mask)
        return {"loss": nll + c.stage2_cls_weight * ce, "nll": nll, "cls": ce}

    # ------------------------------------------------------------------ inference
    @torch.inference_mode()
    def predict(self, batch: Batch, k: int = 6, actor_index: torch.Tensor | None = None, sampler: str | None = None,
                steps: int | None = None, generator: torch.Generator | None = None) -> Forecast:
        """K samples per actor in metres, local frame. Sampler 'adm': the estimator's prior + gamma DDPM
        steps, probabilities softmax(g_prob); 'ddpm' (T steps) / 'ddim' (``steps``, default 50): from
        i.i.d. N(0, I), probabilities uniform 1/K (samples from noise carry no ranking)."""
        smp = self.sampler(sampler, steps)
        if smp.name == "adm" and k != self.config.num_modes:
            raise AdmbenchError(f"model {self.name}: the adm sampler yields its {self.config.num_modes} modes, "
                                f"not k={k}")
        idx = batch.agent_index if actor_index is None else actor_index.to(batch.agent_index.device)
        was_training = self.training
        self.eval()
        try:
            local, global_, phi = self.encode(batch, idx)
            if smp.name == "adm":
                start = self.prior(batch, idx, phi)
                traj = self.run(smp, phi, k, start=start, generator=generator)
                probs = F.softmax(self.heads.logits(self.heads.features(local, global_), traj), dim=-1)
            else:
                traj = self.run(smp, phi, k, generator=generator)
                probs = torch.full((idx.shape[0], k), 1.0 / k, device=traj.device)
        finally:
            self.train(was_training)
        return Forecast(actor_index=idx, trajectories=traj.float(), probabilities=probs.float())
