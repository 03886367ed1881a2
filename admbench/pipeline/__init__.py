"""The end-to-end pipeline shared by ``admbench demo`` and ``admbench reproduce``.

``runner`` holds :func:`run_pipeline` and the timed, resumable steps; ``profiles`` the fixed settings
of the three runs (demo --quick, demo, real-mini); ``budget`` the calibration that fits the training
into a wall-clock budget; ``report`` the ``report.md`` writer.
"""

from admbench.pipeline.profiles import DEMO, PROFILES, QUICK, REAL, Profile
from admbench.pipeline.runner import PipelineResult, StepRecord, run_pipeline

__all__ = ["DEMO", "PROFILES", "QUICK", "REAL", "PipelineResult", "Profile", "StepRecord", "run_pipeline"]
