"""How forecasts are drawn: the options every caller of :mod:`admbench.inference` passes.

These dataclasses are the single source of each option: library functions take them, and the
click options of ``eval``, ``submit``, ``render`` and ``table`` are built from their fields
(:func:`admbench.commands.options.click_options`), so a default, a help text or a choice lives here
and nowhere else. Errors name the field (:class:`~admbench.errors.OptionError`); the CLI says the flag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from admbench.core.options import option
from admbench.core.seeds import DEFAULT_SEED
from admbench.errors import OptionError

# the diffusion models' samplers: models.samplers.SAMPLER_NAMES and the one-step student's (models.student);
# written out so that building the CLI imports no torch (tests/test_samplers_fast.py checks they agree)
SAMPLERS = ("adm", "ddpm", "ddim", "ddim-trailing", "dpmsolver++", "student")
AGENT_MODES = ("focal", "all")


@dataclass
class SamplerOptions:
    """Which forecasts to draw: K per actor, and the diffusion sampler and its steps."""

    k: int = option(6, "Forecasts per actor (metrics at K=1,3,6 <= k; the leaderboard used 6).")
    sampler: str | None = option(None, "Diffusion sampler (default: the model's).", choices=SAMPLERS)
    steps: int | None = option(None, "Sampler steps (DDPM/DDIM; default: the model's).")

    def check(self) -> None:
        """Reject values no model can sample with, naming the field."""
        if self.k < 1:
            raise OptionError("k", f"must be >= 1, got {self.k}")
        if self.sampler is not None and self.sampler not in SAMPLERS:
            raise OptionError("sampler", f"must be one of {SAMPLERS}, got {self.sampler!r}")
        if self.steps is not None and self.steps < 1:
            raise OptionError("steps", f"must be >= 1, got {self.steps}")


@dataclass
class PredictOptions(SamplerOptions):
    """A prediction run over many scenes (defaults: the leaderboard's K=6, focal AGENT only).

    ``admbench eval`` scores exactly what it predicted, so these are also its options
    (:data:`admbench.evaluation.evaluate.EvalOptions`)."""

    agents: str = option("focal", "focal: each scene's AGENT; all: every actor with a full future.",
                         choices=AGENT_MODES)
    noise_std: float = option(0.0, "Gaussian noise (m) on observed city positions; needs --maps.")
    batch_size: int = option(32, "Scenes per batch.")
    seed: int = option(DEFAULT_SEED, "Seed of the sampler's generator (and of the noise).")
    device: str = option("auto", "auto, cpu or cuda[:N].")
    max_scenes: int | None = option(None, "Only the first N scenes of the split.")

    def check(self) -> None:
        super().check()
        if self.agents not in AGENT_MODES:
            raise OptionError("agents", f"must be one of {AGENT_MODES}, got {self.agents!r}")
        if self.batch_size < 1:
            raise OptionError("batch_size", f"must be >= 1, got {self.batch_size}")
        if not (self.noise_std >= 0 and math.isfinite(self.noise_std)):
            raise OptionError("noise_std", f"must be a finite number >= 0, got {self.noise_std}")
        if self.max_scenes is not None and self.max_scenes < 1:
            raise OptionError("max_scenes", f"must be >= 1, got {self.max_scenes}")

    @property
    def sampling(self) -> SamplerOptions:
        return SamplerOptions(k=self.k, sampler=self.sampler, steps=self.steps)
