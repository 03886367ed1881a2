"""Split sources: folders and streamed .tar.gz archives, member safety, discovery, real archives."""

from __future__ import annotations

import io
import random
import tarfile
from collections import Counter
from pathlib import Path

import pytest

from admbench.datasets.argoverse1.csv_reader import read_scenario
from admbench.datasets.argoverse1.sources import (
    SHARD_SPLIT_NAMES,
    ArchiveSource,
    FolderSource,
    ScenarioFile,
    discover_sources,
    split_for_reader,
)
from admbench.errors import AdmbenchError


def payload(seq_id: int) -> bytes:
    """Distinct, incompressible bytes per id, so that cutting an archive lands inside it."""
    return f"scenario {seq_id}\n".encode() + random.Random(seq_id).randbytes(700)


def make_archive(path: Path, members: list[tarfile.TarInfo | tuple[str, bytes]]) -> Path:
    """A .tar.gz of ``members``: (name, bytes) for regular files, or a prepared TarInfo."""
    with tarfile.open(path, "w:gz") as tar:
        for m in members:
            if isinstance(m, tarfile.TarInfo):
                tar.addfile(m)
            else:
                info = tarfile.TarInfo(m[0])
                info.size = len(m[1])
                tar.addfile(info, io.BytesIO(m[1]))
    return path


def directory(name: str) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type = tarfile.DIRTYPE
    return info


def special(name: str, kind: bytes, linkname: str = "") -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type = kind
    info.linkname = linkname
    return info


def official_layout(split: str, ids: list[int]) -> list[tarfile.TarInfo | tuple[str, bytes]]:
    return [directory(f"{split}/"), directory(f"{split}/data/")] + [
        (f"{split}/data/{i}.csv", payload(i)) for i in ids
    ]


def make_folder(root: Path, split: str, ids: list[int]) -> Path:
    data = root / split / "data"
    data.mkdir(parents=True)
    for i in ids:
        (data / f"{i}.csv").write_bytes(payload(i))
    return data


# --------------------------------------------------------------------------------- names


def test_split_names() -> None:
    assert SHARD_SPLIT_NAMES == {"train": "train", "val": "val", "test_obs": "test", "forecasting_sample": "sample"}
    assert [split_for_reader(s) for s in ("test_obs", "test", "forecasting_sample", "sample")] == [
        "test", "test", "sample", "sample",
    ]
    with pytest.raises(AdmbenchError, match="unknown split 'testing'"):
        split_for_reader("testing")


# -------------------------------------------------------------------------------- archives


def test_archive_streams_members(tmp_path: Path) -> None:
    path = make_archive(tmp_path / "forecasting_val_v1.1.tar.gz", official_layout("val", [30, 4, 100]))
    source = ArchiveSource(path)
    assert (source.split, source.shard_split, source.location) == ("val", "val", path)
    assert source.seq_ids() == [4, 30, 100] and len(source) == 3
    files = list(source.iter_files())
    assert [f.seq_id for f in files] == [30, 4, 100]  # member order
    assert files[0] == ScenarioFile(30, f"{path}!val/data/30.csv", payload(30))
    assert [f.seq_id for f in source.iter_files({100, 4})] == [4, 100]
    assert list(source.iter_files(set())) == []
    assert list(source.iter_files({999})) == []


def test_archive_accepts_dot_slash_and_any_name(tmp_path: Path) -> None:
    members = [directory("./"), directory("./test_obs"), ("./test_obs/data/5.csv", payload(5))]
    source = ArchiveSource(make_archive(tmp_path / "mine.tar.gz", members))
    assert source.split == "test_obs" and source.shard_split == "test"
    assert [f.data for f in source.iter_files()] == [payload(5)]


