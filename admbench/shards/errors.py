"""What can be wrong with a shard folder, as a small hierarchy under :class:`AdmbenchError`.

After mcap's ``exceptions.py``: one base class a caller catches for "these shards cannot be
used" (:class:`ShardSetError`), and one subclass per kind of defect so tests and callers can tell
an unfinished conversion from a corrupt file without parsing messages. Every message is one line
that names the file and the problem; the CLI prints it and exits 2 like any AdmbenchError.
"""

from __future__ import annotations

from admbench.errors import AdmbenchError


class ShardSetError(AdmbenchError):
    """A shard folder, its manifest or one of its files cannot be used."""


class UnfinishedConversion(ShardSetError):
    """No complete ``manifest.json``: a conversion was killed, or partitions were never merged."""


class ManifestError(ShardSetError):
    """``manifest.json`` is not a well-formed admbench shard manifest."""


class UnsafeShardName(ManifestError):
    """A manifest names a file outside its folder (``..``, an absolute path, a symlink out)."""


class UnknownSplit(ShardSetError):
    """The split asked for is not in the manifest."""


class ShardMissing(ShardSetError):
    """A shard the manifest lists is not on disk."""


class ShardCorrupt(ShardSetError):
    """A shard's size or sha256 differs from the manifest, or its bytes do not decode."""


class SchemaMismatch(ShardSetError):
    """The shards were written under a scene schema version this admbench does not read."""


class ModelMismatch(ShardSetError):
    """A model was configured for other shards (radius, history or horizon length)."""
