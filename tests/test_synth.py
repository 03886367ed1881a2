"""The synthetic Argoverse 1 root: exact formats, determinism, topology, kinematics, multimodality."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from admbench.datasets.synth import split_counts, write_synthetic_root
from admbench.datasets.synth.network import LANE_WIDTH, build_network
from admbench.datasets.synth.routes import route_library
from admbench.datasets.synth.traffic import AGENT, AV, simulate_batch
from admbench.errors import AdmbenchError
from tests.helpers.cli import main_in_process

CITIES = {"PIT": "PIT_10314", "MIA": "MIA_10316"}
HEADER = "TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME"
UUID = re.compile(r"^[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}$")
SCENES = 80


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "argoverse1"
    summary = write_synthetic_root(out, SCENES, seed=7)
    assert summary["splits"] == split_counts(SCENES, (0.7, 0.2, 0.1))
    return out


def _csvs(root: Path, split: str) -> list[Path]:
    return sorted((root / split / "data").glob("*.csv"))


def test_layout_and_split_counts(root: Path) -> None:
    assert sorted(p.name for p in root.iterdir()) == ["map_files", "test_obs", "train", "val"]
    names = sorted(p.name for p in (root / "map_files").iterdir())
    expected = sorted(
        n
        for c in CITIES.values()
        for n in (f"pruned_argoverse_{c}_vector_map.xml", f"{c}_halluc_bbox_table.npy",
                  f"{c}_tableidx_to_laneid_map.json", f"{c}_driveable_area_mat_2019_05_28.npy",
                  f"{c}_npyimage_to_city_se2_2019_05_28.npy", f"{c}_ground_height_mat_2019_05_28.npy")
    )
    assert names == expected
    counts = {s: len(_csvs(root, s)) for s in ("train", "val", "test_obs")}
    assert counts == {"train": 56, "val": 16, "test_obs": 8}
    stems = [p.stem for s in counts for p in _csvs(root, s)]
    assert all(s.isdigit() and not s.startswith("0") for s in stems)
    assert len(set(stems)) == SCENES
    assert not list(root.parent.glob(".*synth-tmp*"))


def test_split_fractions_are_configurable(tmp_path: Path) -> None:
    s = write_synthetic_root(tmp_path / "r", 20, seed=1, split_fractions=(0.5, 0.5, 0.0))
    assert s["splits"] == {"train": 10, "val": 10, "test_obs": 0}
    assert len(_csvs(tmp_path / "r", "val")) == 10 and not _csvs(tmp_path / "r", "test_obs")
    with pytest.raises(AdmbenchError):
        split_counts(10, (0.5, -0.1, 0.2))


@pytest.mark.parametrize("city", sorted(CITIES))
def test_vector_map_xml_format(root: Path, city: str) -> None:
    path = root / "map_files" / f"pruned_argoverse_{CITIES[city]}_vector_map.xml"
    text = path.read_text()
    assert text.startswith("<ArgoverseVectorMap>\n<node ") and text.endswith("</ArgoverseVectorMap>\n")
    for line in text.splitlines():  # k precedes v; nodes id x y; the official self-closing style
        if line.startswith("<tag"):
            assert re.fullmatch(r'<tag k="[a-z_]+" v="[^"]+" />', line), line
        elif line.startswith("<node"):
            assert re.fullmatch(r'<node id="\d+" x="-?[0-9.e+-]+" y="-?[0-9.e+-]+" />', line), line
    tree = ET.parse(path).getroot()
    assert tree.tag == "ArgoverseVectorMap"
    kinds = [el.tag for el in tree]
    n_nodes = kinds.count("node")
    assert set(kinds) == {"node", "way"} and kinds == ["node"] * n_nodes + ["way"] * (len(kinds) - n_nodes)
    nodes = tree[:n_nodes]
    assert [int(n.get("id")) for n in nodes] == list(range(n_nodes))
    assert all(list(n.attrib) == ["id", "x", "y"] for n in nodes)
    coords = np.array([[float(n.get("x")), float(n.get("y"))] for n in nodes])
    assert len(np.unique(coords, axis=0)) == n_nodes  # a node per distinct point, shared at joints
    ways = tree[n_nodes:]
    lane_ids = [int(w.get("lane_id")) for w in ways]
    assert len(set(lane_ids)) == len(lane_ids)
    first_use: list[int] = []
    seen: set[int] = set()
    for way in ways:
        assert list(way.attrib) == ["lane_id"]
        children = list(way)
        head = [(c.tag, c.get("k")) for c in children[:5]]
        assert head == [("tag", "has_traffic_control"), ("tag", "turn_direction"), ("tag", "is_intersection"),
                        ("tag", "l_neighbor_id"), ("tag", "r_neighbor_id")]
        assert all(list(c.attrib) == ["k", "v"] for c in children if c.tag == "tag")
        assert children[0].get("v") in ("True", "False") and children[2].get("v") in ("True", "False")
        assert children[1].get("v") in ("NONE", "LEFT", "RIGHT")
        for c in children[3:5]:
            v = c.get("v")
            assert v == "None" or (v.isdigit() and int(v) in set(lane_ids))
        rest = children[5:]
        nds = [c for c in rest if c.tag == "nd"]
        assert rest[: len(nds)] == nds and len(nds) >= 2  # nd refs, then only predecessor/successor tags
        tail = [c.get("k") for c in rest[len(nds):]]
        assert tail == sorted(tail, key=lambda k: k != "predecessor")  # predecessors, then successors
        for k in ("predecessor", "successor"):
            ids = [int(c.get("v")) for c in rest[len(nds):] if c.get("k") == k]
            assert ids == sorted(ids) and set(ids) <= set(lane_ids)
        for nd in nds:
            ref = int(nd.get("ref"))
            assert list(nd.attrib) == ["ref"] and 0 <= ref < n_nodes
            if ref not in seen:
                seen.add(ref)
                first_use.append(ref)
    assert first_use == list(range(n_nodes))  # numbered from 0 in order of first use


@pytest.mark.parametrize("city", sorted(CITIES))
def test_npy_and_json_formats(root: Path, city: str) -> None:
    c = CITIES[city]
    maps = root / "map_files"
    tree = ET.parse(maps / f"pruned_argoverse_{c}_vector_map.xml").getroot()
    nodes = {int(n.get("id")): (float(n.get("x")), float(n.get("y"))) for n in tree.iter("node")}
    ways = list(tree.iter("way"))
    table = json.loads((maps / f"{c}_tableidx_to_laneid_map.json").read_text())
    assert list(table) == [str(i) for i in range(len(ways))]
    assert all(type(v) is int for v in table.values())
    assert [table[str(i)] for i in range(len(ways))] == [int(w.get("lane_id")) for w in ways]
    bbox = np.load(maps / f"{c}_halluc_bbox_table.npy")
    assert bbox.dtype == np.float64 and bbox.shape == (len(ways), 4)
    lines = [np.array([nodes[int(nd.get("ref"))] for nd in w.iter("nd")]) for w in ways]
    want = np.array([[*(p.min(0) - 1.9), *(p.max(0) + 1.9)] for p in lines])
    np.testing.assert_array_equal(bbox, want)
    se2 = np.load(maps / f"{c}_npyimage_to_city_se2_2019_05_28.npy")
    assert se2.dtype == np.float64 and se2.shape == (3, 3)
    np.testing.assert_array_equal(se2[:2, :2], np.eye(2))
    np.testing.assert_array_equal(se2[2], [0, 0, 1])
    da = np.load(maps / f"{c}_driveable_area_mat_2019_05_28.npy")
    gh = np.load(maps / f"{c}_ground_height_mat_2019_05_28.npy")
    assert da.dtype == np.uint8 and da.ndim == 2 and set(np.unique(da)) == {0, 1}
    assert gh.shape == da.shape and gh.dtype == np.uint8 and not gh.any()
    pts = np.concatenate(lines)
    col = (np.round(pts[:, 0]) + se2[0, 2]).astype(np.int64)
    row = (np.round(pts[:, 1]) + se2[1, 2]).astype(np.int64)
    assert (col > 0).all() and (row > 0).all() and (col < da.shape[1]).all() and (row < da.shape[0]).all()
    assert da[row, col].all()  # every centerline point is on the drivable area


def test_csv_format(root: Path) -> None:
    for split, steps in (("train", 50), ("val", 50), ("test_obs", 20)):
        for path in _csvs(root, split):
            with open(path) as fh:
                assert fh.readline().rstrip("\n") == HEADER
            df = pl.read_csv(path, schema_overrides={"TRACK_ID": pl.String})
            assert df.schema == {"TIMESTAMP": pl.Float64, "TRACK_ID": pl.String, "OBJECT_TYPE": pl.String,
                                 "X": pl.Float64, "Y": pl.Float64, "CITY_NAME": pl.String}
            stamps = df["TIMESTAMP"].to_numpy()
            assert (np.diff(stamps) >= 0).all()  # rows in time order
            uniq = np.unique(stamps)
            assert len(uniq) == steps and 315e6 < uniq[0] < 316e6
            assert ((np.diff(uniq) > 0.08) & (np.diff(uniq) < 0.5)).all()
            assert df["CITY_NAME"].n_unique() == 1 and df["CITY_NAME"][0] in CITIES
            assert set(df["OBJECT_TYPE"].unique()) <= {"AV", "AGENT", "OTHERS"}
            assert all(UUID.match(t) for t in df["TRACK_ID"].unique())
            assert df.select("TRACK_ID", "TIMESTAMP").is_duplicated().sum() == 0  # one row per (track, stamp)
            av = df.filter(pl.col("OBJECT_TYPE") == "AV")
            agent = df.filter(pl.col("OBJECT_TYPE") == "AGENT")
            assert av["TRACK_ID"].unique().to_list() == ["00000000-0000-0000-0000-000000000000"]
            assert len(av) == steps and len(agent) == steps and agent["TRACK_ID"].n_unique() == 1
            first = df.filter(pl.col("TIMESTAMP") == uniq[0])
            assert first["OBJECT_TYPE"][0] == "AV"  # the AV leads every timestamp, as in real files
    stamps_text = (root / "val" / "data").glob("*.csv").__next__().read_text().splitlines()[1].split(",")[0]
    assert re.fullmatch(r"3159\d{5}\.\d+", stamps_text)  # float seconds like 315971499.0250085


def test_tracks_per_scene_like_real(root: Path) -> None:
    tracks = [pl.read_csv(p)["TRACK_ID"].n_unique() for p in _csvs(root, "train")]
    assert 5 <= min(tracks) and max(tracks) <= 140
    assert 20 <= np.median(tracks) <= 50
    partial = [(pl.read_csv(p).group_by("TRACK_ID").len()["len"] < 50).mean() for p in _csvs(root, "train")[:20]]
    assert np.mean(partial) > 0.4  # OTHERS enter and leave


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    a, b, c = (write_synthetic_root(tmp_path / n, 24, seed=s) for n, s in (("a", 3), ("b", 3), ("c", 4)))
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*") if p.is_file())
    for f in files:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f
    assert a["rows"] == b["rows"]
    csv_a = sorted((tmp_path / "a").rglob("*.csv"))
    csv_c = sorted((tmp_path / "c").rglob("*.csv"))
    assert [p.read_bytes() for p in csv_a] != [p.read_bytes() for p in csv_c]
    assert c["scenes"] == 24


@pytest.mark.parametrize("city", sorted(CITIES))
def test_topology(city: str) -> None:
    net = build_network(city)
    lengths = net.lengths()
    assert net.centerlines.shape[1] == 10
    assert 5.0 <= lengths.min() and lengths.max() <= 45.0 and 15.0 <= np.median(lengths) <= 35.0
    for i, succ in enumerate(net.successors):
        assert succ, f"lane {i} has no successor"
        for s in succ:
            assert i in net.predecessors[s]
            assert tuple(net.centerlines[i, -1]) == tuple(net.centerlines[s, 0])  # shared joint, bit for bit
    for i, preds in enumerate(net.predecessors):
        assert all(i in net.successors[p] for p in preds)
    for side in (net.l_neighbor, net.r_neighbor):
        lanes = np.flatnonzero(side >= 0)
        assert len(lanes) > 20
        for i in lanes:
            a, b = net.centerlines[i], net.centerlines[side[i]]
            gap = np.linalg.norm(a - b, axis=1)
            assert np.allclose(gap, LANE_WIDTH, atol=0.3)
            ha, hb = np.diff(a, axis=0), np.diff(b, axis=0)
            cos = (ha * hb).sum(1) / np.linalg.norm(ha, axis=1) / np.linalg.norm(hb, axis=1)
            assert (cos > np.cos(np.deg2rad(10))).all()
    for i in np.flatnonzero(net.l_neighbor >= 0):  # right-hand traffic: left of me is on my left
        a, b = net.centerlines[i], net.centerlines[net.l_neighbor[i]]
        d = a[-1] - a[0]
        off = b[5] - a[5]
        assert d[0] * off[1] - d[1] * off[0] > 0
        assert net.r_neighbor[net.l_neighbor[i]] == i
    assert {0, 1, 2} <= set(net.turn.tolist())
    assert net.is_intersection.any() and (~net.is_intersection).any()
    assert net.traffic_control.any() and (net.is_intersection & ~net.traffic_control).any()
    assert not (net.traffic_control & ~net.is_intersection).any()
    forks = [i for i, s in enumerate(net.successors) if len(s) >= 2]
    assert len(forks) > 50 and all((net.lane_junction[net.successors[i]] >= 0).all() for i in forks)
    assert np.mean([net.is_intersection[net.successors[i]].all() for i in forks]) > 0.9


def test_two_cities_differ() -> None:
    pit, mia = build_network("PIT"), build_network("MIA")
    assert pit.num_lanes != mia.num_lanes
    assert not set(pit.lane_ids.tolist()) & set(mia.lane_ids.tolist())
    assert np.abs(pit.centerlines.mean((0, 1)) - mia.centerlines.mean((0, 1))).max() > 100


@pytest.mark.parametrize("city", sorted(CITIES))
def test_kinematics_bounds(city: str) -> None:
    batch = simulate_batch(route_library(city), np.random.default_rng(5), 200)
    dt = np.diff(batch.timestamps, axis=1)[batch.scene]
    vel = np.diff(batch.clean, axis=1) / dt[..., None]
    speed = np.linalg.norm(vel, axis=-1)
    both = batch.valid[:, 1:] & batch.valid[:, :-1]
    assert speed[both].max() <= 20.0
    mid = 0.5 * (dt[:, 1:] + dt[:, :-1])
    acc = np.diff(speed, axis=1) / mid
    assert np.abs(acc[both[:, 1:] & both[:, :-1]]).max() <= 6.0
    assert (batch.speed >= 0).all() and batch.speed.max() <= 20.0
    av, agent = batch.kind == AV, batch.kind == AGENT
    assert av.sum() == agent.sum() == 200 and batch.valid[av].all() and batch.valid[agent].all()
    assert (batch.speed[agent].max(axis=1) > 1.0).mean() > 0.9  # the AGENT is (almost always) moving
    still = (batch.speed.max(axis=1) == 0).mean()
    assert 0.03 < still < 0.3  # some parked / standing actors
    # noise is small: the noisy track stays within centimetres-to-decimetres of the clean one
    err = np.linalg.norm(batch.positions - batch.clean, axis=-1)[batch.valid]
    assert np.median(err) < 0.1 and err.max() < 2.0


def test_agent_futures_fork() -> None:
    batch = simulate_batch(route_library("PIT"), np.random.default_rng(11), 300)
    assert 0.4 < batch.agent_fork.mean() < 0.95
    lib = route_library("PIT")
    # futures diverge: AGENTs entering the same lane leave it through different successors
    exits: dict[int, set[int]] = {}
    for a in batch.agent[batch.agent_fork]:
        lanes = lib.lane[batch.route[a], np.clip((batch.arc[a] / 0.5).astype(int), 0, lib.lane.shape[1] - 1)]
        for x, y in zip(lanes[19:-1], lanes[20:]):
            if x != y and len(lib.net.successors[x]) >= 2:
                exits.setdefault(int(x), set()).add(int(y))
    assert any(len(v) >= 2 for v in exits.values()) or len(exits) > 20


def test_measured_from_files(root: Path) -> None:
    from admbench.datasets.synth.stats import measure_root

    m = measure_root(root, "train")
    assert m["scenes"] == 56
    assert m["cv_fde_mean"] > 2.0  # constant velocity is clearly wrong on this world
    assert m["fork_share"] > 0.3


def test_map_loads_through_reader(root: Path) -> None:
    from admbench.maps.hdmap import HDMap

    hd = HDMap(root / "map_files")
    assert sorted(hd.available_cities()) == ["MIA", "PIT"]
    for city in CITIES:
        cm = hd.city(city)
        net = build_network(city)
        assert cm.num_lanes == net.num_lanes
        np.testing.assert_array_equal(cm.lane_ids, net.lane_ids)
        np.testing.assert_array_equal(cm.centerline_points, net.centerlines.reshape(-1, 2))
        np.testing.assert_array_equal(cm.turn_directions, net.turn)
        xy = net.centerlines[:, 5]
        assert cm.on_drivable_area(xy).all()
        rows = cm.lane_ids_in_xy_bbox(float(xy[0, 0]), float(xy[0, 1]), 5.0)
        assert net.lane_ids[0] in rows


def test_every_csv_passes_the_reader(root: Path) -> None:
    from admbench.datasets.argoverse1.csv_reader import read_scenario

    for split, reader_split, steps in (("train", "train", 50), ("val", "val", 50), ("test_obs", "test", 20)):
        for path in _csvs(root, split):
            scene = read_scenario(path, split=reader_split)
            assert scene.seq_id == int(path.stem) and len(scene.timestamps) == steps
            assert scene.valid[scene.agent_index].all() and scene.valid[scene.av_index].all()


def test_atomic_write(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import admbench.datasets.synth as synth

    calls = {"n": 0}
    real = synth.write_scene_files

    def failing(*args, **kwargs):  # noqa: ANN002, ANN003
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(synth, "write_scene_files", failing)
    with pytest.raises(KeyboardInterrupt):
        synth.write_synthetic_root(tmp_path / "out", 30, seed=0)
    assert list(tmp_path.iterdir()) == []  # neither the root nor its temporary tree
    stale = tmp_path / ".out.synth-tmp-999999999"  # a killed run's leftovers (no such process)
    (stale / "train").mkdir(parents=True)
    synth.write_synthetic_root(tmp_path / "out", 3, seed=0)
    assert not stale.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    monkeypatch.setattr(synth, "write_scene_files", real)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("x")
    with pytest.raises(AdmbenchError, match="not empty"):
        synth.write_synthetic_root(tmp_path / "full", 5, seed=0)
    synth.write_synthetic_root(tmp_path / "full", 5, seed=0, overwrite=True)
    assert not (tmp_path / "full" / "keep.txt").exists() and (tmp_path / "full" / "map_files").is_dir()


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cmd = ["synth", "--out", str(tmp_path / "r"), "--scenes", "12", "--seed", "2",
           "--val-fraction", "0.25", "--test-fraction", "0.25", "--json"]
    code, out, err = main_in_process(capsys, *cmd)
    assert code == 0, err
    summary = json.loads(out)
    assert summary["splits"] == {"train": 6, "val": 3, "test_obs": 3}
    code, _, err = main_in_process(capsys, *cmd[:2], str(tmp_path / "s"), "--val-fraction", "0.8", "--test-fraction", "0.5")
    assert code == 2 and err.count("\n") == 1 and "exceeds 1" in err


def test_actors_do_not_drive_through_each_other() -> None:
    batch = simulate_batch(route_library("MIA"), np.random.default_rng(2), 120)
    overlapping = 0
    for s in range(120):
        idx = np.flatnonzero(batch.scene == s)
        p, v = batch.clean[idx], batch.valid[idx]
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        close = ((d < 2.0) & v[:, None] & v[None]).any(-1)
        np.fill_diagonal(close, False)
        overlapping += int(close.any(1).sum())
    assert overlapping / len(batch.scene) < 0.05  # without the drop rule it is ~40%
