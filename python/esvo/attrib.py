"""Attribute decoders (docs/SPEC.md §5, docs/FORMAT.md §3.4), vectorised."""

from __future__ import annotations

import numpy as np


def _normalize(v: np.ndarray, fallback) -> np.ndarray:
    v = v.astype(np.float32)
    d = (v * v).sum(axis=1, dtype=np.float32)
    ok = (d > np.float32(1e-30)) & np.isfinite(d)
    out = np.tile(np.asarray(fallback, dtype=np.float32), (v.shape[0], 1))
    r = np.float32(1.0) / np.sqrt(d[ok])
    out[ok] = v[ok] * r[:, None]
    return out


def decode_palette(colour: np.ndarray, normal: np.ndarray):
    """ABGR colour words → RGBA bytes; raw normal words (§5.3) → unit float32 vectors."""
    c = colour.astype(np.uint32)
    rgba = np.stack([(c >> s) & 0xFF for s in (0, 8, 16, 24)], axis=1).astype(np.uint8)
    w = normal.astype(np.uint32)
    t = ((w.view(np.int32) >> 31) ^ 0x7FFFFFFF).astype(np.float32)
    u = (w << 3).view(np.int32).astype(np.float32)
    v = (w << 18).view(np.int32).astype(np.float32)
    y_axis = (w & (1 << 29)) != 0
    z_axis = ~y_axis & ((w & (1 << 30)) != 0)
    vec = np.stack([t, u, v], axis=1)
    vec[y_axis] = np.stack([v, t, u], axis=1)[y_axis]
    vec[z_axis] = np.stack([u, v, t], axis=1)[z_axis]
    return rgba, _normalize(vec, [1.0, 0.0, 0.0])


def _round_div(n: np.ndarray, d: int) -> np.ndarray:
    """n/d rounded to nearest, ties away from zero (integers)."""
    return np.where(n >= 0, (2 * n + d) // (2 * d), -((-2 * n + d) // (2 * d)))


def _oct_decode(ou: np.ndarray, ov: np.ndarray, levels: int) -> np.ndarray:
    px = ou.astype(np.float32) * np.float32(2.0 / levels) - np.float32(1.0)
    py = ov.astype(np.float32) * np.float32(2.0 / levels) - np.float32(1.0)
    pz = np.float32(1.0) - np.abs(px) - np.abs(py)
    fold = pz < 0
    sx = np.where(px >= 0, np.float32(1.0), np.float32(-1.0))
    sy = np.where(py >= 0, np.float32(1.0), np.float32(-1.0))
    fx = (np.float32(1.0) - np.abs(py)) * sx
    fy = (np.float32(1.0) - np.abs(px)) * sy
    px, py = np.where(fold, fx, px), np.where(fold, fy, py)
    return _normalize(np.stack([px, py, pz], axis=1), [0.0, 0.0, 1.0])


def decode_compact6(records: np.ndarray):
    """(N, 6) uint8 records [Y, Co, Cg, u, v, material] (FORMAT §3.4.1) → RGBA bytes
    (alpha 255), unit normals, materials."""
    r = records.astype(np.int64)
    yy, c, k = 254 * r[:, 0], 255 * (r[:, 1] - 128), 255 * (r[:, 2] - 128)
    ch = lambda v: np.clip(_round_div(v, 254), 0, 255).astype(np.uint8)  # noqa: E731
    rgba = np.stack([ch(yy + c - k), ch(yy + k), ch(yy - c - k), np.full(r.shape[0], 255, np.uint8)], axis=1)
    return rgba, _oct_decode(r[:, 3], r[:, 4], 255), records[:, 5].astype(np.uint8)


def decode_compact(records: np.ndarray):
    """(N, 5) uint8 records → RGBA bytes (alpha 255), unit normals, materials."""
    r = records.astype(np.uint64)
    w = r[:, 0] | r[:, 1] << np.uint64(8) | r[:, 2] << np.uint64(16) | r[:, 3] << np.uint64(24) | r[:, 4] << np.uint64(32)
    f = lambda s: ((w >> np.uint64(s)) & np.uint64(63)).astype(np.int64)  # noqa: E731
    y = (w & np.uint64(0xFF)).astype(np.int64)
    co, cg, ou, ov = f(8), f(14), f(20), f(26)
    material = (w >> np.uint64(32)).astype(np.uint8)
    yy, c, k = 62 * y, 255 * (co - 32), 255 * (cg - 32)
    ch = lambda v: np.clip(_round_div(v, 62), 0, 255).astype(np.uint8)  # noqa: E731
    rgba = np.stack([ch(yy + c - k), ch(yy + k), ch(yy - c - k), np.full(y.size, 255, np.uint8)], axis=1)
    normal = _oct_decode(ou, ov, 63)
    return rgba, normal, material
