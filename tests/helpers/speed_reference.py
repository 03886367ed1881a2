"""Reference outputs of the models for ``test_models_speed.py``, and the script that wrote them.

``python -m tests.helpers.speed_reference`` (run from the repository root on the code before the speed
work, commit 85e0379, with ``init_weights`` of ``admbench/models/layers.py`` as it is now: HiVT's rule
for attention layers) wrote ``tests/data/speed_reference.npz``: fixed seeds, fixed random scenes,
the encoder's outputs, ADM/DDIM forecasts and a stage-1 training step (losses and gradients, train
mode with dropout on). The speed test rebuilds the same models and inputs with :func:`inputs` and
compares today's code against these numbers, so any later speed change that moves an output
beyond float tolerance fails.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from admbench.data.batch import collate
from admbench.models.random_scene import random_scene, random_scenes
from admbench.models.zoo import build_model

PATH = Path(__file__).resolve().parent.parent / "data" / "speed_reference.npz"
SMALL = {"hidden": 32, "num_modes": 6, "num_heads": 4, "denoiser_heads": 4, "trajectory_scale": 10.0}  # as saved


def inputs():  # noqa: ANN201 - (small model, small batch, paper-size model, median scene)
    """The models and batches the references are computed on (weights from fixed seeds)."""
    torch.manual_seed(0)
    small = build_model("adm", SMALL)
    batch = collate(random_scenes(3, 3, num_actors=14, num_lanes=60))
    torch.manual_seed(1)
    paper = build_model("adm", {"hidden": 128, "num_modes": 6, "trajectory_scale": 10.0}).eval()
    scene = collate([random_scene(np.random.default_rng(0), num_actors=33, num_lanes=450, extent=60.0)])
    return small, batch, paper, scene


def compute() -> dict[str, np.ndarray]:
    small, batch, paper, scene = inputs()
    out: dict[str, np.ndarray] = {}
    small.eval()
    with torch.no_grad():
        enc = small.encoder(batch)
        out["small_local"], out["small_global"] = enc.local.numpy(), enc.global_.numpy()
        targets = batch.agent_index
        local, glob, phi = small.encode(batch, targets)
        out["small_t_local"], out["small_t_global"], out["small_t_phi"] = local.numpy(), glob.numpy(), phi.numpy()
    for name in ("adm", "ddim"):
        f = small.predict(batch, k=6, sampler=name, steps=5 if name == "ddim" else None,
                          generator=torch.Generator().manual_seed(3))
        out[f"small_{name}_traj"], out[f"small_{name}_prob"] = f.trajectories.numpy(), f.probabilities.numpy()
    f = paper.predict(scene, k=6, sampler="adm", generator=torch.Generator().manual_seed(4))
    out["paper_adm_traj"], out["paper_adm_prob"] = f.trajectories.numpy(), f.probabilities.numpy()
    for stage in (1, 2):
        params = small.configure_stage(stage)
        small.train()
        small.zero_grad(set_to_none=True)
        torch.manual_seed(10 + stage)
        losses = small.losses(batch, stage)
        losses["loss"].backward()
        for key, value in losses.items():
            out[f"train{stage}_{key}"] = value.detach().numpy()
        # per parameter tensor: the gradient's norm and its dot with a fixed random direction
        probe = torch.Generator().manual_seed(5)
        out[f"train{stage}_grad"] = torch.tensor(
            [[p.grad.norm().item(), (p.grad * torch.randn(p.shape, generator=probe)).sum().item()]
             if p.grad is not None else [float("nan"), float("nan")] for p in params]).numpy()
    return out


if __name__ == "__main__":
    torch.set_num_threads(1)
    PATH.parent.mkdir(exist_ok=True)
    np.savez_compressed(PATH, **compute())
    print(PATH, PATH.stat().st_size, "bytes")
