"""What a conversion is asked to do: :class:`ConvertOptions` (the manifest records the fields that
decide the output), the shard task, split names, and the flags that resume a run."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from typing import Any

from admbench.core.options import option
from admbench.datasets.registry import BUILTIN, get_dataset
from admbench.errors import AdmbenchError, OptionError
from admbench.scene.contract import RADIUS
from admbench.scene.splits import SPLITS, split_name

SPLIT_ORDER = SPLITS
FORMATS = ("parquet", "mcap")
BUFFER_BYTES = 128 << 20  # raw CSV bytes held for shards still waiting for files
DEFAULT_SHARD_SIZE = 512  # ~0.35 GB per worker while a shard is built (1024: ~0.55 GB)

ON_ERROR = ("fail", "skip")
# the options that decide the bytes of the output: recorded in the manifest as ``options``, in this order
RECORDED = ("splits", "shard_size", "formats", "mcap_viz", "on_error", "radius", "row_group_size", "limit",
            "dataset", "centerline")
# the command line's choices: every built-in dataset by alias and by name
DATASETS = tuple(n for d in BUILTIN for n in (d.alias, d.spec.name))
CENTERLINES = ("json", "av2")  # admbench.maps.argoverse2_archive.CENTERLINES


@dataclass(frozen=True)
class ConvertOptions:
    """How to convert: what :func:`convert` takes and what ``admbench convert``'s flags are built from.

    The fields in :data:`RECORDED` decide the output and are written to the manifest (a resumed
    or merged run must share them); the others only decide how the work is carried out."""

    splits: tuple[str, ...] | None = option(
        None, "Comma-separated splits (train,val,test_obs,forecasting_sample or test,sample); default: all found.",
        flag="--split")
    workers: int = option(1, "Worker processes.")
    shard_size: int = option(DEFAULT_SHARD_SIZE, "Scenes per shard (worker memory grows with it).")
    num_partitions: int = option(1, "Split the shards over this many independent runs (e.g. machines).")
    partition: int = option(0, "Which partition this run converts.")
    formats: tuple[str, ...] = option(FORMATS, "Comma-separated: parquet, mcap.", flag="--format")
    mcap_viz: bool = option(True, "Write the Foxglove channels (/scene/lanes, /scene/actors) into MCAP shards.")
    on_error: str = option("fail", "fail: stop at the first bad scene; skip: convert the rest and list rejects "
                           "in errors.jsonl.", choices=ON_ERROR)
    overwrite: bool = option(False, "Delete an existing run in --out and start over.")
    radius: float = option(RADIUS, "Lane radius (m) around actors (HiVT's local radius).", cli=False)
    row_group_size: int = option(1024, "Scenes per Parquet row group.", cli=False)
    limit: int | None = option(None, "First N scenes only (sorted ids, splits in order; benchmarks, quick looks).",
                               cli=False)
    progress: bool | None = option(None, "Progress (None: a bar on a terminal, a line every 10 s in a log; False: "
                                   "none).", cli=False)
    buffer_bytes: int = option(BUFFER_BYTES, "Raw CSV bytes held for shards still waiting for files.", cli=False)
    dataset: str = option("argoverse1", "av1: Argoverse 1 CSVs + --maps; av2: Argoverse 2 roots "
                          "(<split>/<scenario_id>/ folders, maps inside).", choices=DATASETS)
    centerline: str = option("json", "Argoverse 2 lane centerlines: json, the map archive's own (a lane "
                             "without one gets av2's); av2, av2's get_lane_segment_centerline for every "
                             "lane (10 points from the boundaries).", choices=CENTERLINES)

    def check(self) -> None:
        """Reject values that cannot convert, naming the field."""
        if self.shard_size < 1:
            raise OptionError("shard_size", f"must be at least 1 (got {self.shard_size})")
        if self.workers < 1:
            raise OptionError("workers", f"must be at least 1 (got {self.workers})")
        if self.num_partitions < 1:
            raise OptionError("num_partitions", f"must be at least 1 (got {self.num_partitions})")
        if not 0 <= self.partition < self.num_partitions:
            raise OptionError("partition", f"must be in [0, {self.num_partitions}) for {self.num_partitions} "
                              f"partition(s) (got {self.partition})")
        if not any(f in self.formats for f in FORMATS):
            raise OptionError("formats", f"must name at least one of {', '.join(FORMATS)}")
        if self.on_error not in ON_ERROR:
            raise OptionError("on_error", f"must be fail or skip (got {self.on_error!r})")
        if self.limit is not None and self.limit < 1:
            raise OptionError("limit", f"must be at least 1 (got {self.limit})")
        try:
            dataset = get_dataset(self.dataset)
        except AdmbenchError:
            raise OptionError("dataset", f"must be one of {', '.join(DATASETS)} (got {self.dataset!r})") from None
        if self.centerline not in CENTERLINES:
            raise OptionError("centerline", f"must be one of {', '.join(CENTERLINES)} (got {self.centerline!r})")
        if self.centerline not in dataset.centerlines:
            raise OptionError("centerline", "applies to Argoverse 2 maps only (--dataset av2)")

    def to_json(self) -> dict[str, Any]:
        """The recorded options, as the manifest stores them (``centerline`` only when not the default
        ``json``, so that runs converted without the option keep their manifests and resume)."""
        out = {name: list(v) if isinstance(v := getattr(self, name), tuple) else v for name in RECORDED}
        if out["centerline"] == "json":
            del out["centerline"]
        return out


@dataclass
class ShardTask:
    split: str
    index: int
    seq_ids: list[int]
    files: list[Any] = field(default_factory=list)  # ScenarioFile, filled while streaming
    nbytes: int = 0


def normalise_splits(names: Iterable[str] | None) -> tuple[str, ...] | None:
    """Map folder names (test_obs, forecasting_sample) to shard split names; None = every split found."""
    if names is None:
        return None
    out = []
    for name in names:
        name = name.strip()
        if not name:
            continue
        out.append(split_name(name))
    return tuple(s for s in SPLIT_ORDER if s in out)



def resume_flags(options: ConvertOptions) -> list[str]:
    """The flags, beyond --root/--maps/--out, of the ``admbench convert`` that ``options`` came from
    (every command-line option not at its default, --overwrite left out): recorded in the run file
    so that the hint of an unfinished conversion is exactly the command that resumes it."""
    words: list[str] = []
    for f in fields(ConvertOptions):
        value, default = getattr(options, f.name), f.default
        if not f.metadata.get("cli") or f.name == "overwrite" or value == default:
            continue
        flag = f.metadata.get("flag") or "--" + f.name.replace("_", "-")
        if f.name == "dataset":
            value = get_dataset(value).alias
            if value == get_dataset(default).alias:
                continue
        if isinstance(value, bool):
            words.append(flag if value else f"--no-{flag[2:]}")
        elif isinstance(value, tuple):
            words += [flag, ",".join(map(str, value))]
        else:
            words += [flag, str(value)]
    return words


def library_only(options: ConvertOptions) -> dict[str, Any]:
    """Recorded options that no flag sets, where they differ from the default (a library call's)."""
    return {f.name: getattr(options, f.name) for f in fields(ConvertOptions)
            if f.name in RECORDED and not f.metadata.get("cli") and getattr(options, f.name) != f.default}
