"""Run HiVT's own code beside admbench's HiVT-style model (writes the parity test's reference).

HiVT's code is not part of this repository: point ``--hivt`` at a checkout of
github.com/ZikangZhou/HiVT (its ``models/``, ``losses/``, ``metrics/`` and ``utils.py`` are imported
from there, unmodified) and install ``torch_geometric``. Run from the repository root::

    python -m tests.helpers.hivt_reference --hivt ../HiVT fixture            # tests/data/hivt_parity.npz
    python -m tests.helpers.hivt_reference --hivt ../HiVT compare --split val --scenes 32 --hidden 128

``fixture`` runs HiVT's code at hidden 16 on the five real forecasting_sample scenes with the
weights of :func:`tests.helpers.hivt_parity.hivt_weights` and writes its forecasts, loss and
gradients. ``compare`` initialises HiVT's model with HiVT's own rule (seed 2022), imports its
state_dict through admbench's weight map, runs both on the first N scenes of a real split and
prints the largest differences (``--float64`` runs both in double precision).

Adapters for today's libraries, applied here at run time, not to HiVT's files: ``pytorch_lightning``
and ``torchmetrics`` are replaced by minimal modules when they are not installed (HiVT's model is
then a plain ``nn.Module``, its ``log`` a no-op); ``TemporalData.__inc__`` passes on the extra
arguments torch_geometric 2.x gives it; ``TemporalEncoderLayer.forward`` accepts the ``is_causal``
argument ``nn.TransformerEncoder`` passes since torch 2.0.
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import tarfile
import time
import types
from pathlib import Path

import numpy as np
import torch

from tests.helpers.hivt_parity import CONSTANT, HEADS, HIDDEN, PATH, hivt_fields, hivt_weights, sample_scenes

REAL_ROOT = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "argoverse1"
FLOAT_FIELDS = ("x", "positions", "y", "rotate_angles", "lane_vectors", "lane_actor_vectors")


def _stub_modules() -> None:
    """Minimal ``pytorch_lightning`` / ``torchmetrics`` for HiVT's imports, when they are absent."""
    from torch import nn

    try:
        import pytorch_lightning  # noqa: F401
    except ImportError:
        pl = types.ModuleType("pytorch_lightning")

        class LightningModule(nn.Module):
            def save_hyperparameters(self, *args, **kwargs) -> None:
                caller = inspect.currentframe().f_back.f_locals
                self.hparams = {k: v for k, v in caller.items() if k not in ("self", "__class__", "kwargs")}

            @property
            def device(self) -> torch.device:
                return next(self.parameters()).device

            def log(self, *args, **kwargs) -> None:
                pass

        pl.LightningModule = LightningModule
        sys.modules["pytorch_lightning"] = pl
    try:
        import torchmetrics  # noqa: F401
    except ImportError:
        tm = types.ModuleType("torchmetrics")

        class Metric(nn.Module):
            def __init__(self, *args, **kwargs) -> None:
                super().__init__()

            def add_state(self, name: str, default, dist_reduce_fx=None) -> None:  # noqa: ANN001
                setattr(self, name, default)

        tm.Metric = Metric
        sys.modules["torchmetrics"] = tm


def load_hivt_code(root: Path) -> types.SimpleNamespace:
    """HiVT's model class and TemporalData from the checkout ``root``, with the adapters above."""
    _stub_modules()
    sys.path.insert(0, str(root.resolve()))
    import torch_geometric.data  # noqa: F401 - fail early with a clear ImportError
    import utils  # HiVT's utils.py
    from models import local_encoder  # HiVT's models/
    from models.hivt import HiVT

    base_inc = utils.TemporalData.__inc__
    if len(inspect.signature(base_inc).parameters) == 3:
        def __inc__(self, key, value, *args, **kwargs):  # noqa: ANN001, ANN202, N807
            if key == "lane_actor_index":
                return base_inc(self, key, value)
            return super(utils.TemporalData, self).__inc__(key, value, *args, **kwargs)

        utils.TemporalData.__inc__ = __inc__
    layer = local_encoder.TemporalEncoderLayer
    base_forward = layer.forward
    if "is_causal" not in inspect.signature(base_forward).parameters:
        def forward(self, src, src_mask=None, src_key_padding_mask=None, is_causal=None):  # noqa: ANN001, ANN202
            return base_forward(self, src, src_mask, src_key_padding_mask)

        layer.forward = forward
    return types.SimpleNamespace(HiVT=HiVT, TemporalData=utils.TemporalData)


