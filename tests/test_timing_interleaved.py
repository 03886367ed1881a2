"""The latency tables time their rows interleaved: scene i of every row before scene i+1 of any."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from admbench.inference import timing
from admbench.inference.options import SamplerOptions
from admbench.models.random_scene import random_scene


class _Recorder(torch.nn.Module):
    def __init__(self, name: str, log: list[tuple[str, int]]) -> None:
        super().__init__()
        self.name, self.log = name, log


def test_rows_are_timed_round_robin_after_every_rows_warmup(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(0)
    scenes = [random_scene(rng, num_actors=3 + i, num_lanes=4) for i in range(4)]
    sizes = {int(s.num_actors): i for i, s in enumerate(scenes)}
    log: list[tuple[str, int]] = []
    seeds: dict[str, int] = {}

    def fake_sample(model, batch, actor_index, sampling, generator):  # noqa: ANN001, ANN202
        log.append((model.name, sizes[int(batch.positions.shape[0])]))
        seeds.setdefault(model.name, int(torch.randint(0, 2**31, (1,), generator=generator)))

    monkeypatch.setattr(timing, "sample", fake_sample)
    a, b, c = (_Recorder(n, log) for n in "abc")
    opts = SamplerOptions()
    ms = timing.time_predict_interleaved([(a, opts, 4), (b, opts, 2), (c, opts, 9)], scenes, "cpu", warmup=3, seed=7)
    assert [m.size for m in ms] == [4, 2, 4]  # a run times at most the scenes given
    assert all((m >= 0).all() for m in ms)
    warm = [(n, w % k) for w in range(3) for n, k in (("a", 4), ("b", 2), ("c", 4))]
    timed = [(n, i) for i in range(4) for n, k in (("a", 4), ("b", 2), ("c", 4)) if i < k]
    assert log == warm + timed
    assert len(set(seeds.values())) == 1  # every run's generator starts from the same seed
