"""``admbench table NAME``: the paper's tables as Markdown + CSV (+ PNG), logic in admbench.reports."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from admbench.commands.invocation import command_line
from admbench.commands.options import click_options
from admbench.commands.suggest import SuggestingGroup
from admbench.inference.options import PredictOptions


def _common(f: Callable[..., Any]) -> Callable[..., Any]:
    """Options every table takes."""
    opts = [
        click.option("--out", required=True, type=click.Path(path_type=Path), help="Directory for NAME.md/.csv/.json."),
        click.option("--shards", required=True, type=click.Path(path_type=Path), help="Shard directory."),
        click.option("--split", default="val", show_default=True),
        click_options(PredictOptions, ["max_scenes", "device", "batch_size", "seed"]),
        click.option("--paper", is_flag=True, help="Show the paper's published numbers beside ours (labelled)."),
    ]
    for opt in reversed(opts):
        f = opt(f)
    return f


def _run(name: str, out: Path, paper: bool, **kwargs: Any) -> None:
    from admbench.reports import make_table
    from admbench.reports.common import markdown

    table, paths = make_table(name, out=out, paper=paper, command=command_line(), **kwargs)
    click.echo(markdown(table, paper), nl=False)
    click.echo("wrote " + ", ".join(str(p) for p in paths.values()))


@click.group(cls=SuggestingGroup)
def table() -> None:
    """Produce the paper's tables (Markdown + CSV + PNG)."""


@table.command("inference-time")
@click.option("--stage1", required=True, help="Stage-1 checkpoint (DDPM / DDIM rows).")
@click.option("--stage2", required=True, help="Stage-2 ADM checkpoint (ADM-5 row).")
@click.option("--hivt", help="Optional HiVT checkpoint (one-pass row).")
@click.option("--ddpm-max-scenes", type=int, help="Evaluate DDPM-1000 on only this many scenes (slow on CPU).")
@click.option("--ddim-steps", default="50,30,20,5", show_default=True, help="Comma-separated DDIM step counts.")
@click.option("--timing-scenes", default=20, show_default=True, type=int, help="Scenes timed one by one.")
@click.option("--warmup", default=3, show_default=True, type=int)
@_common
def inference_time(stage1: str, stage2: str, hivt: str | None, ddpm_max_scenes: int | None, ddim_steps: str,
                   timing_scenes: int, warmup: int, out: Path, shards: Path, split: str,
                   max_scenes: int | None, device: str, batch_size: int, seed: int, paper: bool) -> None:
    """Table II: DDPM-1000, DDIM-50/30/20/5 (stage 1) and ADM-5 (stage 2): accuracy and ms per agent."""
    steps = tuple(int(s) for s in ddim_steps.split(",") if s.strip())
    _run("inference-time", out, paper, stage1=stage1, stage2=stage2, shards=shards, split=split, hivt=hivt,
         max_scenes=max_scenes, ddpm_max_scenes=ddpm_max_scenes, ddim_steps=steps,
         timing_scenes=timing_scenes, warmup=warmup, device=device, batch_size=batch_size, seed=seed)


@table.command()
@click.option("--checkpoint", "checkpoints", multiple=True, help="NAME=CHECKPOINT (repeatable).")
@click.option("--no-cv", is_flag=True, help="Leave out the constant-velocity baseline.")
@_common
def accuracy(checkpoints: tuple[str, ...], no_cv: bool, out: Path, shards: Path, split: str, max_scenes: int | None,
             device: str, batch_size: int, seed: int, paper: bool) -> None:
    """minADE, minFDE, MR, brier-minFDE (K=6) for every model given, plus constant velocity."""
    from admbench.reports.common import parse_named

    _run("accuracy", out, paper, checkpoints=parse_named(checkpoints), shards=shards, split=split,
         include_cv=not no_cv, max_scenes=max_scenes, device=device, batch_size=batch_size, seed=seed)


