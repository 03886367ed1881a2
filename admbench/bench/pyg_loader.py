"""``admbench bench loader --pyg``: a torch_geometric DataLoader over admbench shards, beside HiVT's cache.

Both rows feed the same scenes as the same ``TemporalData`` batches through
``torch_geometric.loader.DataLoader`` (same batch size, shuffle and workers), in one run:

1. **admbench shards** -- :class:`admbench.data.pyg.ShardDataset`: the first epoch decodes each
   Parquet shard (checksummed) into flat columns, every later epoch slices scenes out of them;
2. **HiVT's ``.pt`` cache** -- the baseline: every scene written first (untimed) with
   ``torch.save`` to one file per scene, as HiVT's ``ArgoverseV1Dataset.process`` does, then read
   back one ``torch.load`` per scene as its ``get`` does, from the page cache. Twice: as HiVT's
   torch (< 2.6) loads it, a full unpickle (the baseline the ratios use; only files this function
   has just written into its own private temporary folder are read that way), and with
   ``weights_only=True`` (:func:`admbench.data.pyg.load_temporal_data`), what a current torch
   does by default and what admbench itself uses for any file it did not write.

Each row is the best of ``repeat`` epochs, the rows taking turns epoch by epoch (so that the load
of a shared machine hits them alike); the report carries bytes on disk of both, the load average
and the machine.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

HIVT = "HiVT .pt cache (torch.load)"
HIVT_SAFE = "HiVT .pt cache, weights_only"


def _epoch(loader) -> int:
    return sum(int(batch.num_graphs) for batch in loader)


def _interleaved_best(arms: dict, repeat: int) -> dict[str, tuple[float, int]]:
    """Best (seconds, scenes) of ``repeat`` epochs of each arm, the arms taking turns (the order
    reversed every round), so that the load of a shared machine falls on all of them alike."""
    best = {name: (float("inf"), 0) for name in arms}
    for r in range(repeat):
        for name in (list(arms) if r % 2 == 0 else list(arms)[::-1]):
            start = time.perf_counter()
            n = arms[name]()
            best[name] = min(best[name], (time.perf_counter() - start, n))
    return best


def run_pyg_loader_bench(shards: Path, split: str = "train", batch_size: int = 32, workers: int = 0,
                         threads: int = 1, shuffle: bool = True, repeat: int = 3) -> dict:
    """Scenes/s of the two datasets above through PyG's DataLoader (see the module docstring)."""
    import torch
    from torch.utils.data import Dataset as TorchDataset
    from torch_geometric.loader import DataLoader

    from admbench.core.provenance import machine_description, provenance
    from admbench.data.pyg import ShardDataset, load_temporal_data
    from admbench.shards.shardset import forget_verified

    torch.set_num_threads(threads)
    def loader(dataset) -> DataLoader:
        return DataLoader(dataset, batch_size=batch_size, shuffle=shuffle, num_workers=workers,
                          generator=torch.Generator().manual_seed(0))

    def first_epoch() -> int:
        forget_verified()  # each first epoch checks the shards' sha256, as a new process does
        return _epoch(loader(ShardDataset(shards, split)))

    first = ShardDataset(shards, split)
    parquet_bytes = sum(p.stat().st_size for p in first.loader.paths)
    _epoch(loader(first))  # decodes every shard into ``first``; also warms the page cache
    arms = {"admbench shards, first epoch": first_epoch,
            "admbench shards, later epoch": lambda: _epoch(loader(first))}

    class PtCache(TorchDataset):
        """HiVT's processed folder: one torch.save'd TemporalData per scene."""

        def __init__(self, files: list[Path], weights_only: bool) -> None:
            self.files, self.weights_only = files, weights_only

        def __len__(self) -> int:
            return len(self.files)

        def __getitem__(self, i: int):
            if self.weights_only:
                return load_temporal_data(self.files[i])
            # HiVT's own read: a full unpickle, of a file written above into our private mkdtemp folder
            return torch.load(self.files[i], weights_only=False)

    work = Path(tempfile.mkdtemp(prefix="admbench-bench-pyg-"))
    try:
        files = []
        for i in range(first.len()):
            data = first.get(i)
            path = work / f"{data.seq_id}.pt"
            torch.save(data, path)
            files.append(path)
        cache_bytes = sum(p.stat().st_size for p in files)
        for name, weights_only in ((HIVT, False), (HIVT_SAFE, True)):
            cache = PtCache(files, weights_only)
            _epoch(loader(cache))  # page cache warm, as for the shards
            arms[name] = lambda c=cache: _epoch(loader(c))
        rows = {name: {"seconds": t, "scenes": n, "scenes_per_s": n / t}
                for name, (t, n) in _interleaved_best(arms, repeat).items()}
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {
        "shards": str(shards), "split": split, "num_scenes": first.len(), "batch_size": batch_size,
        "workers": workers, "threads": threads, "shuffle": shuffle, "repeat": repeat,
        "parquet_bytes": parquet_bytes, "pt_cache_bytes": cache_bytes, "results": rows,
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "machine": machine_description(), **provenance(),
    }


def format_pyg_report(report: dict) -> str:
    lines = [f"PyG loader benchmark: {report['num_scenes']} {report['split']} scenes as TemporalData, "
             f"batch {report['batch_size']}, {report['workers']} worker(s), {report['threads']} torch thread(s), "
             f"best of {report['repeat']}"
             + (f", load average {report['load_average'][0]:.1f}" if report.get("load_average") else "")]
    base = report["results"][HIVT]["scenes_per_s"]
    for name, r in report["results"].items():
        lines.append(f"  {name:30s} {r['scenes_per_s']:9.0f} scenes/s  {r['scenes_per_s'] / base:5.2f}x HiVT's cache")
    lines.append(f"  on disk: Parquet {report['parquet_bytes'] / 1e6:.1f} MB, .pt cache "
                 f"{report['pt_cache_bytes'] / 1e6:.1f} MB ({report['pt_cache_bytes'] / report['parquet_bytes']:.1f}x)")
    m = report["machine"]
    lines.append("  machine: " + ", ".join(f"{k}={v}" for k, v in m.items()))
    lines.append(f"  admbench {report['admbench_version']} ({report['git_revision']})")
    return "\n".join(lines)
