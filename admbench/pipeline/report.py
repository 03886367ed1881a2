"""``report.md`` of a pipeline run: what ran, how long each step took, on which machine, with which
settings, the four tables, the submission's validation and the rendered scenes, all linked."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from admbench.core.atomic import write_atomic
from admbench.core.paths import shown_command, shown_path
from admbench.datasets.registry import get_dataset
from admbench.pipeline.budget import Plan
from admbench.pipeline.profiles import Profile
from admbench.reports import TABLES
from admbench.submission.formats import for_dataset


def headline(tables: Path) -> dict[str, Any]:
    """ADM's and constant velocity's val minFDE from the accuracy table (and their ratio)."""
    path = tables / "accuracy.json"
    if not path.is_file():
        return {}
    rows = {r["method"]: r for r in json.loads(path.read_text())["rows"]}
    adm, cv = rows.get("ADM"), rows.get("constant velocity")
    if adm is None or cv is None:
        return {}
    return {"adm_minFDE": adm["minFDE"], "cv_minFDE": cv["minFDE"], "adm_minADE": adm["minADE"],
            "cv_minADE": cv["minADE"], "ratio": adm["minFDE"] / cv["minFDE"] if cv["minFDE"] else None,
            "hivt_minFDE": rows.get("HiVT", {}).get("minFDE"), "mlp_minFDE": rows.get("ADM-MLP", {}).get("minFDE")}


def _shown_detail(value: Any) -> Any:
    return shown_path(value) if isinstance(value, str) and os.path.isabs(value) else value


def _demote(markdown: str, levels: int = 2) -> str:
    """A table's own Markdown with its headings pushed down, to sit under a report section."""
    return "\n".join("#" * levels + line if line.startswith("#") else line for line in markdown.splitlines())


def _fmt_s(seconds: float) -> str:
    return f"{seconds:.1f} s" if seconds < 120 else f"{seconds / 60:.1f} min"


def _threads(n: Any) -> str:
    return f"{n} torch thread{'' if n == 1 else 's'}"


def title_line(profile: Profile) -> str:
    """The report's first line; a smoke test's says so, and that its numbers are not results."""
    title = f"# admbench pipeline report: {profile.name}"
    if profile.smoke:
        title += " (SMOKE TEST: it checks that every step runs; its numbers are not results)"
    return title