def hivt_hparams(hidden: int, heads: int = 8, dropout: float = 0.1, t_max: int = 64) -> dict[str, object]:
    """HiVT's constructor arguments (its train.py defaults but for the width, heads, dropout, T_max)."""
    return dict(historical_steps=20, future_steps=30, num_modes=6, rotate=True, node_dim=2, edge_dim=2,
                embed_dim=hidden, num_heads=heads, dropout=dropout, num_temporal_layers=4, num_global_layers=3,
                local_radius=50, parallel=False, lr=5e-4, weight_decay=1e-4, T_max=t_max)


def hivt_model(code: types.SimpleNamespace, hidden: int, heads: int = 8, dropout: float = 0.1):  # noqa: ANN201
    return code.HiVT(**hivt_hparams(hidden, heads, dropout))


def _pyg_batch(code: types.SimpleNamespace, scenes: list, dtype: torch.dtype):  # noqa: ANN202
    from torch_geometric.data import Batch

    data = Batch.from_data_list([code.TemporalData(**hivt_fields(s)) for s in scenes])
    for k in FLOAT_FIELDS:
        data[k] = data[k].to(dtype)
    return data


def run_hivt(code: types.SimpleNamespace, model, scenes: list, dtype: torch.dtype = torch.float32):  # noqa: ANN001, ANN201
    """HiVT's training_step loss and gradients (eval mode: no dropout), then its forecasts:
    (loc [N, 6, 30, 2], scale, pi logits [N, 6], loss, {HiVT name: gradient})."""
    model.eval()
    model.zero_grad(set_to_none=True)
    loss = model.training_step(_pyg_batch(code, scenes, dtype), 0)
    loss.backward()
    with torch.no_grad():
        y_hat, pi = model(_pyg_batch(code, scenes, dtype))
    grads = {n: p.grad.detach().clone() for n, p in model.named_parameters()}
    return y_hat[..., :2].transpose(0, 1), y_hat[..., 2:].transpose(0, 1), pi, loss.detach(), grads


def run_admbench(state: dict, hparams: dict, scenes: list, dtype: torch.dtype = torch.float32):  # noqa: ANN201
    """admbench's HiVTModel holding HiVT's ``state``: (model with gradients, loc, scale, pi, loss)."""
    from admbench.data.batch import collate
    from admbench.models.hivt import HiVTModel
    from admbench.models.hivt_import import convert_state, hivt_config

    model = HiVTModel(hivt_config(state, hparams)).to(dtype)
    model.load_state_dict(convert_state(state, model.state_dict()))
    model.eval()
    batch = collate(scenes)
    for k in FLOAT_FIELDS:
        setattr(batch, k, getattr(batch, k).to(dtype))
    out = model.losses(batch)
    out["loss"].backward()
    with torch.no_grad():
        loc, scale, pi = model(batch)
    return model, loc, scale, pi, out["loss"].detach()


def differences(hivt: tuple, mine: tuple) -> dict[str, float]:
    """Largest absolute differences of the outputs, and of the gradients relative to each tensor's
    largest gradient (floored at 1e-6 of the largest of all, for the tensors whose gradient is 0
    in exact arithmetic, such as key biases under a softmax)."""
    from admbench.models.hivt_import import admbench_name

    hloc, hscale, hpi, hloss, hgrads = hivt
    model, loc, scale, pi, loss = mine
    params = dict(model.named_parameters())
    top = max(float(g.abs().max()) for g in hgrads.values())
    grad_abs = grad_rel = 0.0
    for name, g in hgrads.items():
        d = float((params[admbench_name(name)].grad.reshape(g.shape) - g).abs().max())
        grad_abs = max(grad_abs, d)
        grad_rel = max(grad_rel, d / max(float(g.abs().max()), 1e-6 * top))
    return {"loc": float((loc - hloc).abs().max()), "scale": float((scale - hscale).abs().max()),
            "pi": float((pi - hpi).abs().max()), "loss": float((loss - hloss).abs()), "grad_abs": grad_abs,
            "grad_rel": grad_rel, "loc_max": float(hloc.abs().max()), "grad_max": top}


