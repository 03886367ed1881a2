"""Test-side access to the random scene factory (the benchmark shares it, so it lives in the package)."""

from admbench.models.random_scene import random_scene, random_scenes

__all__ = ["random_scene", "random_scenes"]
