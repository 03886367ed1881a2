"""Checkpoints: plain tensors and dicts on disk, written atomically, read with ``weights_only=True``.

A checkpoint is one ``torch.save`` of a dict holding only tensors, numbers, strings, lists, tuples
and dicts, so ``torch.load(weights_only=True)`` reads it back and nothing in the file can run code:
a pickle that names any other callable (an object with ``__reduce__``, say) is refused with an
:class:`~admbench.errors.AdmbenchError` before anything is executed.  Every checkpoint carries the
model's zoo name and config dict, so :func:`load_model` can rebuild the model without being told
what it is; ``format`` marks the file as ours.
"""

from __future__ import annotations

import pickle
import zipfile
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

import torch

from admbench.errors import AdmbenchError
from admbench.models.base import ForecastModel

FORMAT = "admbench-checkpoint"
FORMAT_VERSION = 1
REQUIRED_KEYS = ("format", "format_version", "model_name", "model_config", "model_state", "stage")


def _zoo() -> ModuleType:
    """The model zoo (imported lazily: checkpoint I/O must not pay for building every model)."""
    from admbench.models import zoo

    return zoo


def build_model_from_dict(name: str, config: Mapping[str, Any] | None, where: str | Path | None = None) -> ForecastModel:
    """A fresh zoo model ``name`` configured from a plain dict (as stored in checkpoints and TOML)."""
    zoo = _zoo()
    if name not in zoo.MODEL_NAMES:
        raise AdmbenchError(f"unknown model {name!r} (the zoo has {', '.join(zoo.MODEL_NAMES)})", where)
    try:
        cfg = zoo.config_from_dict(name, dict(config or {}))
    except AdmbenchError:
        raise
    except (TypeError, ValueError, KeyError) as exc:
        raise AdmbenchError(f"bad config for model {name!r}: {exc}", where) from exc
    return zoo.build_model(name, cfg)


def model_config_dict(model: ForecastModel) -> dict[str, Any]:
    """The model's config as a plain dict (what checkpoints and config.json store)."""
    import dataclasses

    cfg = getattr(model, "config", None)
    if cfg is None:
        return {}
    if dataclasses.is_dataclass(cfg):
        return dataclasses.asdict(cfg)
    if isinstance(cfg, Mapping):
        return dict(cfg)
    raise TypeError(f"model {model.name!r} has a config of type {type(cfg).__name__}, expected a dataclass")


def save_checkpoint(path: str | Path, payload: Mapping[str, Any]) -> Path:
    """Write ``payload`` to ``path`` atomically (:func:`admbench.core.atomic.write_atomic`).

    ``format``/``format_version`` are added; a reader never sees a half-written file, and a crash
    mid-write leaves the previous checkpoint intact."""
    from admbench.core.atomic import write_atomic

    data = {"format": FORMAT, "format_version": FORMAT_VERSION, **payload}
    return write_atomic(Path(path), lambda tmp: torch.save(data, tmp))


def load_checkpoint(
    path: str | Path, expect_model: str | None = None, expect_stage: int | None = None
) -> dict[str, Any]:
    """Read a checkpoint with ``weights_only=True``; refuse anything else with AdmbenchError.

    ``expect_model``/``expect_stage`` turn "this is a checkpoint of another model / stage" into a
    clear error instead of a shape mismatch three calls later."""
    path = Path(path)
    if not path.is_file():
        raise AdmbenchError("checkpoint not found", path)
    if not zipfile.is_zipfile(path):
        raise AdmbenchError("not a readable checkpoint (not a torch.save zip archive)", path)
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if "Unsupported" in ln or "GLOBAL" in ln]
        why = lines[0].split(". Please")[0] if lines else "weights_only unpickler rejected it"
        raise AdmbenchError(
            f"refused to load: the file holds objects other than tensors and plain data ({why})", path
        ) from exc
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError) as exc:
        raise AdmbenchError(f"not a readable checkpoint ({type(exc).__name__}: {exc})", path) from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise AdmbenchError("not an admbench checkpoint (no 'format' marker)", path)
    if data.get("format_version") != FORMAT_VERSION:
        raise AdmbenchError(
            f"checkpoint format version {data.get('format_version')} (this admbench reads {FORMAT_VERSION})", path
        )
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise AdmbenchError(f"checkpoint lacks {', '.join(missing)}", path)
    if expect_model is not None and data["model_name"] != expect_model:
        raise AdmbenchError(f"checkpoint of model {data['model_name']!r}, expected {expect_model!r}", path)
    if expect_stage is not None and int(data["stage"]) != int(expect_stage):
        raise AdmbenchError(f"checkpoint of stage {data['stage']}, expected stage {expect_stage}", path)
    return data


def load_state(model: ForecastModel, state: Mapping[str, torch.Tensor], where: str | Path) -> None:
    """``model.load_state_dict(state, strict=True)`` with mismatches reported as AdmbenchError."""
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        detail = "; ".join(lines[1:4]) if len(lines) > 1 else lines[0] if lines else ""
        raise AdmbenchError(
            f"weights do not fit model {model.name!r} with the stored config ({detail})", where
        ) from exc


def load_model(
    path: str | Path, device: str | torch.device = "cpu", expect_model: str | None = None
) -> tuple[ForecastModel, dict[str, Any]]:
    """Rebuild the zoo model a checkpoint names, load its weights, put it in eval mode on ``device``.

    Returns ``(model, checkpoint_dict)``; the dict holds ``stage``, ``step``, ``epoch``,
    ``model_name``, ``model_config``, ``train_config``, ``metrics`` and provenance."""
    data = load_checkpoint(path, expect_model=expect_model)
    model = build_model_from_dict(data["model_name"], data["model_config"], where=path)
    load_state(model, data["model_state"], path)
    model.to(device)
    model.eval()
    return model, data