def split_scenes(root: Path, split: str, n: int) -> list:
    """The first ``n`` scenes of ``forecasting_<split>_mini.tar.gz``, converted by admbench."""
    from admbench.convert.convert import convert_scene
    from admbench.maps.hdmap import HDMap

    hd = HDMap(root / "map_files")
    out = []
    with tarfile.open(root / f"forecasting_{split}_mini.tar.gz") as tar:
        for member in tar:
            if member.name.endswith(".csv") and len(out) < n:
                out.append(convert_scene(tar.extractfile(member).read(), name=member.name, split=split,
                                         seq_id=int(Path(member.name).stem), hdmap=hd, radius=50.0))
    return out


def fixture(code: types.SimpleNamespace, root: Path, out: Path) -> dict[str, float]:
    scenes = sample_scenes(root)
    model = hivt_model(code, HIDDEN, HEADS)
    sd = model.state_dict()
    names = [k for k in sd if k not in CONSTANT]
    weights = hivt_weights(names, [tuple(sd[k].shape) for k in names])
    model.load_state_dict({**sd, **weights})
    hivt = run_hivt(code, model, scenes)
    loc, scale, pi, loss, grads = hivt
    offsets = np.cumsum([0] + [s.num_actors for s in scenes])
    rows = np.array([o + i for s, o in zip(scenes, offsets) for i in (s.agent_index, s.av_index)])
    arrays = {"names": np.array(json.dumps(names)), "shapes": np.array(json.dumps([list(sd[k].shape) for k in names])),
              "seq_ids": np.array([s.seq_id for s in scenes]), "rows": rows, "loc": loc[rows].numpy(),
              "scale": scale[rows].numpy(), "pi": pi.numpy(), "loss": loss.numpy(),
              "num_actors": np.array(int(offsets[-1])),
              **{f"grad/{n}": grads[n].numpy() for n in names if n in grads}}
    np.savez_compressed(out, **arrays)
    return differences(hivt, run_admbench(weights, {"num_heads": HEADS}, scenes))


def compare(code: types.SimpleNamespace, root: Path, split: str, n: int, hidden: int,
            dtype: torch.dtype) -> dict[str, object]:
    torch.set_default_dtype(dtype)  # HiVT builds its rotation matrices in the default dtype
    scenes = split_scenes(root, split, n)
    torch.manual_seed(2022)
    model = hivt_model(code, hidden).to(dtype)
    state = dict(model.state_dict())
    result = differences(run_hivt(code, model, scenes, dtype), run_admbench(state, {"num_heads": 8}, scenes, dtype))
    return {**result, "split": split, "scenes": len(scenes), "actors": sum(s.num_actors for s in scenes),
            "hidden": hidden, "dtype": str(dtype)}


