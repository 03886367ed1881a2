"""``admbench bench gpu``: the paper-scale check of one accelerator, in one command.

Four measurements, each on the same device in the same process, with the device name and versions:

1. **latency at batch 1** (the paper's Table II protocol, adm-paper.md reading 14: one scene's AGENT,
   K = 6, encoder included): ADM-5, DDIM-5/20/50, DDPM-1000 on the paper-size ADM, and HiVT-128 —
   the paper's figures (ms on its GPU) are printed beside ours;
2. **training throughput**: scenes/s of ADM stage 1 at batch 32, fp32 and bf16 autocast;
3. **evaluation throughput**: scenes/s of batched ADM-5 and HiVT over ``--eval-scenes`` val scenes
   (``--eval-batch`` scenes per forward pass) beside scene-by-scene ADM-5 on a subset of them;
4. **peak device memory** of each part (``torch.cuda.max_memory_allocated``; on CPU: the process's
   peak RSS, which includes everything the process ever held).

Weights are untrained: a forward pass costs the same whatever their values. Without ``--shards`` a
synthetic city of ``--scenes`` scenes is written and converted (Parquet only) into a temporary
folder first. Defaults fit well inside 10 minutes on one H100-class GPU; ``--hidden``, the repeats and
the scene counts shrink it for a CPU (the test runs it that way).
"""

from __future__ import annotations

import contextlib
import json
import platform
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click
import numpy as np

# The paper's Table II (ms, one agent, K = 6, their GPU; adm-paper.md s.7) and the released HiVT-128 log.
PAPER_MS: dict[str, float] = {"adm-5": 136.7, "ddim-5": 136.0, "ddim-20": 322.8, "ddim-50": 671.8,
                              "ddpm-1000": 11578.9, "hivt": 51.3}
SAMPLERS = ("adm-5", "ddim-5", "ddim-20", "ddim-50", "ddpm-1000")


def device_info(device: str) -> dict[str, Any]:
    """Device name and the versions that decide its speed."""
    import torch

    info: dict[str, Any] = {"device": device, "torch": torch.__version__, "python": platform.python_version(),
                            "cpu": platform.processor() or platform.machine(), "threads": torch.get_num_threads()}
    if device.startswith("cuda"):
        idx = torch.device(device).index or 0
        props = torch.cuda.get_device_properties(idx)
        info.update(name=torch.cuda.get_device_name(idx), cuda=torch.version.cuda,
                    cudnn=torch.backends.cudnn.version(), memory_gb=round(props.total_memory / 2**30, 1),
                    bf16_supported=torch.cuda.is_bf16_supported())
    else:
        info["name"] = info["cpu"]
    return info


@contextlib.contextmanager
def peak_memory(device: str, into: dict[str, Any]) -> Iterator[None]:
    """Record the peak memory of the block in ``into["peak_mem_mb"]`` (see the module docstring)."""
    import resource

    import torch

    cuda = device.startswith("cuda")
    if cuda:
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    try:
        yield
    finally:
        if cuda:
            torch.cuda.synchronize()
            into["peak_mem_mb"] = round(torch.cuda.max_memory_allocated() / 2**20, 1)
            into["peak_mem_kind"] = "cuda max_memory_allocated"
        else:
            into["peak_mem_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
            into["peak_mem_kind"] = "process peak RSS"


def synthetic_shards(folder: Path, scenes: int, workers: int) -> Path:
    """A synthetic city of ``scenes`` scenes converted to Parquet shards under ``folder``."""
    from admbench.convert.convert import ConvertOptions, convert
    from admbench.datasets.synth import write_synthetic_root

    root, shards = folder / "city", folder / "shards"
    write_synthetic_root(root, scenes, seed=0, split_fractions=(0.6, 0.3, 0.1), workers=workers)
    opts = ConvertOptions(splits=("train", "val"), workers=workers, formats=("parquet",), mcap_viz=False,
                          progress=False)
    convert([root], root / "map_files", shards, opts)
    return shards


def latency(shards: Path, device: str, hidden: int, samplers: tuple[str, ...], repeats: int, slow_repeats: int,
            warmup: int) -> dict[str, Any]:
    """Batch-1 latency of each sampler on the paper-size ADM, and of HiVT (one val scene of median size)."""
    import torch

    from admbench.bench.inference import run_inference_bench
    from admbench.data.batch import collate
    from admbench.inference.forecast import sample
    from admbench.inference.options import SamplerOptions
    from admbench.inference.timing import time_calls
    from admbench.models.zoo import build_model

    part: dict[str, Any] = {}
    with peak_memory(device, part):
        adm = run_inference_bench(hidden=hidden, samplers=samplers, repeats=repeats, slow_repeats=slow_repeats,
                                  warmup=warmup, shards=shards, split="val", device=device)
    rows = {spec: {**r, "paper_ms": PAPER_MS.get(spec)} for spec, r in adm["results"].items()}
    from admbench.bench.inference import _scene

    scene = _scene(shards, "val", 33, 450, 0)
    batch = collate([scene]).to(device)
    hivt = build_model("hivt", {"hidden": hidden}).to(device).eval()
    sampling = SamplerOptions(k=6)

    def call(_i: int) -> None:
        with torch.inference_mode():
            sample(hivt, batch, None, sampling, None)

    hv: dict[str, Any] = {}
    with peak_memory(device, hv):
        ms = time_calls(call, repeats, torch.device(device), warmup=warmup)
    rows["hivt"] = {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)), "min_ms": float(ms.min()),
                    "steps": 1, "repeats": int(ms.size), "paper_ms": PAPER_MS["hivt"]}
    return {"scene": adm["scene"], "rows": rows, "peak_mem_mb": max(part["peak_mem_mb"], hv["peak_mem_mb"]),
            "peak_mem_kind": part["peak_mem_kind"]}


