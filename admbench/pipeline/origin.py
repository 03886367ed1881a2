"""What made a pipeline folder: ``<work>/.pipeline/origin.json``, checked before anything is written.

A pipeline folder reuses its finished steps, so a second command pointed at it must be the same run:
another profile, dataset, synthetic city, data root or smoke-test cut would otherwise pick up the first
run's city, shards and checkpoints, or overwrite them. The record names the profile, the dataset, the
data, the seed and the training mode; a run that asks for anything else is refused with one line
before any file is touched, unless it is a fresh start (``--fresh``), which replaces the folder's run.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from admbench.errors import AdmbenchError
from admbench.pipeline.profiles import Profile

ORIGIN = "origin.json"


def describe(prof: Profile, root: Path, synth_seed: int, budget_s: float | None, max_steps: int | None,
             max_scenes: int | None) -> dict[str, Any]:
    """The settings that make a run what it is (what a folder's steps may be reused for)."""
    return {
        "profile": prof.name,
        "dataset": prof.dataset,
        "data": str(root.resolve()) if prof.synth_scenes is None else "synthetic",
        "synth_seed": synth_seed if prof.synth_scenes is not None else None,
        "seed": prof.seed,
        "mode": "pinned" if budget_s is None else "budget",
        "max_steps": max_steps,
        "max_scenes": max_scenes,
    }


def _said(origin: dict[str, Any]) -> str:
    parts = [f"profile {origin.get('profile')}", f"dataset {origin.get('dataset')}"]
    if origin.get("data") not in (None, "synthetic"):
        parts.append(f"data {origin['data']}")
    if origin.get("synth_seed") is not None:
        parts.append(f"city seed {origin['synth_seed']}")
    parts.append(f"seed {origin.get('seed')}, {origin.get('mode')} epochs")
    cuts = [f"{k.replace('_', '-')} {origin[k]}" for k in ("max_steps", "max_scenes") if origin.get(k) is not None]
    return ", ".join(parts + cuts)


def check(work: Path, want: dict[str, Any], option: str, synthetic: bool) -> None:
    """Refuse to resume in ``work`` a run other than ``want`` (``option``: the command's name for the
    folder, for the message). A folder of steps that records no origin is refused for a synthetic run
    (its city could be either dataset's) and taken as it is for real data, whose stored plan is still
    checked for its seed and mode."""
    markers = work / ".pipeline"
    path = markers / ORIGIN
    if path.is_file():
        try:
            have = json.loads(path.read_text())
            if not isinstance(have, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            raise AdmbenchError(f"unreadable record of the run in this folder ({exc}); use another {option}, "
                                "or --fresh to start over", path) from None
        differ = [k for k in want if have.get(k) != want[k]]
        if differ:
            raise AdmbenchError(f"this folder holds another run ({_said(have)}), not this one ({_said(want)}); "
                                f"use another {option}, or --fresh to replace it", work)
    elif synthetic and markers.is_dir() and any(markers.glob("*.json")):
        raise AdmbenchError("this folder holds pipeline steps that do not record what made them; use another "
                            f"{option}, or --fresh to replace them", work)


def record(work: Path, want: dict[str, Any]) -> None:
    from admbench.core.atomic import write_text_atomic

    (work / ".pipeline").mkdir(parents=True, exist_ok=True)
    write_text_atomic(work / ".pipeline" / ORIGIN, json.dumps(want, indent=2) + "\n")
