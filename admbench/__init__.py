"""admbench: Argoverse 1 -> scene shards -> ADM and its baselines -> the ADM paper's tables."""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
