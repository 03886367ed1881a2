"""The :class:`Submission` interface (write, validate, score) with one class per benchmark file: the
Argoverse 1 leaderboard h5 and the Argoverse 2 challenge Parquet.

A dataset's adapter names its format (:attr:`admbench.datasets.base.Dataset.submission`);
``admbench submit`` and the pipeline take the class from :func:`for_dataset` (writing) or
:func:`for_file` (a file to check: its first bytes say which) and never branch on a dataset name."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Collection
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from admbench.datasets.registry import get_dataset
from admbench.errors import AdmbenchError
from admbench.submission.forecasts import challenge_predictions, focal_tracks, normalised_probabilities

if TYPE_CHECKING:
    from admbench.inference.predict import Predictions

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
PARQUET_MAGIC = b"PAR1"


class Submission(ABC):
    """One benchmark's submission file."""

    key: ClassVar[str]  # what a dataset adapter's ``submission`` names
    suffixes: ClassVar[tuple[str, ...]]  # the file names it takes
    what: ClassVar[str]  # "an Argoverse 1 leaderboard h5": how messages name the file written
    kind: ClassVar[str]  # "an Argoverse 1 h5": how messages name a file given to check
    server_note: ClassVar[str]  # where a file written for the test split is scored now
    checks: ClassVar[str]  # what ``submit validate`` checks, as the pipeline's report says it
    # the ``submit validate`` / ``submit score`` options of the other format, refused with one line
    validate_refuses: ClassVar[tuple[str, ...]]
    score_refuses: ClassVar[tuple[str, ...]]

    @abstractmethod
    def write(self, pred: Predictions, out: str | Path) -> Path:
        """``pred`` (the focal tracks' K forecasts) as this file, written atomically."""

    @abstractmethod
    def expected(self, shards: Path, split: str) -> Collection[Any]:
        """What a file for ``split`` of ``shards`` must cover (sequence ids, or focal tracks by scenario)."""

    @abstractmethod
    def validate(self, file: Path, expected: Collection[Any] | None, modes: int, **options: Any) -> list[str]:
        """Every problem with ``file`` (empty: valid); ``expected`` None skips the coverage check."""

    @abstractmethod
    def coverage(self, shards: Path | None, split: str, annotations: Path | None
                 ) -> tuple[Collection[Any] | None, str | None]:
        """What ``submit validate`` checks a file against, and how to name it (None: no coverage check)."""

    @abstractmethod
    def valid_line(self, expected: Collection[Any] | None, source: str | None, split: str, modes: int) -> str:
        """What ``submit validate`` says of a valid file."""

    @abstractmethod
    def written_problems(self, file: Path, pred: Predictions, shards: Path, split: str, modes: int) -> list[str]:
        """The validator's problems with a file just written from ``pred`` (every scene covered)."""

    @abstractmethod
    def score(self, file: Path, *, shards: Path | None, split: str, maps: Path | None, annotations: Path | None,
              modes: int) -> tuple[list[str], list[str]]:
        """The file scored locally: (the table's lines, notes)."""

    def refuse(self, given: dict[str, object]) -> None:
        """One line for options that belong to the other benchmark's format."""
        used = [name for name, value in given.items() if value]
        if used:
            raise AdmbenchError(f"{', '.join(used)} do(es) not apply to {self.kind} file")