def train_compare(code: types.SimpleNamespace, root: Path, split: str, n: int, hidden: int, steps: int,
                  batch_size: int) -> dict[str, object]:
    """Both codes trained side by side from the same weights on the same batches, dropout off:
    HiVT's ``configure_optimizers`` (AdamW 5e-4, wd 1e-4, its decay split) against admbench's
    :func:`~admbench.training.optim.build_optimizer`; the loss of every step and the largest weight
    difference at the end (learning rate held: the schedule is compared in tests/test_train_hivt_init.py),
    and whether both optimisers decay the same tensors."""
    from admbench.data.batch import collate
    from admbench.models.hivt import HiVTModel
    from admbench.models.hivt_import import admbench_name, convert_state, hivt_config
    from admbench.training.optim import build_optimizer

    scenes = split_scenes(root, split, n)
    batches = [scenes[i:i + batch_size] for i in range(0, len(scenes), batch_size)]
    torch.manual_seed(2022)
    theirs = hivt_model(code, hidden, dropout=0.0)
    state = dict(theirs.state_dict())
    mine = HiVTModel(hivt_config(state, {"num_heads": 8, "dropout": 0.0}))
    mine.load_state_dict(convert_state(state, mine.state_dict()))
    their_opt = theirs.configure_optimizers()[0][0]
    my_opt = build_optimizer(mine, list(mine.parameters()), 5e-4, 1e-4)
    their_names = {id(p): n for n, p in theirs.named_parameters()}
    my_names = {id(p): n for n, p in mine.named_parameters()}
    their_split = {admbench_name(their_names[id(p)]): g["weight_decay"] for g in their_opt.param_groups
                   for p in g["params"]}
    my_split = {my_names[id(p)]: g["weight_decay"] for g in my_opt.param_groups for p in g["params"]}
    losses = []
    for step in range(steps):
        b = batches[step % len(batches)]
        theirs.train()
        their_opt.zero_grad(set_to_none=True)
        lt = theirs.training_step(_pyg_batch(code, b, torch.float32), step)
        lt.backward()
        their_opt.step()
        mine.train()
        my_opt.zero_grad(set_to_none=True)
        lm = mine.losses(collate(b))["loss"]
        lm.backward()
        my_opt.step()
        losses.append((float(lt.detach()), float(lm.detach())))
    params = dict(mine.named_parameters())
    weight, worst = max((float((params[admbench_name(k)].detach().reshape(v.shape) - v.detach()).abs().max()), k)
                        for k, v in theirs.named_parameters())
    return {"steps": steps, "batch": batch_size, "scenes": len(scenes), "hidden": hidden,
            "loss_first": losses[0], "loss_last": losses[-1],
            "loss_max_rel_diff": max(abs(a - b) / abs(a) for a, b in losses), "weight_max_abs_diff": weight,
            "weight_max_diff_in": worst,
            "same_decay_split": their_split == my_split,
            "decayed_tensors": sum(1 for v in my_split.values() if v > 0)}


def train_on_shards(code: types.SimpleNamespace, shards: Path, split: str, hidden: int, epochs: int,
                    batch_size: int) -> dict[str, object]:
    """HiVT's own model and ``training_step`` (its loss), with its AdamW, trained on an admbench shard
    folder through :class:`admbench.data.pyg.ShardDataset` and torch_geometric's DataLoader: HiVT's
    code on admbench shards with no preprocessing of its own. The mean loss of each epoch."""
    from torch_geometric.loader import DataLoader

    from admbench.data.pyg import ShardDataset

    torch.manual_seed(2022)
    model = hivt_model(code, hidden)
    opt = model.configure_optimizers()[0][0]
    data = ShardDataset(shards, split)
    loader = DataLoader(data, batch_size=batch_size, shuffle=True)
    t0 = time.perf_counter()
    means = hivt_epochs(model, opt, loader, epochs)
    return {"scenes": len(data), "hidden": hidden, "batch": batch_size, "epoch_mean_loss": means,
            "seconds": round(time.perf_counter() - t0, 1)}


def hivt_epochs(model, opt, loader, epochs: int, sched=None, log: bool = False) -> list[float]:  # noqa: ANN001
    """``epochs`` passes of HiVT's ``training_step`` over ``loader`` with ``opt`` (and ``sched``
    stepped once per epoch, as Lightning steps HiVT's); the mean loss of each epoch, one JSON line
    per epoch on stderr with ``log``."""
    t0, means = time.perf_counter(), []
    model.train()
    for epoch in range(epochs):
        total = 0.0
        for step, batch in enumerate(loader):
            loss = model.training_step(batch, step)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += float(loss.detach())
        if sched is not None:
            sched.step()
        means.append(total / len(loader))
        if log:
            print(json.dumps({"epoch": epoch, "loss": round(means[-1], 5), "s": round(time.perf_counter() - t0, 1)}),
                  file=sys.stderr, flush=True)
    return means


