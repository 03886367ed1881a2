"""The CSV reader's words as integers: short OBJECT_TYPE and CITY_NAME fields packed into 8-byte
words and found by binary search, TRACK_IDs hashed word by word and grouped by one sort."""

from __future__ import annotations

import numpy as np

from admbench.scene import OBJECT_TYPES

CITIES = ("MIA", "PIT")
MAX_ID = 256  # longest TRACK_ID accepted, in bytes (official ids have 36)
# odd 64-bit multipliers for the TRACK_ID hash, one per 8-byte word (wrapping uint64 arithmetic)
MIX = (np.arange(1, MAX_ID // 8 + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)) | np.uint64(1)
# LOW_BYTES[n] keeps the low n bytes of a little-endian word; n = 9 stands for "longer than 8"
LOW_BYTES = np.array([(1 << (8 * n)) - 1 for n in range(9)] + [0], dtype=np.uint64)


def group_codes(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dense group codes for equal keys (one sort), and the first row of each group."""
    order = np.argsort(keys)
    ranked = keys[order]
    new_group = np.empty(keys.size, dtype=bool)
    new_group[0] = True
    np.not_equal(ranked[1:], ranked[:-1], out=new_group[1:])
    codes = np.empty(keys.size, dtype=np.int64)
    codes[order] = np.cumsum(new_group) - 1
    first = np.full(int(new_group.sum()), keys.size, dtype=np.int64)
    np.minimum.at(first, codes, np.arange(keys.size))
    return codes, first


def pack_word(word: str) -> int:
    """The little-endian integer of a word of at most 8 bytes, zero padded."""
    return int.from_bytes(word.encode().ljust(8, b"\0"), "little")


# every OBJECT_TYPE then every CITY_NAME word, packed and sorted for a binary search
WORDS = [(pack_word(w), i) for i, w in enumerate(OBJECT_TYPES + CITIES)]
WORD_KEYS = np.array([k for k, _ in sorted(WORDS)], dtype=np.uint64)
WORD_INDEX = np.array([i for _, i in sorted(WORDS)], dtype=np.int64)
