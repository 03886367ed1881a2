"""A one-step student distilled from the stage-1 denoiser (zoo model ``adm-student``).

Reading of MoFlow's one-step student (Fu et al., CVPR 2025, "MoFlow: One-Step Flow Matching for Human
Trajectory Forecasting via Implicit Maximum Likelihood Estimation based Distillation"): a generator
G(z, scene) maps one noise draw z ~ N(0, I) to one future in a single network call; it is trained
with the IMLE objective on samples of the multi-step teacher,
    L = mean_j min_i || G(z_i, scene) - y_j ||^2,   y_1..y_K teacher samples, z_1..z_M fresh noise,
so every teacher sample pulls the nearest student sample towards it (a mode-covering objective: no
teacher mode is left without a student sample, the failure of plain regression onto ODE endpoints).
MoFlow's teacher is its own flow-matching model; here it is the stage-1 denoiser run with
``distill_teacher_sampler`` (default DPM-Solver++(2M), ``distill_teacher_steps`` = 10 steps), and the
generator is a copy of the denoiser (same architecture, initialised from its weights, fed t = T-1)
whose output is read as x0 directly. The encoder, aggregator and teacher denoiser stay frozen, so the
student shares the teacher's scene context and only learns the noise-to-future map.

Stages: 1 is the teacher's (the ordinary diffusion stage 1; the student is untouched), 2 is the
distillation (``admbench train --stage distill --from RUN/stage1.pt`` derives the stage-1 checkpoint
of ``adm-student`` from a diffusion stage-1 checkpoint, then trains stage 2). Distillation uses each
scene's focal AGENT (the actor the benchmark scores); it needs no ground truth.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
from torch import nn

from admbench.data.batch import Batch
from admbench.errors import AdmbenchError
from admbench.models.adm import DiffusionForecaster
from admbench.models.base import Forecast
from admbench.models.config import DiffusionConfig


@dataclass
class StudentConfig(DiffusionConfig):
    """A diffusion model without estimator plus the one-step student (see the module docstring)."""

    estimator: str = "none"
    sampler: str = "student"
    distill_teacher_sampler: str = "dpmsolver++"
    distill_teacher_steps: int = 10
    distill_teacher_samples: int = 6  # K teacher samples per actor (the IMLE targets)
    distill_student_samples: int = 12  # M student candidates per actor at training time


class StudentForecaster(DiffusionForecaster):
    """The stage-1 diffusion model plus ``student``, a one-call generator (sampler ``student``)."""

    def __init__(self, config: StudentConfig, name: str = "adm-student") -> None:
        if config.estimator != "none":
            raise AdmbenchError(f"model {name}: the student has no estimator (estimator = none)")
        super().__init__(config, name)
        self.student = copy.deepcopy(self.denoiser)
        self.stages = (1, 2)

    def configure_stage(self, stage: int) -> list[nn.Parameter]:
        """Stage 1: the teacher's stage 1 (student frozen). Stage 2: only the student trains."""
        if stage == 1:
            params = super().configure_stage(1)
            self.student.requires_grad_(False)
            self._frozen.append(self.student)
            self.train(self.training)
            return params
        if stage != 2:
            raise AdmbenchError(f"model {self.name} has stages {self.stages}, not {stage}")
        parts = [self.encoder, self.aggregator, self.denoiser, self.heads]
        for m in parts:
            m.requires_grad_(False)
        self.student.requires_grad_(True)
        self._frozen = parts
        self.train(self.training)
        return list(self.student.parameters())

    def _components(self) -> dict[str, nn.Module]:
        return {**super()._components(), "student": self.student}

    def generate(self, phi: torch.Tensor, m: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """[A, m, 30, 2] student samples in the normalised space, one network call."""
        a = phi.shape[0]
        dev = generator.device if generator is not None else phi.device
        z = torch.randn((a * m, self.config.num_future, 2), generator=generator, device=dev, dtype=phi.dtype).to(phi.device)
        t = torch.full((a * m,), self.schedule.num_steps - 1, dtype=torch.long, device=phi.device)
        return self.student(z, t, phi.repeat_interleave(m, dim=0)).view(a, m, self.config.num_future, 2)

    def losses(self, batch: Batch, stage: int) -> dict[str, torch.Tensor]:
        if stage == 1:
            return super().losses(batch, 1)
        if stage != 2:
            raise AdmbenchError(f"model {self.name} has stages {self.stages}, not {stage}")
        c = self.config
        idx = batch.agent_index
        with torch.no_grad():
            _, _, phi = self.encode(batch, idx)
            teacher = self.sampler(c.distill_teacher_sampler, c.distill_teacher_steps)
            y = self.run(teacher, phi, c.distill_teacher_samples) / c.trajectory_scale  # [A, K, 30, 2]
        x = self.generate(phi, c.distill_student_samples)  # [A, M, 30, 2]
        a = idx.shape[0]
        d2 = torch.cdist(y.reshape(a, y.shape[1], -1), x.reshape(a, x.shape[1], -1)).square()  # [A, K, M]
        imle = d2.min(-1).values.mean() / (c.num_future * 2)
        return {"loss": imle, "imle": imle}

    @torch.inference_mode()
    def predict(self, batch: Batch, k: int = 6, actor_index: torch.Tensor | None = None, sampler: str | None = None,
                steps: int | None = None, generator: torch.Generator | None = None) -> Forecast:
        """Sampler ``student`` (default): K one-call samples, uniform probabilities; any other sampler
        runs the teacher denoiser as :class:`DiffusionForecaster` does."""
        if (sampler or self.config.sampler) != "student":
            return super().predict(batch, k, actor_index, sampler, steps, generator)
        if steps not in (None, 1):
            raise AdmbenchError(f"model {self.name}: the student is one step (got steps={steps})")
        idx = batch.agent_index if actor_index is None else actor_index.to(batch.agent_index.device)
        was_training = self.training
        self.eval()
        try:
            _, _, phi = self.encode(batch, idx)
            traj = self.generate(phi, k, generator) * self.config.trajectory_scale
        finally:
            self.train(was_training)
        probs = torch.full((idx.shape[0], k), 1.0 / k, device=traj.device)
        return Forecast(actor_index=idx, trajectories=traj.float(), probabilities=probs)
