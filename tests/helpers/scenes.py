"""Framed scenes built through the converter's own framing, and the one bit-exact scene comparison."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from admbench.scene.contract import Scene
from admbench.scene.frames import build_scene
from tests.helpers.maps import random_map
from tests.helpers.rows import random_rows, raw_from_rows


def framed_scenes(n: int, seed: int = 0, split_of: Callable[[int], str] = lambda i: "train") -> list[Scene]:
    """``n`` scenes of random rows (0-19 OTHERS) framed by ``build_scene`` on one random 60-lane map;
    distinct seq ids; scene i belongs to split ``split_of(i)`` (test scenes have no future)."""
    rng = np.random.default_rng(seed)
    amap = random_map(rng, 60)
    out = []
    for i in range(n):
        raw = raw_from_rows(random_rows(rng, int(rng.integers(0, 20))), seq_id=int(rng.integers(1, 10**6)) * 10 + i)
        out.append(build_scene(raw, amap, split_of(i)))
    return out


def assert_same_scene(a: Scene, b: Scene) -> None:
    """Every field equal: arrays bit-exact with the same dtype and shape (scenes hold no NaNs)."""
    for f in dataclasses.fields(Scene):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert isinstance(x, np.ndarray) and isinstance(y, np.ndarray), f.name
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert np.array_equal(x, y), f.name
        else:
            assert x == y, f.name
