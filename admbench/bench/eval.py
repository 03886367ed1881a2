"""``admbench bench eval``: evaluation throughput (scenes/s), batched beside scene by scene.

What is timed is :func:`admbench.evaluation.evaluate.evaluate` exactly as ``admbench eval`` runs it
(batches of ``--batch-size`` scenes -> ``model.predict`` for each scene's AGENT, K = 6 -> city frame ->
the official metrics), on the same first ``--scenes`` scenes of ``--split`` held in memory, once at
``--batch-size`` and once at batch 1 ("scene by scene"), for each model. The two are interleaved in
``--rounds`` rounds (the order alternating per round) so that a burst of load on a shared machine
hits both alike; the ratio is taken per round and its median reported. Reading the scenes from the
shards is timed once, apart (it is the same for both).

Wall-clock seconds and the process's CPU seconds are both reported: on a shared CPU the wall clock
measures the share of the cores the run got, scenes per CPU second the work. Weights are untrained
(a forward pass costs the same whatever their values); the models are the zoo's at ``--hidden``
(128: the paper's size). ``--val-scenes`` turns each throughput into the time of one pass over a
split of that size (Argoverse 1 val: 39,472 scenes).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

import click
import numpy as np

MODELS = {"adm-5": ("adm", "adm"), "hivt": ("hivt", None), "cv": ("cv", None)}  # spec -> (zoo name, sampler)
AV1_VAL_SCENES = 39_472


def _timed_eval(model: Any, scenes: list, batch_size: int, sampler: str | None, device: str,
                seed: int) -> dict[str, float]:
    from admbench.evaluation.evaluate import evaluate
    from admbench.inference.options import PredictOptions

    opts = PredictOptions(sampler=sampler, batch_size=batch_size, device=device, seed=seed)
    t0, c0 = time.perf_counter(), time.process_time()
    res = evaluate(model, scenes, opts, ks=(6,))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"wall_s": wall, "cpu_s": cpu, "model_s": float(res.summary["predict_seconds"]),
            "minFDE": float(res.summary["metrics"]["K=6"]["minFDE"])}


def run_eval_bench(shards: Path | None = None, split: str = "val", scenes: int = 64, hidden: int = 128,
                   models: tuple[str, ...] = ("adm-5", "hivt"), batch_size: int = 32, rounds: int = 2,
                   device: str = "cpu", threads: int | None = None, seed: int = 2022,
                   val_scenes: int = AV1_VAL_SCENES, city_scenes: int | None = None,
                   workers: int = 1) -> dict[str, Any]:
    """Every measurement of the module docstring; one JSON-able dict. Without ``shards`` a synthetic
    city of ``city_scenes`` scenes (default: enough for ``scenes`` val scenes) is written and converted
    into a temporary folder first."""
    import torch

    from admbench.core.device import resolve_device
    from admbench.core.provenance import machine_description
    from admbench.errors import AdmbenchError
    from admbench.inference.load import shard_lengths
    from admbench.models.checkpoint import build_model_from_dict
    from admbench.shards.shardset import ShardSet

    unknown = [m for m in models if m not in MODELS]
    if unknown:
        raise AdmbenchError(f"unknown model {unknown[0]!r} (have {', '.join(MODELS)})")
    if threads is not None:
        torch.set_num_threads(threads)
    device = resolve_device(device)
    out: dict[str, Any] = {"device": device, "hidden": hidden, "batch_size": batch_size, "rounds": rounds,
                           "split": split, "load_avg": [list(os.getloadavg())]}
    with tempfile.TemporaryDirectory(prefix="admbench-eval-") as tmp:
        if shards is None:
            from admbench.bench.gpu import synthetic_shards

            n_city = city_scenes or int(np.ceil(scenes / 0.3)) + 8  # the synthetic split puts 30% in val
            shards = synthetic_shards(Path(tmp), n_city, workers)
            out["data"] = f"synthetic city, {n_city} scenes (seed 0), converted here"
        else:
            out["data"] = str(shards)
        shardset = ShardSet.open(shards)
        t0 = time.perf_counter()
        held = []
        for scene in shardset.iter_scenes(split):
            if len(held) == scenes:
                break
            held.append(scene)
        read_s = time.perf_counter() - t0
        if not held:
            raise AdmbenchError(f"no scenes in split {split!r}", shards)
        lengths = shard_lengths(shardset)
    out["scenes"] = len(held)
    out["read"] = {"seconds": read_s, "scenes_per_s": len(held) / max(read_s, 1e-9)}
    out["actors_per_scene"] = float(np.mean([s.num_actors for s in held]))
    results: dict[str, Any] = {}
    for spec in models:
        name, sampler = MODELS[spec]
        torch.manual_seed(0)
        model = build_model_from_dict(name, {**lengths, "hidden": hidden} if name != "cv" else lengths)
        for bs in (batch_size, 1):  # warm-up: allocator, first-call dispatch
            _timed_eval(model, held[:2], bs, sampler, device, seed)
        runs: dict[str, list[dict[str, float]]] = {"batched": [], "scene by scene": []}
        for r in range(rounds):
            order = (("batched", batch_size), ("scene by scene", 1))
            for label, bs in order if r % 2 == 0 else order[::-1]:
                runs[label].append(_timed_eval(model, held, bs, sampler, device, seed))
        row: dict[str, Any] = {}
        for label, rs in runs.items():
            wall = float(np.median([x["wall_s"] for x in rs]))
            cpu = float(np.median([x["cpu_s"] for x in rs]))
            row[label] = {"batch_size": batch_size if label == "batched" else 1, "wall_s": wall, "cpu_s": cpu,
                          "scenes_per_s": len(held) / wall, "scenes_per_cpu_s": len(held) / max(cpu, 1e-9),
                          "model_share": float(np.median([x["model_s"] / x["wall_s"] for x in rs])),
                          "minFDE": rs[0]["minFDE"],
                          "val_hours": val_scenes * wall / len(held) / 3600.0}
        row["speedup"] = float(np.median([s["wall_s"] / b["wall_s"]
                                          for b, s in zip(runs["batched"], runs["scene by scene"], strict=True)]))
        row["speedup_cpu"] = float(np.median([s["cpu_s"] / b["cpu_s"]
                                              for b, s in zip(runs["batched"], runs["scene by scene"], strict=True)]))
        results[spec] = row
    out["results"] = results
    out["val_scenes"] = val_scenes
    out["load_avg"].append(list(os.getloadavg()))
    out["machine"] = machine_description()
    return out


def report_lines(r: dict[str, Any]) -> list[str]:
    """The human-readable form: machine and load lines, one line per model and mode, the projection."""
    import json

    la = r["load_avg"]
    lines = [f"machine: {json.dumps(r['machine'])}  device: {r['device']}",
             f"load avg (1/5/15 min) before: {' '.join(f'{x:.2f}' for x in la[0])}  "
             f"after: {' '.join(f'{x:.2f}' for x in la[1])}",
             f"data: {r['data']}; {r['scenes']} {r['split']} scenes in memory "
             f"({r['actors_per_scene']:.1f} actors a scene, read at {r['read']['scenes_per_s']:.1f} scenes/s, "
             "not timed below); hidden "
             f"{r['hidden']}, K 6, focal AGENT, official metrics; {r['rounds']} interleaved rounds (medians)",
             f"{'model':>8s} {'mode':>15s} {'batch':>5s} {'wall s':>8s} {'scenes/s':>9s} {'CPU s':>8s} "
             f"{'scenes/CPU s':>12s} {'model %':>7s} {'minFDE':>8s} {'val h':>7s}"]
    for spec, row in r["results"].items():
        for label in ("batched", "scene by scene"):
            x = row[label]
            lines.append(f"{spec:>8s} {label:>15s} {x['batch_size']:>5d} {x['wall_s']:>8.2f} "
                         f"{x['scenes_per_s']:>9.2f} {x['cpu_s']:>8.2f} {x['scenes_per_cpu_s']:>12.2f} "
                         f"{100 * x['model_share']:>7.1f} {x['minFDE']:>8.3f} {x['val_hours']:>7.2f}")
        lines.append(f"{spec:>8s} batched / scene by scene: {row['speedup']:.2f}x wall clock, "
                     f"{row['speedup_cpu']:.2f}x CPU seconds")
    lines.append(f"val h: hours of one pass over {r['val_scenes']:,} scenes at the measured wall-clock rate "
                 "(scene reading excluded)")
    return lines


@click.command("eval")
@click.option("--shards", type=click.Path(path_type=Path, file_okay=False, exists=True), default=None,
              help="Converted shards (default: a synthetic city written and converted in a temporary folder).")
@click.option("--split", default="val", show_default=True)
@click.option("--scenes", default=64, show_default=True, type=click.IntRange(min=1),
              help="Scenes evaluated by each run (the same ones, held in memory).")
@click.option("--hidden", default=128, show_default=True, type=click.IntRange(min=1),
              help="Model width (128: the paper's).")
@click.option("--model", "models", multiple=True, type=click.Choice(list(MODELS)),
              help="Repeatable; default adm-5 and hivt.")
@click.option("--batch-size", default=32, show_default=True, type=click.IntRange(min=1),
              help="Scenes per forward pass of the batched runs (admbench eval's default).")
@click.option("--rounds", default=2, show_default=True, type=click.IntRange(min=1),
              help="Interleaved rounds of batched and scene-by-scene runs.")
@click.option("--device", default="cpu", show_default=True)
@click.option("--threads", type=int, default=None, help="torch threads (default: torch's).")
@click.option("--val-scenes", default=AV1_VAL_SCENES, show_default=True, type=click.IntRange(min=1),
              help="Split size the throughput is projected to.")
@click.option("--json", "as_json", is_flag=True, help="Print the JSON record instead of the table.")
def command(shards: Path | None, split: str, scenes: int, hidden: int, models: tuple[str, ...], batch_size: int,
            rounds: int, device: str, threads: int | None, val_scenes: int, as_json: bool) -> None:
    """Eval throughput (scenes/s) of batched ADM-5 and HiVT beside scene by scene, interleaved."""
    import json

    r = run_eval_bench(shards, split, scenes, hidden, models or ("adm-5", "hivt"), batch_size, rounds, device,
                       threads, val_scenes=val_scenes)
    click.echo(json.dumps(r, indent=2) if as_json else "\n".join(report_lines(r)))
