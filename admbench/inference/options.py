"""How forecasts are drawn: the options every caller of :mod:`admbench.inference` passes.

These dataclasses are the single source of each option: library functions take them, and the
click options of ``eval``, ``submit``, ``render`` and ``table`` are built from their fields
(:func:`admbench.commands.options.click_options`), so a default, a help text or a choice lives here
and nowhere else. Errors name the field; the CLI maps field names to flags.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from admbench.errors import AdmbenchError

SAMPLERS = ("adm", "ddpm", "ddim")  # the diffusion models' samplers (models.samplers)
AGENT_MODES = ("focal", "all")


def option(default, help: str, choices: tuple[str, ...] | None = None, flag: str | None = None):  # noqa: A002, ANN001, ANN201
    """A dataclass field whose metadata a CLI turns into a click option (help text, choices, flag)."""
    meta = {"help": help}
    if choices is not None:
        meta["choices"] = choices
    if flag is not None:
        meta["flag"] = flag
    return field(default=default, metadata=meta)


@dataclass
class SamplerOptions:
    """Which forecasts to draw: K per actor, and the diffusion sampler and its steps."""

    k: int = option(6, "Forecasts per actor (metrics at K=1,3,6 <= k).")
    sampler: str | None = option(None, "Diffusion sampler (default: the model's).", choices=SAMPLERS)
    steps: int | None = option(None, "Sampler steps (DDPM/DDIM; default: the model's).")

    def check(self) -> None:
        """Reject values no model can sample with, naming the field."""
        if self.k < 1:
            raise AdmbenchError(f"k must be >= 1, got {self.k}")
        if self.sampler is not None and self.sampler not in SAMPLERS:
            raise AdmbenchError(f"sampler must be one of {SAMPLERS}, got {self.sampler!r}")
        if self.steps is not None and self.steps < 1:
            raise AdmbenchError(f"steps must be >= 1, got {self.steps}")


@dataclass
class PredictOptions(SamplerOptions):
    """A prediction run over many scenes (defaults: the leaderboard's K=6, focal AGENT only).

    ``admbench eval`` scores exactly what it predicted, so these are also its options
    (:data:`admbench.evaluation.evaluate.EvalOptions`)."""

    agents: str = option("focal", "focal: each scene's AGENT; all: every actor with a full future.",
                         choices=AGENT_MODES)
    noise_std: float = option(0.0, "Gaussian noise (m) on observed city positions; needs --maps.")
    batch_size: int = option(32, "Scenes per batch.")
    seed: int = option(2022, "Seed of the sampler's generator (and of the noise).")
    device: str = option("cpu", "auto, cpu or cuda[:N].")
    max_scenes: int | None = option(None, "Only the first N scenes of the split.")

    def check(self) -> None:
        super().check()
        if self.agents not in AGENT_MODES:
            raise AdmbenchError(f"agents must be one of {AGENT_MODES}, got {self.agents!r}")
        if self.batch_size < 1:
            raise AdmbenchError(f"batch_size must be >= 1, got {self.batch_size}")
        if not (self.noise_std >= 0 and math.isfinite(self.noise_std)):
            raise AdmbenchError(f"noise_std must be a finite number >= 0, got {self.noise_std}")
        if self.max_scenes is not None and self.max_scenes < 1:
            raise AdmbenchError(f"max_scenes must be >= 1, got {self.max_scenes}")

    @property
    def sampling(self) -> SamplerOptions:
        return SamplerOptions(k=self.k, sampler=self.sampler, steps=self.steps)
