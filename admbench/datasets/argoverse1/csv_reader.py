"""Read one Argoverse 1 forecasting CSV into a :class:`~admbench.scene.raw.RawScene`.

The official files are plain comma-separated text with a fixed six-column header, no quoting and
one row per observed (track, timestamp). A general CSV parser spends most of its time on
generality (quoting, type inference, per-column builders), so this reader tokenises the bytes
itself with NumPy: one pass finds every separator, a reshape checks that every line has exactly
six fields, and the field boundaries become an Arrow binary array laid over the file's own
buffer (no copy). Arrow parses the three numeric columns (correctly rounded, so values are
bit-identical to Python's ``float``); track ids are read as 8-byte words, hashed and grouped by
one sort (with an exact check against collisions); the short OBJECT_TYPE and CITY_NAME fields
are packed into 8-byte integers and looked up by value. Everything after that is dense NumPy
indexing. There is no per-row Python anywhere on the success path.

Every problem a user's file can have becomes an :class:`~admbench.errors.AdmbenchError` that
names the file and, where there is one, the line: the fuzz test in tests/test_csv_reader.py holds
the reader to raising nothing else.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NoReturn

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from admbench.core.files import read_capped
from admbench.datasets.argoverse1.csv_words import (
    CITIES,
    LOW_BYTES,
    MAX_ID,
    MIX,
    WORD_INDEX,
    WORD_KEYS,
    group_codes,
)
from admbench.errors import AdmbenchError
from admbench.scene import NUM_HISTORY, NUM_STEPS, OBJECT_TYPES
from admbench.scene.limits import MAX_CITY_COORD, MAX_STEP_JUMP, MAX_TRACKS, max_rows
from admbench.scene.raw import RawScene

COLUMNS = ("TIMESTAMP", "TRACK_ID", "OBJECT_TYPE", "X", "Y", "CITY_NAME")
# shard split name -> (fewest, most) unique timestamps a file of that split may hold
TIMESTAMP_RANGE: dict[str, tuple[int, int]] = {
    "train": (NUM_STEPS, NUM_STEPS),
    "val": (NUM_STEPS, NUM_STEPS),
    "sample": (NUM_STEPS, NUM_STEPS),
    "test": (NUM_HISTORY, NUM_STEPS),
}
# steps the scene frame needs the AV at (HiVT: origin at step 19, heading from 18 -> 19)
AV_FRAME_STEPS = (NUM_HISTORY - 2, NUM_HISTORY - 1)

_COMMA, _NEWLINE = ord(","), ord("\n")
_SEP_PATTERN = np.array([_COMMA] * 5 + [_NEWLINE], dtype=np.uint8)
_AV, _AGENT = OBJECT_TYPES.index("AV"), OBJECT_TYPES.index("AGENT")
_INT_STEM = re.compile(r"[0-9]+")
MAX_CSV_BYTES = 64 << 20  # real scenario CSVs are well under 1 MB; anything larger is refused unread
# bytes a text CSV never holds: C0 controls other than tab, LF, CR, and DEL
_BINARY = np.zeros(256, dtype=bool)
_BINARY[[*range(0, 9), 11, 12, *range(14, 32), 127]] = True


def seq_id_from_name(name: str) -> int:
    """``int(stem)`` of the file a name points at (``"a.tar.gz!val/data/12.csv"`` -> 12)."""
    stem = Path(name.rsplit("!", 1)[-1]).stem
    if not _INT_STEM.fullmatch(stem):
        raise AdmbenchError(f"file name stem {stem!r} is not an integer scenario id", name)
    return int(stem)


def read_csv_file(path: str | Path, name: str | None = None, *, follow_links: bool = True) -> bytes:
    """A scenario file's bytes, refused unread when it is not a regular file or is larger than
    :data:`MAX_CSV_BYTES` (the cap archive members have): a 300 MB file is a mistake, and reading
    it first would cost a minute and gigabytes before saying so. ``follow_links=False``: a symbolic
    link is refused unopened (what split folders require)."""
    return read_capped(path, MAX_CSV_BYTES, "a scenario CSV", name=name or str(path), follow_links=follow_links)


def read_scenario(
    source: str | Path | bytes,
    *,
    name: str | None = None,
    split: str | None = "train",
    seq_id: int | None = None,
) -> RawScene:
    """Parse one Argoverse 1 forecasting CSV (a path, or its bytes) into a :class:`RawScene`.

    ``name`` is what messages and ``RawScene.source`` call the file (default: the path, or
    ``"<bytes>"``). ``split`` is a shard split name (train, val, sample: exactly 50 timestamps;
    test: 20 to 50), or None for a file whose folder names no split (20 to 50). ``seq_id``
    defaults to the integer stem of the file name. A path's name and size are checked before
    its bytes are read.
    """
    is_bytes = isinstance(source, (bytes, bytearray, memoryview))
    name = name or ("<bytes>" if is_bytes else str(source))
    if split is not None and split not in TIMESTAMP_RANGE:
        raise AdmbenchError(f"unknown split {split!r} (expected one of {', '.join(TIMESTAMP_RANGE)})", name)
    if seq_id is None:
        seq_id = seq_id_from_name(name)
    data = bytes(source) if is_bytes else read_csv_file(source, name)
    return _Parser(data, name).scene(split, seq_id)


class _Parser:
    """The state of one parse: the bytes, field boundaries, and helpers that name lines in errors."""

    def __init__(self, data: bytes, name: str) -> None:
        self.name = name
        if not data or data.isspace():
            self.fail("empty file")
        binary = np.flatnonzero(_BINARY[np.frombuffer(data, dtype=np.uint8)])
        if binary.size:
            self.fail(f"not a text CSV (binary byte 0x{data[binary[0]]:02x} at offset {int(binary[0])})")
        if b"\r" in data:  # tolerate Windows line ends; a stray lone CR stays and fails below
            data = data.replace(b"\r\n", b"\n")
        if b'"' in data:
            self.fail("quoted fields are not part of the Argoverse CSV format")
        data = data.rstrip(b"\n") + b"\n"  # trailing blank lines are tolerated
        self.data = data
        size = len(data)
        header_end = data.index(b"\n")
        self.col = self._header(data[:header_end])
        if header_end + 1 == size:
            self.fail("no data rows after the header")
        self.buf = np.frombuffer(data, dtype=np.uint8)
        body = self.buf[header_end + 1 : size]
        sep = np.flatnonzero((body == _COMMA) | (body == _NEWLINE)) + (header_end + 1)
        rows = int((self.buf[sep] == _NEWLINE).sum()) if sep.size > 6 * max_rows(NUM_STEPS) else 0
        if rows > max_rows(NUM_STEPS):  # before the fields are parsed, grouped and laid out per track
            self.fail(f"{rows} data rows, more than a scenario holds ({max_rows(NUM_STEPS)}: {MAX_TRACKS} tracks "
                      f"x {NUM_STEPS} timestamps)")
        self._check_fields(sep)
        self.n = sep.size // 6
        starts = np.empty(sep.size, dtype=np.int64)
        starts[0] = header_end + 1
        starts[1:] = sep[:-1] + 1
        self.starts = starts.reshape(self.n, 6)
        self.ends = sep.reshape(self.n, 6)
        # one Arrow array over the file's own bytes: element 2k is field k, 2k+1 the separator after it
        offsets = np.empty(2 * sep.size + 1, dtype=np.int64)
        offsets[0:-1:2] = starts
        offsets[1::2] = sep
        offsets[-1] = sep[-1] + 1
        self.fields = pa.Array.from_buffers(
            pa.large_binary(), 2 * sep.size, [None, pa.py_buffer(offsets), pa.py_buffer(data)]
        )

    # ----------------------------------------------------------------------------------- errors
    def fail(self, message: str) -> NoReturn:
        raise AdmbenchError(message, self.name)

    def field_text(self, row: int | np.integer, column: str) -> str:
        raw = self.data[self.starts[row, self.col[column]] : self.ends[row, self.col[column]]]
        text = raw.decode("utf-8", errors="replace")
        return repr(text if len(text) <= 40 else text[:40] + "...")

    @staticmethod
    def line(row: int | np.integer) -> int:
        return int(row) + 2  # line 1 is the header

    # ---------------------------------------------------------------------------------- structure
    def _header(self, header: bytes) -> dict[str, int]:
        try:
            names = header.decode("utf-8").split(",")
        except UnicodeDecodeError:
            self.fail("header is not UTF-8 text")
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            self.fail(f"header repeats column(s) {', '.join(map(repr, repeated))}")
        missing = [c for c in COLUMNS if c not in names]
        extra = [n for n in names if n not in COLUMNS]
        if missing or extra:
            parts = []
            if missing:
                parts.append(f"missing column(s) {', '.join(missing)}")
            if extra:  # a few, shortened: the first line of a wrong file is not echoed whole
                shown = [repr(n if len(n) <= 20 else n[:20] + "...") for n in extra[:3]]
                parts.append(f"unexpected column(s) {', '.join(shown)}{' ...' if len(extra) > 3 else ''}")
            self.fail(f"bad header ({'; '.join(parts)}); expected {','.join(COLUMNS)}")
        return {n: i for i, n in enumerate(names)}

    def _check_fields(self, sep: np.ndarray) -> None:
        """Every line must be exactly five commas and a newline apart."""
        chars = self.buf[sep]
        if sep.size % 6 == 0 and (chars.reshape(-1, 6) == _SEP_PATTERN).all():
            return
        line_ends = np.flatnonzero(chars == _NEWLINE)
        per_line = np.diff(np.concatenate(([-1], line_ends)))  # fields on each line
        bad = int(np.flatnonzero(per_line != 6)[0])
        self.fail(f"line {self.line(bad)} has {int(per_line[bad])} fields, expected 6")

    # ----------------------------------------------------------------------------------- columns
    def _columns(self, *columns: str) -> pa.Array:
        """The field array with only ``columns``' fields valid: Arrow kernels skip null slots, so
        a cast or hash over it touches just those fields, with no gather copy."""
        valid = np.zeros((self.n, 12), dtype=bool)
        valid[:, [2 * self.col[c] for c in columns]] = True
        bitmap = np.packbits(valid.reshape(-1), bitorder="little")
        return pa.Array.from_buffers(
            pa.large_binary(), 12 * self.n, [pa.py_buffer(bitmap), *self.fields.buffers()[1:]]
        )

    def _slots(self, out: pa.Array, dtype: type, column: str) -> np.ndarray:
        """One column's slots of a 12-per-row Arrow result (a strided view of its value buffer)."""
        values = np.frombuffer(out.buffers()[1], dtype=dtype, count=out.offset + 12 * self.n)
        return values[out.offset :].reshape(self.n, 12)[:, 2 * self.col[column]]

    def numbers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """TIMESTAMP, X, Y as float64, all finite (Arrow's parser: correctly rounded, strict syntax)."""
        names = ("TIMESTAMP", "X", "Y")
        try:
            out = pc.cast(self._columns(*names), pa.float64())
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            self._report_unparsable(names)
        values = [self._slots(out, np.float64, c) for c in names]
        for column, v in zip(names, values):
            nonfinite = ~np.isfinite(v)
            if nonfinite.any():
                row = int(np.flatnonzero(nonfinite)[0])
                self.fail(f"line {self.line(row)}: {column} {self.field_text(row, column)} is not finite")
        for column, v in zip(names[1:], values[1:]):
            absurd = np.abs(v) > MAX_CITY_COORD
            if absurd.any():
                row = int(np.flatnonzero(absurd)[0])
                self.fail(f"line {self.line(row)}: {column} {self.field_text(row, column)} is outside the "
                          f"city frame (|{column}| <= {MAX_CITY_COORD:.0f} m)")
        return values[0], values[1], values[2]

    def _report_unparsable(self, names: tuple[str, ...]) -> NoReturn:
        """Find the first field Arrow cannot parse as float64, by bisection (error path only)."""
        index = np.arange(self.n, dtype=np.int64)[:, None] * 12 + np.array([2 * self.col[c] for c in names])
        text = pc.take(self.fields, pa.array(index.reshape(-1)))  # row-major: line order
        lo, hi = 0, len(text)  # invariant: text[lo:hi] holds a failure
        while hi - lo > 1:
            mid = (lo + hi) // 2
            try:
                pc.cast(text.slice(lo, mid - lo), pa.float64())
                lo = mid
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                hi = mid
        row, column = lo // len(names), names[lo % len(names)]
        self.fail(f"line {self.line(row)}: {column} {self.field_text(row, column)} is not a number")

    def _windows(self, starts: np.ndarray, width: int) -> np.ndarray:
        """[len(starts), width] bytes from each start (a copy), zero past the end of the file."""
        padded = np.frombuffer(self.data + bytes(width), dtype=np.uint8)
        view = np.ndarray((len(self.data), width), dtype=np.uint8, buffer=padded, strides=(1, 1))
        return view[starts]

    def _keywords(self) -> tuple[np.ndarray, np.ndarray]:
        """OBJECT_TYPE as an index into OBJECT_TYPES and CITY_NAME as one into CITIES, per row.

        Both are short words, so each field is packed into one zero-padded 8-byte integer and
        looked up by value; a field longer than 8 bytes packs to 0, which matches no word.
        """
        columns = (("OBJECT_TYPE", OBJECT_TYPES), ("CITY_NAME", CITIES))
        cols = [self.col[c] for c, _ in columns]
        starts = self.starts[:, cols].T.reshape(-1)
        lengths = np.minimum(self.ends[:, cols].T.reshape(-1) - starts, 9)
        keys = self._windows(starts, 8).view("<u8")[:, 0] & LOW_BYTES[lengths]
        pos = np.minimum(np.searchsorted(WORD_KEYS, keys), WORD_KEYS.size - 1)
        index = np.where(WORD_KEYS[pos] == keys, WORD_INDEX[pos], -1).reshape(2, self.n)
        for (column, vocabulary), got, offset in zip(columns, index, (0, len(OBJECT_TYPES))):
            bad = (got < offset) | (got >= offset + len(vocabulary))
            if bad.any():
                row = int(np.flatnonzero(bad)[0])
                self.fail(
                    f"line {self.line(row)}: unknown {column} {self.field_text(row, column)} "
                    f"(expected one of {', '.join(vocabulary)})"
                )
        return index[0], index[1] - len(OBJECT_TYPES)

    def track_codes(self) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """Per-row track code, each code's first row, and the distinct TRACK_ID strings.

        Each id is read as zero-padded 8-byte words, hashed to one uint64 (a dot product with odd
        constants, plus the length) and grouped by a sort of the hashes; an exact comparison of
        every row's words with its group's first row catches collisions, which fall back to
        grouping by the bytes themselves.
        """
        starts, ends = self.starts[:, self.col["TRACK_ID"]], self.ends[:, self.col["TRACK_ID"]]
        lengths = ends - starts
        if (lengths == 0).any():
            self.fail(f"line {self.line(np.flatnonzero(lengths == 0)[0])}: empty TRACK_ID")
        longest = int(lengths.max())
        if longest > MAX_ID:
            self.fail(
                f"line {self.line(np.argmax(lengths))}: TRACK_ID of {longest} bytes "
                f"(at most {MAX_ID} supported)"
            )
        width = -(-longest // 8) * 8
        chars = self._windows(starts, width)
        if lengths.min() == longest:
            chars[:, longest:] = 0
        else:
            chars[np.arange(width)[None, :] >= lengths[:, None]] = 0
        words = chars.view("<u8")
        digest = words @ MIX[: words.shape[1]] + lengths.astype(np.uint64)
        codes, first = group_codes(digest)
        if not (np.array_equal(words, words[first[codes]]) and np.array_equal(lengths, lengths[first[codes]])):
            # two different ids share a hash (astronomically rare): group by the exact bytes instead
            exact = np.ascontiguousarray(np.concatenate([words, lengths[:, None].astype(np.uint64)], axis=1))
            _, codes = np.unique(exact.view(np.dtype((np.void, exact.shape[1] * 8))).reshape(-1), return_inverse=True)
            codes, first = group_codes(codes.reshape(-1))
        head = chars[first]
        try:
            if (head < 128).all():  # ASCII, as official ids are: decode all in one NumPy cast
                ids = head.view(f"S{width}").reshape(-1).astype(f"U{width}").tolist()
            else:
                spans = zip(starts[first].tolist(), lengths[first].tolist())
                ids = [self.data[a : a + n].decode("utf-8") for a, n in spans]
        except UnicodeDecodeError:
            self.fail("a TRACK_ID is not valid UTF-8 text")
        return codes, first, ids

    def timestamp_steps(self, t_raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sorted unique timestamps and each row's step; official files list rows in time order."""
        if t_raw.size == 1 or (t_raw[1:] >= t_raw[:-1]).all():
            change = np.empty(t_raw.size, dtype=bool)
            change[0] = True
            np.greater(t_raw[1:], t_raw[:-1], out=change[1:])
            return t_raw[change], np.cumsum(change) - 1
        timestamps, steps = np.unique(t_raw, return_inverse=True)
        return timestamps, steps.reshape(-1)

    # ------------------------------------------------------------------------------------- scene
    def scene(self, split: str | None, seq_id: int) -> RawScene:
        t_raw, x, y = self.numbers()
        codes, first_any, ids = self.track_codes()
        row_type, city_index = self._keywords()
        row_type = row_type.astype(np.int8)
        if (city_index != city_index[0]).any():
            row = int(np.flatnonzero(city_index != city_index[0])[0])
            self.fail(
                f"mixed CITY_NAME: line 2 says {self.field_text(0, 'CITY_NAME')}, "
                f"line {self.line(row)} says {self.field_text(row, 'CITY_NAME')}"
            )

        timestamps, t_idx = self.timestamp_steps(t_raw)
        num_t = timestamps.size
        lo, hi = TIMESTAMP_RANGE[split or "test"]
        if not lo <= num_t <= hi:
            want = f"exactly {lo}" if lo == hi else f"{lo} to {hi}"
            self.fail(f"{num_t} unique timestamps, split {split} needs {want}" if split else
                      f"{num_t} unique timestamps, a scenario has {want} (the file is not in a split folder)")

        # HiVT's actor order: first appearance among rows of the first 20 steps, then future-only
        k = len(ids)
        if k > MAX_TRACKS:  # before the per-(track, step) arrays, which grow as k x 50
            self.fail(f"{k} tracks, more than a scenario holds ({MAX_TRACKS})")
        observed = t_idx < NUM_HISTORY
        first_observed = np.full(k, 2 * self.n, dtype=np.int64)
        np.minimum.at(first_observed, codes[observed], np.flatnonzero(observed))
        num_observed = int((first_observed < self.n).sum())
        sort_key = np.minimum(first_observed, first_any + self.n)
        order = np.argsort(sort_key)  # keys are distinct row numbers
        rank = np.empty(k, dtype=np.int64)
        rank[order] = np.arange(k)
        actor = rank[codes]

        cell = actor * num_t + t_idx
        counts = np.bincount(cell, minlength=k * num_t)
        if counts.max() > 1:
            dup = np.flatnonzero(counts[cell] > 1)
            first, second = int(dup[0]), int(dup[np.flatnonzero(cell[dup] == cell[dup[0]])[1]])
            self.fail(
                f"lines {self.line(first)} and {self.line(second)}: track {ids[codes[first]]} has "
                f"two rows at TIMESTAMP {self.field_text(first, 'TIMESTAMP')}"
            )
        positions = np.zeros((k * num_t, 2), dtype=np.float64)
        positions[cell, 0] = x
        positions[cell, 1] = y
        valid = counts.astype(bool).reshape(k, num_t)
        self._check_jumps(positions.reshape(k, num_t, 2), valid, cell, ids, order)

        object_types = np.empty(k, dtype=np.int8)
        object_types[actor] = row_type
        mixed = object_types[actor] != row_type
        if mixed.any():
            row = int(np.flatnonzero(mixed)[0])
            self.fail(f"line {self.line(row)}: track {ids[codes[row]]} changes OBJECT_TYPE")

        agent_index = self._single_track(object_types, _AGENT, row_type, t_idx, num_t)
        av_index = self._single_track(object_types, _AV, row_type, t_idx, num_t)
        missing = [s for s in AV_FRAME_STEPS if not valid[av_index, s]]
        if missing:
            self.fail(
                f"the AV has no row at step(s) {', '.join(map(str, missing))}, needed for the scene frame"
            )
        return RawScene(
            seq_id=int(seq_id),
            city=CITIES[int(city_index[0])],
            source=self.name,
            timestamps=timestamps,
            track_ids=[ids[c] for c in order.tolist()],
            object_types=object_types,
            positions=positions.reshape(k, num_t, 2),
            valid=valid,
            av_index=av_index,
            agent_index=agent_index,
            num_observed=num_observed,
            rows_at_now=actor[t_idx == NUM_HISTORY - 1].astype(np.int64),  # file row order (HiVT's df_19)
        )

    def _check_jumps(self, positions: np.ndarray, valid: np.ndarray, cell: np.ndarray, ids: list[str],
                     order: np.ndarray) -> None:
        """No track moves more than :data:`MAX_STEP_JUMP` between two consecutive timestamps."""
        d = np.diff(positions, axis=1)
        squared = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
        both = valid[:, 1:] & valid[:, :-1]
        if squared[both].max(initial=0.0) <= MAX_STEP_JUMP**2:
            return
        actor, t = (int(i) for i in np.argwhere(both & (squared > MAX_STEP_JUMP**2))[0])
        row = int(np.flatnonzero(cell == actor * valid.shape[1] + t + 1)[0])
        self.fail(f"line {self.line(row)}: track {ids[order[actor]]} moves {squared[actor, t] ** 0.5:.1f} m in one timestep "
                  f"(at most {MAX_STEP_JUMP:.0f} m: not a physical motion)")

    def _single_track(
        self, object_types: np.ndarray, kind: int, row_type: np.ndarray, t_idx: np.ndarray, num_t: int
    ) -> int:
        """The one track of an object type; AGENT must also have exactly one row at every timestamp."""
        label = OBJECT_TYPES[kind]
        tracks = np.flatnonzero(object_types == kind)
        if tracks.size == 0:
            self.fail(f"no {label} rows")
        if kind == _AGENT:
            per_step = np.bincount(t_idx[row_type == kind], minlength=num_t)
            if (per_step != 1).any():
                step = int(np.flatnonzero(per_step != 1)[0])
                self.fail(
                    f"{int(per_step[step])} AGENT rows at step {step} (the AGENT must be one track "
                    f"present at every timestamp)"
                )
        if tracks.size > 1:
            self.fail(f"{tracks.size} tracks have OBJECT_TYPE {label}, expected one")
        return int(tracks[0])
