"""Stage-1 checkpoints derived from another model's stage 1: ADM-MLP's from ADM's, the one-step
student's from a diffusion teacher's.

Deriving reads a checkpoint, builds a zoo model and writes a checkpoint, so it sits above both
:mod:`admbench.models.checkpoint` and :mod:`admbench.models.zoo` (and the student's model module,
which only defines the model, imports neither).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch

from admbench.errors import AdmbenchError
from admbench.models.checkpoint import (
    build_model_from_dict,
    load_checkpoint,
    load_state,
    model_config_dict,
    save_checkpoint,
)
from admbench.models.student import StudentConfig


def without_estimator(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Every weight of ``state`` but the estimator's (stage 1 never trains an estimator)."""
    return {k: v for k, v in state.items() if not k.startswith("estimator.")}


def derive_stage1(src: str | Path, name: str, overrides: Mapping[str, Any], dst: str | Path, *,
                  data: Mapping[str, Any] | None = None,
                  carry: Callable[[Mapping[str, torch.Tensor]], dict[str, torch.Tensor]] = without_estimator,
                  fresh: tuple[str, ...] = ("estimator.",)) -> Path:
    """A stage-1 checkpoint at ``dst`` of zoo model ``name`` (``src``'s config with ``overrides``)
    holding the trained weights of stage-1 checkpoint ``src`` that ``carry`` maps onto it.

    Stage 1 trains the encoder, denoiser and heads but never the estimator, so ADM-MLP's stage 1 *is*
    ADM's stage 1 with an (untrained) MLP estimator in place of ADM's: Table III then compares the two
    estimators on the same frozen denoiser, as the paper does; the one-step student starts as a copy
    of its teacher's denoiser (its ``carry`` copies those weights, ``fresh=()``). Every weight of the
    new model outside the ``fresh`` prefixes must be carried with its shape; the fresh ones keep their
    initialisation, seeded by ``src``'s training seed. ``data``: ``src`` already loaded (with, e.g.,
    its config narrowed to the new model's keys)."""
    data = load_checkpoint(src, expect_stage=1) if data is None else data
    torch.manual_seed(int(data.get("train_config", {}).get("seed", 0) or 0))
    model = build_model_from_dict(name, {**data["model_config"], **overrides}, where=src)
    state = model.state_dict()
    carried = carry(data["model_state"])
    bad = [k for k in state if not k.startswith(fresh) and
           (k not in carried or tuple(carried[k].shape) != tuple(state[k].shape))]
    if bad:
        raise AdmbenchError(f"cannot derive a {name} stage-1 checkpoint: weights differ at {', '.join(bad[:5])}", src)
    state.update(carried)
    load_state(model, state, src)
    return save_checkpoint(dst, {
        "model_name": name, "model_config": model_config_dict(model),
        "model_state": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "stage": 1, "step": int(data.get("step", 0)), "epoch": int(data.get("epoch", 0)),
        "train_config": data.get("train_config", {}), "derived_from": str(src),
    })


DIFFUSION_MODELS = ("adm", "adm-mlp", "ddpm", "ddim")


def derive_student(teacher: str | Path, dst: str | Path, overrides: dict[str, Any] | None = None) -> Path:
    """The stage-1 checkpoint of ``adm-student`` holding a diffusion stage-1 checkpoint's weights, the
    student initialised as a copy of its denoiser (the estimator, if any, is dropped)."""
    data = load_checkpoint(teacher, expect_stage=1)
    if data["model_name"] not in DIFFUSION_MODELS:
        raise AdmbenchError(f"the teacher must be a diffusion stage-1 checkpoint ({', '.join(DIFFUSION_MODELS)}), "
                            f"not {data['model_name']!r}", teacher)
    known = {f.name for f in dataclasses.fields(StudentConfig)}
    cfg = {k: v for k, v in data["model_config"].items() if k in known}

    def carry(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        kept = without_estimator(state)
        return {**kept, **{"student." + k[len("denoiser."):]: v for k, v in kept.items() if k.startswith("denoiser.")}}

    return derive_stage1(teacher, "adm-student", {"estimator": "none", "sampler": "student", "sampler_steps": None,
                                                  **(overrides or {})},
                         dst, data={**data, "model_config": cfg}, carry=carry, fresh=())
