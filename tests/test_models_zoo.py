"""Zoo API, configs, parameter counts, predict shapes and semantics, stages, losses, baselines."""

from __future__ import annotations

import io
import json
from dataclasses import asdict

import numpy as np
import pytest
import torch

from admbench.data.batch import collate
from admbench.errors import AdmbenchError
from admbench.models.base import local_to_scene
from admbench.models.losses import best_of_k, laplace_nll, soft_target_ce, summed_l2
from admbench.models.random_scene import random_scenes
from admbench.models.zoo import MODEL_NAMES, build_model, config_from_dict, count_parameters, default_config
from tests.helpers.zoo import SMALL_DIFF, small

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def batch():
    return collate(random_scenes(11, 3, num_actors=8, num_lanes=40))


def test_names_and_configs() -> None:
    assert MODEL_NAMES == ("adm", "adm-mlp", "ddpm", "ddim", "adm-student", "hivt", "cv")
    assert default_config("adm").estimator == "adm" and default_config("adm-mlp").estimator == "mlp"
    assert default_config("ddpm").sampler == "ddpm" and default_config("ddim").sampler_steps == 50
    assert default_config("adm").hidden == 128 and default_config("adm").gamma == 5
    with pytest.raises(AdmbenchError, match="unknown config key"):
        config_from_dict("adm", {"hiden": 64})
    with pytest.raises(AdmbenchError, match="should be int"):
        config_from_dict("adm", {"hidden": "64"})
    with pytest.raises(AdmbenchError, match="unknown model"):
        build_model("led")
    assert config_from_dict("adm", {"radius": 30, "sampler_steps": None}).radius == 30.0


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_config_is_plain_json_and_checkpointable(name: str) -> None:
    model = small(name)
    assert model.name == name
    cfg = asdict(model.config)
    json.dumps(cfg)
    buf = io.BytesIO()
    torch.save({"config": cfg, "state": model.state_dict()}, buf)
    buf.seek(0)
    loaded = torch.load(buf, weights_only=True)
    again = build_model(name, loaded["config"])
    again.load_state_dict(loaded["state"])
    assert asdict(again.config) == cfg


def test_parameter_counts_near_paper() -> None:
    adm = count_parameters(build_model("adm"))
    mlp = count_parameters(build_model("adm-mlp"))
    hivt = count_parameters(build_model("hivt"))
    assert abs(adm["estimator"] - 1.6e6) / 1.6e6 < 0.03
    assert abs(mlp["estimator"] - 230e3) / 230e3 < 0.03
    assert abs(hivt["total"] - 2529e3) / 2529e3 < 0.03  # HiVT-P Table 4
    assert count_parameters(build_model("cv")) == {"total": 0}
    assert adm["total"] == sum(v for k, v in adm.items() if k != "total")


@pytest.mark.parametrize("name,sampler,steps", [
    ("adm", None, None), ("adm", "ddpm", None), ("adm", "ddim", 7), ("adm-mlp", "adm", 5),
    ("ddpm", None, None), ("ddim", None, None), ("ddim", "ddim", 3), ("hivt", None, None), ("cv", None, None)])
def test_predict_shapes(batch, name: str, sampler: str | None, steps: int | None) -> None:
    torch.manual_seed(0)
    model = small(name)
    f = model.predict(batch, k=6, sampler=sampler, steps=steps, generator=torch.Generator().manual_seed(0))
    assert f.trajectories.shape == (3, 6, 30, 2) and f.trajectories.dtype == torch.float32
    assert torch.equal(f.actor_index, batch.agent_index)
    assert torch.allclose(f.probabilities.sum(-1), torch.ones(3)) and bool(torch.isfinite(f.trajectories).all())
    idx = torch.tensor([0, 4, 9, 20])
    g = model.predict(batch, k=6, actor_index=idx, sampler=sampler, steps=steps)
    assert g.trajectories.shape == (4, 6, 30, 2)
    assert local_to_scene(g, batch).shape == (4, 6, 30, 2)


def test_predict_reproducible_and_modes_differ(batch) -> None:
    model = small("ddim").eval()
    a = model.predict(batch, generator=torch.Generator().manual_seed(3)).trajectories
    b = model.predict(batch, generator=torch.Generator().manual_seed(3)).trajectories
    assert torch.equal(a, b) and not torch.allclose(a[:, 0], a[:, 1])
    model.train()
    model.predict(batch)
    assert model.training  # predict restores the mode it found


def test_predict_errors(batch) -> None:
    with pytest.raises(AdmbenchError, match="no estimator"):
        small("ddpm").predict(batch, sampler="adm")
    with pytest.raises(AdmbenchError, match="k=3"):
        small("adm").predict(batch, k=3)
    with pytest.raises(AdmbenchError):
        small("adm").predict(batch, sampler="ddpm", steps=10)
    with pytest.raises(AdmbenchError):
        small("cv").losses(batch, 1)


