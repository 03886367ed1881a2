"""The split names: what shards, manifests, scenes and every ``--split`` option call a split.

Shards use four names (:data:`SPLITS`, in conversion order). The Argoverse 1 folders (and
archives) name two of them differently (``test_obs``, ``forecasting_sample``); those folder names
are accepted wherever a split is asked for, and mean the same split.
"""

from __future__ import annotations

from admbench.errors import AdmbenchError

SPLITS = ("train", "val", "test", "sample")  # shard split names, in the order conversion writes them
ARGOVERSE1_FOLDERS = {"train": "train", "val": "val", "test_obs": "test", "forecasting_sample": "sample"}  # folder -> split
SPLIT_ALIASES = {**{s: s for s in SPLITS}, **ARGOVERSE1_FOLDERS}  # every accepted name -> shard split name


def split_name(name: str) -> str:
    """The shard split name for a shard or folder split name; anything else is an AdmbenchError."""
    try:
        return SPLIT_ALIASES[name]
    except KeyError:
        raise AdmbenchError(f"unknown split {name!r} (expected one of {', '.join(SPLIT_ALIASES)})") from None


def canonical_split(name: str) -> str:
    """The shard split name for a known name, else ``name`` unchanged (so the caller's own
    "no such split in this shard folder" error can name what the user typed)."""
    return SPLIT_ALIASES.get(name, name)