@pytest.mark.parametrize(
    ("member", "match"),
    [
        (("/train/data/1.csv", b"x"), "member '/train/data/1.csv' has an absolute path"),
        (("train/data/../../../etc/1.csv", b"x"), "has a '..' component"),
        (("../train/data/1.csv", b"x"), "has a '..' component"),
        (("train\\data\\1.csv", b"x"), "has an absolute path"),
        (special("train/data/2.csv", tarfile.SYMTYPE, "/etc/passwd"), "symbolic link to '/etc/passwd', not a regular file"),
        (special("train/data/2.csv", tarfile.LNKTYPE, "train/data/1.csv"), "hard link to 'train/data/1.csv'"),
        (special("train/data/2.csv", tarfile.CHRTYPE), "device or FIFO, not a regular file"),
        (special("train/data/2.csv", tarfile.FIFOTYPE), "device or FIFO"),
        (("train/README", b"hello"), "member 'train/README' is not train/data/<integer id>.csv"),
        (("train/data/abc.csv", b"x"), "'train/data/abc.csv' is not train/data/<integer id>.csv"),
        (("train/data/1.txt", b"x"), "is not train/data/<integer id>.csv"),
        (("train/data/sub/1.csv", b"x"), "is not train/data/<integer id>.csv"),
        (("train//data/3.csv", b"x"), "is not a plain relative path"),
        (directory("train/processed/"), "unexpected directory member 'train/processed'"),
        (("val/data/9.csv", b"x"), "member 'val/data/9.csv' is not under train/"),
        (("train/data/1.csv", b"again"), "members 'train/data/1.csv' and 'train/data/1.csv' both hold scenario 1"),
        (("train/data/001.csv", b"again"), "members 'train/data/1.csv' and 'train/data/001.csv' both hold scenario 1"),
    ],
)
def test_archive_refuses_bad_members(tmp_path: Path, member, match: str) -> None:
    path = make_archive(tmp_path / "a.tar.gz", official_layout("train", [1]) + [member])
    with pytest.raises(AdmbenchError, match=match) as info:
        list(ArchiveSource(path).iter_files())
    assert str(info.value).startswith(f"{path}: ")
    with pytest.raises(AdmbenchError, match=match) as info:  # the listing pass refuses it too
        ArchiveSource(path).seq_ids()
    assert str(info.value).startswith(f"{path}: ")


