"""Scoring a model on a split: the inference path over shards, the official metrics, eval outputs.

- :mod:`.evaluate`: predict + score (:func:`~.evaluate.evaluate`, :func:`~.evaluate.evaluate_checkpoint`);
- :mod:`.score`: Predictions -> per-actor metrics and their means;
- :mod:`.outputs`: ``per_actor.parquet``, ``summary.json``, ``summary.md``.
"""
