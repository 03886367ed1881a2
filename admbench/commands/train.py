"""``admbench train``: stage 1 / stage 2 (or a one-stage baseline); logic in :mod:`admbench.training`.

Settings come from, in increasing precedence: :class:`~admbench.training.TrainConfig` defaults
(or, with ``--resume``, the checkpoint's stored settings), the ``[train]`` table of ``--config``,
and the flags given on the command line.  Works unchanged under ``torchrun -m admbench train``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from admbench.commands.options import click_options, flags_for_options
from admbench.training.config import TrainConfig


@click.command("train")
@click.option("--stage", type=click.Choice(["1", "2", "distill"]), default="1", show_default=True,
              help="1: encoder + denoiser (or a one-stage model); 2: estimator + heads, denoiser frozen; "
                   "distill: the one-step adm-student from the diffusion stage-1 checkpoint --from.")
@click.option("--shards", type=click.Path(path_type=Path), required=True, help="Shard directory (manifest.json).")
@click.option("--out", type=click.Path(path_type=Path),
              help="Run directory RUN (stage 2: defaults to the folder of --from).")
@click.option("--from", "init_from", type=click.Path(path_type=Path), help="Stage 2: the stage-1 checkpoint.")
@click.option("--init-encoder-from", "init_encoder_from", type=click.Path(path_type=Path),
              help="Stage 1: start the HiVT encoder from this checkpoint's (e.g. one written by "
                   "`admbench models import-hivt`); its encoder sizes are used.")
@click.option("--model", help="Zoo model (stage 1 default: adm; stage 2: the checkpoint's). See `admbench models`.")
@click.option("--config", "config_file", type=click.Path(path_type=Path),
              help="TOML file with [model] (zoo config keys) and [train] (TrainConfig fields).")
@click.option("--profile", "profile_name", type=click.Choice(["paper"]),
              help="paper: the paper's model size (HiVT-128 encoder) and schedule (64 epochs, batch 32, AdamW "
                   "5e-4, wd 1e-4, cosine); --config and flags still override it.")
@click.option("--resume", is_flag=True, help="Continue from RUN/stage{k}.pt if present.")
@click_options(TrainConfig, ["epochs", "batch_size", "lr", "weight_decay", "lr_schedule", "device", "max_steps", "seed",
                             "train_split", "val_split", "val_scenes", "checkpoint_every", "bf16", "num_threads",
                             "progress", "logger"], layered=True)
def train(stage: str, shards: Path, out: Path | None, init_from: Path | None, init_encoder_from: Path | None,
          model: str | None,
          config_file: Path | None, profile_name: str | None, **flags: Any) -> None:
    """Train a zoo model; checkpoints, config.json and metrics-stage{k}.{jsonl,csv} go to RUN
    (with --logger tensorboard, TensorBoard events to RUN/tb/stage{k}/)."""
    from admbench.training import read_config_file
    from admbench.training import train as run_training

    resume = flags.pop("resume")
    model_cfg: dict[str, Any] = {}
    overrides: dict[str, Any] = {}
    if profile_name is not None:
        from admbench.pipeline.profiles import paper_train_settings

        model_cfg, overrides = paper_train_settings(model or "adm")
        if stage != "1":  # stage 2 and distill take the checkpoint's model; only the schedule applies
            model_cfg = {}
    if config_file is not None:
        file_model, file_train = read_config_file(config_file)
        model_cfg, overrides = {**model_cfg, **file_model}, {**overrides, **file_train}
    given = {k: v for k, v in flags.items() if v is not None}
    if "val_split" in given and given["val_split"].lower() in ("none", ""):
        given["val_split"] = None
    overrides.update(given)
    argv = ["admbench", *sys.argv[1:]]
    with flags_for_options():
        if stage == "distill":
            from admbench.training.distill import distill

            if init_encoder_from is not None:
                raise click.UsageError("--init-encoder-from applies to --stage 1")
            if model not in (None, "adm-student"):
                raise click.UsageError("--stage distill trains the adm-student model; drop --model")
            result = distill(shards, out, init_from, model_config=model_cfg or None, config=overrides,
                             resume=resume, argv=argv)
        else:
            result = run_training(shards, out, stage=int(stage), model=model, model_config=model_cfg or None,
                                  init_from=init_from, init_encoder_from=init_encoder_from, config=overrides,
                                  resume=resume, argv=argv)
    if result.checkpoint is None:  # ranks other than 0 stay quiet
        return
    last = result.epochs[-1] if result.epochs else {}
    shown = ", ".join(f"{k} {last[k]:.4f}" for k in ("loss", "val_minADE", "val_minFDE", "val_MR") if k in last)
    shown_stage = "distill" if stage == "distill" else stage
    click.echo(f"stage {shown_stage}: step {result.step}, {result.epoch} epoch(s) done"
               f"{' (stopped at --max-steps)' if result.stopped_early else ''}{'; ' + shown if shown else ''}")
    click.echo(f"wrote {result.checkpoint}" + (f" and {result.best_checkpoint}" if result.best_checkpoint else ""))