def test_stages_freeze_the_right_parts(batch) -> None:
    model = small("adm")
    assert model.stages == (1, 2)
    params = model.configure_stage(1)
    assert {id(p) for p in params} >= {id(p) for p in model.denoiser.parameters()}
    assert not any(p.requires_grad for p in model.heads.prob.parameters())  # no stage-1 loss reaches g_prob
    assert not any(p.requires_grad for p in model.estimator.parameters())
    model.train()
    out = model.losses(batch, 1)
    assert set(out) == {"loss", "eps_mse", "nll"}
    out["loss"].backward()
    assert all(p.grad is not None for p in params)  # every returned parameter gets a gradient
    model.zero_grad(set_to_none=True)
    params = model.configure_stage(2)
    ids = {id(p) for p in params}
    assert ids == {id(p) for m in (model.estimator, model.heads) for p in m.parameters()}
    assert not any(p.requires_grad for p in model.denoiser.parameters())
    model.train()
    assert not model.denoiser.training and not model.encoder.training and model.estimator.training
    out = model.losses(batch, 2)
    assert set(out) == {"loss", "nll", "cls"}
    out["loss"].backward()
    assert all(p.grad is not None for p in params)
    assert all(p.grad is None for p in model.denoiser.parameters())
    assert all(p.grad is None for p in model.encoder.parameters())
    assert all(p.grad is not None for p in model.estimator.parameters())
    with pytest.raises(AdmbenchError):
        small("ddim").configure_stage(2)
    trainable = build_model("adm", {**SMALL_DIFF, "stage2_train_encoder": True})
    assert {id(p) for p in trainable.encoder.parameters()} <= {id(p) for p in trainable.configure_stage(2)}


def test_losses_definitions() -> None:
    y = torch.zeros(2, 30, 2)
    mask = torch.ones(2, 30, dtype=torch.bool)
    mask[1, 15:] = False
    traj = torch.zeros(2, 2, 30, 2)
    traj[:, 0, :, 0] = 1.0  # 1 m off everywhere
    traj[:, 1, -1, 0] = 10.0  # exact except a large final error -> better by summed L2, worse by FDE
    l2 = summed_l2(traj, y, mask)
    assert torch.allclose(l2, torch.tensor([[30.0, 10.0], [15.0, 0.0]]))
    best, _ = best_of_k(traj, y, mask)
    assert torch.equal(best, traj[:, 1])
    scale = torch.full((2, 30, 2), 0.5)
    nll = laplace_nll(traj[:, 0], scale, y, mask)
    # x: log(1) + 1/0.5 = 2, y: log(1) + 0 = 0 -> mean 1
    assert nll.item() == pytest.approx(1.0)
    logits = torch.zeros(2, 2)
    ce = soft_target_ce(logits, l2, mask)
    assert ce.item() == pytest.approx(np.log(2))


def test_constant_velocity_extrapolates_last_velocity(batch) -> None:
    f = build_model("cv").predict(batch, k=3, actor_index=torch.arange(batch.num_actors))
    assert f.trajectories.shape == (batch.num_actors, 3, 30, 2)
    assert torch.equal(f.trajectories[:, 0], f.trajectories[:, 2])
    vel = f.trajectories[:, 0, 0]
    assert torch.allclose(f.trajectories[:, 0, 29], 30 * vel, atol=1e-4)
    # in the local frame the last displacement points along +x (rotate_angles is its heading)
    hist_ok = ~batch.padding_mask[:, 18] & ~batch.padding_mask[:, 19]
    speed = batch.x[:, 19].norm(dim=-1)
    assert torch.allclose(vel[hist_ok, 0], speed[hist_ok], atol=1e-4)
    assert vel[hist_ok, 1].abs().max() < 1e-4


def _fixed_loss(model, batch, stage: int) -> float:
    torch.manual_seed(123)
    model.eval()
    with torch.no_grad():
        return float(model.losses(batch, stage)["loss"])


@pytest.mark.parametrize("name,stage", [("hivt", 1), ("ddim", 1), pytest.param("adm", 2, marks=pytest.mark.slow)])
def test_overfit_one_batch(batch, name: str, stage: int) -> None:
    torch.manual_seed(0)
    model = small(name)
    if name == "adm":
        model.configure_stage(1)
    params = model.configure_stage(stage)
    opt = torch.optim.Adam(params, lr=3e-3)
    before = _fixed_loss(model, batch, stage)
    for _ in range(100):
        model.train()
        opt.zero_grad()
        model.losses(batch, stage)["loss"].backward()
        opt.step()
    after = _fixed_loss(model, batch, stage)
    assert after < before - 0.5 * abs(before) or after < before - 2.0, (before, after)


def test_predict_for_agents_matches_all_actors(batch) -> None:
    model = small("hivt")
    every = model.predict(batch, actor_index=torch.arange(batch.num_actors))
    agents = model.predict(batch)
    assert torch.allclose(every.trajectories[batch.agent_index], agents.trajectories, atol=1e-5)
    assert torch.allclose(every.probabilities[batch.agent_index], agents.probabilities, atol=1e-6)


@pytest.mark.parametrize("name,stage", [("adm", 1), ("adm", 2), ("hivt", 1)])
def test_padded_future_does_not_enter_losses(name: str, stage: int) -> None:
    scenes = random_scenes(12, 2, num_actors=8, num_lanes=30)
    b = collate(scenes)
    assert b.padding_mask[:, 20:].any()
    noisy = collate(scenes)
    noisy.y = b.y.clone()
    noisy.y[b.padding_mask[:, 20:]] = 1e3
    model = small(name)
    assert _fixed_loss(model, b, stage) == pytest.approx(_fixed_loss(model, noisy, stage), rel=1e-5)


@pytest.mark.parametrize("name,stage", [("adm", 1), ("adm", 2), ("hivt", 1)])
def test_bf16_autocast_losses_and_predict(batch, name: str, stage: int) -> None:
    """The trainer may run under torch.autocast(bfloat16): the sparse ops must accept mixed dtypes."""
    model = small(name)
    model.configure_stage(1)
    model.configure_stage(stage)
    model.train()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = model.losses(batch, stage)
    out["loss"].backward()
    assert bool(torch.isfinite(out["loss"]))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        f = model.predict(batch)
    assert f.trajectories.dtype == torch.float32 and bool(torch.isfinite(f.trajectories).all())
