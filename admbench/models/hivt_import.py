"""HiVT's own weights in admbench's HiVT-style model: the name map and the checkpoint import.

HiVT (``models/hivt.py``, a LightningModule) holds ``local_encoder`` (``aa_encoder``,
``temporal_encoder``, ``al_encoder``), ``global_interactor`` and ``decoder``; a Lightning
checkpoint stores that module's ``state_dict`` under ``'state_dict'`` with the same names (the
module is the model, so there is no ``model.`` prefix) and its constructor arguments under
``'hyper_parameters'``. admbench's :class:`~admbench.models.hivt.HiVTModel` computes the same
functions with the parameters grouped differently:

- the centre embedding and the BOS tokens live on the encoder, not on its agent-agent layer;
- each interaction layer keeps its query, gate, output, norms and MLP in a shared ``block``
  (:class:`~admbench.models.layers.GatedGraphAttention`);
- HiVT's global ``multihead_proj`` (global -> K mode embeddings) belongs to the decoder here;
- HiVT's time-major tokens ``[T, 1, D]`` are ``[T, D]`` here, its lane attribute tables are
  ``nn.Embedding`` weights, and its temporal ``attn_mask`` buffer is rebuilt, not stored.

Every tensor maps one to one with its values unchanged (only the singleton axis of the tokens is
dropped), so the imported model's outputs equal HiVT's code's up to float round-off
(tests/test_hivt_parity.py).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from admbench.errors import AdmbenchError
from admbench.models.config import HiVTConfig
from admbench.scene.contract import RADIUS

if TYPE_CHECKING:
    from admbench.models.hivt import HiVTModel

# HiVT's gated attention layers: the names inside the layer -> the names inside admbench's layer
_BLOCK = ("lin_self", "lin_ih", "lin_hh", "out_proj", "norm1", "norm2", "mlp")
_LAYER_RULES: tuple[tuple[str, str], ...] = (
    *((rf"{n}\.(.*)", rf"block.{n}.\1") for n in _BLOCK),
    (r"lin_q\.(.*)", r"block.lin_q.\1"),
    (r"lin_q_node\.(.*)", r"block.lin_q.\1"),
    (r"(lin_[kv](?:_node|_edge)?)\.(.*)", r"\1.\2"),
)
_EMBED = (r"module_list\.(\d+)\.(.*)", r"branches.\1.\2"), (r"aggr_embed\.(.*)", r"aggr.\1")
_TOKENS = {"local_encoder.temporal_encoder.padding_token": "encoder.padding_token",
           "local_encoder.temporal_encoder.cls_token": "encoder.cls_token",
           "local_encoder.temporal_encoder.pos_embed": "encoder.pos_embed",
           "local_encoder.aa_encoder.bos_token": "encoder.bos_token"}
_ATTRIBUTE_TABLES = ("is_intersection_embed", "turn_direction_embed", "traffic_control_embed")
IGNORED = ("local_encoder.temporal_encoder.attn_mask",)  # a constant buffer: the causal mask


def _sub(rules: tuple[tuple[str, str], ...], name: str) -> str | None:
    for pattern, repl in rules:
        if re.fullmatch(pattern, name):
            return re.sub(pattern, repl, name)
    return None


def _embedding(name: str) -> str | None:
    return _sub(_EMBED, name)


def admbench_name(key: str) -> str | None:
    """admbench's parameter name for HiVT's ``key``, or None if HiVT's model has no such tensor."""
    if key in _TOKENS:
        return _TOKENS[key]
    m = re.fullmatch(r"local_encoder\.aa_encoder\.(.*)", key)
    if m:
        rest = m.group(1)
        if rest.startswith("center_embed.embed."):
            return "encoder.center_embed." + rest.removeprefix("center_embed.embed.")
        if rest.startswith("nbr_embed."):
            inner = _embedding(rest.removeprefix("nbr_embed."))
            return None if inner is None else "encoder.aa_layers.0.nbr_embed." + inner
        inner = _sub(_LAYER_RULES, rest)
        return None if inner is None else "encoder.aa_layers.0." + inner
    m = re.fullmatch(r"local_encoder\.temporal_encoder\.transformer_encoder\.(layers\.\d+\..*|norm\..*)", key)
    if m:
        return "encoder.temporal." + m.group(1)
    m = re.fullmatch(r"local_encoder\.al_encoder\.(.*)", key)
    if m:
        rest = m.group(1)
        if rest in _ATTRIBUTE_TABLES:
            return f"encoder.al_layers.0.{rest}.weight"
        if rest.startswith("lane_embed."):
            inner = _embedding(rest.removeprefix("lane_embed."))
            return None if inner is None else "encoder.al_layers.0.lane_embed." + inner
        inner = _sub(_LAYER_RULES, rest)
        return None if inner is None else "encoder.al_layers.0." + inner
    m = re.fullmatch(r"global_interactor\.(.*)", key)
    if m:
        rest = m.group(1)
        if rest.startswith("rel_embed."):
            inner = _embedding(rest.removeprefix("rel_embed."))
            return None if inner is None else "encoder.rel_embed." + inner
        if rest.startswith("norm."):
            return "encoder.global_norm." + rest.removeprefix("norm.")
        if rest.startswith("multihead_proj."):
            return "decoder." + rest
        lm = re.fullmatch(r"global_interactor_layers\.(\d+)\.(.*)", rest)
        if lm:
            inner = _sub(_LAYER_RULES, lm.group(2))
            return None if inner is None else f"encoder.global_layers.{lm.group(1)}.{inner}"
        return None
    m = re.fullmatch(r"decoder\.((?:aggr_embed|loc|scale|pi)\.\d+\.(?:weight|bias))", key)
    return "decoder." + m.group(1) if m else None


