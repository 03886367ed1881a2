"""The model zoo: name -> (description, config dataclass with the paper's defaults, builder).

``adm`` and ``adm-mlp`` train in stages (1, 2); ``ddpm``/``ddim`` are the same diffusion network
without estimator (one stage; sampled from noise with DDPM-1000 / DDIM-50); ``hivt`` is the one-pass
HiVT-128 baseline; ``adm-student`` is the one-step student distilled from a diffusion stage-1 denoiser
(:mod:`admbench.models.student`); ``cv`` is constant velocity (no parameters, no training).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass

from torch import nn

from admbench.errors import AdmbenchError
from admbench.models.adm import DiffusionForecaster
from admbench.models.base import ForecastModel
from admbench.models.config import CVConfig, DiffusionConfig, HiVTConfig
from admbench.models.cv import ConstantVelocity
from admbench.models.hivt import HiVTModel
from admbench.models.student import StudentConfig, StudentForecaster


@dataclass(frozen=True)
class ZooEntry:
    description: str
    make_config: Callable[[], object]
    build: Callable[[object, str], ForecastModel]


ZOO: dict[str, ZooEntry] = {
    "adm": ZooEntry("ADM: HiVT encoder + motion pattern estimator prior + 5 DDPM steps (stages 1, 2)",
                    lambda: DiffusionConfig(estimator="adm", sampler="adm"), DiffusionForecaster),
    "adm-mlp": ZooEntry("ADM with the ~230k MLP estimator (Table 3 ablation; stages 1, 2)",
                        lambda: DiffusionConfig(estimator="mlp", sampler="adm"), DiffusionForecaster),
    "ddpm": ZooEntry("Diffusion without estimator, DDPM-1000 from N(0, I) (one stage)",
                     lambda: DiffusionConfig(estimator="none", sampler="ddpm"), DiffusionForecaster),
    "ddim": ZooEntry("Diffusion without estimator, DDIM-50 (eta 0, uniform) from N(0, I) (one stage)",
                     lambda: DiffusionConfig(estimator="none", sampler="ddim", sampler_steps=50), DiffusionForecaster),
    "adm-student": ZooEntry("One-step student distilled (IMLE, MoFlow) from a diffusion stage-1 denoiser "
                            "(stage 1: the teacher's; stage 2: `train --stage distill`)",
                            StudentConfig, StudentForecaster),
    "hivt": ZooEntry("HiVT-128 one-pass baseline: encoder + MLP decoder, K Laplace modes + pi (one stage)",
                     HiVTConfig, HiVTModel),
    "cv": ZooEntry("Constant velocity (last observed velocity, no parameters)", CVConfig, ConstantVelocity),
}

MODEL_NAMES: tuple[str, ...] = tuple(ZOO)


def _entry(name: str) -> ZooEntry:
    if name not in ZOO:
        raise AdmbenchError(f"unknown model {name!r}; the zoo has {', '.join(MODEL_NAMES)}")
    return ZOO[name]


def default_config(name: str) -> typing.Any:
    """The config dataclass of ``name`` with the paper's defaults."""
    return _entry(name).make_config()


def _check_type(name: str, key: str, value: object, annotation: object) -> object:
    """Accept JSON values for a field (ints for floats; None only where the field allows it)."""
    hint = annotation
    args = typing.get_args(hint)
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        if value is None and type(None) in args:
            return None
        hint = next(a for a in args if a is not type(None))
    ok = {int: isinstance(value, int) and not isinstance(value, bool),
          float: isinstance(value, (int, float)) and not isinstance(value, bool),
          bool: isinstance(value, bool), str: isinstance(value, str)}.get(hint, True)  # type: ignore[call-overload]
    if not ok:
        raise AdmbenchError(f"model {name}: config key {key!r} should be {getattr(hint, '__name__', hint)}, "
                            f"got {value!r}")
    return float(value) if hint is float else value  # type: ignore[arg-type]


def config_from_dict(name: str, d: dict[str, object]) -> typing.Any:
    """``default_config(name)`` updated from ``d``; unknown keys and wrongly typed values raise AdmbenchError."""
    cfg = default_config(name)
    hints = typing.get_type_hints(type(cfg))
    known = {f.name for f in dataclasses.fields(cfg)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise AdmbenchError(f"model {name}: unknown config key(s) {', '.join(unknown)}; "
                            f"known: {', '.join(sorted(known))}")
    values = {k: _check_type(name, k, v, hints[k]) for k, v in d.items()}
    return dataclasses.replace(cfg, **values)


# sizes that must be at least 1 (a layer count may be 0 where the config allows no layer of that kind)
_POSITIVE = ("hidden", "num_heads", "denoiser_heads", "num_modes", "num_history", "num_future", "diffusion_steps",
             "estimator_enc_width", "estimator_dec_width", "mlp_estimator_width", "gamma", "stage1_samples")
# (width, heads): attention splits the width evenly over the heads
_DIVISIBLE = (("hidden", "num_heads"), ("hidden", "denoiser_heads"))


def check_config(name: str, config: object) -> None:
    """Refuse, before any layer is built, a config that cannot build or train: a size below 1, a
    width that its heads do not divide, a float that is not finite, a dropout outside [0, 1)."""
    values = dataclasses.asdict(config)  # type: ignore[call-overload]
    for key in _POSITIVE:
        if key in values and not (isinstance(values[key], int) and values[key] >= 1):
            raise AdmbenchError(f"model {name}: config key {key!r} must be an integer >= 1, got {values[key]!r}")
    for width, heads in _DIVISIBLE:
        if width in values and heads in values and values[width] % values[heads]:
            raise AdmbenchError(f"model {name}: {width} = {values[width]} is not divisible by {heads} = "
                                f"{values[heads]} (attention splits the width evenly over the heads)")
    for key, value in values.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise AdmbenchError(f"model {name}: config key {key!r} must be finite, got {value!r}")
    if "dropout" in values and not 0.0 <= values["dropout"] < 1.0:
        raise AdmbenchError(f"model {name}: config key 'dropout' must be in [0, 1), got {values['dropout']!r}")


def build_model(name: str, config: object | None = None) -> ForecastModel:
    """A fresh model; ``config`` is its dataclass, a dict (see :func:`config_from_dict`) or None (defaults)."""
    entry = _entry(name)
    if config is None:
        config = entry.make_config()
    elif isinstance(config, dict):
        config = config_from_dict(name, config)
    elif type(config) is not type(entry.make_config()):
        raise AdmbenchError(f"model {name} needs a {type(entry.make_config()).__name__}, got {type(config).__name__}")
    check_config(name, config)
    model = entry.build(config, name)
    model.name, model.config = name, config
    return model


def count_parameters(model: nn.Module) -> dict[str, int]:
    """Parameters by top-level component (encoder, aggregator, denoiser, estimator, heads, decoder)
    plus ``total``."""
    counts = {name: sum(p.numel() for p in child.parameters()) for name, child in model.named_children()}
    counts = {k: v for k, v in counts.items() if v}
    counts["total"] = sum(p.numel() for p in model.parameters())
    return counts
