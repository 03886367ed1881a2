"""An independent, loop-by-loop re-statement of HiVT's ``process_argoverse`` (tests only).

The reference works from CSV-like rows (file order) with torch float32 tensors, one actor at a
time, with HiVT's own calls (0-d ``torch.atan2``/``cos``/``sin``, per-actor and per-lane
``torch.matmul``, ``torch.norm``, the official box query fed HiVT's 0-d float32 tensors).
tests/test_frames.py holds admbench's framing to it field by field, tests/test_pyg.py the
``TemporalData`` export (through :func:`hivt_process_argoverse`, the full dict HiVT returns).
"""

from __future__ import annotations

from itertools import permutations

import numpy as np
import torch

from admbench.scene.contract import TURN_DIRECTIONS
from tests.helpers.maps import ToyMap, official_lane_ids_in_xy_bbox
from tests.helpers.rows import Row


class RealMap:
    """The project's CityMap seen through the ArgoverseMap calls HiVT makes (for the reference)."""

    def __init__(self, city_map) -> None:
        self.cm = city_map
        self._rows: dict[int, int] = {}  # lane id -> table row, looked up once per lane (both calls below)

    def lane_rows_in_boxes(self, xy, radius):
        return self.cm.lane_rows_in_boxes(xy, radius)

    def __getattr__(self, name):
        return getattr(self.cm, name)

    def get_lane_ids_in_xy_bbox(self, x, y, radius: float) -> list[int]:
        return official_lane_ids_in_xy_bbox(self.cm.bboxes, self.cm.lane_ids, x, y, radius)

    def _row(self, lane_id: int) -> int:
        row = self._rows.get(lane_id)
        if row is None:
            row = self._rows[lane_id] = int(self.cm.row_of(lane_id))
        return row

    def centerline_of(self, lane_id: int) -> np.ndarray:
        return self.cm.centerline(self._row(lane_id))

    def attributes_of(self, lane_id: int) -> tuple[bool, str, bool]:
        row = self._row(lane_id)
        return (bool(self.cm.is_intersections[row]), TURN_DIRECTIONS[int(self.cm.turn_directions[row])],
                bool(self.cm.traffic_controls[row]))


def hivt_reference(rows: list[Row], amap: ToyMap, split: str, radius: float = 50.0) -> dict:
    """HiVT's process_argoverse + get_lane_features, statement by statement, on rows in file order."""
    stamps = sorted({r.ts for r in rows})
    hist = set(stamps[:20])
    actor_ids = list(dict.fromkeys(r.track for r in rows if r.ts in hist))
    rows = [r for r in rows if r.track in actor_ids]
    n = len(actor_ids)
    av_rows = [r for r in rows if r.otype == "AV"]
    origin = torch.tensor([av_rows[19].x, av_rows[19].y], dtype=torch.float)
    hv = origin - torch.tensor([av_rows[18].x, av_rows[18].y], dtype=torch.float)
    theta = torch.atan2(hv[1], hv[0])
    rot = torch.tensor([[torch.cos(theta), -torch.sin(theta)], [torch.sin(theta), torch.cos(theta)]])
    x = torch.zeros(n, 50, 2)
    pad = torch.ones(n, 50, dtype=torch.bool)
    bos = torch.zeros(n, 20, dtype=torch.bool)
    angles = torch.zeros(n)
    for node, actor in enumerate(actor_ids):
        mine = [r for r in rows if r.track == actor]
        steps = [stamps.index(r.ts) for r in mine]
        pad[node, steps] = False
        if pad[node, 19]:
            pad[node, 20:] = True
        xy = torch.from_numpy(np.stack([[r.x for r in mine], [r.y for r in mine]], axis=-1)).float()
        x[node, steps] = torch.matmul(xy - origin, rot)
        hsteps = [s for s in steps if s < 20]
        if len(hsteps) > 1:
            h = x[node, hsteps[-1]] - x[node, hsteps[-2]]
            angles[node] = torch.atan2(h[1], h[0])
        else:
            pad[node, 20:] = True
    bos[:, 0] = ~pad[:, 0]
    bos[:, 1:20] = pad[:, :19] & ~pad[:, 1:20]
    positions = x.clone()
    x[:, 20:] = torch.where((pad[:, 19].unsqueeze(-1) | pad[:, 20:]).unsqueeze(-1), torch.zeros(n, 30, 2),
                            x[:, 20:] - x[:, 19].unsqueeze(-2))
    x[:, 1:20] = torch.where((pad[:, :19] | pad[:, 1:20]).unsqueeze(-1), torch.zeros(n, 19, 2),
                             x[:, 1:20] - x[:, :19])
    x[:, 0] = 0
    rows19 = [r for r in rows if r.ts == stamps[19]]
    inds19 = [actor_ids.index(r.track) for r in rows19]
    p19 = torch.from_numpy(np.stack([[r.x for r in rows19], [r.y for r in rows19]], axis=-1)).float()
    lane_ids: set[int] = set()
    for p in p19:
        lane_ids.update(amap.get_lane_ids_in_xy_bbox(p[0], p[1], radius))
    p19 = torch.matmul(p19 - origin, rot).float()
    lp, lv, inter, turn, tc = [], [], [], [], []
    for lane_id in lane_ids:
        c = torch.from_numpy(np.ascontiguousarray(amap.centerline_of(lane_id)[:, :2])).float()
        c = torch.matmul(c - origin, rot)
        lp.append(c[:-1])
        lv.append(c[1:] - c[:-1])
        a = amap.attributes_of(lane_id)
        k = len(c) - 1
        inter.append(int(a[0]) * torch.ones(k, dtype=torch.uint8))
        turn.append(TURN_DIRECTIONS.index(a[1]) * torch.ones(k, dtype=torch.uint8))
        tc.append(int(a[2]) * torch.ones(k, dtype=torch.uint8))
    out = {"x": x[:, :20], "y": None if split == "test" else x[:, 20:], "positions": positions,
           "padding_mask": pad, "bos_mask": bos, "rotate_angles": angles, "theta": theta,
           "origin": origin, "lane_ids": list(lane_ids)}
    if not lp:
        out.update(lane_positions=torch.zeros(0, 2), lane_vectors=torch.zeros(0, 2),
                   lane_actor_index=torch.zeros(2, 0, dtype=torch.long), lane_actor_vectors=torch.zeros(0, 2),
                   is_intersections=torch.zeros(0), turn_directions=torch.zeros(0), traffic_controls=torch.zeros(0))
        return out
    lp, lv = torch.cat(lp), torch.cat(lv)
    # HiVT's list(product(torch.arange(segments), node_inds)): every (segment, actor) pair, segment-major
    index = torch.cartesian_prod(torch.arange(lp.size(0)), torch.tensor(inds19, dtype=torch.long)).reshape(-1, 2).t()
    vec = lp.repeat_interleave(len(inds19), dim=0) - p19.repeat(lp.size(0), 1)
    keep = torch.norm(vec, p=2, dim=-1) < radius
    out.update(lane_positions=lp, lane_vectors=lv, lane_actor_index=index[:, keep], lane_actor_vectors=vec[keep],
               is_intersections=torch.cat(inter), turn_directions=torch.cat(turn), traffic_controls=torch.cat(tc))
    return out


