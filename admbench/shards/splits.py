"""Split names: the folder names of the raw datasets map to the split names shards are written under.

Argoverse 1 ships ``test_obs`` and ``forecasting_sample``; shards, manifests and every command
call them ``test`` and ``sample``. One table, so that ``--split test_obs`` means the same split to
convert, train, eval, submit and render.
"""

from __future__ import annotations

SPLIT_ORDER: tuple[str, ...] = ("train", "val", "test", "sample")
SPLIT_ALIASES: dict[str, str] = {"test_obs": "test", "forecasting_sample": "sample"}


def canonical_split(name: str) -> str:
    """The shard split name for ``name`` (an alias, or already a split name)."""
    return SPLIT_ALIASES.get(name, name)
