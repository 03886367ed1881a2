"""Priors at ADM's tau that need no learned estimator, each followed by ADM's gamma DDPM steps.

ADM replaces the first 995 of 1000 denoising steps by an estimated sample of x_{gamma-1} (the prior
"A_gamma", gamma = 5) and runs the last gamma steps with the stage-1 denoiser. The two priors here fill
x_{gamma-1} without training anything new on top of the denoiser:

- :class:`GaussianMarginalPrior`, in the spirit of OptTrajDiff (Wang et al., ECCV 2024, "optimal
  Gaussian diffusion"): if the future given the scene were Gaussian N(m, C), the forward process would
  make x_t ~ N(sqrt(ab_t) m, ab_t C + (1 - ab_t) I) exactly, so a sample of that marginal *is* x_t.
  (m, C) are the moments of a pre-trained one-pass predictor's mixture, here the HiVT-style decoder
  (:class:`~admbench.models.hivt.HiVTModel`): K Laplace modes loc_k with scales b_k and weights
  pi_k give m = sum_k pi_k loc_k and C = sum_k pi_k (loc_k - m)(loc_k - m)^T + diag(sum_k pi_k 2 b_k^2)
  (a Laplace of scale b has variance 2 b^2; the modes' coordinates are taken as independent given the
  mode, the one covariance reading HiVT's factorised Laplace allows). C is never formed: a sample is
  m + sum_k sqrt(pi_k) e_k (loc_k - m) + sqrt(diag) * e with scalar e_k ~ N(0, 1) and e ~ N(0, I),
  which has exactly covariance C.
- :class:`AnchoredPrior`, DiffusionDrive-style (Liao et al., CVPR 2025, "truncated diffusion"): K-means
  anchors of training futures in the agent (local) frame, noised by the forward process to the truncated
  step: x_{gamma-1} = sqrt(ab) a_k + sqrt(1 - ab) e, one chain per anchor. DiffusionDrive trains its
  decoder for that truncated schedule; here the stage-1 denoiser is used as it is (the benchmark asks
  what the prior alone buys at ADM's tau).

Everything is in the denoiser's normalised space (metres / ``trajectory_scale``). Anchors are stored with
the model as ``RUN/anchors.pt``, a plain tensor file read with ``weights_only=True``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch
from torch import nn

from admbench.data.batch import Batch
from admbench.errors import AdmbenchError
from admbench.models.adm import DiffusionForecaster
from admbench.models.base import Forecast, ForecastModel
from admbench.models.hivt import HiVTModel
from admbench.models.samplers import ADMSampler
from admbench.models.targets import local_future
from admbench.scene.contract import NUM_FUTURE

ANCHORS_FORMAT = "admbench-anchors"


def _randn(shape: tuple[int, ...], like: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    dev = generator.device if generator is not None else like.device
    return torch.randn(shape, generator=generator, device=dev, dtype=like.dtype).to(like.device)


def mixture_moments(loc: torch.Tensor, scale: torch.Tensor, pi: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Moments of a Laplace mixture [A, K, 30, 2] / weights [A, K]: mean [A, 60], covariance factors
    [A, K, 60] (C = F^T F + diag) and the diagonal part [A, 60]."""
    a, k = pi.shape
    loc, scale = loc.reshape(a, k, -1), scale.reshape(a, k, -1)
    mean = (pi[..., None] * loc).sum(1)
    factors = pi.sqrt()[..., None] * (loc - mean[:, None])
    diag = (pi[..., None] * 2 * scale.square()).sum(1)
    return mean, factors, diag


