"""The pipeline's training plans: pinned epochs do not depend on the machine's speed, a budget plan
does, and a resumed run refuses a work directory planned for another seed or mode."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from admbench.errors import AdmbenchError
from admbench.models.config import DiffusionConfig
from admbench.pipeline.budget import Costs, make_plan, pinned_plan
from admbench.pipeline.profiles import DEMO, DEMO_AV2, QUICK, QUICK_AV2, REAL
from admbench.pipeline.runner import _check_stored_plan


def _costs(scale: float) -> Costs:
    return Costs({"adm-stage1": 0.4 * scale, "adm-stage2": 1.9 * scale, "hivt": 0.4 * scale},
                 0.009 * scale, 0.0004 * scale, 0.01 * scale, 0.0015 * scale, 0.002 * scale)


def test_pinned_plan_is_the_same_on_a_slow_and_a_fast_machine() -> None:
    slow = pinned_plan(_costs(3.0), REAL, 10.0, n_train=2593, n_val=396, n_test=208)
    fast = pinned_plan(_costs(0.5), REAL, 10.0, n_train=2593, n_val=396, n_test=208)
    assert slow.mode == fast.mode == "pinned" and slow.seed == REAL.seed
    assert {k: (v.epochs, v.max_steps, v.steps) for k, v in slow.train.items()} == \
           {k: (v.epochs, v.max_steps, v.steps) for k, v in fast.train.items()}
    assert {k: v.epochs for k, v in slow.train.items()} == REAL.pinned_epochs
    assert slow.train["adm-stage1"].steps == 10 * 163 and slow.eval_scenes == fast.eval_scenes == 396  # all of val
    assert slow.budget_s > 5 * fast.budget_s  # the prediction, not the plan, follows the machine
    # a budget plan does follow the machine
    b_slow = make_plan(_costs(3.0), REAL, 3600.0, 10.0, 2593, 396, 208)
    b_fast = make_plan(_costs(0.5), REAL, 3600.0, 10.0, 2593, 396, 208)
    assert b_slow.mode == "budget" and b_fast.train["adm-stage1"].steps > b_slow.train["adm-stage1"].steps


def test_demo_pins_its_steps_and_threads() -> None:
    # 1000 synthetic scenes split 70/20/10: 700 train scenes, 44 steps per epoch at batch 16
    slow = pinned_plan(_costs(3.0), DEMO, 10.0, n_train=700, n_val=200, n_test=100)
    fast = pinned_plan(_costs(0.2), DEMO, 10.0, n_train=700, n_val=200, n_test=100)
    steps = {k: (v.epochs, v.max_steps, v.steps) for k, v in slow.train.items()}
    assert steps == {k: (v.epochs, v.max_steps, v.steps) for k, v in fast.train.items()}
    assert steps == {"adm-stage1": (6, None, 264), "adm-stage2": (3, None, 132), "adm-mlp-stage2": (1, 22, 22),
                     "hivt": (6, None, 264)}  # the README's good run (revision 47d8514)
    assert slow.eval_scenes == fast.eval_scenes == 96 and DEMO.pinned_threads == 1


def test_av2_demo_pins_its_steps_and_recipe() -> None:
    # 300 synthetic scenes split 70/20/10: 210 train scenes, 14 steps per epoch at batch 16
    plan = pinned_plan(_costs(1.0), DEMO_AV2, 10.0, n_train=210, n_val=60, n_test=30)
    steps = {k: (v.epochs, v.max_steps, v.steps) for k, v in plan.train.items()}
    assert steps == {"adm-stage1": (5, None, 70), "adm-stage2": (3, None, 42), "adm-mlp-stage2": (1, 4, 4),
                     "hivt": (4, None, 56)}  # docs/training.md, "What was tried: the Argoverse 2 demo", row J
    assert DEMO_AV2.pinned_threads == 1 and plan.eval_scenes == 32


def test_every_pipeline_profile_trains_adm_with_its_chosen_recipe() -> None:
    # docs/training.md, "What was tried": both demo cities' train splits, two training seeds each;
    # "Ranking from the trajectories": the real pack's train scenes, three training seeds
    demo = {"trajectory_scale": 0.1, "estimator_anchor": "cv", "estimator_increments": True, "ranking": "actor"}
    real = {"trajectory_scale": 1.0, "estimator_anchor": "cv", "estimator_increments": False, "ranking": "trajectory"}
    for prof, recipe in ((QUICK, demo), (DEMO, demo), (QUICK_AV2, demo), (DEMO_AV2, demo), (REAL, real)):
        config = DiffusionConfig(**prof.adm_config)
        assert {k: getattr(config, k) for k in recipe} == recipe, prof.name


def test_pinned_plan_needs_pinned_epochs() -> None:
    with pytest.raises(ValueError, match="pins no epochs"):
        pinned_plan(_costs(1.0), QUICK, 0.0, 100, 20, 20)


def test_resume_refuses_a_plan_of_another_seed_or_mode(tmp_path: Path) -> None:
    path = tmp_path / "plan.json"
    plan = pinned_plan(_costs(1.0), REAL, 10.0, 2593, 396, 208)
    path.write_text(json.dumps(plan.to_dict()))
    _check_stored_plan(path, REAL, None)  # same seed, same mode: fine
    with pytest.raises(AdmbenchError, match="seed 2022 .*not seed 7"):
        _check_stored_plan(path, dataclasses.replace(REAL, seed=7), None)
    with pytest.raises(AdmbenchError, match="pinned epochs.*budget epochs"):
        _check_stored_plan(path, REAL, 3600.0)
    path.write_text("{not json")
    with pytest.raises(AdmbenchError, match="unreadable pipeline plan"):
        _check_stored_plan(path, REAL, None)


def test_steps_reuse_until_one_reruns_and_fresh_clears_outputs(tmp_path: Path) -> None:
    from admbench.pipeline.runner import _Steps

    ran: list[str] = []

    def step(name: str, out: Path, keep: list[str]) -> None:
        def fn() -> dict[str, str]:
            keep.append(out.read_text() if out.exists() else "")  # what the step found when it started
            out.write_text(name)
            ran.append(name)
            return {}
        return fn

    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    found: list[str] = []
    first = _Steps(tmp_path, resume=True, log=lambda _: None)
    first.run("a", [a], step("a", a, found))
    first.run("b", [b], step("b", b, found))
    again = _Steps(tmp_path, resume=True, log=lambda _: None)
    assert [again.run(n, [p], step(n, p, found)).status for n, p in (("a", a), ("b", b))] == ["reused", "reused"]
    a.unlink()  # a's output lost: a reruns, and b after it, from scratch (b's old output cleared first)
    third = _Steps(tmp_path, resume=True, log=lambda _: None)
    assert [third.run(n, [p], step(n, p, found)).status for n, p in (("a", a), ("b", b))] == ["ran", "ran"]
    assert ran == ["a", "b", "a", "b"] and found[-1] == ""
    # a step that never finished (no marker) keeps its partial output for the resume
    (tmp_path / ".pipeline" / "b.json").unlink()
    b.write_text("partial")
    fourth = _Steps(tmp_path, resume=True, log=lambda _: None)
    fourth.run("a", [a], step("a", a, found))
    fourth.run("b", [b], step("b", b, found))
    assert found[-1] == "partial"
    fresh = _Steps(tmp_path, resume=False, log=lambda _: None)
    fresh.run("a", [a], step("a", a, found))
    assert found[-1] == ""


def test_a_pinned_run_uses_its_pinned_threads_whatever_the_load(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import torch

    from admbench.pipeline import runner

    seen = []
    monkeypatch.setattr(runner, "default_threads", lambda: 2)  # an idle 2-core machine
    monkeypatch.setattr(runner, "_run", lambda *a, **k: seen.append(torch.get_num_threads()))
    before = torch.get_num_threads()
    runner.run_pipeline(tmp_path / "city", None, tmp_path / "pinned", profile="demo")
    runner.run_pipeline(tmp_path / "city", None, tmp_path / "budget", profile="demo", budget_minutes=9)
    runner.run_pipeline(tmp_path / "city", None, tmp_path / "pinned", profile="demo", num_threads=2)
    assert seen == [1, 2, 2] and torch.get_num_threads() == before