def write_report(*, out: Path, work: Path, profile: Profile, plan: Plan, steps: Sequence[Any], total_s: float,
                 command: str, invocation_s: float | None = None, device: str, root: Path, maps: Path, shards: Path, submission: Any,
                 renders: Sequence[Path], head: dict[str, Any]) -> Path:
    from admbench.core.provenance import machine_description, provenance

    machine = machine_description()
    prov = provenance()
    dataset = get_dataset(profile.dataset)
    same = work.resolve() == out.resolve()
    reused = [r for r in steps if getattr(r, "status", "") == "reused"]
    took = f"; this run took **{_fmt_s(total_s)}** of wall clock"
    if reused and invocation_s is not None:
        took += (f" ({len(reused)} of its {len(steps)} steps reused from an earlier call, counted with the time "
                 f"they took then; this call took {_fmt_s(invocation_s)})")
    lines = [
        title_line(profile),
        "",
        f"- command: `{shown_command(command)}`",
        "- paths below are relative to the directory the command ran in; links to the report's folder",
        f"- machine: {machine.get('cpu')}, {machine.get('cores')} cores, {_threads(machine.get('torch_threads'))}, "
        f"device {device}{' (' + str(machine['cuda_device']) + ')' if machine.get('cuda_device') else ''}, "
        f"python {machine.get('python')}, torch {machine.get('torch')}",
        f"- admbench {prov['admbench_version']} at {prov['git_revision']}; finished "
        f"{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}",
        f"- data: `{shown_path(root)}` (maps `{shown_path(maps)}`), shards `{shown_path(shards)}`"
        + ("" if same else " (in the work directory, not committed)"),
        (f"- pinned epochs (machine-independent), predicted {_fmt_s(plan.budget_s)}"
         if plan.mode == "pinned" else f"- budget {_fmt_s(plan.budget_s)}")
        + took,
        "",
    ]
    if head:
        verdict = "better" if head["adm_minFDE"] < head["cv_minFDE"] else "NOT better"
        lines += [
            "## Headline",
            "",
            f"ADM minFDE (K=6, val{'' if dataset.reference_metrics else ', ' + profile.dataset + ' definitions'}) "
            f"**{head['adm_minFDE']:.3f} m** vs constant velocity "
            f"**{head['cv_minFDE']:.3f} m** (ratio {head['ratio']:.2f}: ADM is {verdict}); "
            f"HiVT {head['hivt_minFDE']:.3f} m, ADM-MLP {head['mlp_minFDE']:.3f} m.",
            "",
        ]
    lines += ["## Steps (wall clock)", "", "| step | status | time | details |", "|---|---|---|---|"]
    for rec in steps:
        detail = ", ".join(f"{k}={_shown_detail(v)}" for k, v in rec.detail.items() if k not in ("rows", "files", "problems"))
        lines.append(f"| {rec.name} | {rec.status} | {_fmt_s(rec.seconds)} | {detail} |")
    c = plan.costs
    lines += [
        "",
        "## Training plan" if plan.mode == "pinned" else "## Budget plan",
        "",
        f"Calibrated on this machine before training ({_fmt_s(c.seconds)}): seconds per optimiser step "
        + ", ".join(f"{k} {v:.3f}" for k, v in c.step_s.items())
        + f" (batch {profile.batch_size}); inference per val scene: encoder {1e3 * c.enc_s:.1f} ms + "
        f"{1e3 * c.den_s:.2f} ms per denoiser call (batched), {1e3 * c.enc1_s:.1f} + {1e3 * c.den1_s:.2f} ms at "
        f"batch 1; re-framing a noisy scene {1e3 * c.reframe_s:.1f} ms.",
        "",
        (f"Epochs pinned by the profile (not fitted to this machine); predicted from the calibration: tables "
         f"{_fmt_s(plan.eval_predicted_s)} on {plan.eval_scenes} val scenes, training as below "
         f"({plan.steps_per_epoch} steps per epoch):" if plan.mode == "pinned" else
         f"Time left when planning: {_fmt_s(plan.left_s)}; tables predicted {_fmt_s(plan.eval_predicted_s)} on "
         f"{plan.eval_scenes} val scenes; training got the rest ({plan.steps_per_epoch} steps per epoch):"),
        "",
        "| run | epochs | step cap | steps | predicted |",
        "|---|---|---|---|---|",
    ]
    for key, tp in plan.train.items():
        lines.append(f"| {key} | {tp.epochs} | {tp.max_steps if tp.max_steps is not None else '–'} | {tp.steps} | "
                     f"{_fmt_s(tp.predicted_s)} |")
    lines += [*(f"- {n}" for n in plan.notes), ""]
    lines += [
        "## Settings",
        "",
        "Fixed before the run, not tuned on this run's val split; the tables use each run's *last* checkpoint, "
        "not the best on val (training validation is off). AdamW, cosine schedule and weight decay as in the "
        "paper/HiVT code; the learning rate is 10x the paper's for these short schedules (chosen once on "
        "synthetic data, see `admbench/pipeline/profiles.py`).",
        "",
        f"- ADM / ADM-MLP model config overrides (zoo `config_from_dict`): `{json.dumps(profile.adm_config)}`; "
        "ADM-MLP adds `estimator = mlp` and starts stage 2 from ADM's stage-1 weights",
        f"- HiVT model config overrides: `{json.dumps(profile.hivt_config)}`",
        f"- training: batch {profile.batch_size}, lr {profile.lr}"
        + (f" (ADM stage 1: {profile.stage1_lr})" if profile.stage1_lr is not None else "")
        + f", seed {profile.seed}, device {device}",
        f"- tables: {plan.eval_scenes} val scenes, K=6 (ablation K={list(profile.ablation_ks)}), DDIM steps "
        f"{list(profile.ddim_steps)}, DDPM-1000 on {profile.ddpm_scenes} scene(s), {profile.timing_scenes} scenes "
        f"timed one by one, noise std {list(profile.robustness_stds)} m",
        f"- fast-samplers: the first {min(plan.eval_scenes, profile.fast_scenes)} val scenes for every row "
        f"(DDPM-1000 included), NFE {list(profile.fast_nfes)}, sampling seeds {list(profile.fast_seeds)}; the one-step "
        f"student distilled from ADM's stage 1 for {profile.distill_epochs} epoch(s)"
        + (f" (at most {profile.distill_max_steps} steps)" if profile.distill_max_steps else ""),
                f"- resolved configs of every run: `{shown_path(work / 'runs')}/*/config.json`",
        "",
        "## Tables",
        "",
    ]
    for name in TABLES:  # the registry's order: accuracy first, as the paper reads
        md = out / "tables" / f"{name}.md"
        if not md.is_file():
            continue
        links = [f"[{name}.md](tables/{name}.md)", f"[csv](tables/{name}.csv)"]
        if (out / "tables" / f"{name}.png").is_file():
            links.append(f"[png](tables/{name}.png)")
        lines += [f"### {name} ({', '.join(links)})", "", _demote(md.read_text().split("\n## How this was made")[0],
                                                                      2), ""]
        if name in ("robustness", "fast-samplers") and (out / "tables" / f"{name}.png").is_file():
            lines += [f"![{name}](tables/{name}.png)", ""]
    if (out / "tables" / "learning-curves.png").is_file():
        lines += ["## Learning curves", "",
                  "Each run's training loss per epoch (its `metrics-stage{k}.jsonl`): a curve still falling at its "
                  "last epoch says more epochs would help.", "",
                  "![learning curves](tables/learning-curves.png)", ""]
    d = submission.detail
    lines += [
        "## Submission (test split)",
        "",
        f"`{shown_path(d['file'])}`{'' if same else ' (work directory, not committed)'}: {d['sequences']} sequences, "
        f"{d['bytes']:,} bytes, validation: **{'valid' if d['valid'] else 'INVALID'}**"
        + ("" if d["valid"] else " — " + "; ".join(d["problems"])),
        for_dataset(profile.dataset).checks,
        "",
        "## Rendered val scenes (ADM, K=6)",
        "",
    ]
    for r in renders:
        if r.suffix == ".png" and same:
            lines += [f"![{r.stem}]({shown_path(r, out)})", ""]
        else:
            lines += [f"- `{shown_path(r)}`" + ("" if same else " (work directory: images of real scenes are not committed)"), ""]
    path = out / "report.md"
    write_atomic(path, lambda p: p.write_text("\n".join(lines).rstrip() + "\n"))
    return path
