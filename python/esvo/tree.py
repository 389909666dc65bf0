"""Walking the runtime words (docs/FORMAT.md §5), one level at a time with NumPy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .attrib import decode_compact, decode_compact6, decode_palette
from .container import EsvoError, EsvoFile

_POPC = np.array([bin(i).count("1") for i in range(256)], dtype=np.int64)


@dataclass
class Leaves:
    """Occupied voxels as parallel arrays, sorted by (level, morton).

    `morton` is the Morton code of the integer coordinate at the voxel's `level`
    (x bit 0, y bit 1, z bit 2 per level); `coords` the coordinate itself, in
    `0..2**level`. `node` and `child` say where the voxel is stored (parent descriptor
    dword, child index). Attributes: `stored` is the raw value (palette: colour word and
    normal word; compact: the 5 record bytes as an int), `rgba` (uint8 × 4), `normal`
    (float32 × 3, unit) and `material`; `has_attr` is False where no value is stored.
    """

    morton: np.ndarray
    level: np.ndarray
    coords: np.ndarray
    leaf: np.ndarray
    node: np.ndarray
    child: np.ndarray
    has_attr: np.ndarray
    stored: np.ndarray
    rgba: np.ndarray
    normal: np.ndarray
    material: np.ndarray

    def __len__(self) -> int:
        return len(self.morton)


def _popc_below(mask: np.ndarray, c: int) -> np.ndarray:
    return _POPC[mask & ((1 << c) - 1)]


def _fetch(words: np.ndarray, idx: np.ndarray, what: str) -> np.ndarray:
    if idx.size and (idx.min() < 0 or idx.max() >= words.size):
        bad = int(idx[(idx < 0) | (idx >= words.size)][0])
        raise EsvoError(f"{what} at dword {bad} lies outside the {words.size} words")
    return words[idx].astype(np.int64)


def _s32(v: np.ndarray) -> np.ndarray:
    return v.astype(np.uint32).view(np.int32).astype(np.int64)


def morton_decode(code: np.ndarray, level: np.ndarray) -> np.ndarray:
    """Integer coordinates (N, 3) of Morton codes at their levels."""
    out = np.zeros((code.size, 3), dtype=np.int64)
    code = code.astype(np.uint64)
    for bit in range(int(level.max()) if level.size else 0):
        for axis in range(3):
            out[:, axis] |= ((code >> np.uint64(3 * bit + axis)) & np.uint64(1)).astype(np.int64) << bit
    return out


def _attributes(f: EsvoFile, n: np.ndarray, c: np.ndarray):
    """Stored attribute of child `c` of the descriptor at `n` (FORMAT §5 step 4)."""
    w = f.words
    if f.attributes in ("compact", "compact6"):
        base = f.compact_base
        slot = n // 2
        if slot.size and slot.max() >= base.size:
            raise EsvoError("a descriptor lies past the compact base array")
        b = base[slot].astype(np.int64)
        valid = (_fetch(w, n, "descriptor") >> 8) & 0xFF
        idx = b + _POPC[valid & ((1 << c) - 1)]
        has = b != 0xFFFFFFFF
        if np.any(idx[has] >= len(f.compact_records)):
            raise EsvoError("a compact record index lies past the records")
        size = f.compact_records.shape[1]
        rec = np.zeros((n.size, size), dtype=np.uint8)
        rec[has] = f.compact_records[idx[has]]
        stored = np.zeros(n.size, dtype=np.uint64)
        for i in range(size):
            stored |= rec[:, i].astype(np.uint64) << np.uint64(8 * i)
        rgba, normal, material = (decode_compact6 if size == 6 else decode_compact)(rec)
        return has, stored, rgba, normal, material
    ph = n & ~2047
    bi = ph + _s32(_fetch(w, ph, "page header"))
    bs = bi + _s32(_fetch(w, bi + 2, "BlockInfo"))
    kind = _fetch(w, bi + 6, "AttachInfo")
    if np.any(kind != 3):
        raise EsvoError("palette mode, but a block's slot-1 attachment is not type 3")
    ad = bi + _s32(_fetch(w, bi + 7, "AttachInfo"))
    pn = _fetch(w, ad + ((n - bs) >> 1), "PaletteNode")
    has = ((pn >> c) & 1) == 1
    v = ad + (pn >> 8) + 2 * _POPC[pn & 0xFF & ((1 << c) - 1)]
    v = np.where(has, v, 0)
    colour = np.where(has, _fetch(w, v, "palette colour"), 0)
    normal_w = np.where(has, _fetch(w, v + 1, "palette normal"), 0)
    stored = (colour.astype(np.uint64) << np.uint64(32)) | normal_w.astype(np.uint64)
    rgba, normal = decode_palette(colour.astype(np.uint32), normal_w.astype(np.uint32))
    return has, stored, rgba, normal, np.zeros(n.size, dtype=np.uint8)


def walk(f: EsvoFile, leaves_only: bool = True) -> Leaves:
    """Every voxel (or leaf) of the tree, level by level, every index bounds-checked."""
    w = f.words
    nodes = np.array([f.root], dtype=np.int64)
    codes = np.array([0], dtype=np.uint64)
    limit = w.size // 2 + 1  # a tree has at most one descriptor per qword
    parts = []
    seen = 1
    for level in range(1, f.depth + 1):
        if nodes.size == 0:
            break
        x = _fetch(w, nodes, "descriptor")
        _fetch(w, nodes + 1, "descriptor")
        ptr, far = x >> 17, (x >> 16) & 1
        valid, nonleaf = (x >> 8) & 0xFF, x & 0xFF
        if np.any(nonleaf & ~valid):
            raise EsvoError("a descriptor marks an invalid child as non-leaf")
        slot = nodes + 2 * ptr
        first = np.where(far == 1, nodes + 2 * _s32(_fetch(w, np.where(far == 1, slot, nodes), "far pointer")), slot)
        next_nodes, next_codes = [], []
        for c in range(8):
            present = ((valid >> c) & 1) == 1
            is_leaf = present & (((nonleaf >> c) & 1) == 0)
            inner = present & ~is_leaf
            keep = is_leaf if leaves_only else present
            if keep.any():
                parts.append((level, c, nodes[keep], (codes[keep] << np.uint64(3)) | np.uint64(c), is_leaf[keep]))
            if inner.any():
                if level == f.depth:
                    raise EsvoError(f"a non-leaf child below the finest level {f.depth}")
                next_nodes.append(first[inner] + 2 * _popc_below(nonleaf[inner], c))
                next_codes.append((codes[inner] << np.uint64(3)) | np.uint64(c))
        nodes = np.concatenate(next_nodes) if next_nodes else np.zeros(0, dtype=np.int64)
        codes = np.concatenate(next_codes) if next_codes else np.zeros(0, dtype=np.uint64)
        seen += nodes.size
        if seen > limit:
            raise EsvoError("more descriptors than the words can hold (shared or cyclic children)")
    if not parts:
        empty = np.zeros(0, dtype=np.int64)
        return Leaves(empty.astype(np.uint64), empty, np.zeros((0, 3), np.int64), empty.astype(bool), empty, empty,
                      empty.astype(bool), empty.astype(np.uint64), np.zeros((0, 4), np.uint8),
                      np.zeros((0, 3), np.float32), empty.astype(np.uint8))
    level = np.concatenate([np.full(p[2].size, p[0], dtype=np.int64) for p in parts])
    child = np.concatenate([np.full(p[2].size, p[1], dtype=np.int64) for p in parts])
    node = np.concatenate([p[2] for p in parts])
    morton = np.concatenate([p[3] for p in parts])
    leaf = np.concatenate([p[4] for p in parts])
    order = np.lexsort((morton, level))
    level, child, node, morton, leaf = level[order], child[order], node[order], morton[order], leaf[order]
    has, stored, rgba, normal, material = _attributes(f, node, child)
    return Leaves(morton, level, morton_decode(morton, level), leaf, node, child, has, stored, rgba, normal, material)
