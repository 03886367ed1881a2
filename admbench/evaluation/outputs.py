"""What ``admbench eval --out`` writes: ``per_actor.parquet``, ``summary.json`` and ``summary.md``."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from admbench.core.atomic import make_dirs, write_atomic
from admbench.metrics.by_dataset import summary_definitions
from admbench.scene.spec import ARGOVERSE1

if TYPE_CHECKING:  # the writer needs only the result's attributes, not torch
    from admbench.evaluation.result import EvalResult


def _definitions(dataset: str) -> str:
    """Whose metric definitions the summary's numbers follow (AV1's sentence unchanged)."""
    return summary_definitions(dataset)


def summary_markdown(summary: Mapping[str, Any]) -> str:
    """The summary as a small Markdown report (metrics by K, then how they were produced)."""
    metrics: Mapping[str, Mapping[str, float]] = summary["metrics"]
    names = list(next(iter(metrics.values())))
    opts = summary.get("options", {})
    lines = [
        f"# Evaluation: {summary.get('model')} on {summary.get('split', '?')}",
        "",
        f"{summary['num_scenes']} scenes, {summary['num_scored']} actors scored "
        f"(agents: {opts.get('agents')}, sampler: {opts.get('sampler') or 'model default'}, "
        f"steps: {opts.get('steps') or 'default'}, noise std: {opts.get('noise_std')} m). "
        + _definitions(summary.get("dataset", ARGOVERSE1.name)),
        *([f"{summary['num_left_out']} forecast actor(s) left out of the metrics: no valid future step "
           "(a track that misses every future step, or the last observed one)."] if summary.get("num_left_out") else []),
        "",
        "| K | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for key, vals in metrics.items():
        lines.append(f"| {key[2:]} | " + " | ".join(f"{vals[n]:.4f}" for n in names) + " |")
    machine = summary.get("machine", {})
    lines += _forecast_lines(summary.get("forecasts"))
    lines += [
        "",
        f"- checkpoint: `{summary.get('checkpoint')}`",
        f"- device: {summary.get('device')} ({machine.get('cuda_device') or machine.get('cpu')})",
        f"- command: `{summary.get('command')}`",
        f"- admbench {summary.get('admbench_version')} at {summary.get('git_revision')}",
    ]
    return "\n".join(lines) + "\n"


def _forecast_lines(stats: Mapping[str, Any] | None) -> list[str]:
    """The spread and smoothness of the K forecasts (admbench.evaluation.forecast_stats), if computed."""
    if not stats:
        return []
    gt = stats.get("smooth_gt_m")
    return ["", f"Forecasts: diversity {stats['diversity_m']:.4f} m (mean pairwise distance of the K final points); "
                f"smoothness {stats['smooth_m']:.4f} m (mean norm of the second difference; ground truth "
                + ("–" if gt is None else f"{gt:.4f}") + " m)."]


def write_eval_outputs(result: EvalResult, out: Path) -> dict[str, Path]:
    """``per_actor.parquet``, ``summary.json`` and ``summary.md`` under ``out`` (each atomically)."""
    make_dirs(out)
    return {
        "parquet": write_atomic(out / "per_actor.parquet", lambda p: result.per_actor.write_parquet(p)),
        "json": write_atomic(out / "summary.json",
                             lambda p: p.write_text(json.dumps(result.summary, indent=2, default=str) + "\n")),
        "markdown": write_atomic(out / "summary.md", lambda p: p.write_text(summary_markdown(result.summary))),
    }