def real_rows(data: bytes) -> tuple[list[Row], str]:
    """A real CSV's rows in file order, parsed with the csv module (independent of csv_reader)."""
    import csv
    import io

    reader = csv.DictReader(io.StringIO(data.decode()))
    rows, city = [], None
    for r in reader:
        rows.append(Row(float(r["TIMESTAMP"]), r["TRACK_ID"], r["OBJECT_TYPE"], float(r["X"]), float(r["Y"])))
        city = city or r["CITY_NAME"]
    return rows, city


def real_pack_csvs(root):
    """(split, name, bytes) of every CSV of the shared pack: val and test_obs archives, the sample."""
    import tarfile

    for archive, split in (("forecasting_val_mini.tar.gz", "val"), ("forecasting_test_mini.tar.gz", "test")):
        with tarfile.open(root / archive) as tar:
            for member in tar:
                if member.isfile() and member.name.endswith(".csv"):
                    yield split, member.name, tar.extractfile(member).read()
    for path in sorted((root / "forecasting_sample" / "data").glob("*.csv")):
        yield "sample", str(path.relative_to(root)), path.read_bytes()


class PackReferences:
    """:func:`hivt_reference` of each scene of the real pack on its real map, computed on first use and
    kept: tests/test_frames.py and tests/test_pyg.py both hold admbench to it on all 609 scenes, and
    the reference (one actor, one lane at a time) is most of their time. Callers only read it."""

    def __init__(self, root) -> None:
        from admbench.maps.hdmap import HDMap

        hd = HDMap(root / "map_files")
        self.root = root
        self.maps = {city: RealMap(hd.city(city)) for city in ("PIT", "MIA")}
        self._kept: dict[tuple[str, str], tuple[list[Row], str, dict]] = {}

    def __iter__(self):
        """(split, name, bytes, rows, city, reference) of every CSV of the pack, in real_pack_csvs' order."""
        for split, name, data in real_pack_csvs(self.root):
            yield (split, name, data, *self.rows_and_reference(split, name, data))

    def rows_and_reference(self, split: str, name: str, data: bytes) -> tuple[list[Row], str, dict]:
        kept = self._kept.get((split, name))
        if kept is None:
            rows, city = real_rows(data)
            kept = self._kept[split, name] = (rows, city, hivt_reference(rows, self.maps[city], split))
        return kept


def hivt_process_argoverse(rows: list[Row], amap, split: str, seq_id: int, city: str,
                           radius: float = 50.0, ref: dict | None = None) -> dict:
    """The dict HiVT's ``process_argoverse`` returns (its keys, shapes and dtypes), from
    :func:`hivt_reference` (``ref``, when already computed for these rows, map, split and radius)
    and the statements of HiVT's function that it does not restate."""
    ref = hivt_reference(rows, amap, split, radius) if ref is None else ref
    stamps = sorted({r.ts for r in rows})
    hist = set(stamps[:20])
    actor_ids = list(dict.fromkeys(r.track for r in rows if r.ts in hist))
    n = len(actor_ids)
    first = {otype: next(r.track for r in rows if r.otype == otype and r.track in actor_ids)
             for otype in ("AV", "AGENT")}
    return {
        "x": ref["x"],
        "positions": ref["positions"],
        "edge_index": torch.LongTensor(list(permutations(range(n), 2))).t().contiguous(),
        "y": ref["y"],
        "num_nodes": n,
        "padding_mask": ref["padding_mask"],
        "bos_mask": ref["bos_mask"],
        "rotate_angles": ref["rotate_angles"],
        "lane_vectors": ref["lane_vectors"],
        "is_intersections": ref["is_intersections"],
        "turn_directions": ref["turn_directions"],
        "traffic_controls": ref["traffic_controls"],
        "lane_actor_index": ref["lane_actor_index"],
        "lane_actor_vectors": ref["lane_actor_vectors"],
        "seq_id": int(seq_id),
        "av_index": actor_ids.index(first["AV"]),
        "agent_index": actor_ids.index(first["AGENT"]),
        "city": city,
        "origin": ref["origin"].unsqueeze(0),
        "theta": ref["theta"],
    }