class GaussianMarginalPrior(nn.Module):
    """x_{gamma-1} from the Gaussian fitted to a one-pass predictor's forecast mixture (see module doc)."""

    name = "gaussian"

    def __init__(self, predictor: HiVTModel) -> None:
        super().__init__()
        self.predictor = predictor

    def sample(self, batch: Batch, idx: torch.Tensor, k: int, alpha_bar: float, unit: float,
               generator: torch.Generator | None) -> torch.Tensor:
        loc, scale, logits = self.predictor(batch, idx)
        mean, factors, diag = mixture_moments(loc / unit, scale / unit, torch.softmax(logits, -1))
        a, m = factors.shape[:2]
        e_modes = _randn((a, k, m), mean, generator)
        e_diag = _randn((a, k, mean.shape[1]), mean, generator)
        x0 = mean[:, None] + torch.einsum("akm,amd->akd", e_modes, factors) + diag.sqrt()[:, None] * e_diag
        noise = _randn(x0.shape, x0, generator)
        xt = math.sqrt(alpha_bar) * x0 + math.sqrt(1 - alpha_bar) * noise
        return xt.view(a, k, -1, 2)


class AnchoredPrior(nn.Module):
    """x_{gamma-1} = the forward process applied to K-means anchors of training futures (metres)."""

    name = "anchored"

    def __init__(self, anchors: torch.Tensor, num_future: int = NUM_FUTURE) -> None:
        super().__init__()
        if anchors.dim() != 3 or tuple(anchors.shape[1:]) != (num_future, 2):
            raise AdmbenchError(f"anchors must be [K, {num_future}, 2], got {tuple(anchors.shape)}")
        self.register_buffer("anchors", anchors.float())

    def sample(self, batch: Batch, idx: torch.Tensor, k: int, alpha_bar: float, unit: float,
               generator: torch.Generator | None) -> torch.Tensor:
        n = self.anchors.shape[0]
        pick = self.anchors[torch.arange(k, device=self.anchors.device) % n] / unit  # [k, 30, 2]
        a = idx.shape[0]
        noise = _randn((a, k, *pick.shape[1:]), pick, generator)
        return math.sqrt(alpha_bar) * pick[None] + math.sqrt(1 - alpha_bar) * noise


class PriorForecaster(ForecastModel):
    """A stage-1 diffusion model run for gamma DDPM steps from a prior without a learned estimator.

    ``predict(steps=g)`` runs g steps from x_{g-1} (g = 1 .. the model's gamma; default gamma);
    probabilities are uniform (neither prior ranks its samples)."""

    def __init__(self, diffusion: DiffusionForecaster, prior: GaussianMarginalPrior | AnchoredPrior,
                 gamma: int | None = None) -> None:
        super().__init__()
        self.diffusion, self.prior = diffusion, prior
        self.gamma = int(gamma or diffusion.config.gamma)
        self.name = f"{diffusion.name}+{prior.name}-prior"
        self.config = diffusion.config

    def predict(self, batch: Batch, k: int = 6, actor_index: torch.Tensor | None = None, sampler: str | None = None,
                steps: int | None = None, generator: torch.Generator | None = None) -> Forecast:
        gamma = self.gamma if steps is None else int(steps)
        d, c = self.diffusion, self.diffusion.config
        idx = batch.agent_index if actor_index is None else actor_index.to(batch.agent_index.device)
        try:
            smp = ADMSampler(d.schedule, c.prediction_type, gamma, c.ddpm_variance, c.clip_sample_range,
                             c.sampler_noise_scale)
        except ValueError as exc:
            raise AdmbenchError(f"model {self.name}: {exc}") from None
        was_training = self.training
        self.eval()
        try:
            with torch.inference_mode():
                _, _, phi = d.encode(batch, idx)
                ab = float(d.schedule.alpha_bar[gamma - 1])
                start = self.prior.sample(batch, idx, k, ab, c.trajectory_scale, generator)
                traj = d.run(smp, phi, k, start=start.to(phi.dtype), generator=generator)
        finally:
            self.train(was_training)
        probs = torch.full((idx.shape[0], k), 1.0 / k, device=traj.device)
        return Forecast(actor_index=idx, trajectories=traj.float(), probabilities=probs)


# ---------------------------------------------------------------------------------------------- anchors