def training(shards: Path, device: str, hidden: int, batch_size: int, steps: int, warmup: int) -> dict[str, Any]:
    """Scenes/s of ADM stage 1 at ``batch_size``, fp32 and bf16 autocast (the same steps otherwise)."""
    from admbench.bench.train import measure

    rows = {}
    for precision in ("fp32", "bf16"):
        part: dict[str, Any] = {}
        with peak_memory(device, part):
            r = measure(shards, "adm", hidden, stage=1, steps=steps, warmup=warmup, batch_size=batch_size,
                        device=device, bf16=precision == "bf16")
        rows[precision] = {"scenes_per_s": r["scenes_per_s"], "ms_per_step": r["ms_per_step"],
                           "data_share": r["data_share"], "steps": steps, "batch_size": batch_size, **part}
    return rows


def evaluation(shards: Path, device: str, hidden: int, scenes: int, batch_size: int, single: int) -> dict[str, Any]:
    """Batched eval throughput (ADM-5, HiVT) over ``scenes`` val scenes; ADM-5 one scene at a time on ``single``."""
    from admbench.evaluation.evaluate import evaluate
    from admbench.inference.options import PredictOptions
    from admbench.models.zoo import build_model
    from admbench.shards.shardset import ShardSet

    rows: dict[str, Any] = {}
    runs = (("adm-5 batched", "adm", batch_size, scenes), ("hivt batched", "hivt", batch_size, scenes),
            ("adm-5 scene by scene", "adm", 1, single))
    for label, name, bs, n in runs:
        model = build_model(name, {"hidden": hidden})
        opts = PredictOptions(device=device, batch_size=bs, max_scenes=n, seed=2022)
        part: dict[str, Any] = {}
        t0, c0 = time.perf_counter(), time.process_time()
        with peak_memory(device, part):  # the scenes stream from the shards (never all in memory)
            res = evaluate(model, ShardSet.open(shards).iter_scenes("val"), opts, ks=(6,))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        done = res.summary["num_scenes"]
        # CPU seconds of this process beside the wall clock: on a shared CPU the wall clock measures the
        # share of the cores the run got; scenes per CPU second do not depend on it
        rows[label] = {"scenes": done, "batch_size": bs, "seconds": wall, "scenes_per_s": done / wall,
                       "cpu_seconds": cpu, "scenes_per_cpu_s": done / max(cpu, 1e-9),
                       "model_seconds": res.summary["predict_seconds"], **part}
    rows["batched / scene by scene"] = rows["adm-5 batched"]["scenes_per_s"] / rows["adm-5 scene by scene"]["scenes_per_s"]
    rows["batched / scene by scene, per CPU second"] = (rows["adm-5 batched"]["scenes_per_cpu_s"]
                                                       / rows["adm-5 scene by scene"]["scenes_per_cpu_s"])
    return rows


def run_gpu_bench(device: str = "auto", shards: Path | None = None, scenes: int = 2048, hidden: int = 128,
                  samplers: tuple[str, ...] = SAMPLERS, repeats: int = 20, slow_repeats: int = 3, warmup: int = 3,
                  train_steps: int = 20, train_batch: int = 32, eval_scenes: int = 640, eval_batch: int = 64,
                  single_scenes: int = 64, workers: int = 4) -> dict[str, Any]:
    """Every part of the module docstring; returns one JSON-able dict."""
    import torch

    from admbench.core.device import resolve_device

    device = resolve_device(device)
    torch.manual_seed(0)
    t0 = time.perf_counter()
    out: dict[str, Any] = {"info": device_info(device), "hidden": hidden}
    with tempfile.TemporaryDirectory(prefix="admbench-gpu-") as tmp:
        if shards is None:
            shards = synthetic_shards(Path(tmp), scenes, workers)
            out["data"] = f"synthetic city, {scenes} scenes (seed 0), converted here"
        else:
            out["data"] = str(shards)
        out["latency"] = latency(shards, device, hidden, samplers, repeats, slow_repeats, warmup)
        out["training"] = training(shards, device, hidden, train_batch, train_steps, warmup=2)
        out["evaluation"] = evaluation(shards, device, hidden, eval_scenes, eval_batch, single_scenes)
    out["seconds"] = time.perf_counter() - t0
    return out