def _count(keys: list[str], pattern: str) -> int:
    found = {int(m.group(1)) for k in keys if (m := re.fullmatch(pattern, k))}
    return max(found) + 1 if found else 0


def _tensor(state: Mapping[str, Any], key: str, where: str | Path | None) -> torch.Tensor:
    value = state.get(key)
    if not isinstance(value, torch.Tensor):
        raise AdmbenchError(f"not a HiVT checkpoint: no tensor {key!r} in its state_dict", where)
    return value


def hivt_config(state: Mapping[str, Any], hparams: Mapping[str, Any] | None = None,
                where: str | Path | None = None) -> HiVTConfig:
    """The :class:`HiVTConfig` HiVT's ``state`` was trained with: sizes from the tensors' shapes,
    heads / radius / dropout from ``hparams`` (a Lightning checkpoint's ``hyper_parameters``; HiVT's
    defaults 8 / RADIUS / 0.1 without them: the weights do not record the number of heads)."""
    keys = list(state)
    bos = _tensor(state, "local_encoder.aa_encoder.bos_token", where)
    proj = _tensor(state, "global_interactor.multihead_proj.weight", where)
    loc = _tensor(state, "decoder.loc.3.weight", where)
    if bos.dim() != 2 or proj.dim() != 2 or loc.dim() != 2:
        raise AdmbenchError("not a HiVT checkpoint: bos_token, multihead_proj or decoder.loc has the wrong rank", where)
    hidden = int(bos.shape[1])
    hp = dict(hparams or {})
    if "embed_dim" in hp and int(hp["embed_dim"]) != hidden:
        raise AdmbenchError(f"HiVT checkpoint: hyper_parameters say embed_dim {hp['embed_dim']}, the weights "
                            f"{hidden}", where)
    if proj.shape[0] % hidden or loc.shape[0] % 2:
        raise AdmbenchError(f"not a HiVT checkpoint: multihead_proj {tuple(proj.shape)} or decoder.loc "
                            f"{tuple(loc.shape)} do not fit hidden size {hidden}", where)
    heads = int(hp.get("num_heads", 8))
    if heads < 1 or hidden % heads:
        raise AdmbenchError(f"HiVT checkpoint: hidden size {hidden} is not divisible by {heads} heads", where)
    return HiVTConfig(
        hidden=hidden, num_heads=heads,
        num_aa_layers=1, num_al_layers=1,
        num_temporal_layers=_count(keys, r"local_encoder\.temporal_encoder\.transformer_encoder\.layers\.(\d+)\..*"),
        num_global_layers=_count(keys, r"global_interactor\.global_interactor_layers\.(\d+)\..*"),
        radius=float(hp.get("local_radius", RADIUS)), dropout=float(hp.get("dropout", 0.1)),
        num_modes=int(proj.shape[0]) // hidden, num_history=int(bos.shape[0]), num_future=int(loc.shape[0]) // 2)


def convert_state(state: Mapping[str, Any], target: Mapping[str, torch.Tensor],
                  where: str | Path | None = None) -> dict[str, torch.Tensor]:
    """HiVT's ``state`` renamed (and its tokens reshaped) into the keys of ``target`` (an admbench
    HiVT-style model's state_dict); any HiVT key without a place, any place left empty and any
    shape that differs is an AdmbenchError naming the tensor."""
    out: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        if key in IGNORED:
            continue
        name = admbench_name(key)
        if name is None or name not in target:
            raise AdmbenchError(f"not a HiVT checkpoint of the kind admbench imports: unexpected tensor {key!r}", where)
        if not isinstance(value, torch.Tensor):
            raise AdmbenchError(f"HiVT checkpoint: {key!r} is not a tensor", where)
        want = target[name].shape
        if key in _TOKENS and value.dim() == 3 and value.shape[1] == 1:
            value = value[:, 0]
        if value.shape != want:
            raise AdmbenchError(f"HiVT checkpoint: {key!r} has shape {tuple(value.shape)}, the model needs "
                                f"{tuple(want)} for {name!r}", where)
        out[name] = value.detach().to(target[name].dtype).clone()
    missing = sorted(set(target) - set(out))
    if missing:
        raise AdmbenchError(f"HiVT checkpoint lacks {len(missing)} tensor(s) the model needs, e.g. {missing[0]!r}",
                            where)
    return out


def split_lightning(data: Any, where: str | Path | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """(state_dict, hyper_parameters) of a Lightning checkpoint, or of a bare HiVT state_dict."""
    if not isinstance(data, Mapping):
        raise AdmbenchError(f"not a HiVT checkpoint: it holds a {type(data).__name__}, not a dict", where)
    if "state_dict" in data:
        state, hp = data["state_dict"], data.get("hyper_parameters") or {}
    else:
        state, hp = data, {}
    if not isinstance(state, Mapping) or not isinstance(hp, Mapping):
        raise AdmbenchError("not a HiVT checkpoint: 'state_dict' or 'hyper_parameters' is not a dict", where)
    if state and all(str(k).startswith("model.") for k in state):
        state = {str(k).removeprefix("model."): v for k, v in state.items()}
    return dict(state), dict(hp)


def load_hivt(path: str | Path) -> tuple[HiVTModel, dict[str, Any]]:
    """admbench's HiVT-style model holding the weights of HiVT's checkpoint ``path`` (read with
    ``weights_only=True``), and the checkpoint's plain metadata (epoch, global_step, hyper_parameters)."""
    from admbench.models.checkpoint import load_state, read_plain
    from admbench.models.hivt import HiVTModel

    data = read_plain(path)
    state, hp = split_lightning(data, path)
    model = HiVTModel(hivt_config(state, hp, path))
    load_state(model, convert_state(state, model.state_dict(), path), path)
    meta = {k: data[k] for k in ("epoch", "global_step") if isinstance(data, Mapping) and k in data}
    meta["hyper_parameters"] = {k: v for k, v in hp.items() if isinstance(v, (bool, int, float, str))}
    return model.eval(), meta


def import_hivt(path: str | Path, out: str | Path) -> tuple[Path, HiVTModel]:
    """Write HiVT's checkpoint ``path`` as an admbench ``hivt`` checkpoint ``out`` (stage 1), which
    ``eval``, ``render``, ``submit`` and ``train --init-encoder-from`` read like a trained one."""
    from admbench.core.provenance import provenance
    from admbench.models.checkpoint import model_config_dict, save_checkpoint

    model, meta = load_hivt(path)
    payload = {"model_name": "hivt", "model_config": model_config_dict(model),
               "model_state": {k: v.detach().cpu() for k, v in model.state_dict().items()},
               "stage": 1, "step": int(meta.get("global_step", 0)), "epoch": int(meta.get("epoch", 0)),
               "metrics": {}, "imported_from": {"format": "hivt", "path": str(path), **meta}, **provenance()}
    return save_checkpoint(out, payload), model
