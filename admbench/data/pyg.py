"""admbench shards as PyTorch Geometric data: HiVT's ``TemporalData``, field for field.

HiVT (and the models built on its code) train on ``TemporalData`` objects that its
``process_argoverse`` writes to a ``.pt`` cache, one per scene. admbench's scenes are framed by the
same arithmetic bit for bit (:mod:`admbench.scene.frames`), so a shard row holds every number of
that object; this module assembles it, with HiVT's keys and dtypes:

==================== ======================= ==========================================
key                  dtype, shape            from the scene
==================== ======================= ==========================================
x                    float32 [N, H, 2]       history step displacements
positions            float32 [N, S, 2]       scene-frame positions
edge_index           int64 [2, N (N - 1)]    every ordered actor pair, ``permutations`` order
y                    float32 [N, F, 2]       future offsets (absent for the test split)
num_nodes            int                     N
padding_mask         bool [N, S]
bos_mask             bool [N, H]
rotate_angles        float32 [N]
lane_vectors         float32 [L, 2]
is_intersections     uint8 [L]
turn_directions      uint8 [L]               0 NONE, 1 LEFT, 2 RIGHT
traffic_controls     uint8 [L]
lane_actor_index     int64 [2, E]            (lane segment, actor)
lane_actor_vectors   float32 [E, 2]
seq_id, av_index,    int
agent_index
city                 str
origin               float32 [1, 2]          the AV's city position, rounded as HiVT's
theta                float32 0-d
==================== ======================= ==========================================

H, F, S are the shards' dataset's (20, 30, 50 for Argoverse 1; Argoverse 2 shards give the same
layout on 50, 60, 110). Batching follows PyG's rules as HiVT relies on them: ``edge_index``,
``av_index`` and ``agent_index`` are shifted by the nodes before them, ``lane_actor_index`` by
(lane segments, nodes) (:meth:`TemporalData.__inc__`), so a ``torch_geometric.loader.DataLoader``
batch is what HiVT's model consumes. Two differences from HiVT's own output, both where HiVT's
code fails or degenerates: a scene without lanes in range has empty lane arrays (HiVT's
``torch.cat`` raises), and a one-actor scene has an ``edge_index`` of shape [2, 0] (HiVT's is [0]).

``torch_geometric`` is an optional dependency (``pip install 'admbench[pyg]'``).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import torch

from admbench.errors import AdmbenchError
from admbench.scene.contract import Scene
from admbench.shards.arrow_decode import SceneColumns

try:
    from torch_geometric.data import Data as _Data
    from torch_geometric.data import Dataset as _Dataset
except ImportError:  # the module still imports; using it says what to install
    _Data = _Dataset = None

_MISSING = "admbench.data.pyg needs torch_geometric (pip install 'admbench[pyg]')"


def _require() -> None:
    if _Data is None:
        raise AdmbenchError(_MISSING)


if _Data is not None:

    class TemporalData(_Data):
        """HiVT's scene object: a PyG ``Data`` whose ``lane_actor_index`` batches as (lanes, nodes)."""

        def __inc__(self, key: str, value: Any, *args: Any, **kwargs: Any) -> Any:
            if key == "lane_actor_index":
                return torch.tensor([[self["lane_vectors"].size(0)], [self.num_nodes]])
            return super().__inc__(key, value, *args, **kwargs)
else:  # pragma: no cover - without torch_geometric
    TemporalData = None  # type: ignore[assignment,misc]


@lru_cache(maxsize=256)
def _pairs(n: int) -> torch.Tensor:
    """[2, n (n - 1)]: (i, j) for every i != j, i major (``itertools.permutations(range(n), 2)``)."""
    idx = np.arange(n, dtype=np.int64)
    rows, cols = np.repeat(idx, n), np.tile(idx, n)
    keep = rows != cols
    return torch.from_numpy(np.stack([rows[keep], cols[keep]]))


def edge_index(n: int) -> torch.Tensor:
    """HiVT's fully connected actor graph of ``n`` actors (a fresh tensor)."""
    return _pairs(n).clone()


def _uint8(values: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.asarray(values).astype(np.uint8))


def _make(fields: dict[str, Any]) -> TemporalData:
    _require()
    return TemporalData(**fields)


def temporal_data(scene: Scene) -> TemporalData:
    """One :class:`~admbench.scene.contract.Scene` as HiVT's ``TemporalData``."""
    n = scene.num_actors

    def t(values: np.ndarray, dtype: Any) -> torch.Tensor:  # a copy: the scene's arrays stay its own
        return torch.from_numpy(np.array(values, dtype=dtype))

    fields = {
        "x": t(scene.x, np.float32),
        "positions": t(scene.positions, np.float32),
        "edge_index": edge_index(n),
        "num_nodes": n,
        "padding_mask": t(scene.padding_mask, bool),
        "bos_mask": t(scene.bos_mask, bool),
        "rotate_angles": t(scene.rotate_angles, np.float32),
        "lane_vectors": t(scene.lane_vectors, np.float32),
        "is_intersections": _uint8(scene.is_intersections),
        "turn_directions": _uint8(scene.turn_directions),
        "traffic_controls": _uint8(scene.traffic_controls),
        "lane_actor_index": t(scene.lane_actor_index, np.int64),
        "lane_actor_vectors": t(scene.lane_actor_vectors, np.float32),
        "seq_id": int(scene.seq_id),
        "av_index": int(scene.av_index),
        "agent_index": int(scene.agent_index),
        "city": scene.city,
        "origin": torch.tensor(np.asarray(scene.origin, dtype=np.float64), dtype=torch.float32).reshape(1, 2),
        "theta": torch.tensor(scene.theta, dtype=torch.float32),
    }
    if scene.y is not None:
        fields["y"] = t(scene.y, np.float32)
    return _make(fields)


