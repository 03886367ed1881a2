"""admbench.data.pyg: shards as HiVT's TemporalData, against a re-statement of HiVT's preprocessing.

The real Argoverse 1 pack is converted to shards and every scene read back through ShardDataset is
compared, key by key (dtype, shape, bits), with the dict HiVT's ``process_argoverse`` returns,
computed by the loop-by-loop re-statement in :mod:`tests.helpers.hivt` from the CSV rows. PyG's
batching of those objects is compared with admbench's own Batch, a small HiVT-layout
MessagePassing model takes an optimiser step on a batch, and the loader benchmark runs once.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

pytest.importorskip("torch_geometric")

from torch import nn  # noqa: E402
from torch_geometric.loader import DataLoader  # noqa: E402
from torch_geometric.nn import MessagePassing  # noqa: E402

from admbench.data.pyg import (  # noqa: E402
    ShardDataset,
    TemporalData,
    edge_index,
    load_temporal_data,
    save_temporal_data,
    shard_temporal_data,
    temporal_data,
)
from admbench.errors import AdmbenchError  # noqa: E402
from admbench.shards.write import write_shard_set  # noqa: E402
from tests.helpers.hivt import PackReferences, hivt_process_argoverse, real_pack_csvs  # noqa: E402
from tests.helpers.scenes import framed_scenes  # noqa: E402

# one worker runs this module and tests/test_frames.py (pytest-xdist): both read the conftest's hivt_pack
pytestmark = pytest.mark.xdist_group("hivt-pack")

HIVT_KEYS = ("x", "positions", "edge_index", "y", "num_nodes", "padding_mask", "bos_mask", "rotate_angles",
             "lane_vectors", "is_intersections", "turn_directions", "traffic_controls", "lane_actor_index",
             "lane_actor_vectors", "seq_id", "av_index", "agent_index", "city", "origin", "theta")


def differences(data: TemporalData, ref: dict) -> list[str]:
    """Keys where ``data`` is not HiVT's: a missing or extra key, another dtype, shape or any bit."""
    bad = [f"extra {k}" for k in sorted(set(data.keys()) - set(ref))]
    for key in HIVT_KEYS:
        mine, theirs = (data[key] if key in data else None), ref.get(key)
        if isinstance(theirs, torch.Tensor):
            if not isinstance(mine, torch.Tensor) or mine.dtype != theirs.dtype or mine.shape != theirs.shape:
                bad.append(f"{key} {getattr(mine, 'dtype', type(mine))}{tuple(getattr(mine, 'shape', ()))} "
                           f"!= {theirs.dtype}{tuple(theirs.shape)}")
            elif mine.is_floating_point():
                if not torch.equal(mine.view(torch.int32), theirs.view(torch.int32)):
                    bad.append(key)
            elif not torch.equal(mine, theirs):
                bad.append(key)
        elif type(mine) is not type(theirs) or mine != theirs:
            bad.append(f"{key} {mine!r} != {theirs!r}")
    return bad


