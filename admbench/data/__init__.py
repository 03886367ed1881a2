"""Shard readers -> torch datasets and batches of variable-size scenes."""
