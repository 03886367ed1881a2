"""``admbench models``: the zoo's names, what each is, its stages and parameter counts by component."""

from __future__ import annotations

import json

import click


@click.command("models")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of a table.")
@click.option("--config", "show_config", is_flag=True, help="Also print each model's default config.")
def models(as_json: bool, show_config: bool) -> None:
    """List the model zoo with parameter counts per component at the default (paper) config."""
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
