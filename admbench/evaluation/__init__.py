"""Scoring a model on a split: run the inference path over shards, apply the official metrics, write outputs."""
