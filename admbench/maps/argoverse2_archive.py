"""Read an Argoverse 2 scenario's map archive, ``log_map_archive_<id>.json``: its name, its size cap,
and the choice of reader.

The fast reader (:mod:`admbench.maps.argoverse2_plain`) takes the archives as the official files
are written; anything it declines is decoded with Python's ``json`` and checked by
:func:`~admbench.maps.argoverse2_json.parse_json_map`, which names each defect. Both fill the same
:class:`~admbench.maps.argoverse2_map.Av2LogMap` (tests/test_av2_map_plain.py compares them), and
the limits below are checked on that map whichever reader made it.

Readings taken (docs/hdmap.md):

* **Centerline: the JSON's ``centerline``**, not ``ArgoverseStaticMap.get_lane_segment_centerline``
  (which re-derives one from the two boundaries with ``compute_midpoint_line``, 10 points). The
  AV2 anchors read the JSON's: QCNet's ``ArgoverseV2Dataset.process`` builds
  ``centerlines = {lane_segment['id']: Polyline.from_json_data(lane_segment['centerline'])}`` and
  its lane features use those polylines; HiVT's AV2 ports follow QCNet. The JSON's z is 0 in the
  real files (the boundaries carry the height), so only x, y are used for framing.
* **Lanes without a centerline** (the lane segments of the AV2 sensor and lidar datasets' archives,
  same schema otherwise) get av2's: ``ArgoverseStaticMap`` never reads the key, and its
  ``get_lane_segment_centerline`` derives one from the boundaries (10 points,
  :mod:`admbench.maps.av2_centerline`). ``read_av2_map(..., centerline="av2")`` (``convert
  --centerline av2``) uses av2's for every lane, for models built on av2's map API; on the real
  maps it differs from the JSON's (median 7 mm, up to 0.56 m).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from admbench.core.files import read_capped
from admbench.errors import AdmbenchError
from admbench.maps.argoverse2_json import parse_json_map
from admbench.maps.argoverse2_map import Av2LogMap
from admbench.maps.argoverse2_plain import read_plain_map
from admbench.maps.lane_index import DEFAULT_CELL_SIZE
from admbench.scene.limits import MAX_AV2_MAP_LANES, MAX_CITY_COORD

MAX_MAP_BYTES = 32 << 20
"""The largest map archive read (real ones hold 94-185 KB): a larger file is refused by its size,
before a byte is parsed."""


def map_archive_name(scenario_id: str) -> str:
    """The official file name of a scenario's map."""
    return f"log_map_archive_{scenario_id}.json"


CENTERLINES = ("json", "av2")


def read_av2_map(path: str | Path, *, scenario_id: str | None = None,
                 cell_size: float = DEFAULT_CELL_SIZE, centerline: str = "json") -> Av2LogMap:
    """Read ``log_map_archive_<id>.json``; with ``scenario_id``, the name must carry that id. The file
    must be a regular file of at most :data:`MAX_MAP_BYTES` (a symbolic link is refused unopened), and
    hold at most :data:`~admbench.scene.limits.MAX_AV2_MAP_LANES` lanes. ``centerline``: ``json`` the
    archive's own (av2's for a lane without one), ``av2`` av2's for every lane (the readings in the module docstring)."""
    if centerline not in CENTERLINES:
        raise AdmbenchError(f"unknown centerline source {centerline!r} (expected one of {', '.join(CENTERLINES)})")
    amap = _read(Path(path), scenario_id, cell_size)
    return amap.use_av2_centerlines() if centerline == "av2" else amap


def _read(path: Path, scenario_id: str | None, cell_size: float) -> Av2LogMap:
    if scenario_id is not None and path.name != map_archive_name(scenario_id):
        raise AdmbenchError(f"map file name does not match scenario {scenario_id} "
                            f"(expected {map_archive_name(scenario_id)})", path)
    data = read_capped(path, MAX_MAP_BYTES, "an AV2 map archive", follow_links=False, missing="map file not found")
    out = read_plain_map(data, str(path), cell_size)
    if out is None:
        try:  # anything the fast reader does not take: Python's json, whose checks name every defect
            doc = json.loads(data)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise AdmbenchError(f"not valid JSON ({exc})", path) from None
        except RecursionError:
            raise AdmbenchError("nested too deeply to read (arrays or objects inside one another past the JSON "
                                "reader's limit)", path) from None
        out = parse_json_map(doc, str(path), cell_size)
    if out.num_lanes > MAX_AV2_MAP_LANES:
        raise AdmbenchError(f"{out.num_lanes} lane segments, more than a scenario map holds ({MAX_AV2_MAP_LANES})",
                            path)
    boxes = out.bboxes  # a lane's box spans its centerline and boundaries; the lane grid spans the boxes
    if boxes.size and max(-boxes.min(), boxes.max()) > MAX_CITY_COORD:
        lane = int(np.flatnonzero((np.abs(boxes) > MAX_CITY_COORD).any(axis=1))[0])
        raise AdmbenchError(f"lane {out.lane_ids[lane]}: a point lies outside the city frame "
                            f"(|x|, |y| <= {MAX_CITY_COORD:.0f} m)", path)
    return out
