"""The `.esvo` container (docs/FORMAT.md §1–§4): header, section table, sections."""

from __future__ import annotations

import json
import os
import zlib
from dataclasses import dataclass, field

import numpy as np

MAGIC = b"ESVO\x00\r\n\x1a"
VERSION = 1
HEADER_SIZE = 64
ENTRY_SIZE = 32
PAGE_BYTES = 8192
META_MAX = 16 << 20
REQUIRED = 1
KNOWN_TAGS = {b"META", b"BTAB", b"BLKS", b"CBAS", b"CREC", b"CRE6"}


class EsvoError(ValueError):
    """A file that is not a well-formed `.esvo` file; the message names the problem."""


@dataclass
class Section:
    tag: str
    flags: int
    offset: int
    length: int
    crc32: int


@dataclass
class EsvoFile:
    """A parsed file: the metadata, the runtime words and the attribute arrays."""

    meta: dict
    sections: list[Section]
    blocks: np.ndarray  # (block_count, 2) uint32: start, len in dwords
    words: np.ndarray  # uint32, the BLKS section verbatim
    compact_base: np.ndarray | None = None  # uint32 per qword slot
    compact_records: np.ndarray | None = None  # (n, 5) uint8, or (n, 6) in compact6
    extra: dict[str, bytes] = field(default_factory=dict)  # sections this reader does not know

    @property
    def depth(self) -> int:
        return int(self.meta["depth"])

    @property
    def root(self) -> int:
        return int(self.meta["root"])

    @property
    def attributes(self) -> str:
        return self.meta["attributes"]

    def leaves(self):
        """Every leaf voxel, as arrays (see `esvo.tree.Leaves`)."""
        from .tree import walk

        return walk(self, leaves_only=True)

    def voxels(self):
        """Every occupied voxel, internal ones included."""
        from .tree import walk

        return walk(self, leaves_only=False)


def _u32(b: bytes, o: int) -> int:
    return int.from_bytes(b[o : o + 4], "little")


def _u64(b: bytes, o: int) -> int:
    return int.from_bytes(b[o : o + 8], "little")


def read(path: str | os.PathLike) -> EsvoFile:
    """Read and check a file; raises `EsvoError` naming the file and the problem."""
    with open(path, "rb") as f:
        data = f.read()
    try:
        return read_bytes(data)
    except EsvoError as e:
        raise EsvoError(f"{os.fspath(path)}: {e}") from None