def fit(code: types.SimpleNamespace, shards: Path, split: str, hidden: int, epochs: int, batch_size: int,
        seed: int, out: Path) -> dict[str, object]:
    """HiVT trained as its ``train.py`` trains it, on an admbench shard folder: seeded init, its
    ``configure_optimizers`` (AdamW, its decay split, ``CosineAnnealingLR(T_max=epochs)`` stepped
    once per epoch), dropout on, shuffled batches. Writes a Lightning-style checkpoint
    (``state_dict`` + ``hyper_parameters``) that ``admbench models import-hivt`` reads, so that
    admbench's own ``eval`` scores HiVT's weights and admbench's side by side."""
    from torch_geometric.loader import DataLoader

    from admbench.data.pyg import ShardDataset

    torch.manual_seed(seed)
    hparams = hivt_hparams(hidden, t_max=epochs)
    model = code.HiVT(**hparams)
    (opt,), (sched,) = model.configure_optimizers()
    data = ShardDataset(shards, split)
    loader = DataLoader(data, batch_size=batch_size, shuffle=True,
                        generator=torch.Generator().manual_seed(seed))
    t0 = time.perf_counter()
    means = [round(m, 5) for m in hivt_epochs(model, opt, loader, epochs, sched, log=True)]
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"state_dict": model.state_dict(),
                "hyper_parameters": hparams, "epoch": epochs - 1, "global_step": epochs * len(loader)}, out)
    return {"scenes": len(data), "hidden": hidden, "batch": batch_size, "seed": seed, "epochs": epochs,
            "epoch_mean_loss": means, "seconds": round(time.perf_counter() - t0, 1), "checkpoint": str(out)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hivt", type=Path, required=True, help="checkout of github.com/ZikangZhou/HiVT")
    parser.add_argument("--data", type=Path, default=REAL_ROOT, help="the Argoverse 1 test pack")
    sub = parser.add_subparsers(dest="mode", required=True)
    sub.add_parser("fixture").add_argument("--out", type=Path, default=PATH)
    cmp_ = sub.add_parser("compare")
    cmp_.add_argument("--split", default="val")
    cmp_.add_argument("--scenes", type=int, default=32)
    cmp_.add_argument("--hidden", type=int, default=128)
    cmp_.add_argument("--float64", action="store_true")
    tr = sub.add_parser("train")
    tr.add_argument("--split", default="train")
    tr.add_argument("--scenes", type=int, default=64)
    tr.add_argument("--hidden", type=int, default=32)
    tr.add_argument("--steps", type=int, default=20)
    tr.add_argument("--batch-size", type=int, default=32)
    sh, ft = sub.add_parser("shards"), sub.add_parser("fit")
    for mode, epochs in ((sh, 3), (ft, 10)):  # HiVT's code on a shard folder: mean loss per epoch / a checkpoint
        mode.add_argument("--shards", type=Path, required=True, help="an admbench shard folder (Argoverse 1)")
        mode.add_argument("--split", default="train")
        mode.add_argument("--hidden", type=int, default=64)
        mode.add_argument("--epochs", type=int, default=epochs)
        mode.add_argument("--batch-size", type=int, default=32)
    ft.add_argument("--seed", type=int, default=2022)
    ft.add_argument("--out", type=Path, required=True, help="checkpoint to write (for admbench models import-hivt)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    code = load_hivt_code(args.hivt)
    if args.mode == "fixture":
        print(json.dumps(fixture(code, args.data, args.out)))
    elif args.mode == "shards":
        print(json.dumps(train_on_shards(code, args.shards, args.split, args.hidden, args.epochs, args.batch_size)))
    elif args.mode == "fit":
        print(json.dumps(fit(code, args.shards, args.split, args.hidden, args.epochs, args.batch_size, args.seed,
                             args.out)))
    elif args.mode == "train":
        print(json.dumps(train_compare(code, args.data, args.split, args.scenes, args.hidden, args.steps,
                                       args.batch_size)))
    else:
        print(json.dumps(compare(code, args.data, args.split, args.scenes, args.hidden,
                                 torch.float64 if args.float64 else torch.float32)))


if __name__ == "__main__":
    main()
