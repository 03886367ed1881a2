"""ADM's trajectory ranking (``ranking = "trajectory"``): g_prob scores each mode from the actor's
features and that mode's own trajectory, so it can rank per actor where the paper's g_prob, fed
features that barely vary across actors, learns one ranking for all."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from admbench.data.batch import collate
from admbench.errors import AdmbenchError
from admbench.models.checkpoint import load_checkpoint
from admbench.models.heads import ModeHeads
from admbench.models.losses import soft_target_ce, summed_l2
from admbench.models.random_scene import random_scenes
from admbench.models.zoo import build_model
from admbench.training.loop import train
from tests.helpers.train import MemoryLoader, make_scenes
from tests.helpers.zoo import SMALL_DIFF

pytestmark = pytest.mark.usefixtures("one_torch_thread")
D, K, F = 16, 6, 30


def _modes(n: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """K curved paths per actor (metres, local frame) and the index of the straightest one: the
    ground truth follows it, so the best mode is visible in the trajectories alone."""
    steps = torch.arange(1, F + 1, dtype=torch.float32) / F
    speed = 5.0 + 25.0 * torch.rand(n, K, 1, generator=gen)
    bend = 20.0 * torch.randn(n, K, 1, generator=gen)
    traj = torch.stack([speed * steps, bend * steps.square()], dim=-1)
    return traj, bend.squeeze(-1).abs().argmin(-1)


def _fit(heads: ModeHeads, feats: torch.Tensor, steps: int = 150) -> ModeHeads:
    gen = torch.Generator().manual_seed(0)
    opt = torch.optim.Adam(heads.parameters(), lr=1e-2)
    mask = torch.ones(feats.shape[0], F, dtype=torch.bool)
    for _ in range(steps):
        traj, best = _modes(feats.shape[0], gen)
        truth = traj[torch.arange(feats.shape[0]), best] + 0.3 * torch.randn(feats.shape[0], F, 2, generator=gen)
        loss = soft_target_ce(heads.logits(feats, traj), summed_l2(traj, truth, mask), mask)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return heads


def test_trajectory_ranking_learns_a_ranking_per_actor_where_the_actor_head_cannot() -> None:
    """Features identical for every actor (the frozen-encoder case at its extreme): the actor head
    can only learn the modes' frequencies, the trajectory scorer finds the straight mode."""
    torch.manual_seed(0)
    feats = torch.ones(64, 2 * D)
    accuracy = {}
    for ranking in ("actor", "trajectory"):
        heads = _fit(ModeHeads(D, K, F, ranking), feats)
        traj, best = _modes(256, torch.Generator().manual_seed(1))  # held-out actors
        with torch.no_grad():
            first = heads.logits(torch.ones(256, 2 * D), traj).argmax(-1)
        accuracy[ranking] = float((first == best).float().mean())
    assert accuracy["actor"] < 0.35  # chance is 1/6
    assert accuracy["trajectory"] > 0.8


def test_trajectory_scorer_starts_as_the_actor_head_and_follows_the_modes() -> None:
    """Untrained, the scorer ranks as the paper's g_prob; its correction is reordered with the modes
    and the ranking loss reaches no trajectory."""
    torch.manual_seed(1)
    heads = ModeHeads(D, K, F, "trajectory")
    feats = torch.randn(5, 2 * D)
    traj = torch.randn(5, K, F, 2, requires_grad=True)
    actor = heads.prob.actor(feats)
    torch.testing.assert_close(heads.logits(feats, traj), actor)
    torch.nn.init.normal_(heads.prob.score[-1].weight)  # as if trained
    perm = torch.tensor([3, 0, 5, 1, 4, 2])
    logits = heads.logits(feats, traj)
    torch.testing.assert_close(heads.logits(feats, traj[:, perm]) - actor, (logits - actor)[:, perm])
    assert float((logits - actor).detach().std(-1).min()) > 0  # the modes are told apart
    logits.sum().backward()
    assert traj.grad is None
    with pytest.raises(ValueError, match="pass them"):
        heads.logits(feats)


def test_adm_ranks_its_forecasts_with_their_trajectories() -> None:
    torch.manual_seed(0)
    model = build_model("adm", {**SMALL_DIFF, "ranking": "trajectory"}).eval()
    batch = collate(random_scenes(3, 2, num_actors=5, num_lanes=20))
    fc = model.predict(batch, k=6, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        local, glob, _ = model.encode(batch, batch.agent_index)
        want = model.heads.logits(model.heads.features(local, glob), fc.trajectories).softmax(-1)
    torch.testing.assert_close(fc.probabilities, want, rtol=1e-5, atol=1e-6)
    assert model.losses(batch, 2)["cls"].isfinite()
    with pytest.raises(AdmbenchError, match="ranking must be one of actor, trajectory"):
        build_model("adm", {**SMALL_DIFF, "ranking": "learned"})


def test_stage2_switches_the_ranking_over_a_stage1_checkpoint(tmp_path: Path) -> None:
    """g_prob is not trained in stage 1: stage 2 may rebuild it as the trajectory scorer and starts
    it fresh, every other tensor as stage 1 left it."""
    scenes = make_scenes(4, seed=0)
    cfg = {"epochs": 1, "batch_size": 2, "num_threads": 1, "val_split": None, "checkpoint_every": 0, "lr": 1e-3}
    train(None, tmp_path, stage=1, model="adm", model_config=SMALL_DIFF, config=cfg,
          train_loader=MemoryLoader(scenes, batch_size=2, seed=1))
    first = load_checkpoint(tmp_path / "stage1.pt")
    res = train(None, tmp_path, stage=2, init_from=tmp_path / "stage1.pt", model_config={"ranking": "trajectory"},
                config={**cfg, "max_steps": 1}, train_loader=MemoryLoader(scenes, batch_size=2, seed=1))
    second = load_checkpoint(res.checkpoint)
    assert second["model_config"]["ranking"] == "trajectory" and first["model_config"]["ranking"] == "actor"
    kept = [k for k in first["model_state"] if k.startswith(("encoder.", "aggregator.", "denoiser."))]
    assert kept and all(torch.equal(first["model_state"][k], second["model_state"][k]) for k in kept)
    assert any(k.startswith("heads.prob.embed.") for k in second["model_state"])
    assert not any(k.startswith("heads.prob.embed.") for k in first["model_state"])
