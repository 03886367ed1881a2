"""Checkpoints: plain tensors and dicts on disk, written atomically, read with ``weights_only=True``.

A checkpoint is one ``torch.save`` of a dict holding only tensors, numbers, strings, lists, tuples
and dicts, so ``torch.load(weights_only=True)`` reads it back and nothing in the file can run code:
a pickle that names any other callable (an object with ``__reduce__``, say) is refused with an
:class:`~admbench.errors.AdmbenchError` before anything is executed.  Every checkpoint carries the
model's zoo name and config dict, so :func:`load_model` can rebuild the model without being told
what it is; ``format`` marks the file as ours.

Integrity: ``torch.load`` does not check the zip members' CRCs, so a flipped byte in the weights
loads and evaluates silently.  Every checkpoint therefore stores ``digest``, a sha256 of its whole
content (every tensor's dtype, shape and bytes, every plain value, under its key path), computed
before writing and checked after reading; a mismatch is refused naming the file.  Checkpoints of
format 1 (written before the digest existed) are accepted with a one-line warning on stderr that
they are not verified: they were written by this tool, and refusing them would force a researcher
to retrain weights that are most likely intact; the next save (``train --resume``) upgrades them.
"""

from __future__ import annotations

import hashlib
import pickle
import sys
import zipfile
from collections.abc import Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

import torch

from admbench.core.atomic import write_stream_atomic
from admbench.errors import AdmbenchError
from admbench.models.base import ForecastModel

FORMAT = "admbench-checkpoint"
FORMAT_VERSION = 2
UNVERIFIED_VERSIONS = (1,)  # older formats without a digest, read with a warning
REQUIRED_KEYS = ("format", "format_version", "model_name", "model_config", "model_state", "stage")
DIGEST_KEY = "digest"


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


def _feed(h: Any, value: Any) -> None:
    """Feed ``value`` to hash ``h`` in a canonical, unambiguous encoding (type tag + length prefix).

    Mappings are fed in sorted key order (a dict and the OrderedDict torch returns hash alike),
    lists and tuples alike; a tensor contributes its dtype, shape and raw bytes."""
    if isinstance(value, torch.Tensor):
        t = value.detach().cpu().contiguous()
        raw = t.reshape(-1).view(torch.uint8).numpy() if t.numel() else b""
        h.update(f"T{t.dtype}{tuple(t.shape)}:{len(raw)}:".encode())
        h.update(raw)
    elif isinstance(value, Mapping):
        keys = sorted(value, key=lambda k: (type(k).__name__, repr(k)))
        h.update(f"M{len(keys)}:".encode())
        for k in keys:
            _feed(h, k)
            _feed(h, value[k])
    elif isinstance(value, (list, tuple)):
        h.update(f"L{len(value)}:".encode())
        for item in value:
            _feed(h, item)
    else:
        text = f"{type(value).__name__}={value!r}"
        h.update(f"V{len(text)}:{text}".encode())


def content_digest(data: Mapping[str, Any]) -> str:
    """``sha256:<hex>`` of a checkpoint's whole content except the digest itself."""
    h = hashlib.sha256()
    _feed(h, {k: v for k, v in data.items() if k != DIGEST_KEY})
    return f"sha256:{h.hexdigest()}"


def save_checkpoint(path: str | Path, payload: Mapping[str, Any]) -> Path:
    """Write ``payload`` to ``path`` atomically (:func:`admbench.core.atomic.write_atomic`).

    ``format``/``format_version`` and the content ``digest`` are added; a reader never sees a
    half-written file, and a crash mid-write leaves the previous checkpoint intact."""
    data = {**payload, "format": FORMAT, "format_version": FORMAT_VERSION}
    data[DIGEST_KEY] = content_digest(data)
    return write_stream_atomic(Path(path), lambda fh: torch.save(data, fh))


def read_plain(path: str | Path) -> Any:
    """``torch.load(path, weights_only=True)`` on the CPU: tensors and plain data only, anything else
    (or a file that is not a torch.save archive) refused with one AdmbenchError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise AdmbenchError("checkpoint not found", path)
    if not zipfile.is_zipfile(path):
        raise AdmbenchError("not a readable checkpoint (not a torch.save zip archive)", path)
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if "Unsupported" in ln or "GLOBAL" in ln]
        why = lines[0].split(". Please")[0] if lines else "weights_only unpickler rejected it"
        raise AdmbenchError(
            f"refused to load: the file holds objects other than tensors and plain data ({why})", path
        ) from exc
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError) as exc:
        raise AdmbenchError(f"not a readable checkpoint ({type(exc).__name__}: {exc})", path) from exc


def load_checkpoint(
    path: str | Path, expect_model: str | None = None, expect_stage: int | None = None
) -> dict[str, Any]:
    """Read a checkpoint with ``weights_only=True``; refuse anything else with AdmbenchError.

    ``expect_model``/``expect_stage`` turn "this is a checkpoint of another model / stage" into a
    clear error instead of a shape mismatch three calls later."""
    path = Path(path)
    data = read_plain(path)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise AdmbenchError("not an admbench checkpoint (no 'format' marker)", path)
    version = data.get("format_version")
    if version in UNVERIFIED_VERSIONS:
        print(f"admbench: warning: {path}: checkpoint format {version} carries no digest, its content is "
              "not verified (written before admbench checked checkpoints)", file=sys.stderr)
    elif version != FORMAT_VERSION:
        raise AdmbenchError(f"checkpoint format version {version} (this admbench reads {FORMAT_VERSION})", path)
    elif data.get(DIGEST_KEY) != content_digest(data):
        raise AdmbenchError(
            "checkpoint is corrupt: its content does not match the sha256 digest stored in it "
            "(bytes changed since it was written)" if DIGEST_KEY in data else
            f"checkpoint of format {version} lacks its digest", path)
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
