"""The end-to-end run shared by ``admbench demo`` and ``admbench reproduce``.

(synthetic city) -> convert train/val/test -> calibrate and plan the budget -> ADM stage 1 -> ADM
stage 2 -> ADM-MLP stage 2 (same stage-1 denoiser) -> HiVT -> the one-step student distilled from ADM's
stage 1 -> the five tables (fast-samplers last) -> a validated
test-split submission -> rendered val scenes -> ``report.md``.

Every step calls the library of the piece it runs (converter, training loop, table builders,
submission writer, renderer) and is timed. A step writes a marker ``<work>/.pipeline/<step>.json``
(its wall-clock seconds and details) only when it finished, so running the same command again skips
finished steps whose outputs are all there (``resume``) and redoes the rest; the budget plan is
stored too, so a resumed run trains exactly the run it started (the training loop resumes
mid-run from its own checkpoints).

Two directories: ``work`` holds everything (data, shards, checkpoints, full tables, the submission,
renders); ``out`` gets ``report.md`` and the tables' Markdown, CSV and plots. For the demo they are
the same folder; for real data ``out`` is what may be committed (no data, no images of real scenes).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from admbench.core.atomic import make_dirs
from admbench.core.lock import output_locks
from admbench.datasets.registry import get_dataset
from admbench.errors import AdmbenchError
from admbench.pipeline import origin
from admbench.pipeline.budget import Plan, calibrate, make_plan, pinned_plan
from admbench.pipeline.profiles import PROFILES, Profile
from admbench.pipeline.steps import MARKERS, PipelineResult, StepRecord, _Steps, _write_json
from admbench.submission.formats import for_dataset

PUBLISHED_SUFFIXES = (".md", ".csv", ".png")  # what goes from work/tables to out/tables


def shrunk_profile(prof: Profile, max_scenes: int) -> Profile:
    """``prof`` for a smoke run (``--max-scenes``): the tables' scenes, renders and training batches cut to
    ``max_scenes`` scenes; the subsets the full run takes of the tables' scenes (the DDPM subset, the
    fast-samplers table's scenes, the timed scenes) to half of them (at least one), so that they stay
    subsets as in the full run; no untimed warm-up calls before the timed ones.

    Nothing is skipped: every step, table row, sampler and seed of the full run still runs, at the
    profile's model size. Where a paper-size smoke run spent its time (2-core CPU, ``reproduce --profile
    paper --max-steps 1 --max-scenes 2``, 469 s before these cuts): training steps at batch 32 (a stage-2
    step backpropagates through ADM's denoising chain for every actor of the batch: ~70 s, made four
    times with the calibration's and the student's), DDPM-1000 chains (~14 s per scene at hidden 128, in
    both the inference-time and the fast-samplers tables, the latter once per seed) and the repeated
    batch-1 timing calls."""
    if max_scenes < 1:
        raise AdmbenchError(f"--max-scenes must be >= 1, got {max_scenes}")
    cap = lambda n: max_scenes if n is None else min(n, max_scenes)  # noqa: E731
    sub = lambda n: min(n, max(1, max_scenes // 2))  # noqa: E731
    return dataclasses.replace(prof, smoke=True, eval_scenes=cap(prof.eval_scenes), render_scenes=cap(prof.render_scenes),
                               batch_size=cap(prof.batch_size), ddpm_scenes=sub(prof.ddpm_scenes),
                               fast_scenes=sub(prof.fast_scenes), timing_scenes=sub(prof.timing_scenes),
                               timing_warmup=0)


def default_threads() -> int:
    """torch threads for the run: all cores on an idle machine, one when others are busy.

    Small models on a shared CPU: with more threads than free cores, OpenMP's threads wait for each
    other and a step was measured 5-8x slower with 2 threads than with 1 on a loaded 2-core VM."""
    cores = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except OSError:
        return cores
    return max(1, min(cores, int(cores - load + 0.5)))


def _manifest_splits(shards: Path) -> dict[str, Any] | None:
    """The ``splits`` of ``shards/manifest.json`` (shard names, sizes, hashes), None without one."""
    try:
        return json.loads((shards / "manifest.json").read_text())["splits"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _split_sizes(shards: Path) -> dict[str, int]:
    from admbench.shards.shardset import ShardSet

    shardset = ShardSet.open(shards)
    return {s: shardset.num_scenes(s) if shardset.has_split(s) else 0 for s in ("train", "val", "test")}


def run_pipeline(
    root: str | Path,
    maps: str | Path | None,
    out: str | Path,
    *,
    work: str | Path | None = None,
    profile: str | Profile = "demo",
    budget_minutes: float | None = None,
    seed: int | None = None,
    synth_seed: int = 0,
    device: str = "cpu",
    num_threads: int | None = None,
    workers: int = 2,
    resume: bool = True,
    command: str | None = None,
    log: Callable[[str], None] | None = None,
    max_steps: int | None = None,
    max_scenes: int | None = None,
    bf16: bool = False,
    folder_option: str = "--work",
) -> PipelineResult:
    """Run everything (see the module docstring); return where the report is and what each step took.

    ``root``: an Argoverse 1 root (train/val/test_obs folders or the official archives), or, for a
    profile with ``synth_scenes``, where the synthetic city is written. ``maps``: its map_files
    (default ``root/map_files``). ``budget_minutes``: the wall-clock target of the whole run; training
    epochs are planned to fit it. Without it a profile with ``pinned_epochs`` trains exactly those
    (machine-independent), any other profile fits its own ``budget_minutes``. ``seed``: the training and
    evaluation seed (default: the profile's). ``num_threads``: torch threads (default: a pinned run's
    ``pinned_threads``, else :func:`default_threads`). ``max_steps`` / ``max_scenes`` shrink a run for a
    smoke test (every step still runs): each training (the student's distillation included) stops after
    ``max_steps`` optimiser steps, and every table, render and training batch takes at most ``max_scenes`` scenes, the
    DDPM subset, fast-samplers table and timed scenes half as many (:func:`shrunk_profile`). ``bf16``: bfloat16
    autocast in training. ``folder_option``: how the command names the work folder, for its messages.

    Every check that can refuse (the profile, the budget, the device, the maps, what the folder holds)
    runs before anything is written."""
    import torch

    from admbench.core.device import resolve_device

    prof = PROFILES[profile] if isinstance(profile, str) else profile
    if isinstance(profile, str) and profile not in PROFILES:
        raise AdmbenchError(f"unknown pipeline profile {profile!r} (have {', '.join(PROFILES)})")
    if seed is not None:
        prof = dataclasses.replace(prof, seed=seed)
    if max_scenes is not None:
        prof = shrunk_profile(prof, max_scenes)
    if max_steps is not None:
        prof = dataclasses.replace(prof, smoke=True)
    started = time.perf_counter()
    root, out = Path(root), Path(out)
    work = Path(work) if work is not None else out
    # Argoverse 1 reads map_files; an Argoverse 2 scenario carries its own map, found in the raw root
    maps = Path(maps) if maps is not None else get_dataset(prof.dataset).default_maps(root)
    pinned = budget_minutes is None and bool(prof.pinned_epochs)
    budget_s = 60.0 * (budget_minutes if budget_minutes is not None else prof.budget_minutes)
    if budget_s <= 0:
        raise AdmbenchError(f"--budget-minutes must be > 0, got {budget_minutes}")
    budget_s = None if pinned else budget_s
    device = resolve_device(device)
    if prof.synth_scenes is None and not maps.is_dir():
        raise AdmbenchError("map directory not found (expected <root>/map_files or --maps)", maps)
    want = origin.describe(prof, root, synth_seed, budget_s, max_steps, max_scenes)
    plan_path = work / MARKERS / "plan.json"
    if resume:
        origin.check(work, want, folder_option, synthetic=prof.synth_scenes is not None)
        if plan_path.is_file():
            _check_stored_plan(plan_path, prof, budget_s, folder_option)
    say = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    command_name = "admbench demo" if prof.name.startswith("demo") else "admbench reproduce"
    with output_locks([out, work], command_name):
        make_dirs(out)
        make_dirs(work)
        origin.record(work, want)
        threads = torch.get_num_threads()
        torch.set_num_threads(num_threads or (prof.pinned_threads if pinned else None) or default_threads())
        try:
            return _run(prof, root, maps, out, work, budget_s, synth_seed, device, workers, resume, command, say,
                        started, max_steps, bf16)
        finally:
            torch.set_num_threads(threads)


def _check_stored_plan(path: Path, prof: Profile, budget_s: float | None, option: str = "--work") -> None:
    """A resumed run continues the plan it started with: refuse one asked for another seed or mode
    (its checkpoints would silently mix two runs)."""
    try:
        stored = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise AdmbenchError(f"unreadable pipeline plan ({exc}); use another {option}, or --fresh to start over",
                            path) from None
    mode = "pinned" if budget_s is None else "budget"
    was_mode, was_seed = stored.get("mode", "budget"), stored.get("seed")
    if was_mode != mode or (was_seed is not None and was_seed != prof.seed):
        raise AdmbenchError(f"this folder holds a run planned with seed {was_seed} ({was_mode} epochs), "
                            f"not seed {prof.seed} ({mode} epochs); use another {option}, or --fresh to start over",
                            path)


def _run(prof: Profile, root: Path, maps: Path, out: Path, work: Path, budget_s: float | None, synth_seed: int,
         device: str, workers: int, resume: bool, command: str | None, say: Callable[[str], None],
         started: float, max_steps: int | None = None, bf16: bool = False) -> PipelineResult:
    steps = _Steps(work, resume, say)
    dataset = get_dataset(prof.dataset)
    submission_format = for_dataset(prof.dataset)
    shards = work / "shards"
    runs = work / "runs"
    tables = work / "tables"
    adm1, adm2 = runs / "adm" / "stage1.pt", runs / "adm" / "stage2.pt"
    mlp1, mlp2 = runs / "adm-mlp" / "stage1.pt", runs / "adm-mlp" / "stage2.pt"
    hivt = runs / "hivt" / "stage1.pt"
    student = runs / "adm-student" / "stage2.pt"

    # 1. data ------------------------------------------------------------------------------------
    if prof.synth_scenes is not None:
        def synth() -> dict[str, Any]:
            from admbench.datasets.synth import write_synthetic_root

            s = write_synthetic_root(root, prof.synth_scenes, synth_seed, overwrite=True, workers=workers,
                                     fmt=dataset.alias, progress=True)
            return {"scenes": s["scenes"], "splits": s["splits"], "seed": synth_seed, "bytes": s["bytes"]}

        folders = dataset.raw_folders
        steps.run("synth", [root / f for f in folders], synth, clear=False)

    redo_shards = steps.redone or not resume  # new inputs, or --fresh: the converter starts over

    def convert() -> dict[str, Any]:
        from admbench.convert.convert import ConvertOptions
        from admbench.convert.convert import convert as run_convert

        opts = ConvertOptions(splits=("train", "val", "test"), workers=workers, formats=("parquet",), mcap_viz=False,
                              progress=None, overwrite=redo_shards and shards.is_dir(), dataset=prof.dataset)
        before = _manifest_splits(shards)
        man = run_convert([root], None if dataset.maps_in_scenes else maps, shards, opts)
        # shards converted beforehand (e.g. for torchrun training) and only verified here: the
        # checkpoints trained on them are kept
        return {"splits": {k: v["num_scenes"] for k, v in man["splits"].items()},
                "unchanged": before is not None and before == man["splits"]}

    steps.run("convert", [shards / "manifest.json"], convert, clear=False)
    sizes = _split_sizes(shards)
    if min(sizes.values()) < 1:
        raise AdmbenchError(f"the pipeline needs train, val and test scenes; the shards have {sizes}", shards)

    # 2. budget ----------------------------------------------------------------------------------
    plan_path = work / MARKERS / "plan.json"  # its seed and mode were checked before anything was written

    def plan_step() -> dict[str, Any]:
        costs = calibrate(shards, maps, prof, device, quick=max_steps is not None)
        elapsed = time.perf_counter() - started
        plan = (pinned_plan(costs, prof, elapsed, sizes["train"], sizes["val"], sizes["test"]) if budget_s is None
                else make_plan(costs, prof, budget_s, elapsed, sizes["train"], sizes["val"], sizes["test"]))
        _write_json(plan_path, plan.to_dict())
        # pinned epochs do not depend on the calibration: checkpoints trained to them stay valid
        return {"eval_scenes": plan.eval_scenes, "mode": plan.mode, "unchanged": plan.mode == "pinned"}

    steps.run("calibrate", [plan_path], plan_step)
    plan = Plan.from_dict(json.loads(plan_path.read_text()))
    n_eval = plan.eval_scenes

    # 3. training --------------------------------------------------------------------------------
    from admbench.training import train

    def tcfg(key: str) -> dict[str, Any]:
        tp = plan.train[key]
        lr = prof.stage1_lr if key == "adm-stage1" and prof.stage1_lr is not None else prof.lr
        caps = [c for c in (tp.max_steps, max_steps) if c is not None]
        return {"epochs": tp.epochs, "max_steps": min(caps) if caps else None, "batch_size": prof.batch_size,
                "lr": lr, "seed": prof.seed, "device": device, "val_split": None,
                "checkpoint_every": prof.checkpoint_every, "progress": None, "bf16": bf16}

    def trained(result: Any) -> dict[str, Any]:
        return {"steps": result.step, "epochs": result.epoch,
                "final_loss": result.losses[-1] if result.losses else None}

    steps.run("train adm stage 1", [adm1], lambda: trained(train(
        shards, adm1.parent, stage=1, model="adm", model_config=prof.adm_config, config=tcfg("adm-stage1"),
        resume=True)))
    steps.run("train adm stage 2", [adm2], lambda: trained(train(
        shards, adm2.parent, stage=2, init_from=adm1, config=tcfg("adm-stage2"), resume=True)))

    def mlp() -> dict[str, Any]:
        from admbench.models.derive import derive_stage1

        derive_stage1(adm1, "adm-mlp", {"estimator": "mlp"}, mlp1)
        return trained(train(shards, mlp2.parent, stage=2, init_from=mlp1, config=tcfg("adm-mlp-stage2"),
                             resume=True))

    steps.run("train adm-mlp stage 2", [mlp1, mlp2], mlp)
    steps.run("train hivt", [hivt], lambda: trained(train(
        shards, hivt.parent, stage=1, model="hivt", model_config=prof.hivt_config, config=tcfg("hivt"),
        resume=True)))

    def distil() -> dict[str, Any]:
        from admbench.training.distill import distill

        caps = [c for c in (prof.distill_max_steps, max_steps) if c is not None]
        cfg = {**tcfg("adm-stage2"), "epochs": prof.distill_epochs, "max_steps": min(caps) if caps else None}
        return trained(distill(shards, student.parent, adm1, config=cfg, resume=True))

    steps.run("train adm-student (distill)", [student.parent / "stage1.pt", student], distil)

    # 4. tables ----------------------------------------------------------------------------------
    from admbench.inference.options import PredictOptions
    from admbench.reports import make_table

    cmd = command or "(library call: admbench.pipeline.run_pipeline)"
    evaluation = PredictOptions(max_scenes=n_eval, device=device, seed=prof.seed)
    common = {"shards": shards, "split": "val", "opts": evaluation}
    specs: dict[str, dict[str, Any]] = {
        "inference-time": {"stage1": adm1, "stage2": adm2, "hivt": hivt, "ddpm_max_scenes": prof.ddpm_scenes,
                           "ddim_steps": prof.ddim_steps, "timing_scenes": prof.timing_scenes,
                           "warmup": prof.timing_warmup},
        "accuracy": {"checkpoints": [("ADM", adm2), ("ADM-MLP", mlp2), ("HiVT", hivt)], "include_cv": True},
        "ablation": {"stage1": adm1, "mlp": mlp2, "adm": adm2, "ks": prof.ablation_ks},
        "robustness": {"checkpoints": [("ADM", adm2), ("HiVT", hivt), ("constant velocity", "cv")], "maps": maps,
                       "stds": prof.robustness_stds},
        "fast-samplers": {"stage1": adm1, "stage2": adm2, "hivt": hivt, "student": student, "nfes": prof.fast_nfes,
                          "seeds": prof.fast_seeds, "timing_scenes": prof.timing_scenes, "warmup": prof.timing_warmup,
                          "opts": dataclasses.replace(evaluation, max_scenes=min(n_eval, prof.fast_scenes))},
    }
    for name, kwargs in specs.items():
        def table(name: str = name, kwargs: dict[str, Any] = kwargs) -> dict[str, Any]:
            t, paths = make_table(name, out=tables, paper=True, command=cmd, smoke_test=prof.smoke,
                                  **{**common, **kwargs})
            return {"rows": t.rows, "files": {k: str(v) for k, v in paths.items()}}

        outputs = [tables / f"{name}.md", tables / f"{name}.csv"] + ([tables / f"{name}.png"]
                                                                     if name in ("robustness", "fast-samplers") else [])
        steps.run(f"table {name}", outputs, table)
    def learning_curves() -> dict[str, Any]:
        from admbench.reports.curves import plot_learning_curves

        png = tables / "learning-curves.png"
        png.unlink(missing_ok=True)  # no picture of an earlier run's curves survives a redone step
        drawn = plot_learning_curves({"ADM": adm1.parent, "ADM-MLP": mlp2.parent, "HiVT": hivt.parent,
                                      "student": student.parent}, png)
        return {"drawn": drawn}

    # no outputs listed: a run whose trainings stop before an epoch ends (a smoke run) draws none
    steps.run("learning curves", [], learning_curves)
    if tables.resolve() != (out / "tables").resolve():
        (out / "tables").mkdir(parents=True, exist_ok=True)
        for p in sorted(tables.iterdir()):
            if p.suffix in PUBLISHED_SUFFIXES and p.is_file():
                shutil.copyfile(p, out / "tables" / p.name)

    # 5. submission ------------------------------------------------------------------------------
    h5 = work / "submission" / ("test" + submission_format.suffixes[0])

    def submission() -> dict[str, Any]:
        from admbench.inference.options import PredictOptions
        from admbench.submission.predict import write_submission_for_checkpoint

        write_submission_for_checkpoint(adm2, shards, h5, split="test",
                                        opts=PredictOptions(device=device, seed=prof.seed))
        expected = submission_format.expected(shards, "test")
        problems = submission_format.validate(h5, expected, 6)
        return {"file": str(h5), "bytes": h5.stat().st_size, "sequences": len(expected), "problems": problems,
                "valid": not problems}

    sub = steps.run("submission", [h5], submission)
    if not sub.detail.get("valid"):
        raise AdmbenchError(f"the submission failed validation: {'; '.join(sub.detail.get('problems', []))}", h5)

    # 6. renders ---------------------------------------------------------------------------------
    from admbench.shards.shardset import ShardSet

    renders = work / "renders"
    ids = sorted(ShardSet.open(shards).seq_ids("val"))[: prof.render_scenes]
    files = [renders / f"val-{i}.png" for i in ids] + ([renders / f"val-{ids[0]}.mcap"] if prof.render_mcap else [])

    def render_all() -> dict[str, Any]:
        from admbench.inference.options import PredictOptions
        from admbench.render import render_checkpoint

        for f in files:
            render_checkpoint(adm2, shards, int(f.stem.split("-", 1)[1]), f, split="val",
                              opts=PredictOptions(seed=prof.seed, device=device, batch_size=1))
        return {"files": [str(f) for f in files]}

    steps.run("render", files, render_all)

    # 7. report ----------------------------------------------------------------------------------
    from admbench.pipeline.report import headline, write_report

    invocation = time.perf_counter() - started
    total = run_seconds(steps.records, invocation)
    head = headline(tables)
    report = write_report(out=out, work=work, profile=prof, plan=plan, steps=steps.records, total_s=total,
                          invocation_s=invocation, command=cmd, device=device, root=root, maps=maps,
                          shards=shards, submission=sub, renders=files, head=head)
    say(f"report: {report} ({total:.0f} s in all)")
    return PipelineResult(report, out, work, steps.records, plan, total, head, invocation)


def run_seconds(records: list[StepRecord], invocation_s: float) -> float:
    """The run's wall clock: this call's, plus the time reused steps took when they ran (a rerun of a
    finished run reports the run's time, not the seconds it took to find its steps done)."""
    return invocation_s + sum(r.seconds for r in records if r.status == "reused")
