"""What an evaluation returns, in its own module: :func:`admbench.evaluation.evaluate.evaluate`
makes it and :mod:`admbench.evaluation.outputs` writes it, and neither imports the other."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from admbench.inference.predict import Predictions


@dataclass
class EvalResult:
    """What :func:`~admbench.evaluation.evaluate.evaluate` returns: predictions, one metrics row per
    scored actor, and a summary."""

    predictions: Predictions
    per_actor: Any  # polars.DataFrame
    summary: dict[str, Any] = field(default_factory=dict)