def read_bytes(data: bytes) -> EsvoFile:
    """Parse a file held in memory (the checks of docs/FORMAT.md §4)."""
    n = len(data)
    if n < HEADER_SIZE:
        raise EsvoError(f"file is {n} bytes, shorter than the {HEADER_SIZE}-byte header")
    if data[:8] != MAGIC:
        if data[:4] == b"ESVO":
            raise EsvoError("damaged magic (text-mode transfer?)")
        raise EsvoError("not an .esvo file (bad magic)")
    version = _u32(data, 8)
    if version != VERSION:
        raise EsvoError(f"unsupported format version {version} (this reader reads {VERSION})")
    if zlib.crc32(data[:60]) != _u32(data, 60):
        raise EsvoError("header checksum mismatch")
    if _u32(data, 12) != HEADER_SIZE:
        raise EsvoError(f"header_size {_u32(data, 12)} (expected {HEADER_SIZE})")
    count = _u32(data, 16)
    file_size = _u64(data, 24)
    table = _u64(data, 32)
    if file_size != n:
        raise EsvoError(f"file_size says {file_size} bytes, the file has {n}")
    if table != HEADER_SIZE:
        raise EsvoError(f"table_offset {table} (expected {HEADER_SIZE})")
    if table + count * ENTRY_SIZE > n:
        raise EsvoError(f"section table of {count} entries does not fit in the file")
    raw_table = data[table : table + count * ENTRY_SIZE]
    if zlib.crc32(raw_table) != _u32(data, 56):
        raise EsvoError("section table checksum mismatch")

    sections: list[Section] = []
    seen = set()
    for i in range(count):
        e = raw_table[i * ENTRY_SIZE : (i + 1) * ENTRY_SIZE]
        tag = e[:4]
        s = Section(tag.decode("latin-1"), _u32(e, 4), _u64(e, 8), _u64(e, 16), _u32(e, 24))
        if tag in seen:
            raise EsvoError(f"section '{s.tag}' appears twice")
        seen.add(tag)
        if s.offset % 8 or (tag == b"BLKS" and s.offset % PAGE_BYTES):
            raise EsvoError(f"section '{s.tag}' is misaligned (offset {s.offset})")
        if s.offset < table + count * ENTRY_SIZE or s.offset + s.length > n:
            raise EsvoError(f"section '{s.tag}' lies outside the file")
        if tag not in KNOWN_TAGS and s.flags & REQUIRED:
            raise EsvoError(f"requires section '{s.tag}', which this reader does not know")
        sections.append(s)
    # No overlaps, and the gaps are zero alignment padding.
    pos = table + count * ENTRY_SIZE
    for s in sorted(sections, key=lambda s: s.offset):
        if s.offset < pos:
            raise EsvoError(f"section '{s.tag}' overlaps the one before it")
        align = PAGE_BYTES if s.tag == "BLKS" else 8
        if s.offset - pos >= align or any(data[pos : s.offset]):
            raise EsvoError(f"bytes before section '{s.tag}' are not zero alignment padding")
        pos = s.offset + s.length
    if pos != n:
        raise EsvoError("bytes after the last section")

    body = {}
    for s in sections:
        chunk = data[s.offset : s.offset + s.length]
        if zlib.crc32(chunk) != s.crc32:
            raise EsvoError(f"section '{s.tag}' checksum mismatch")
        body[s.tag] = chunk
    for tag in ("META", "BTAB", "BLKS"):
        if tag not in body:
            raise EsvoError(f"missing section '{tag}'")
    if len(body["META"]) > META_MAX:
        raise EsvoError("META is larger than 16 MiB")
    try:
        meta = json.loads(body["META"].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise EsvoError(f"META is not JSON: {e}") from None
    if not isinstance(meta, dict) or meta.get("format") != "esvo":
        raise EsvoError("META is not an esvo metadata object")

    def count_of(key: str) -> int:
        v = meta.get(key)
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise EsvoError(f"META '{key}' is not a count")
        return v

    depth, root = count_of("depth"), count_of("root")
    word_count, block_count = count_of("word_count"), count_of("block_count")
    if not 1 <= depth <= 23:
        raise EsvoError(f"depth {depth} is outside 1..=23")
    if len(body["BLKS"]) != 4 * word_count:
        raise EsvoError(f"BLKS holds {len(body['BLKS'])} bytes, word_count {word_count} needs {4 * word_count}")
    if len(body["BTAB"]) != 8 * block_count:
        raise EsvoError(f"BTAB holds {len(body['BTAB'])} bytes, block_count {block_count} needs {8 * block_count}")
    cube = meta.get("cube")
    try:
        size = float(cube["size"])
        origin = [float(v) for v in cube["origin"]]
    except (TypeError, KeyError, ValueError):
        raise EsvoError("META 'cube' is not {origin: [x, y, z], size}") from None
    if len(origin) != 3 or not all(np.isfinite(origin)) or not (np.isfinite(size) and size > 0):
        raise EsvoError("META 'cube' is not finite with a positive size")

    words = np.frombuffer(body["BLKS"], dtype="<u4").astype(np.uint32)
    blocks = np.frombuffer(body["BTAB"], dtype="<u4").astype(np.uint32).reshape(-1, 2)
    prev_end = 0
    for i, (start, length) in enumerate(blocks.tolist()):
        if start % 2048 or length == 0 or start + length > word_count or start < prev_end:
            raise EsvoError(f"block {i} ({start}, {length}) breaks the block table rules")
        prev_end = start + length
    if block_count == 0:
        raise EsvoError("no blocks")
    b0_start, b0_len = (int(v) for v in blocks[0])
    if root % 2 or not b0_start <= root < b0_start + b0_len - 1:
        raise EsvoError(f"root {root} is not an even dword inside block 0")

    f = EsvoFile(meta=meta, sections=sections, blocks=blocks, words=words)
    f.extra = {t: b for t, b in body.items() if t.encode("latin-1") not in KNOWN_TAGS}
    mode = meta.get("attributes")
    if mode in ("compact", "compact6"):
        records = count_of("compact_records")
        tag, size = ("CRE6", 6) if mode == "compact6" else ("CREC", 5)
        if "CBAS" not in body or tag not in body:
            raise EsvoError(f"{mode} mode without CBAS and {tag}")
        slots = (word_count + 1) // 2
        if len(body["CBAS"]) != 4 * slots:
            raise EsvoError(f"CBAS holds {len(body['CBAS'])} bytes, expected {4 * slots}")
        if len(body[tag]) != size * records:
            raise EsvoError(f"{tag} holds {len(body[tag])} bytes, expected {size * records}")
        base = np.frombuffer(body["CBAS"], dtype="<u4").astype(np.uint32)
        if np.any((base != 0xFFFFFFFF) & (base >= records)):
            raise EsvoError("a CBAS entry points past the records")
        f.compact_base = base
        f.compact_records = np.frombuffer(body[tag], dtype=np.uint8).reshape(-1, size)
    elif mode != "palette":
        raise EsvoError(f"unknown attribute mode {mode!r}")
    return f
