"""How an ADM checkpoint ranks its modes (``python -m benchmarks.mode_ranking CKPT SHARDS [--split train]``).

For the first ``--scenes`` scenes of a split, every actor the stage-2 loss trains on (a valid future
step) and, apart, the AGENTs the evaluation scores: how often each mode is the best (smallest summed
L2), the mean soft target the probability head is trained towards, the mean probability it gives,
how often its first choice is the best mode, and how much its logits vary across actors (a head
whose logits do not vary has learnt one ranking for every actor: the modes' frequencies over the
actors it was trained on). Prints one JSON object.
"""

from __future__ import annotations

import json

import click
import torch

from admbench.data.batch import collate
from admbench.models.checkpoint import load_model
from admbench.models.losses import summed_l2
from admbench.models.targets import local_future
from admbench.shards.shardset import ShardSet


def ranking_stats(model, batch) -> dict[str, object]:  # noqa: ANN001 - an ADM DiffusionForecaster, a Batch
    """The figures of the module docstring for one batch (the sampler's noise from the global seed)."""
    c = model.config
    y, mask = local_future(batch)
    sel = mask.any(-1).nonzero(as_tuple=True)[0]
    y, mask = y[sel].masked_fill(~mask[sel][..., None], 0.0), mask[sel]
    with torch.inference_mode():
        local, glob, phi = model.encode(batch)
        local, glob, phi = local[sel], glob[sel], phi[sel]
        traj = model.run(model.sampler("adm"), phi, c.num_modes, start=model.prior(batch, sel, phi))
        logits = model.heads.logits(model.heads.features(local, glob), traj)
    l2 = summed_l2(traj, y, mask)
    target = torch.softmax(-l2 / mask.sum(-1, keepdim=True), -1)
    probs = torch.softmax(logits, -1)
    focal = torch.isin(sel, batch.agent_index)
    out: dict[str, object] = {"num_actors": int(sel.numel()), "num_agents": int(focal.sum()),
                              "logit_std_across_actors": logits.std(0).tolist()}
    for name, keep in (("trained_actors", torch.ones_like(focal)), ("agents", focal)):
        best = l2[keep].argmin(1)
        out[name] = {
            "best_share": (torch.bincount(best, minlength=c.num_modes).double() / best.numel()).tolist(),
            "mean_target": target[keep].mean(0).tolist(),
            "mean_probability": probs[keep].mean(0).tolist(),
            "first_is_best": float((probs[keep].argmax(1) == best).double().mean()),
        }
    return out


@click.command()
@click.argument("checkpoint")
@click.argument("shards")
@click.option("--split", default="train", show_default=True)
@click.option("--scenes", default=128, show_default=True, type=int)
@click.option("--seed", default=0, show_default=True, type=int)
def main(checkpoint: str, shards: str, split: str, scenes: int, seed: int) -> None:
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    model, _ = load_model(checkpoint, device="cpu")
    batch = collate(ShardSet.open(shards).load_scenes(split)[:scenes])
    print(json.dumps(ranking_stats(model, batch), indent=1))


if __name__ == "__main__":
    main()