def kmeans(points: torch.Tensor, k: int, seed: int = 0, iters: int = 100) -> torch.Tensor:
    """Lloyd's K-means [N, D] -> [k, D] from a k-means++ start (seeded); an emptied cluster is reseeded
    at the point farthest from its centre."""
    if points.shape[0] < k:
        raise AdmbenchError(f"K-means needs at least k={k} futures, got {points.shape[0]}")
    x = points.double()
    g = torch.Generator().manual_seed(seed)
    centres = x[torch.randint(x.shape[0], (1,), generator=g)]
    for _ in range(1, k):
        d2 = torch.cdist(x, centres).min(1).values.square()
        centres = torch.cat([centres, x[torch.multinomial(d2 / d2.sum(), 1, generator=g)]])
    for _ in range(iters):
        dist = torch.cdist(x, centres)
        assign = dist.argmin(1)
        counts = torch.bincount(assign, minlength=k)
        sums = torch.zeros_like(centres).index_add_(0, assign, x)
        new = sums / counts.clamp_min(1)[:, None]
        empty = counts == 0
        if empty.any():
            far = dist.min(1).values.topk(int(empty.sum())).indices
            new[empty] = x[far]
        if torch.equal(new, centres):
            break
        centres = new
    return centres.float()


def training_futures(shards: str | Path, split: str = "train", batch_size: int = 64) -> torch.Tensor:
    """[N, F, 2] local-frame futures (metres) of every scene's focal AGENT with all F steps observed."""
    from admbench.data.reader import SceneLoader

    out = []
    for batch in SceneLoader(shards, split, batch_size=batch_size):
        y, mask = local_future(batch)
        idx = batch.agent_index[mask[batch.agent_index].all(-1)]
        out.append(y[idx])
    if not out:
        raise AdmbenchError(f"no scenes in split {split!r}", shards)
    return torch.cat(out)


def compute_anchors(shards: str | Path, k: int = 6, split: str = "train", seed: int = 0) -> dict[str, Any]:
    """K-means anchors of the training futures, with what they were computed from."""
    futures = training_futures(shards, split)
    centres = kmeans(futures.reshape(futures.shape[0], -1), k, seed).view(k, futures.shape[1], 2)
    return {"format": ANCHORS_FORMAT, "anchors": centres, "split": split, "futures": int(futures.shape[0]),
            "k": k, "seed": seed}


def save_anchors(path: str | Path, record: dict[str, Any]) -> Path:
    from admbench.core.atomic import write_stream_atomic

    return write_stream_atomic(Path(path), lambda fh: torch.save(record, fh))


def load_anchors(path: str | Path, num_future: int = NUM_FUTURE) -> torch.Tensor:
    """[K, F, 2] anchors (F = ``num_future``) from ``save_anchors``' file (``weights_only=True``; anything else refused)."""
    path = Path(path)
    if not path.is_file():
        raise AdmbenchError("anchor file not found", path)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any failure to read is the same user error
        raise AdmbenchError(f"not a readable anchor file ({type(exc).__name__})", path) from None
    if not isinstance(data, dict) or data.get("format") != ANCHORS_FORMAT or not torch.is_tensor(data.get("anchors")):
        raise AdmbenchError("not an admbench anchor file (no 'format' marker or no anchors tensor)", path)
    anchors = data["anchors"]
    if anchors.dim() != 3 or tuple(anchors.shape[1:]) != (num_future, 2) or not torch.isfinite(anchors).all():
        raise AdmbenchError(f"anchors must be finite [K, {num_future}, 2], got {tuple(anchors.shape)}", path)
    return anchors


def anchors_for(stage1: str | Path, shards: str | Path, k: int = 6, seed: int = 0,
                num_future: int = NUM_FUTURE) -> torch.Tensor:
    """The anchors stored beside a stage-1 checkpoint (``RUN/anchors.pt``), computed from the train
    split of ``shards`` and stored there on first use."""
    path = Path(stage1).parent / "anchors.pt"
    if not path.is_file():
        save_anchors(path, compute_anchors(shards, k, "train", seed))
    anchors = load_anchors(path, num_future)
    if anchors.shape[0] != k:
        raise AdmbenchError(f"stored anchors have K={anchors.shape[0]}, not {k}; delete the file to recompute", path)
    return anchors