def test_archive_refuses_huge_members(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import admbench.datasets.argoverse1.sources as sources

    monkeypatch.setattr(sources, "MAX_MEMBER_BYTES", 100)
    path = make_archive(tmp_path / "a.tar.gz", official_layout("val", [1]))
    with pytest.raises(AdmbenchError, match=r"member 'val/data/1.csv' holds 711 bytes, more than a scenario CSV can \(100\)"):
        ArchiveSource(path).seq_ids()


def test_archive_split_from_first_member(tmp_path: Path) -> None:
    with pytest.raises(AdmbenchError, match="member 'data/1.csv' is not under a split folder"):
        ArchiveSource(make_archive(tmp_path / "a.tar.gz", [("data/1.csv", b"x")]))
    with pytest.raises(AdmbenchError, match="archive holds no members"):
        ArchiveSource(make_archive(tmp_path / "b.tar.gz", []))
    with pytest.raises(AdmbenchError, match="has an absolute path"):
        ArchiveSource(make_archive(tmp_path / "c.tar.gz", [("/val/data/1.csv", b"x")]))


def test_truncated_and_corrupt_archives(tmp_path: Path) -> None:
    """A truncated, cut or flipped archive is named with the member after which its stream broke."""
    good = make_archive(tmp_path / "good.tar.gz", official_layout("val", list(range(1, 40)))).read_bytes()
    for cut in (len(good) // 3, len(good) // 2, len(good) - 30, len(good) - 4):
        path = tmp_path / f"cut{cut}.tar.gz"
        path.write_bytes(good[:cut])
        with pytest.raises(AdmbenchError, match="archive is truncated or corrupt after member 'val/data/") as info:
            ArchiveSource(path, "val").seq_ids()
        assert str(info.value).startswith(f"{path}: ")
    path = tmp_path / "head.tar.gz"
    path.write_bytes(good[:20])
    with pytest.raises(AdmbenchError, match="truncated or corrupt before its first member"):
        ArchiveSource(path, "val").seq_ids()
    flipped = bytearray(good)
    for i in range(len(good) // 2, len(good) // 2 + 16):
        flipped[i] ^= 0x5A
    path = tmp_path / "flipped.tar.gz"
    path.write_bytes(bytes(flipped))
    with pytest.raises(AdmbenchError, match="truncated or corrupt|not train|not val|is not"):
        source = ArchiveSource(path, "val")
        source.seq_ids()
        list(source.iter_files())
    crc = bytearray(good)
    crc[-8] ^= 0xFF  # the gzip trailer's CRC32
    path = tmp_path / "crc.tar.gz"
    path.write_bytes(bytes(crc))
    with pytest.raises(AdmbenchError, match="truncated or corrupt after member 'val/data/39.csv'.*CRC"):
        ArchiveSource(path, "val").seq_ids()
    path = tmp_path / "plain.tar.gz"
    path.write_bytes(b"this is not gzip data at all" * 20)
    with pytest.raises(AdmbenchError, match="plain.tar.gz: (cannot read as a .tar.gz archive|archive is truncated)"):
        ArchiveSource(path)


# --------------------------------------------------------------------------------- folders


def test_folder_source(tmp_path: Path) -> None:
    data = make_folder(tmp_path, "val", [10, 2, 33])
    (data / "notes.txt").write_text("ignored")
    source = FolderSource(data, "val")
    assert source.seq_ids() == [2, 10, 33] and source.shard_split == "val"
    files = list(source.iter_files())
    assert [f.seq_id for f in files] == [2, 10, 33]
    assert files[1] == ScenarioFile(10, str(data / "10.csv"), payload(10))
    assert [f.seq_id for f in source.iter_files({33})] == [33]


def test_folder_refusals(tmp_path: Path) -> None:
    data = make_folder(tmp_path, "train", [1])
    (data / "x1.csv").write_bytes(b"")
    with pytest.raises(AdmbenchError, match=r"x1\.csv: scenario file name is not <integer id>\.csv"):
        FolderSource(data, "train").seq_ids()
    (data / "x1.csv").unlink()
    (data / "0001.csv").write_bytes(b"")
    with pytest.raises(AdmbenchError, match=r"1\.csv: duplicate scenario id 1 \(also 0001\.csv\)"):
        FolderSource(data, "train").seq_ids()
    (data / "0001.csv").unlink()
    (data / "5.csv").mkdir()
    with pytest.raises(AdmbenchError, match=r"5\.csv: not a regular file"):
        FolderSource(data, "train").seq_ids()
    with pytest.raises(AdmbenchError, match="cannot list folder"):
        FolderSource(tmp_path / "nope", "train").seq_ids()


def test_folder_refuses_symlinks_and_never_echoes_their_target(tmp_path: Path) -> None:
    secret = tmp_path / "secret.txt"
    secret.write_text("root:x:0:0:root:/root:/bin/bash\n")
    data = make_folder(tmp_path, "val", [1])
    (data / "2.csv").symlink_to(secret)
    with pytest.raises(AdmbenchError, match=r"2\.csv: is a symbolic link") as err:
        list(FolderSource(data, "val").iter_files())
    assert "root:" not in str(err.value)
    linked = tmp_path / "linked" / "val"
    linked.parent.mkdir()
    linked.symlink_to(data.parent)  # the split folder itself may be a link (the user chose it)
    (data / "2.csv").unlink()
    assert [f.seq_id for f in discover_sources([linked])["val"].iter_files()] == [1]


def test_folder_files_get_the_archive_size_cap(tmp_path: Path) -> None:
    from admbench.datasets.argoverse1.csv_reader import MAX_CSV_BYTES

    data = make_folder(tmp_path, "val", [1])
    with open(data / "3.csv", "wb") as fh:
        fh.truncate(MAX_CSV_BYTES + 1)
    with pytest.raises(AdmbenchError, match=r"3\.csv: file holds \d+ bytes, more than a scenario CSV can"):
        list(FolderSource(data, "val").iter_files())


# ------------------------------------------------------------------------------- discovery


def test_discover_root_folders_and_archives(tmp_path: Path) -> None:
    make_folder(tmp_path, "forecasting_sample", [2645])
    make_folder(tmp_path, "train", [1, 2])
    make_archive(tmp_path / "forecasting_val_v1.1.tar.gz", official_layout("val", [3]))
    make_archive(tmp_path / "forecasting_test_v1.1.tar.gz", official_layout("test_obs", [4]))
    (tmp_path / "map_files").mkdir()
    found = discover_sources([tmp_path], None)
    assert list(found) == ["train", "val", "test", "sample"]
    assert isinstance(found["train"], FolderSource) and isinstance(found["test"], ArchiveSource)
    assert found["test"].split == "test_obs"
    assert list(discover_sources([tmp_path], ["test_obs", "train"])) == ["train", "test"]
    assert list(discover_sources([tmp_path], ["sample"])) == ["sample"]
    with pytest.raises(AdmbenchError, match=r"split\(s\) val not found in the inputs \(found: train\)"):
        discover_sources([tmp_path / "train"], ["val"])
    # a split folder, a data folder and archive paths are inputs too
    assert list(discover_sources([tmp_path / "train"], None)) == ["train"]
    assert list(discover_sources([tmp_path / "train" / "data"], None)) == ["train"]
    archives = [tmp_path / "forecasting_test_v1.1.tar.gz", tmp_path / "forecasting_val_v1.1.tar.gz"]
    assert list(discover_sources(archives, None)) == ["val", "test"]


def test_discover_refusals(tmp_path: Path) -> None:
    make_folder(tmp_path, "val", [1])
    make_archive(tmp_path / "forecasting_val_v1.1.tar.gz", official_layout("val", [1]))
    with pytest.raises(AdmbenchError, match="split val found twice: .*val/data and .*forecasting_val_v1.1.tar.gz"):
        discover_sources([tmp_path], None)
    with pytest.raises(AdmbenchError, match="nope: no such file or directory"):
        discover_sources([tmp_path / "nope"], None)
    (tmp_path / "x.csv").write_text("")
    with pytest.raises(AdmbenchError, match=r"x\.csv: not a \.tar\.gz archive or a folder"):
        discover_sources([tmp_path / "x.csv"], None)
    (tmp_path / "empty").mkdir()
    with pytest.raises(AdmbenchError, match="empty: no Argoverse split folders"):
        discover_sources([tmp_path / "empty"], None)


# ------------------------------------------------------------------------------- real data

# split -> (scenes, PIT, MIA), from the pack's README
EXPECTED = {"train": (2593, 1205, 1388), "val": (396, 181, 215), "test": (208, 88, 120), "sample": (5, 2, 3)}


@pytest.mark.realdata
def test_real_pack_reads_without_error(real_root: Path) -> None:
    found = discover_sources([real_root], None)
    assert list(found) == ["train", "val", "test", "sample"]
    assert isinstance(found["sample"], FolderSource) and found["test"].split == "test_obs"
    for split, source in found.items():
        cities: Counter[str] = Counter()
        steps: Counter[int] = Counter()
        ids = []
        for f in source.iter_files():
            scene = read_scenario(f.data, name=f.name, split=source.shard_split, seq_id=f.seq_id)
            cities[scene.city] += 1
            steps[scene.timestamps.size] += 1
            ids.append(f.seq_id)
        scenes, pit, mia = EXPECTED[split]
        assert len(ids) == scenes and sorted(ids) == source.seq_ids()
        assert (cities["PIT"], cities["MIA"]) == (pit, mia)
        assert steps == Counter({20 if split == "test" else 50: scenes})
