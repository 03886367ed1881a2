"""``admbench inspect <shard dir>``: what a converted directory holds, whether it is intact, one scene.

The summary needs only the manifest and one small column per Parquet shard (``city``), so it is
instant on any size; ``verify`` re-reads every byte (sha256 against the manifest) and decodes
every file completely (each scene validated against the scene contract, seq ids against the
manifest), which is what a user wants before training on shards copied from elsewhere.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from admbench.errors import AdmbenchError
from admbench.scene.contract import Scene
from admbench.shards.manifest import check_file, load_manifest


def _cities(root: Path, split: dict[str, Any]) -> Counter:
    """City counts of a split, from the Parquet ``city`` column or the MCAP per-scene metadata."""
    counts: Counter = Counter()
    for shard in split["shards"]:
        files = shard["files"]
        if "parquet" in files:
            import pyarrow.parquet as pq

            table = pq.read_table(root / files["parquet"]["name"], columns=["city"])
            counts.update(table.column("city").to_pylist())
        elif "mcap" in files:
            from mcap.reader import make_reader

            from admbench.shards.mcap_schema import METADATA_NAME

            with open(root / files["mcap"]["name"], "rb") as f:
                counts.update(m.metadata["city"] for m in make_reader(f).iter_metadata() if m.name == METADATA_NAME)
    return counts


def _read_shard(root: Path, fmt: str, name: str, seq_ids: list[int] | None = None) -> list[Scene]:
    path = root / name
    if fmt == "parquet":
        from admbench.shards.parquet import read_parquet_shard

        return read_parquet_shard(path, seq_ids=seq_ids)
    from admbench.shards.mcap import read_mcap_scenes

    scenes = read_mcap_scenes(path)
    return scenes if seq_ids is None else [s for s in scenes if s.seq_id in set(seq_ids)]


def verify_shards(root: Path, manifest: dict[str, Any]) -> tuple[int, list[str]]:
    """Check every file's size + sha256, then decode it fully; return (files checked, problems)."""
    problems: list[str] = []
    checked = 0
    for split_name, split in manifest["splits"].items():
        for shard in split["shards"]:
            for fmt, entry in shard["files"].items():
                checked += 1
                problem = check_file(root, entry)
                if problem is None:
                    try:
                        scenes = _read_shard(root, fmt, entry["name"])
                        ids = [int(s.seq_id) for s in scenes]
                        if ids != shard["seq_ids"]:
                            problem = f"{root / entry['name']}: holds seq ids {ids[:5]}..., manifest says " \
                                      f"{shard['seq_ids'][:5]}..."
                        elif any(s.split != split_name for s in scenes):
                            problem = f"{root / entry['name']}: holds scenes of another split than {split_name}"
                    except AdmbenchError as exc:
                        problem = str(exc)
                    except Exception as exc:  # a file that breaks a reader is corrupt, whatever the reader raises
                        problem = f"{root / entry['name']}: unreadable ({type(exc).__name__}: {exc})"
                if problem:
                    problems.append(problem)
    return checked, problems


def _format_array(name: str, value: Any) -> str:
    if value is None:
        return f"  {name:<20} None"
    if isinstance(value, np.ndarray):
        flat = value.reshape(-1)[:6]
        vals = np.array2string(flat, separator=", ", max_line_width=200,
                               formatter={"float_kind": lambda v: f"{v:.10g}"})
        more = " ..." if value.size > 6 else ""
        return f"  {name:<20} {str(value.dtype):<8} {str(list(value.shape)):<14} {vals}{more}"
    if isinstance(value, list):
        return f"  {name:<20} list[{len(value)}]  {value[:3]}{' ...' if len(value) > 3 else ''}"
    return f"  {name:<20} {value!r}"


def describe_scene(scene: Scene, where: str) -> str:
    from dataclasses import fields

    lines = [f"scene {scene.seq_id} ({scene.split}, {scene.city}) from {where}: {scene.num_actors} actors, "
             f"{len(scene.timestamps)} timestamps, {scene.num_lanes} lane segments, "
             f"{scene.lane_actor_index.shape[1]} lane-actor pairs"]
    lines += [_format_array(f.name, getattr(scene, f.name)) for f in fields(scene)]
    return "\n".join(lines)


def inspect_shards(path: Path, verify: bool = False, scene: int | None = None) -> str:
    """The text ``admbench inspect`` prints for a shard directory (one holding manifest.json)."""
    root = Path(path)
    manifest = load_manifest(root)
    opts = manifest["options"]
    out = [f"{root}: admbench shards, schema {manifest['schema_version']}, written by admbench "
           f"{manifest.get('admbench_version')} ({manifest.get('git_revision')})",
           "options: " + ", ".join(f"{k}={v}" for k, v in opts.items())]
    header = f"{'split':<8}{'scenes':>8}{'rejected':>10}{'shards':>8}  {'cities':<22}"
    formats = list(opts.get("formats", ["parquet", "mcap"]))
    header += "".join(f"{fmt + ' MB':>12}{'B/scene':>10}" for fmt in formats)
    out.append(header)
    totals = Counter()
    for name, split in manifest["splits"].items():
        cities = _cities(root, split)
        row = (f"{name:<8}{split['num_scenes']:>8}{split['num_errors']:>10}{len(split['shards']):>8}  "
               f"{', '.join(f'{c} {n}' for c, n in sorted(cities.items())):<22}")
        for fmt in formats:
            nbytes = sum(s["files"][fmt]["bytes"] for s in split["shards"] if fmt in s["files"])
            totals[fmt] += nbytes
            per = nbytes / split["num_scenes"] if split["num_scenes"] else 0
            row += f"{nbytes / 1e6:>12.2f}{per:>10.0f}"
        out.append(row)
        totals["scenes"] += split["num_scenes"]
    out.append(f"total: {totals['scenes']} scenes, " + ", ".join(f"{f} {totals[f] / 1e6:.2f} MB" for f in formats))
    from admbench.shards.arrow_schema import SCHEMA_VERSION

    if (verify or scene is not None) and manifest["schema_version"] != SCHEMA_VERSION:
        raise AdmbenchError(f"shards written with scene schema version {manifest['schema_version']}; this admbench "
                            f"reads version {SCHEMA_VERSION}: convert the data again (admbench convert --overwrite)",
                            root / "manifest.json")
    if verify:
        checked, problems = verify_shards(root, manifest)
        if problems:
            more = f"; and {len(problems) - 5} more" if len(problems) > 5 else ""
            raise AdmbenchError(f"{len(problems)} of {checked} shard files failed verification: "
                                + "; ".join(problems[:5]) + more)
        out.append(f"verify: {checked} files OK (size, sha256, every scene decoded and validated)")
    if scene is not None:
        found = []
        for split in manifest["splits"].values():
            for shard in split["shards"]:
                if scene in shard["seq_ids"]:
                    fmt = "parquet" if "parquet" in shard["files"] else next(iter(shard["files"]))
                    name = shard["files"][fmt]["name"]
                    found += [describe_scene(s, name) for s in _read_shard(root, fmt, name, [scene])]
        if not found:
            raise AdmbenchError(f"no scene with seq id {scene} in the manifest", root)
        out += found
    return "\n".join(out)
