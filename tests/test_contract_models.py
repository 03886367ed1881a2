"""The contract every zoo model keeps (``admbench models``, admbench/models/zoo.py), after diffusers'
``SchedulerCommonTest``: one base class of tests, subclassed once per zoo entry.

What a model promises: ``build_model(name)`` gives a ``ForecastModel`` named ``name``, the same
weights under the same ``torch.manual_seed``; ``predict`` returns a ``Forecast`` for the asked
actors (default every scene's AGENT) with float32 [A, K, 30, 2] finite trajectories and float32
[A, K] probabilities summing to 1 (or None), the same forecasts for the same generator seed,
without touching the weights or the train/eval mode it found; for each training stage
``configure_stage`` names the trainable parameters and ``losses`` returns a finite scalar
``"loss"`` whose gradients reach only them, the same under the same seed; it runs on the device
it is moved to (CPU here; CUDA when present, from the same CPU generator); and a checkpoint
(``save_checkpoint`` / ``load_model``) gives back the same model, config and forecasts.

Adding a model to the zoo takes a subclass here (``test_every_zoo_model_has_a_contract`` fails
until it exists)::

    class TestStudent(ModelContract):
        name = "student"
        variants = [Variant({"sampler": "student"}, stochastic=True)]

``variants`` are keyword arguments to ``predict`` (sampler and steps); ``stochastic`` says whether
that forecast draws from the generator. The model is built at test size by
``tests.helpers.zoo.small_config`` (override ``config`` for a model with other fields).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import pytest
import torch

from admbench.data.batch import Batch, collate
from admbench.models.base import Forecast, ForecastModel
from admbench.models.checkpoint import load_model, model_config_dict, save_checkpoint
from admbench.models.random_scene import random_scenes
from admbench.models.zoo import MODEL_NAMES, build_model
from tests.helpers.zoo import small_config

pytestmark = pytest.mark.usefixtures("one_torch_thread")

K = 6


@dataclass(frozen=True)
class Variant:
    """One way to call ``predict``: its keyword arguments, and whether it draws random numbers."""

    kwargs: dict[str, Any]
    stochastic: bool = True

    def __str__(self) -> str:
        return ",".join(f"{k}={v}" for k, v in self.kwargs.items()) or "defaults"


@pytest.fixture(scope="module")
def batch() -> Batch:
    """Three scenes of 8 actors and 40 lane segments (agents at 1, 9, 17)."""
    return collate(random_scenes(11, 3, num_actors=8, num_lanes=40))


def _predict(model: ForecastModel, batch: Batch, variant: Variant, seed: int = 0, **kw: Any) -> Forecast:
    return model.predict(batch, k=K, generator=torch.Generator().manual_seed(seed), **variant.kwargs, **kw)


def _same_state(a: ForecastModel, b: ForecastModel) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


class ModelContract:
    """Base class: subclasses set ``name`` (a zoo entry) and ``variants``."""

    name: ClassVar[str]
    variants: ClassVar[list[Variant]] = [Variant({})]
    config: ClassVar[dict[str, Any] | None] = None  # None: tests.helpers.zoo.small_config(name)

    def build(self, seed: int = 0) -> ForecastModel:
        torch.manual_seed(seed)
        return build_model(self.name, small_config(self.name) if self.config is None else self.config)

    # -- identity ---------------------------------------------------------------------------------

    def test_built_from_the_zoo_under_a_seed(self) -> None:
        a, b, c = self.build(0), self.build(0), self.build(1)
        assert isinstance(a, ForecastModel) and a.name == self.name and self.name in MODEL_NAMES
        assert dataclasses.is_dataclass(a.config) and set(a.stages) <= {1, 2}
        assert _same_state(a, b)  # construction is a function of the seed
        if any(p.numel() for p in a.parameters()):
            assert not _same_state(a, c)

    # -- forecasts --------------------------------------------------------------------------------

    def test_forecast_shapes_and_dtypes(self, batch: Batch) -> None:
        model = self.build().eval()
        for v in self.variants:
            for idx in (None, torch.tensor([0, 4, 9, 20, 23])):
                f = _predict(model, batch, v, actor_index=idx)
                want = batch.agent_index if idx is None else idx
                assert isinstance(f, Forecast) and f.actor_index.dtype == torch.int64, v
                assert torch.equal(f.actor_index, want), v
                assert f.trajectories.shape == (len(want), K, 30, 2) and f.trajectories.dtype == torch.float32, v
                assert torch.isfinite(f.trajectories).all(), v
                if f.probabilities is not None:
                    p = f.probabilities
                    assert p.shape == (len(want), K) and p.dtype == torch.float32 and (p >= 0).all(), v
                    torch.testing.assert_close(p.sum(-1), torch.ones(len(want)), msg=str(v))

    def test_forecast_is_a_function_of_the_seed(self, batch: Batch) -> None:
        model = self.build().eval()
        before = {k: t.clone() for k, t in model.state_dict().items()}
        for v in self.variants:
            a, b, c = (_predict(model, batch, v, seed=s) for s in (3, 3, 4))
            assert torch.equal(a.trajectories, b.trajectories), v
            assert torch.equal(a.trajectories, c.trajectories) is not v.stochastic, v
        assert all(torch.equal(t, model.state_dict()[k]) for k, t in before.items())  # predict reads only

    def test_predict_keeps_the_mode_it_found(self, batch: Batch) -> None:
        model = self.build()
        for training in (True, False):
            model.train(training)
            _predict(model, batch, self.variants[0])
            assert model.training is training

    # -- training ---------------------------------------------------------------------------------

    def test_losses_per_stage_train_only_that_stage(self, batch: Batch) -> None:
        model = self.build().train()
        if not model.stages:
            assert not any(p.numel() for p in model.parameters())  # nothing to train (cv)
            return
        for stage in model.stages:
            trainable = {id(p) for p in model.configure_stage(stage)}
            assert trainable, stage
            runs = []
            for _ in range(2):
                model.zero_grad(set_to_none=True)
                torch.manual_seed(5)
                out = model.losses(batch, stage)
                loss = out["loss"]
                assert loss.shape == () and loss.dtype == torch.float32 and torch.isfinite(loss), stage
                loss.backward()
                runs.append({k: float(v.detach()) for k, v in out.items()})
                got = {id(p) for p in model.parameters() if p.grad is not None}
                assert got <= trainable, stage  # frozen parts get no gradient
                assert any(p.grad.abs().sum() > 0 for p in model.parameters() if p.grad is not None), stage
            assert runs[0] == runs[1], stage  # dropout and noise follow the seed

    # -- devices ----------------------------------------------------------------------------------

    def test_runs_on_cpu(self, batch: Batch) -> None:
        model = self.build().to("cpu").eval()
        for v in self.variants:
            f = _predict(model, batch.to("cpu"), v)
            assert f.trajectories.device.type == "cpu" and f.actor_index.device.type == "cpu", v

    @pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
    def test_runs_on_cuda_like_on_cpu(self, batch: Batch) -> None:
        model = self.build().eval()
        for v in self.variants:
            cpu = _predict(model, batch, v)
            model.to("cuda")
            gpu = _predict(model, batch.to("cuda"), v)  # the same CPU generator draws the same noise
            model.to("cpu")
            assert gpu.trajectories.device.type == "cuda", v
            torch.testing.assert_close(gpu.trajectories.cpu(), cpu.trajectories, rtol=1e-3, atol=1e-3, msg=str(v))

    # -- checkpoints ------------------------------------------------------------------------------

    def test_checkpoint_round_trip_gives_the_same_model(self, batch: Batch, tmp_path: Path) -> None:
        model = self.build(seed=2).eval()
        path = save_checkpoint(tmp_path / "m.pt", {
            "model_name": self.name, "model_config": model_config_dict(model),
            "model_state": model.state_dict(), "stage": max(model.stages, default=1)})
        again, data = load_model(path)
        assert type(again) is type(model) and again.name == self.name and not again.training
        assert again.config == model.config and data["model_config"] == dataclasses.asdict(model.config)
        assert _same_state(again, model)
        for v in self.variants:
            a, b = _predict(model, batch, v, seed=9), _predict(again, batch, v, seed=9)
            assert torch.equal(a.trajectories, b.trajectories), v
            if a.probabilities is not None:
                assert torch.equal(a.probabilities, b.probabilities), v


class TestADM(ModelContract):
    name = "adm"
    variants = [Variant({}), Variant({"sampler": "ddim", "steps": 3}, stochastic=True),
                Variant({"sampler": "ddpm"})]


class TestADMMLP(ModelContract):
    name = "adm-mlp"
    variants = [Variant({}), Variant({"sampler": "ddim", "steps": 2})]


class TestDDPM(ModelContract):
    name = "ddpm"


class TestDDIM(ModelContract):
    name = "ddim"
    variants = [Variant({}), Variant({"steps": 4})]


class TestADMStudent(ModelContract):
    name = "adm-student"
    variants = [Variant({}), Variant({"sampler": "dpmsolver++", "steps": 3}, stochastic=True),
                Variant({"sampler": "ddim-trailing", "steps": 2}, stochastic=True)]


class TestHiVT(ModelContract):
    name = "hivt"
    variants = [Variant({}, stochastic=False)]


class TestConstantVelocity(ModelContract):
    name = "cv"
    variants = [Variant({}, stochastic=False)]


def _all_subclasses(cls: type) -> set[type]:
    return {c for s in cls.__subclasses__() for c in (s, *_all_subclasses(s))}


def test_every_zoo_model_has_a_contract() -> None:
    """A model added to the zoo needs its ModelContract subclass above."""
    covered = {c.name for c in _all_subclasses(ModelContract)}
    assert set(MODEL_NAMES) - covered == set(), f"add a ModelContract subclass for {sorted(set(MODEL_NAMES) - covered)}"