class LeaderboardH5(Submission):
    """The Argoverse 1 leaderboard's h5 (argoverse-api's ``generate_forecasting_h5``)."""

    key = "h5"
    suffixes = (".h5", ".hdf5")
    what = "an Argoverse 1 leaderboard h5"
    kind = "an Argoverse 1 h5"
    server_note = ("note: the Argoverse 1 test server is gone (EvalAI shut down); score locally with "
                   "`admbench submit score` on a split with futures.")
    validate_refuses = ("--annotations",)
    checks = ("(`admbench submit validate` checks: the official layout, 6x30 rows per sequence, every test id once, "
              "probabilities summing to 1).")
    score_refuses = ("--annotations",)

    def write(self, pred: Predictions, out: str | Path) -> Path:
        from admbench.submission.argoverse1_h5 import write_submission_h5

        order = np.argsort(pred.seq_id, kind="stable")
        traj = {int(pred.seq_id[i]): pred.trajectories[i] for i in order}
        probs = None
        if pred.probabilities is not None:
            p = normalised_probabilities(pred)
            probs = {int(pred.seq_id[i]): p[i] for i in order}
        return write_submission_h5(traj, probs, out)

    def expected(self, shards: Path, split: str) -> Collection[Any]:
        from admbench.shards.shardset import ShardSet

        return ShardSet.open(shards).seq_ids(split)

    def validate(self, file: Path, expected: Collection[Any] | None, modes: int, **options: Any) -> list[str]:
        from admbench.submission.argoverse1_h5 import validate_submission

        return validate_submission(file, expected, num_modes=modes,
                                   require_probabilities=not options.get("allow_no_probabilities", False))

    def coverage(self, shards: Path | None, split: str, annotations: Path | None
                 ) -> tuple[Collection[Any] | None, str | None]:
        return (self.expected(shards, split), split) if shards is not None else (None, None)

    def valid_line(self, expected: Collection[Any] | None, source: str | None, split: str, modes: int) -> str:
        what = f"all {len(expected)} sequences of {split!r}" if expected is not None else "sequence ids not checked"
        return f"valid ({what})"

    def written_problems(self, file: Path, pred: Predictions, shards: Path, split: str, modes: int) -> list[str]:
        return self.validate(file, self.expected(shards, split), modes)

    def score(self, file: Path, *, shards: Path | None, split: str, maps: Path | None, annotations: Path | None,
              modes: int) -> tuple[list[str], list[str]]:
        if shards is None:
            raise AdmbenchError("scoring an Argoverse 1 h5 file needs --shards (a shard directory with futures)")
        from admbench.maps.load import load_city_maps
        from admbench.submission.argoverse1_h5 import score_submission

        results = score_submission(file, shards, split, city_maps=load_city_maps(maps), num_modes=modes)
        names = list(next(iter(results.values())))
        lines = ["| K | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        lines += [f"| {k} | " + " | ".join(f"{vals[n]:.4f}" for n in names) + " |" for k, vals in results.items()]
        return lines, []


class ChallengeParquet(Submission):
    """The Argoverse 2 challenge's Parquet (av2's ``ChallengeSubmission.from_parquet`` reads it)."""

    key = "parquet"
    suffixes = (".parquet",)
    what = "the Argoverse 2 challenge Parquet"
    kind = "an Argoverse 2 Parquet"
    server_note = ("note: the Argoverse 2 server is gone too; score the test split locally with "
                   "`admbench submit score FILE --annotations` on the released test annotations.")
    validate_refuses = ("--allow-no-probabilities",)
    checks = ("(the Argoverse 2 challenge Parquet, as av2's `ChallengeSubmission.from_parquet` reads it; `admbench "
              "submit validate` checks: the official columns and types, 6 rows of 60 positions per focal track, "
              "every test scenario once, probabilities summing to 1 per scenario, no tie at the top probability).")
    score_refuses = ("--shards", "--maps")

    def write(self, pred: Predictions, out: str | Path) -> Path:
        from admbench.submission.argoverse2_parquet import write_submission_parquet

        return write_submission_parquet(challenge_predictions(pred), out)

    def expected(self, shards: Path, split: str) -> Collection[Any]:
        """``{scenario_id: {focal track id}}`` of a shard split: what a submission for it covers."""
        from admbench.shards.shardset import ShardSet

        shardset = ShardSet.open(shards)
        if get_dataset(shardset.options.dataset).submission != self.key:
            raise AdmbenchError(f"holds {shardset.options.dataset} shards; an Argoverse 2 submission needs "
                                "Argoverse 2 shards", shards)
        return {str(s.scenario_id): {str(s.track_ids[s.agent_index])} for s in shardset.iter_scenes(split)}

    def validate(self, file: Path, expected: Collection[Any] | None, modes: int, **options: Any) -> list[str]:
        from admbench.submission.argoverse2_parquet import validate_submission_parquet

        return validate_submission_parquet(file, expected, num_modes=modes)

    def coverage(self, shards: Path | None, split: str, annotations: Path | None
                 ) -> tuple[Collection[Any] | None, str | None]:
        """The released annotations' focal tracks, or a shard split's."""
        from admbench.submission.argoverse2_parquet import read_annotations

        if shards is not None and annotations is not None:
            raise AdmbenchError("give --shards or --annotations, not both (each names what the file must cover)")
        if annotations is not None:
            return read_annotations(annotations).focal(), str(annotations)
        if shards is not None:
            return self.expected(shards, split), f"split {split!r} of {shards}"
        return None, None

    def valid_line(self, expected: Collection[Any] | None, source: str | None, split: str, modes: int) -> str:
        what = (f"all {len(expected)} scenarios of {source}" if expected is not None
                else "scenario ids not checked: give --shards DIR --split test, or --annotations")
        return f"valid Argoverse 2 submission, {modes} modes per track ({what})"

    def written_problems(self, file: Path, pred: Predictions, shards: Path, split: str, modes: int) -> list[str]:
        return self.validate(file, focal_tracks(pred), modes)

    def score(self, file: Path, *, shards: Path | None, split: str, maps: Path | None, annotations: Path | None,
              modes: int) -> tuple[list[str], list[str]]:
        from admbench.metrics.argoverse2 import QCNET_COLUMN, challenge_round
        from admbench.submission.argoverse2_parquet import score_submission_parquet

        if annotations is None:
            raise AdmbenchError("scoring an Argoverse 2 file needs --annotations (scenario_id, track_id, "
                                "is_focal_track, gt_trajectory_x, gt_trajectory_y)", file)
        results, notes = score_submission_parquet(file, annotations, num_modes=modes)
        qcnet = results.pop(QCNET_COLUMN[0])
        lines = ["| " + " | ".join(results) + " |", "|" + "---|" * len(results),
                 "| " + " | ".join(f"{challenge_round(v):.4f}" for v in results.values()) + " |",
                 f"minADE is the challenge's (smallest ADE of the K); QCNet's reading, the ADE of the "
                 f"min-FDE mode: {QCNET_COLUMN[0]} = {challenge_round(qcnet):.4f}"]
        return lines, list(notes)


FORMATS: dict[str, Submission] = {f.key: f for f in (LeaderboardH5(), ChallengeParquet())}


def for_dataset(dataset: str) -> Submission:
    """The submission file of ``dataset``'s benchmark, as its adapter names it."""
    return FORMATS[get_dataset(dataset).submission]


def for_file(path: Path) -> Submission:
    """The format of a file to check, from its first bytes, else from its suffix (so that a missing file
    still gets its format's own message)."""
    if path.is_file():
        with path.open("rb") as fh:
            head = fh.read(8)
        if head.startswith(PARQUET_MAGIC):
            return FORMATS["parquet"]
        if head == HDF5_SIGNATURE:
            return FORMATS["h5"]
    if path.suffix.lower() == ".parquet":
        return FORMATS["parquet"]
    if path.suffix.lower() in (".h5", ".hdf5") or not path.exists():
        return FORMATS["h5"]
    raise AdmbenchError("neither an HDF5 file (Argoverse 1) nor a Parquet file (Argoverse 2)", path)
