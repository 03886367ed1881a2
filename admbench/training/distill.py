"""``admbench train --stage distill``: a one-step student from a diffusion stage-1 checkpoint.

The student (:mod:`admbench.models.student`, zoo model ``adm-student``) is a two-stage model whose
stage 1 is the teacher's: distillation first derives ``RUN/stage1.pt`` of ``adm-student`` from the
teacher checkpoint (the teacher's weights, the student a copy of its denoiser), then runs the ordinary
training loop's stage 2 on it, so resume, DDP, checkpoints and logs are the loop's own.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from admbench.errors import AdmbenchError
from admbench.training.config import TrainConfig
from admbench.training.loop import TrainResult, train

STUDENT = "adm-student"


def default_student_dir(teacher: str | Path) -> Path:
    """``RUN/../adm-student`` for a teacher at ``RUN/stage1.pt``, spelled as the teacher was (relative
    stays relative: the path is printed and recorded, and a report must not hold this machine's
    absolute paths)."""
    return Path(os.path.normpath(Path(teacher).parent / os.pardir / STUDENT))


def distill(shards: str | Path | None, out: str | Path | None, teacher: str | Path | None, *,
            model_config: Mapping[str, Any] | None = None, config: TrainConfig | Mapping[str, Any] | None = None,
            resume: bool = False, argv: Sequence[str] | None = None, **loaders: Any) -> TrainResult:
    """Derive (once) and distil the student of ``teacher`` into ``out`` (default: a sibling
    ``adm-student`` folder); ``model_config`` overrides student keys (e.g. ``distill_teacher_steps``)."""
    from admbench.models.derive import derive_student

    if teacher is None:
        raise AdmbenchError("--stage distill needs --from TEACHER/stage1.pt (a diffusion stage-1 checkpoint)")
    run_dir = Path(out) if out is not None else default_student_dir(teacher)
    init = run_dir / "stage1.pt"
    resuming = resume and (run_dir / "stage2.pt").exists()
    if not resuming:  # deterministic and atomic: every DDP rank may write the same file
        derive_student(teacher, init, dict(model_config or {}))
    return train(shards, run_dir, stage=2, model=STUDENT, init_from=None if resuming else init,
                 config=config, resume=resume, argv=argv, **loaders)