def from_columns(cols: SceneColumns, i: int) -> TemporalData:
    """Scene ``i`` of decoded shard columns as ``TemporalData``: slices of the columns, no Scene object.

    Each tensor owns a copy of its slice (as a scene read from HiVT's ``.pt`` cache does), so a
    transform that edits a scene in place never reaches the decoded columns."""
    a0, a1 = int(cols.actor_ptr[i]), int(cols.actor_ptr[i + 1])
    l0, l1 = int(cols.lane_ptr[i]), int(cols.lane_ptr[i + 1])
    e0, e1 = int(cols.pair_ptr[i]), int(cols.pair_ptr[i + 1])
    n = a1 - a0
    if cols.lane_actor_vectors is None:
        raise ValueError("from_columns needs columns decoded with their lane-actor vectors")

    def t(values: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.array(values))

    fields = {
        "x": t(cols.x[a0:a1]),
        "positions": t(cols.positions[a0:a1]),
        "edge_index": edge_index(n),
        "num_nodes": n,
        "padding_mask": t(cols.padding_mask[a0:a1]),
        "bos_mask": t(cols.bos_mask[a0:a1]),
        "rotate_angles": t(cols.rotate_angles[a0:a1]),
        "lane_vectors": t(cols.lane_vectors[l0:l1]),
        "is_intersections": _uint8(cols.is_intersections[l0:l1]),
        "turn_directions": _uint8(cols.turn_directions[l0:l1]),
        "traffic_controls": _uint8(cols.traffic_controls[l0:l1]),
        "lane_actor_index": torch.from_numpy(np.stack([cols.pair_lane[e0:e1],
                                                       cols.pair_actor[e0:e1]]).astype(np.int64)),
        "lane_actor_vectors": t(cols.lane_actor_vectors[e0:e1]),
        "seq_id": int(cols.seq_id[i]),
        "av_index": int(cols.av_index[i]),
        "agent_index": int(cols.agent_index[i]),
        "city": cols.city[i],
        "origin": torch.from_numpy(cols.origin[i].astype(np.float32).reshape(1, 2)),
        "theta": torch.tensor(cols.theta[i], dtype=torch.float32),
    }
    if bool(cols.has_future[i]):
        fields["y"] = t(cols.y[a0:a1])
    return _make(fields)


class ShardDataset(_Dataset if _Dataset is not None else object):  # type: ignore[misc]
    """A split of a shard folder as a ``torch_geometric`` Dataset of :class:`TemporalData`.

    Shards are read through :class:`~admbench.shards.shardset.ShardSet` (manifest, checksums) and
    decoded once, on first use, into flat columns; ``get(i)`` slices scene ``i`` out of them. With
    ``cache=False`` only the most recently used shard stays decoded (sequential reading of a split
    larger than memory). ``transform`` is applied by PyG on every access, as in HiVT's dataset."""

    def __init__(self, shard_dir: str | Path, split: str = "train", transform: Any = None,
                 cache: bool = True) -> None:
        _require()
        from admbench.data.reader import SceneLoader

        self.loader = SceneLoader(shard_dir, split, batch_size=1, cache=False)
        self.keep_all = cache
        self._decoded: dict[int, SceneColumns] = {}
        super().__init__(None, transform=transform)

    def len(self) -> int:
        return self.loader.num_scenes_total

    @property
    def seq_ids(self) -> list[int]:
        return self.loader.shardset.seq_ids(self.loader.split)

    def _columns(self, shard: int) -> SceneColumns:
        cols = self._decoded.get(shard)
        if cols is None:
            from admbench.data.reader import _check_shapes, _decode

            cols = _decode(self.loader.shardset, self.loader.shards[shard])
            _check_shapes(cols, self.loader.paths[shard])
            if not self.keep_all:
                self._decoded.clear()
            self._decoded[shard] = cols
        return cols

    def get(self, idx: int) -> TemporalData:
        total = self.len()
        if not -total <= idx < total:
            raise IndexError(f"scene {idx} of a split of {total}")
        idx %= total
        shard = int(np.searchsorted(self.loader.shard_ptr, idx, side="right") - 1)
        return from_columns(self._columns(shard), idx - int(self.loader.shard_ptr[shard]))


def shard_temporal_data(shard_dir: str | Path, split: str = "train") -> list[TemporalData]:
    """Every scene of a split of a shard folder as ``TemporalData``, in manifest order."""
    ds = ShardDataset(shard_dir, split)
    return [ds.get(i) for i in range(ds.len())]


def _safe_classes() -> list[type]:
    """What a pickled ``TemporalData`` references, for ``torch.load(weights_only=True)``."""
    from torch_geometric.data.data import DataEdgeAttr, DataTensorAttr
    from torch_geometric.data.storage import GlobalStorage

    return [TemporalData, DataEdgeAttr, DataTensorAttr, GlobalStorage]


def save_temporal_data(data: TemporalData, path: str | Path) -> None:
    """``torch.save`` one scene, as HiVT's ``process`` writes its ``.pt`` cache (atomically)."""
    from admbench.core.atomic import write_atomic

    write_atomic(Path(path), lambda tmp: torch.save(data, tmp))


def load_temporal_data(path: str | Path) -> TemporalData:
    """One ``.pt`` scene written by :func:`save_temporal_data` (or HiVT's cache of this class),
    loaded with ``weights_only=True``: only tensors and PyG's storage classes are unpickled."""
    _require()
    try:
        with torch.serialization.safe_globals(_safe_classes()):
            return torch.load(path, weights_only=True)
    except FileNotFoundError as exc:
        raise AdmbenchError("scene file not found", path) from exc
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a bad file
        raise AdmbenchError(f"not a TemporalData file ({type(exc).__name__})", path) from exc