@pytest.fixture(scope="module")
def real_shards(real_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from admbench.convert.convert import ConvertOptions, convert

    out = tmp_path_factory.mktemp("pyg") / "shards"
    roots = [real_root / "forecasting_val_mini.tar.gz", real_root / "forecasting_test_mini.tar.gz",
             real_root / "forecasting_sample"]
    convert(roots, real_root / "map_files", out, ConvertOptions(progress=False, shard_size=128))
    return out


def _compare_real(pack: PackReferences, shards: Path, per_split: int | None) -> dict[str, int]:
    datasets = {split: ShardDataset(shards, split) for split in ("val", "test", "sample")}
    where = {split: {seq: i for i, seq in enumerate(ds.seq_ids)} for split, ds in datasets.items()}
    counts: dict[str, int] = {}
    differing = []
    for split, name, data in real_pack_csvs(pack.root):
        if per_split is not None and counts.get(split, 0) >= per_split:
            continue
        seq_id = int(Path(name).stem)
        rows, city, frames = pack.rows_and_reference(split, name, data)  # on RealMap(the city's map)
        ref = hivt_process_argoverse(rows, pack.maps[city], split, seq_id, city, ref=frames)
        mine = datasets[split].get(where[split][seq_id])
        bad = differences(mine, ref)
        if bad:
            differing.append(f"{name}: {', '.join(bad)}")
        counts[split] = counts.get(split, 0) + 1
    print(f"TemporalData equal to HiVT's process_argoverse: {sum(counts.values()) - len(differing)} of "
          f"{sum(counts.values())} real scenes {counts}")
    assert differing == []
    return counts


@pytest.mark.realdata
def test_real_scenes_are_hivts_temporal_data(hivt_pack: PackReferences, real_shards: Path) -> None:
    assert _compare_real(hivt_pack, real_shards, per_split=4) == {"val": 4, "test": 4, "sample": 4}


@pytest.mark.realdata
@pytest.mark.slow
def test_every_real_scene_is_hivts_temporal_data(hivt_pack: PackReferences, real_shards: Path) -> None:
    assert _compare_real(hivt_pack, real_shards, per_split=None) == {"val": 396, "test": 208, "sample": 5}


def test_edge_index_is_permutations_order() -> None:
    from itertools import permutations

    for n in (1, 2, 5):
        assert edge_index(n).tolist() == (torch.LongTensor(list(permutations(range(n), 2))).t().tolist()
                                          if n > 1 else [[], []])
    assert edge_index(3) is not edge_index(3)  # fresh tensors: a transform may edit one


@pytest.fixture(scope="module")
def toy_shards(tmp_path_factory: pytest.TempPathFactory) -> Path:
    scenes = framed_scenes(24, seed=3, split_of=lambda i: "test" if i % 4 == 3 else "train")
    root = tmp_path_factory.mktemp("pyg-toy") / "shards"
    write_shard_set(root, {"train": [s for s in scenes if s.split == "train"],
                           "test": [s for s in scenes if s.split == "test"]}, shard_size=5)
    return root


def test_dataset_equals_scene_conversion_and_copies(toy_shards: Path) -> None:
    from admbench.shards.shardset import ShardSet

    shardset = ShardSet.open(toy_shards)
    for split in ("train", "test"):
        scenes = shardset.load_scenes(split)
        for cache in (True, False):
            ds = ShardDataset(toy_shards, split, cache=cache)
            assert len(ds) == len(scenes) and ds.seq_ids == [s.seq_id for s in scenes]
            for i in (*range(len(ds)), -1):
                ref = temporal_data(scenes[i]).to_dict()
                assert differences(ds[i], ref) == [], (split, i)
        assert ("y" in ds[0]) == (split == "train")
    ds = ShardDataset(toy_shards, "train")
    ref = temporal_data(shardset.load_scenes("train")[0]).to_dict()
    edited = ds[0]
    edited.x.add_(1.0)  # a transform editing a scene in place leaves the decoded shard as it was
    assert differences(edited, ref) == ["x"] and differences(ds[0], ref) == []
    assert [d.seq_id for d in shard_temporal_data(toy_shards, "test")] == shardset.seq_ids("test")
    with pytest.raises(IndexError):
        ds.get(len(ds))


def test_pyg_batches_are_admbenchs_batches(toy_shards: Path) -> None:
    from admbench.data.reader import SceneLoader

    ds = ShardDataset(toy_shards, "train")
    mine = next(iter(DataLoader(ds, batch_size=6, shuffle=False)))
    ours = next(iter(SceneLoader(toy_shards, "train", batch_size=6)))
    assert mine.num_graphs == ours.num_scenes == 6
    for key in ("x", "positions", "padding_mask", "bos_mask", "rotate_angles", "y", "lane_vectors",
                "lane_actor_index", "lane_actor_vectors", "agent_index", "av_index"):
        assert torch.equal(mine[key], getattr(ours, key)), key
    for key in ("is_intersections", "turn_directions", "traffic_controls"):
        assert mine[key].dtype == torch.uint8 and torch.equal(mine[key].long(), getattr(ours, key)), key
    assert torch.equal(mine.batch, ours.actor_scene) and torch.equal(mine.ptr, ours.actor_ptr)
    assert torch.equal(mine.origin, ours.origin.float()) and torch.equal(mine.theta, ours.theta.float())
    assert mine.seq_id.tolist() == ours.seq_id.tolist() and mine.city == ours.city
    # agent-agent edges: every ordered pair of actors of the same scene, none across scenes
    src, dst = mine.edge_index
    assert torch.equal(mine.batch[src], mine.batch[dst]) and not (src == dst).any()
    sizes = torch.diff(mine.ptr)
    assert mine.edge_index.shape[1] == int((sizes * (sizes - 1)).sum())


class _ActorActor(MessagePassing):
    """HiVT's agent-agent interaction in miniature: messages from neighbours' embeddings and the
    relative positions at the current step, rotated into the receiver's heading."""

    def __init__(self, hidden: int) -> None:
        super().__init__(aggr="mean")
        self.msg = nn.Sequential(nn.Linear(hidden + 2, hidden), nn.ReLU(), nn.Linear(hidden, hidden))

    def forward(self, h, rel, edge_index):
        return self.propagate(edge_index, h=h, rel=rel)

    def message(self, h_j, rel):
        return self.msg(torch.cat([h_j, rel], -1))


class _LaneActor(MessagePassing):
    """HiVT's lane-actor interaction: lane segments (bipartite source) to actors."""

    def __init__(self, hidden: int) -> None:
        super().__init__(aggr="mean")
        self.lane = nn.Embedding(3, hidden)
        self.msg = nn.Sequential(nn.Linear(4 + hidden, hidden), nn.ReLU(), nn.Linear(hidden, hidden))

    def forward(self, lane_vectors, turn, lane_actor_vectors, index, num_actors):
        x = torch.cat([lane_vectors, self.lane(turn)], -1)
        return self.propagate(index, x=(x, None), vec=lane_actor_vectors, size=(x.size(0), num_actors))

    def message(self, x_j, vec):
        return self.msg(torch.cat([x_j, vec], -1))


class HiVTLayoutModel(nn.Module):
    """A few layers in HiVT's layout, consuming the TemporalData batch fields as HiVT's model does."""

    def __init__(self, hidden: int = 16, history: int = 20, future: int = 30) -> None:
        super().__init__()
        self.history, self.future = history, future
        self.embed = nn.Sequential(nn.Linear(2 * history, hidden), nn.ReLU(), nn.Linear(hidden, hidden))
        self.aa, self.al = _ActorActor(hidden), _LaneActor(hidden)
        self.head = nn.Linear(3 * hidden, 2 * future)

    def forward(self, data) -> torch.Tensor:
        h_steps = self.history
        cos, sin = torch.cos(data.rotate_angles), torch.sin(data.rotate_angles)
        rot = torch.stack([torch.stack([cos, -sin], -1), torch.stack([sin, cos], -1)], -2)  # [N, 2, 2]
        x = torch.where(data.padding_mask[:, :h_steps, None], 0.0, data.x) @ rot
        h = self.embed(x.reshape(x.size(0), -1))
        src, dst = data.edge_index
        now = data.positions[:, h_steps - 1]
        rel = ((now[src] - now[dst])[:, None] @ rot[dst])[:, 0]
        a = self.aa(h, rel, data.edge_index)
        lanes = self.al(data.lane_vectors, data.turn_directions.long(), data.lane_actor_vectors,
                        data.lane_actor_index, data.num_nodes)
        return self.head(torch.cat([h, a, lanes], -1)).reshape(-1, self.future, 2)


def test_one_training_step_of_a_hivt_layout_model(toy_shards: Path) -> None:
    torch.manual_seed(0)
    batch = next(iter(DataLoader(ShardDataset(toy_shards, "train"), batch_size=4, shuffle=True)))
    model = HiVTLayoutModel()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-2)
    before = {k: v.clone() for k, v in model.state_dict().items()}

    def loss_of() -> torch.Tensor:
        pred = model(batch)
        mask = ~batch.padding_mask[:, 20:]
        return (torch.norm(pred - batch.y, dim=-1) * mask).sum() / mask.sum()  # HiVT's regression target

    loss = loss_of()
    opt.zero_grad()
    loss.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())  # every layer fed
    opt.step()
    assert any(not torch.equal(v, model.state_dict()[k]) for k, v in before.items())
    assert torch.isfinite(loss) and loss_of() < loss  # the step helped on this batch


