"""``train --stage 1 --init-encoder-from X.pt``: a fresh model whose HiVT encoder starts from X's.

X is any admbench checkpoint whose model has the HiVT-style encoder: a ``hivt`` checkpoint written
by ``admbench models import-hivt`` from HiVT's own weights, a trained ``hivt`` run, or an ``adm`` /
``ddpm`` run. The encoder's shape (hidden size, heads, layers, radius, observed steps) is taken
from X's config unless the ``[model]`` config names it, and a named value that differs is refused:
the weights would not fit. Everything outside the encoder keeps its fresh initialisation.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from admbench.errors import AdmbenchError

# the EncoderConfig fields that fix the encoder's parameter shapes (dropout does not)
ENCODER_SHAPE = ("hidden", "num_heads", "num_aa_layers", "num_temporal_layers", "num_al_layers",
                 "num_global_layers", "radius", "num_history")
PREFIX = "encoder."


def read_encoder(path: str | Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(encoder shape fields of X's config, X's ``encoder.*`` weights without the prefix)."""
    from admbench.models.checkpoint import load_checkpoint

    data = load_checkpoint(path)
    config = data["model_config"] or {}
    state = {k.removeprefix(PREFIX): v for k, v in data["model_state"].items() if k.startswith(PREFIX)}
    if not state or any(f not in config for f in ENCODER_SHAPE):
        raise AdmbenchError(f"checkpoint of model {data['model_name']!r} has no HiVT-style encoder to start from", path)
    return {f: config[f] for f in ENCODER_SHAPE}, state


def encoder_overrides(shape: Mapping[str, Any], overrides: Mapping[str, Any] | None,
                      where: str | Path) -> dict[str, Any]:
    """The ``[model]`` overrides with X's encoder shape filled in; a conflicting value is refused."""
    given = dict(overrides or {})
    clash = [f"{k} {given[k]!r} (the checkpoint's encoder has {v!r})" for k, v in shape.items()
             if k in given and given[k] != v]
    if clash:
        raise AdmbenchError(f"--init-encoder-from: the [model] config sets {', '.join(clash)}", where)
    return {**given, **shape}


def load_encoder(model: Any, state: Mapping[str, Any], where: str | Path) -> None:
    """Copy X's encoder weights into ``model.encoder`` (strict: every tensor, the same shapes)."""
    encoder = getattr(model, "encoder", None)
    if encoder is None:
        raise AdmbenchError(f"model {model.name!r} has no encoder for --init-encoder-from", where)
    try:
        encoder.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        raise AdmbenchError(f"encoder weights do not fit model {model.name!r} ({'; '.join(lines[1:3])})", where) from exc
