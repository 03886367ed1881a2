"""``admbench convert``: Argoverse 1 CSVs (folders or official archives) or Argoverse 2 scenario
folders -> scene shards + manifest.

How the work is cut and why:

* **Shards are fixed by the data, not by the run.** Per split the seq ids are sorted and cut into
  chunks of ``shard_size``; shard ``k`` of the run's global list (splits in order train, val,
  test, sample) belongs to partition ``k % P``. A rerun, a resumed run and ``P`` partitions merged
  therefore produce the same files, and no scene can land in two shards.
* **A shard is the unit of work.** The parent streams member bytes out of each source (an
  archive is read once per pass, in place) and hands a shard's files to a worker as soon as all
  of them have arrived; at most ``workers + 1`` shards are in flight and the bytes buffered for
  incomplete shards are capped (:data:`BUFFER_BYTES`), so memory does not grow with the dataset.
  A shard whose first file arrives when the buffer is full is left for another pass over the
  source (an archive sorted by id, as the official ones are, needs one pass). When there are
  fewer shards than twice the workers (a small dataset), a shard's files are cut into pieces that
  several workers convert; one worker then writes the shard from the pieces' scenes, in file
  order, so the files are those of one worker (the scenes cross process boundaries twice, ~1.8 ms
  of pickling per AV2 scene, which is why large runs keep whole shards).
* **Workers** load the HD map lazily, once per city each, and write each shard's files under a
  temporary name, rename them, then write a sidecar ``O/.convert/<split>-<NNNNN>.json`` with
  sizes and sha256. A shard is done exactly when its sidecar checks out, so a run killed at any
  moment (``kill -9`` included) and started again redoes only unfinished shards.
* ``on_error="fail"`` stops at the first bad scene, naming it, and never writes that shard;
  ``"skip"`` writes the shard without it and lists it in ``<split>/errors.jsonl``.
* **Argoverse 2** (``dataset="av2"``): the inputs are AV2 roots (``<split>/<scenario_id>/``) and
  the maps come with the scenarios, so there is no ``maps`` argument and no map to load per
  worker. The parent only lists the folders (seq id = the UUID's first 60 bits); a worker reads a
  scenario's Parquet and map archive in place. Everything else (shards, sidecars, resume,
  partitions, merge) is the same; the manifest and the recorded options carry the ``dataset``.

The job is cut by stage, one module each: :mod:`~admbench.convert.options` (what to do),
:mod:`~admbench.convert.plan` (refusals and shard planning), :mod:`~admbench.convert.scenes` (the
per-scene path), :mod:`~admbench.convert.worker` and :mod:`~admbench.convert.pool` (the processes),
:mod:`~admbench.convert.stream` (feeding them), :mod:`~admbench.convert.write` and
:mod:`~admbench.convert.resume` (shard files, manifest, resume), :mod:`~admbench.convert.run` (the
job) and :mod:`~admbench.convert.merge` (partitions combined). This module is the public face.
"""

from admbench.convert.merge import merge
from admbench.convert.options import (
    BUFFER_BYTES,
    CENTERLINES,
    DATASETS,
    DEFAULT_SHARD_SIZE,
    FORMATS,
    ON_ERROR,
    RECORDED,
    SPLIT_ORDER,
    ConvertOptions,
    ShardTask,
    library_only,
    normalise_splits,
    resume_flags,
)
from admbench.convert.plan import (
    MIN_PIECE,
    pieces_per_shard,
    plan_shards,
    refuse_av2_as_av1,
    refuse_shared_scenarios,
)
from admbench.convert.pool import _mp_context, _Runner
from admbench.convert.run import convert
from admbench.convert.scenes import convert_files, convert_scene, scene_stages
from admbench.convert.worker import _init_worker, _load_maps
from admbench.convert.write import convert_shard, write_shard
from admbench.shards.manifest import FORMAT_SUFFIX

__all__ = ["BUFFER_BYTES", "CENTERLINES", "DATASETS", "DEFAULT_SHARD_SIZE", "FORMATS", "FORMAT_SUFFIX",
           "MIN_PIECE", "ON_ERROR", "RECORDED", "SPLIT_ORDER",
           "ConvertOptions", "ShardTask", "_Runner", "_init_worker", "_load_maps", "_mp_context", "convert",
           "convert_files", "convert_scene", "convert_shard", "library_only", "merge", "normalise_splits",
           "pieces_per_shard", "plan_shards", "refuse_av2_as_av1", "refuse_shared_scenarios", "resume_flags",
           "scene_stages", "write_shard"]
