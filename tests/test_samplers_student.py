"""The one-step student: derivation from a teacher, its IMLE loss, stage freezing, one-call predict,
and `train --stage distill` through the real training loop."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from admbench.data.batch import collate
from admbench.errors import AdmbenchError
from admbench.models.checkpoint import load_checkpoint, load_model, model_config_dict, save_checkpoint
from admbench.models.derive import derive_student
from admbench.models.random_scene import random_scenes
from admbench.models.student import StudentForecaster
from admbench.models.zoo import build_model
from admbench.training.distill import distill
from tests.helpers.train import MemoryLoader, make_scenes

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMALL = {"hidden": 16, "num_heads": 2, "num_temporal_layers": 1, "num_global_layers": 1, "denoiser_layers": 1,
         "denoiser_heads": 2, "estimator_enc_width": 16, "estimator_dec_width": 32, "diffusion_steps": 100}


def _teacher(tmp_path: Path, name: str = "adm") -> Path:
    torch.manual_seed(0)
    model = build_model(name, SMALL)
    return save_checkpoint(tmp_path / name / "stage1.pt", {
        "model_name": name, "model_config": model_config_dict(model),
        "model_state": model.state_dict(), "stage": 1, "step": 7, "epoch": 1, "train_config": {"seed": 3}})


def test_derive_student_copies_the_teacher_and_its_denoiser(tmp_path: Path) -> None:
    src = _teacher(tmp_path)
    dst = derive_student(src, tmp_path / "adm-student" / "stage1.pt")
    data = load_checkpoint(dst, expect_model="adm-student", expect_stage=1)
    teacher = load_checkpoint(src)["model_state"]
    state = data["model_state"]
    assert not any(k.startswith("estimator.") for k in state)
    for k, v in teacher.items():
        if not k.startswith("estimator."):
            assert torch.equal(state[k], v)
        if k.startswith("denoiser."):
            assert torch.equal(state["student." + k[len("denoiser."):]], v)
    assert data["model_config"]["estimator"] == "none" and data["model_config"]["sampler"] == "student"
    hivt = build_model("hivt", {k: SMALL[k] for k in ("hidden", "num_heads", "num_temporal_layers",
                                                       "num_global_layers")})
    bad = save_checkpoint(tmp_path / "h.pt", {"model_name": "hivt", "model_config": model_config_dict(hivt),
                                              "model_state": hivt.state_dict(), "stage": 1})
    with pytest.raises(AdmbenchError, match="diffusion stage-1"):
        derive_student(bad, tmp_path / "x.pt")


def test_derive_stage1_carries_every_weight_but_the_estimator(tmp_path: Path) -> None:
    """ADM-MLP's stage 1 from ADM's (the one derivation the student's uses too): the encoder, denoiser
    and heads carried exactly, a fresh MLP estimator seeded by the source's training seed, and a
    source whose other weights do not fit refused with one line."""
    from admbench.models.derive import derive_stage1

    src = _teacher(tmp_path)
    first = derive_stage1(src, "adm-mlp", {"estimator": "mlp"}, tmp_path / "mlp" / "stage1.pt")
    data = load_checkpoint(first, expect_model="adm-mlp", expect_stage=1)
    assert data["model_config"]["estimator"] == "mlp" and data["derived_from"] == str(src)
    assert (data["step"], data["epoch"], data["train_config"]) == (7, 1, {"seed": 3})
    teacher = load_checkpoint(src)["model_state"]
    state = data["model_state"]
    for k, v in state.items():
        if not k.startswith("estimator."):
            assert torch.equal(v, teacher[k]), k
    assert any(k.startswith("estimator.") for k in state)
    again = load_checkpoint(derive_stage1(src, "adm-mlp", {"estimator": "mlp"}, tmp_path / "again.pt"))
    assert all(torch.equal(v, again["model_state"][k]) for k, v in state.items())  # the seed fixes the estimator
    with pytest.raises(AdmbenchError, match="cannot derive a adm-mlp stage-1 checkpoint: weights differ at"):
        derive_stage1(src, "adm-mlp", {"estimator": "mlp", "hidden": 32, "estimator_enc_width": 32},
                      tmp_path / "x.pt")
    assert not (tmp_path / "x.pt").exists()


def test_imle_loss_is_the_nearest_candidate_per_teacher_sample_and_trains_only_the_student() -> None:
    torch.manual_seed(0)
    model = build_model("adm-student", {**SMALL, "estimator": "none", "distill_teacher_steps": 2,
                                        "distill_teacher_samples": 3, "distill_student_samples": 4})
    assert isinstance(model, StudentForecaster) and model.stages == (1, 2)
    params = model.configure_stage(2)
    assert {id(p) for p in params} == {id(p) for p in model.student.parameters()}
    batch = collate(random_scenes(2, 3, num_actors=5, num_lanes=20))
    model.train()
    torch.manual_seed(1)
    out = model.losses(batch, 2)
    # the same draws by hand: teacher samples, then student candidates, then min over candidates
    torch.manual_seed(1)
    with torch.no_grad():
        _, _, phi = model.encode(batch, batch.agent_index)
        y = model.run(model.sampler("dpmsolver++", 2), phi, 3) / model.config.trajectory_scale
    x = model.generate(phi, 4)
    expect = torch.stack([torch.stack([min(((x[a, i] - y[a, j]) ** 2).mean() for i in range(4))
                                       for j in range(3)]) for a in range(3)]).mean()
    assert torch.allclose(out["loss"], expect, rtol=1e-5)
    out["loss"].backward()
    assert all(p.grad is not None for p in model.student.parameters())
    assert all(p.grad is None for p in model.denoiser.parameters()) and all(
        p.grad is None for p in model.encoder.parameters())
    assert set(model.configure_stage(1)).isdisjoint(set(model.student.parameters()))


def test_student_predicts_with_one_network_call(tmp_path: Path) -> None:
    model, _ = load_model(derive_student(_teacher(tmp_path, "ddpm"), tmp_path / "s" / "stage1.pt"))
    calls = {"student": 0, "denoiser": 0}
    # the student network runs through forward; the teacher's denoiser once per step through denoise
    # (its conditioning is computed once per forecast, TransformerDenoiser.condition)
    for name, method in (("student", "forward"), ("denoiser", "denoise")):
        mod = getattr(model, name)
        orig = getattr(mod, method)

        def spy(*args, _orig=orig, _name=name):  # noqa: ANN002, ANN202
            calls[_name] += 1
            return _orig(*args)

        setattr(mod, method, spy)
    batch = collate(random_scenes(4, 2, num_actors=5, num_lanes=20))
    fc = model.predict(batch, k=6, generator=torch.Generator().manual_seed(0))
    assert calls == {"student": 1, "denoiser": 0}
    assert fc.trajectories.shape == (2, 6, 30, 2) and torch.allclose(fc.probabilities, torch.full((2, 6), 1 / 6))
    model.predict(batch, k=6, sampler="dpmsolver++", steps=3)
    assert calls["denoiser"] == 3  # the teacher is still there for the other samplers
    with pytest.raises(AdmbenchError, match="one step"):
        model.predict(batch, k=6, steps=5)


@pytest.mark.slow  # two training runs through the loop: ~15 s quiet, ~60 s on the loaded VM
def test_train_stage_distill_runs_the_loop_and_resumes(tmp_path: Path) -> None:
    teacher = _teacher(tmp_path)
    scenes = make_scenes(6, seed=0)
    cfg = {"epochs": 2, "batch_size": 3, "num_threads": 1, "val_split": None, "checkpoint_every": 0, "lr": 1e-3}
    res = distill(None, None, teacher, model_config={"distill_teacher_steps": 2}, config=cfg,
                  train_loader=MemoryLoader(scenes, batch_size=3, seed=1))
    assert res.run_dir == tmp_path / "adm-student" and res.stage == 2 and res.step == 4
    data = load_checkpoint(res.checkpoint, expect_model="adm-student", expect_stage=2)
    assert data["model_config"]["distill_teacher_steps"] == 2
    init = load_checkpoint(tmp_path / "adm-student" / "stage1.pt")["model_state"]
    moved = [k for k in init if not torch.equal(init[k], data["model_state"][k])]
    assert moved and all(k.startswith("student.") for k in moved)  # only the student trained
    again = distill(None, None, teacher, config={**cfg, "epochs": 2}, resume=True,
                    train_loader=MemoryLoader(scenes, batch_size=3, seed=1))
    assert again.step == 4 and not again.losses  # finished run: nothing left to do
    with pytest.raises(AdmbenchError, match="needs --from"):
        distill(None, tmp_path / "x", None)


def test_default_student_folder_is_the_teachers_sibling_as_spelled() -> None:
    from admbench.training.distill import default_student_dir

    assert default_student_dir("runs/adm/stage1.pt") == Path("runs/adm-student")
    assert default_student_dir("stage1.pt") == Path("../adm-student")
    assert default_student_dir("/data/runs/adm/stage1.pt") == Path("/data/runs/adm-student")