def test_av2_shards_give_the_same_layout_on_their_axis(tmp_path: Path) -> None:
    from admbench.convert.convert import ConvertOptions, convert
    from admbench.shards.shardset import ShardSet
    from tests.av2_support import real_av2_root

    convert([real_av2_root()], None, tmp_path / "out", ConvertOptions(dataset="av2", splits=("val",), progress=False))
    ds = ShardDataset(tmp_path / "out", "val")
    data = ds[0]
    assert data.x.shape[1:] == (50, 2) and data.y.shape[1:] == (60, 2) and data.positions.shape[1:] == (110, 2)
    assert differences(data, temporal_data(ShardSet.open(tmp_path / "out").load_scenes("val")[0]).to_dict()) == []


def test_pt_files_round_trip_with_weights_only(toy_shards: Path, tmp_path: Path) -> None:
    data = ShardDataset(toy_shards, "train")[2]
    save_temporal_data(data, tmp_path / "a.pt")
    assert differences(load_temporal_data(tmp_path / "a.pt"), data.to_dict()) == []
    (tmp_path / "bad.pt").write_bytes(b"not a pickle")
    with pytest.raises(AdmbenchError, match="not a TemporalData file"):
        load_temporal_data(tmp_path / "bad.pt")

    class Evil:
        def __reduce__(self):
            return (os.system, ("true",))

    torch.save({"x": Evil()}, tmp_path / "evil.pt")
    with pytest.raises(AdmbenchError, match="not a TemporalData file"):  # never unpickled
        load_temporal_data(tmp_path / "evil.pt")
    with pytest.raises(AdmbenchError, match="not found"):
        load_temporal_data(tmp_path / "missing.pt")


def test_loader_bench_measures_both_datasets(toy_shards: Path) -> None:
    from admbench.bench.pyg_loader import format_pyg_report, run_pyg_loader_bench

    report = run_pyg_loader_bench(toy_shards, "train", batch_size=4, repeat=1)
    assert report["num_scenes"] == 18
    assert set(report["results"]) == {"admbench shards, first epoch", "admbench shards, later epoch",
                                      "HiVT .pt cache (torch.load)", "HiVT .pt cache, weights_only"}
    assert all(r["scenes"] == 18 and r["scenes_per_s"] > 0 for r in report["results"].values())
    assert report["pt_cache_bytes"] > report["parquet_bytes"] > 0
    assert "x HiVT's cache" in format_pyg_report(report)
