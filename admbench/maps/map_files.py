"""Reading an Argoverse 1 map folder's array and JSON files as data: ``.npy`` rasters and tables
with numbers only (never unpickled), size caps checked before a byte is read, one line per problem."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from admbench.core.files import read_capped, size_within
from admbench.errors import AdmbenchError

MAX_NPY_BYTES = 1 << 30
MAX_TABLE_INDEX_BYTES = 64 << 20


NPY_MAGIC = b"\x93NUMPY"


def npy_error(path: Path, exc: Exception) -> AdmbenchError:
    """One line for a .npy file numpy cannot read, without numpy's advice to unpickle it: a map file
    is numbers, so a file that does not start like a .npy or claims an object dtype is not one."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(NPY_MAGIC))
    except OSError as err:
        return AdmbenchError(f"cannot read the map file ({err.strerror or err})", path)
    if head != NPY_MAGIC:
        return AdmbenchError("not a .npy array file (it does not start with the .npy signature)", path)
    if "pickle" in str(exc):
        return AdmbenchError("not a numeric .npy array (its header declares Python objects, which admbench "
                             "never loads)", path)
    return AdmbenchError(f"not a readable .npy array ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})",
                         path)


def load_npy(path: Path) -> np.ndarray:
    """A map raster or table: numbers only (never pickled objects), its size checked first."""
    size_within(path, MAX_NPY_BYTES, "a map raster or table")
    try:
        return np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise AdmbenchError("map file not found", path) from None
    except (ValueError, OSError, EOFError) as exc:
        raise npy_error(path, exc) from None


def npy_header(path: Path) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of a .npy file without reading its data (the ground-height raster is unused)."""
    size_within(path, MAX_NPY_BYTES, "a map raster or table")
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
        shape, dtype = arr.shape, arr.dtype
        del arr
    except FileNotFoundError:
        raise AdmbenchError("map file not found", path) from None
    except (ValueError, OSError, EOFError) as exc:
        raise npy_error(path, exc) from None
    return tuple(shape), np.dtype(dtype)


def read_table_index(path: Path, num_rows: int) -> np.ndarray:
    """The lane id of each bbox-table row, from the city's ``tableidx_to_laneid_map`` JSON."""
    data = read_capped(path, MAX_TABLE_INDEX_BYTES, "a lane table index", missing="map file not found")
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AdmbenchError(f"not valid JSON ({exc})", path) from None
    except RecursionError:
        raise AdmbenchError("nested too deeply to read (arrays or objects inside one another past the JSON reader's limit)", path) from None
    if not isinstance(doc, dict):
        raise AdmbenchError("expected a JSON object {\"row\": lane_id}", path)
    if len(doc) != num_rows:
        raise AdmbenchError(f"has {len(doc)} entries but the bbox table has {num_rows} rows", path)
    ids = np.empty(num_rows, dtype=np.int64)
    for i in range(num_rows):  # one pass over L keys; the official API looks rows up as str(row)
        v = doc.get(str(i))
        if v is None:
            raise AdmbenchError(f"no entry for row {i!r} (keys must be \"0\"..\"{num_rows - 1}\")", path)
        if type(v) is not int or not 0 <= v < 2**63:
            raise AdmbenchError(f"row {i}: lane id {v!r} is not a non-negative integer", path)
        ids[i] = v
    return ids
