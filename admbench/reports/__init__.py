"""The paper's tables (``admbench table NAME``): one module per table, each building a
:class:`~admbench.reports.common.Table` that :func:`~admbench.reports.common.write_table` puts on disk
as Markdown + CSV + JSON (+ PNG)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

# the one list of tables: name -> (module, builder), in the order the reports present them
TABLES: dict[str, tuple[str, str]] = {
    "accuracy": ("admbench.reports.accuracy", "accuracy_table"),
    "inference-time": ("admbench.reports.inference_time", "inference_time_table"),
    "fast-samplers": ("admbench.reports.fast_samplers", "fast_samplers_table"),
    "ablation": ("admbench.reports.ablation", "ablation_table"),
    "robustness": ("admbench.reports.robustness", "robustness_table"),
}


def make_table(name: str, out: str | Path | None = None, paper: bool = False, command: str | None = None,
               smoke_test: bool = False, **kwargs: Any):
    """Build table ``name`` with the builder's keyword arguments; with ``out``, write it there
    (``smoke_test``: a ``--quick`` run's table, marked so on its first line). Every builder takes
    ``opts`` (:class:`~admbench.inference.options.PredictOptions`): the k, device, batch size, seed and
    scene cap of its evaluations.

    Returns ``(table, paths)`` (paths is empty without ``out``)."""
    from admbench.errors import AdmbenchError

    if name not in TABLES:
        raise AdmbenchError(f"unknown table {name!r} (have {', '.join(TABLES)})")
    if out is not None:
        from admbench.core.lock import output_lock

        with output_lock(out, f"admbench table {name}"):
            return _make_table(name, out, paper, command, smoke_test, **kwargs)
    return _make_table(name, out, paper, command, smoke_test, **kwargs)


def _make_table(name: str, out: str | Path | None, paper: bool, command: str | None, smoke_test: bool,
                **kwargs: Any):
    import importlib

    module, attr = TABLES[name]
    if kwargs.get("shards") is not None:  # opened (and checked) once; every row reads this one
        from admbench.shards.shardset import ShardSet

        kwargs["shards"] = ShardSet.open(kwargs["shards"])
    table = getattr(importlib.import_module(module), attr)(**kwargs)
    if kwargs.get("shards") is not None:
        dataset = kwargs["shards"].options.dataset
        if dataset != "argoverse1":  # the paper's numbers are Argoverse 1's: never beside another dataset's
            table.paper_rows, table.paper_source = [], f"ADM paper: Argoverse 1 only (no published {dataset} numbers)"
    paths = {}
    if out is not None:
        from admbench.core.device import resolve_device
        from admbench.reports.common import write_table

        opts = kwargs.get("opts")
        paths = write_table(table, out, with_paper=paper, command=command,
                            device=resolve_device("auto" if opts is None else opts.device), smoke_test=smoke_test)
    return table, paths
