"""``admbench models``: the zoo's names, what each is, its stages and parameter counts by component;
``admbench models import-hivt``: HiVT's own checkpoints as admbench ``hivt`` checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import click


@click.group("models", invoke_without_command=True)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a table.")
@click.option("--config", "show_config", is_flag=True, help="Also print each model's default config.")
@click.pass_context
def models(ctx: click.Context, as_json: bool, show_config: bool) -> None:
    """List the model zoo with parameter counts per component at the default (paper) config."""
    if ctx.invoked_subcommand is not None:
        return
    from dataclasses import asdict

    from admbench.models.zoo import MODEL_NAMES, ZOO, build_model, count_parameters

    rows = {}
    for name in MODEL_NAMES:
        model = build_model(name)
        rows[name] = {"description": ZOO[name].description, "stages": list(model.stages),
                      "parameters": count_parameters(model)}
        if show_config:
            rows[name]["config"] = asdict(model.config)
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    for name, row in rows.items():
        params = row["parameters"]
        parts = ", ".join(f"{k} {v:,}" for k, v in params.items() if k != "total")
        stages = ",".join(map(str, row["stages"])) or "-"
        click.echo(f"{name:8s} {params['total']:>10,} params  stages {stages:4s} {row['description']}")
        if parts:
            click.echo(f"{'':8s} {parts}")
        if show_config:
            click.echo(f"{'':8s} config {json.dumps(row['config'])}")


@models.command("import-hivt")
@click.argument("checkpoint", type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(path_type=Path), required=True, help="admbench checkpoint to write (X.pt).")
def import_hivt(checkpoint: Path, out: Path) -> None:
    """Convert HiVT's checkpoint (its Lightning .ckpt, or a bare state_dict) into an admbench 'hivt'
    checkpoint: the same weights in admbench's HiVT-style model (read with weights_only=True)."""
    from admbench.models.hivt_import import import_hivt as run_import
    from admbench.models.zoo import count_parameters

    path, model = run_import(checkpoint, out)
    c = model.config
    click.echo(f"wrote {path}: hivt, hidden {c.hidden}, {c.num_heads} heads, {c.num_modes} modes, "
               f"{c.num_history}/{c.num_future} steps, {count_parameters(model)['total']:,} parameters")