def markdown(r: dict[str, Any]) -> str:
    """The result as Markdown tables (what docs/scale.md quotes)."""
    i = r["info"]
    lines = [f"device: {i['name']} ({i['device']}); torch {i['torch']}"
             + (f", CUDA {i['cuda']}, cuDNN {i['cudnn']}" if "cuda" in i else "") + f"; hidden {r['hidden']}; "
             f"data: {r['data']}; {r['seconds']:.0f} s in all", "",
             "| batch-1 latency (AGENT, K=6) | median ms | p90 ms | min ms | paper ms (their GPU) |", "|---|---|---|---|---|"]
    for spec, row in r["latency"]["rows"].items():
        paper = "" if row["paper_ms"] is None else f"{row['paper_ms']:,.1f}"
        lines.append(f"| {spec} | {row['median_ms']:,.1f} | {row['p90_ms']:,.1f} | {row['min_ms']:,.1f} | {paper} |")
    lines += ["", f"latency peak memory: {r['latency']['peak_mem_mb']:,.0f} MB ({r['latency']['peak_mem_kind']})", "",
              "| training, ADM stage 1 | batch | scenes/s | ms/step | data share | peak MB |", "|---|---|---|---|---|---|"]
    for prec, row in r["training"].items():
        lines.append(f"| {prec} | {row['batch_size']} | {row['scenes_per_s']:.1f} | {row['ms_per_step']:.1f} | "
                     f"{row['data_share']:.1%} | {row['peak_mem_mb']:,.0f} |")
    lines += ["", "| evaluation (val, official metrics) | scenes | batch | scenes/s | scenes per CPU s | peak MB |",
              "|---|---|---|---|---|---|"]
    ev = r["evaluation"]
    for label, row in ev.items():
        if isinstance(row, dict):
            lines.append(f"| {label} | {row['scenes']} | {row['batch_size']} | {row['scenes_per_s']:.2f} | "
                         f"{row['scenes_per_cpu_s']:.2f} | {row['peak_mem_mb']:,.0f} |")
    lines.append(f"\nbatched ADM-5 is {ev['batched / scene by scene']:.1f}x scene by scene "
                 f"({ev['batched / scene by scene, per CPU second']:.1f}x per CPU second)")
    return "\n".join(lines) + "\n"


@click.command("gpu")
@click.option("--device", default="auto", show_default=True, help="auto, cuda[:N] or cpu.")
@click.option("--shards", type=click.Path(path_type=Path, file_okay=False, exists=True),
              help="Converted shards with train and val (default: a synthetic city written to a temp folder).")
@click.option("--scenes", default=2048, show_default=True, type=click.IntRange(min=16),
              help="Scenes of the synthetic city (without --shards).")
@click.option("--hidden", default=128, show_default=True, type=click.IntRange(min=8),
              help="Encoder/denoiser width (the paper: 128).")
@click.option("--sampler", "samplers", multiple=True, help=f"Sampler spec (repeatable); default {' '.join(SAMPLERS)}.")
@click.option("--repeats", default=20, show_default=True, type=click.IntRange(min=1), help="Timed batch-1 calls.")
@click.option("--slow-repeats", default=3, show_default=True, type=click.IntRange(min=1),
              help="Timed calls of samplers over 100 steps (DDPM-1000).")
@click.option("--warmup", default=3, show_default=True, type=click.IntRange(min=0), help="Untimed calls first.")
@click.option("--train-steps", default=20, show_default=True, type=click.IntRange(min=1), help="Timed training steps.")
@click.option("--train-batch", default=32, show_default=True, type=click.IntRange(min=1), help="Training batch.")
@click.option("--eval-scenes", default=640, show_default=True, type=click.IntRange(min=1),
              help="Val scenes of the batched evaluation runs.")
@click.option("--eval-batch", default=64, show_default=True, type=click.IntRange(min=1), help="Scenes per eval batch.")
@click.option("--single-scenes", default=64, show_default=True, type=click.IntRange(min=1),
              help="Val scenes of the scene-by-scene ADM-5 run.")
@click.option("--workers", default=4, show_default=True, type=click.IntRange(min=1),
              help="Processes writing/converting the synthetic city.")
@click.option("--out", type=click.Path(path_type=Path, dir_okay=False), help="Also write the JSON here.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of Markdown.")
def command(device: str, shards: Path | None, scenes: int, hidden: int, samplers: tuple[str, ...], repeats: int,
            slow_repeats: int, warmup: int, train_steps: int, train_batch: int, eval_scenes: int, eval_batch: int,
            single_scenes: int, workers: int, out: Path | None, as_json: bool) -> None:
    """Paper-size latency (Table II), training and eval throughput, peak memory of one GPU."""
    r = run_gpu_bench(device, shards, scenes, hidden, samplers or SAMPLERS, repeats, slow_repeats, warmup,
                      train_steps, train_batch, eval_scenes, eval_batch, single_scenes, workers)
    if out is not None:
        from admbench.core.atomic import write_text_atomic

        write_text_atomic(out, json.dumps(r, indent=2) + "\n")
    click.echo(json.dumps(r, indent=2) if as_json else markdown(r))