@table.command()
@click.option("--stage1", required=True, help="Stage-1 checkpoint: no estimator, DDIM from i.i.d. noise.")
@click.option("--mlp", help="Stage-2 checkpoint of adm-mlp (MLP estimator).")
@click.option("--adm", help="Stage-2 checkpoint of adm (ADM estimator).")
@click.option("--ks", default="6,20,40", show_default=True, help="K values for the no-estimator rows.")
@click.option("--ddim-steps", default=30, show_default=True, type=int)
@_common
def ablation(stage1: str, mlp: str | None, adm: str | None, ks: str, ddim_steps: int, out: Path, shards: Path,
             split: str, max_scenes: int | None, device: str, batch_size: int, seed: int, paper: bool) -> None:
    """Table III: no estimator (K=6/20/40), MLP estimator, ADM estimator, with parameter counts."""
    _run("ablation", out, paper, stage1=stage1, mlp=mlp, adm=adm, shards=shards, split=split,
         ks=tuple(int(k) for k in ks.split(",") if k.strip()), ddim_steps=ddim_steps, max_scenes=max_scenes,
         device=device, batch_size=batch_size, seed=seed)


@table.command()
@click.option("--checkpoint", "checkpoints", multiple=True, required=True, help="NAME=CHECKPOINT (repeatable).")
@click.option("--maps", required=True, type=click.Path(path_type=Path),
              help="map_files (Argoverse 1) or the raw root the AV2 shards came from (noisy scenes are re-framed).")
@click.option("--stds", default="0,0.2,0.4,0.6,0.8,1.0", show_default=True, help="Noise std values (m).")
@_common
def robustness(checkpoints: tuple[str, ...], maps: Path, stds: str, out: Path, shards: Path, split: str,
               max_scenes: int | None, device: str, batch_size: int, seed: int, paper: bool) -> None:
    """Gaussian observation noise std 0..1 m per model: Markdown, CSV and a PNG line plot."""
    from admbench.reports.common import parse_named

    _run("robustness", out, paper, checkpoints=parse_named(checkpoints), shards=shards, maps=maps, split=split,
         stds=tuple(float(s) for s in stds.split(",") if s.strip()), max_scenes=max_scenes, device=device,
         batch_size=batch_size, seed=seed)


def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(s) for s in text.split(",") if s.strip())


@table.command("fast-samplers")
@click.option("--stage1", required=True, help="Stage-1 diffusion checkpoint: every sampler's denoiser.")
@click.option("--stage2", help="Stage-2 ADM checkpoint of the same stage 1 (ADM-5 row).")
@click.option("--hivt", help="HiVT checkpoint: the Gaussian prior's moments (and a one-pass row).")
@click.option("--student", help="adm-student checkpoint distilled from --stage1 (one-step row).")
@click.option("--nfes", default="1,2,5,10", show_default=True, help="Comma-separated denoiser-call counts.")
@click.option("--seeds", default="2022", show_default=True, help="Comma-separated sampling seeds (seed spread).")
@click.option("--noise-scale", type=float, help="Injected-noise scale of every stochastic step (default: the model's).")
@click.option("--no-ddpm", is_flag=True, help="Leave out the DDPM-1000 reference (1000 calls per scene).")
@click.option("--timing-scenes", default=20, show_default=True, type=int, help="Scenes timed one by one.")
@click.option("--warmup", default=3, show_default=True, type=int)
@_common
def fast_samplers(stage1: str, stage2: str | None, hivt: str | None, student: str | None, nfes: str, seeds: str,
                  noise_scale: float | None, no_ddpm: bool, timing_scenes: int, warmup: int, out: Path,
                  shards: Path, split: str, max_scenes: int | None, device: str, batch_size: int, seed: int,
                  paper: bool) -> None:
    """DDPM-1000, DDIM (uniform, trailing), DPM-Solver++(2M), ADM, estimator-free priors and the one-step
    student on one stage-1 denoiser: accuracy, latency and the Pareto front (Markdown, CSV, PNG)."""
    _run("fast-samplers", out, paper, stage1=stage1, stage2=stage2, hivt=hivt, student=student, shards=shards,
         split=split, max_scenes=max_scenes, nfes=_ints(nfes), seeds=_ints(seeds) or (seed,),
         noise_scale=noise_scale, with_ddpm=not no_ddpm, timing_scenes=timing_scenes, warmup=warmup,
         device=device, batch_size=batch_size, seed=seed)
