"""OctoMap ``.bt`` files: write a :class:`CellDecomposition`, read a mission's ``map.file``.

Writing (:func:`bt_bytes`, :func:`write_bt`). The binary format of
``OccupancyOcTreeBase::writeBinary``: a text header (``# Octomap OcTree binary file``,
``id OcTree``, ``size`` = number of nodes, ``res``, ``data``) and then, for every inner
node in depth-first pre-order starting at the root, two bytes holding 2 bits per child
(children 0-3 in the first byte, 4-7 in the second, child ``i`` at bits ``2i, 2i+1``):
``00`` unknown, ``01`` free leaf (bit ``2i`` set), ``10`` occupied leaf (bit ``2i + 1``),
``11`` inner node. The decomposition's occupied cells are OctoMap nodes already, so the
stream is built vectorised: pre-order is the sort by (Morton code of the node's low
key, level descending). Only occupied cells are written; the rest of the tree is
unknown, which both OctoMap and FCL treat as not occupied. ``res`` is written with
full precision (``repr``). An empty map has ``size 0`` and no data.

Reading (:func:`read_bt_occupied`, in :mod:`obstacles.octomap_read`): OctoMap's own reader
(``octomap.OcTree.readBinary``)
and leaf iterator; a leaf counts when ``isNodeOccupied`` (log-odds at or above the
file's occupancy threshold). Each occupied leaf (of any depth) becomes a box
``center -+ size / 2`` (OctoMap's coordinates are single precision, so the box is
rebuilt from the rounded grid index: ``[i res, (i + n) res]``). The file keeps its own
resolution; how its voxels become cells of ``map.resolution`` is described in
:mod:`obstacles.decomposition`.

python-fcl (``fcl.OcTree(resolution, data)``) wants only the part after ``data\\n``
(it calls ``readBinaryData``, not ``readBinary``) and converts ``data`` into a C++
``std::vector<char>``: ``char`` is signed on x86-64, so it must be a list of ints in
-128..127; ``bytes`` raises ``OverflowError`` for bytes >= 128. :func:`fcl_octree_data`
returns that list.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from obstacles.decomposition import TREE_DEPTH, CellDecomposition, pack_keys
from obstacles.octomap_read import BT_HEADER, BtOccupancy, read_bt_occupied

# the reader lives in obstacles.octomap_read (decomposition needs it, without the writer)
__all__ = ["BT_HEADER", "BtOccupancy", "bt_bytes", "bt_data", "fcl_octree_data",
           "read_bt_occupied", "to_octomap", "write_bt"]



def _spread_bits(v: np.ndarray) -> np.ndarray:
    """Put bit j of a 16-bit integer at bit 3 j (Morton interleave helper)."""
    x = np.asarray(v, dtype=np.uint64) & np.uint64(0xFFFF)
    x = (x | (x << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
    x = (x | (x << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
    x = (x | (x << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
    x = (x | (x << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
    x = (x | (x << np.uint64(2))) & np.uint64(0x1249249249249249)
    return x


def morton(keys: np.ndarray) -> np.ndarray:
    """Morton code with x at bit 0, y at bit 1, z at bit 2 of each octal digit."""
    k = np.asarray(keys)
    return (_spread_bits(k[:, 0]) | (_spread_bits(k[:, 1]) << np.uint64(1))
            | (_spread_bits(k[:, 2]) << np.uint64(2)))


def bt_data(decomp: CellDecomposition) -> tuple[bytes, int]:
    """The binary node stream (what follows ``data\\n``) and the number of nodes."""
    lo_all, lv_all = decomp.occupied_key_lo, decomp.occupied_level
    if not len(lv_all):
        return b"", 0
    inner_lo: list[np.ndarray] = []
    inner_lv: list[int] = []
    inner_word: list[np.ndarray] = []
    below_lo = np.zeros((0, 3), np.int64)  # inner nodes of the current level
    below_word = np.zeros(0, np.uint64)
    for level in range(TREE_DEPTH):
        leaves = lo_all[lv_all == level]
        inner_lo.append(below_lo)
        inner_lv.append(level)
        inner_word.append(below_word)
        nodes = np.concatenate([leaves, below_lo])
        code = np.concatenate([np.full(len(leaves), 2, np.int64),
                               np.full(len(below_lo), 3, np.int64)])
        if not len(nodes):
            below_lo, below_word = nodes, np.zeros(0, np.uint64)
            continue
        child = ((nodes >> level) & 1) @ np.array([1, 2, 4], np.int64)
        parent = nodes & ~((np.int64(1) << (level + 1)) - 1)
        codes, first, inv = np.unique(pack_keys(parent), return_index=True,
                                      return_inverse=True)
        word = np.bincount(inv, weights=(code << (2 * child)).astype(float),
                           minlength=len(codes))
        below_lo, below_word = parent[first], word.astype(np.uint64)
    inner_lo.append(below_lo)  # the root
    inner_lv.append(TREE_DEPTH)
    inner_word.append(below_word)
    lo = np.concatenate(inner_lo)
    lv = np.concatenate([np.full(len(a), v, np.int64) for a, v in zip(inner_lo, inner_lv,
                                                                       strict=True)])
    word = np.concatenate(inner_word)
    order = np.lexsort((-lv, morton(lo)))
    data = word[order].astype("<u2").tobytes()
    return data, int(len(lo) + len(lv_all))


def bt_bytes(decomp: CellDecomposition) -> bytes:
    """The whole ``.bt`` file (header and data) of the occupied cells."""
    data, size = bt_data(decomp)
    header = (BT_HEADER + b"\n# written by parnav obstacles.octomap_file (occupied cells)\n#\n"
              + b"id OcTree\n" + f"size {size}\n".encode()
              + f"res {decomp.resolution_m!r}\n".encode() + b"data\n")
    return header + data


def write_bt(decomp: CellDecomposition, path: str | Path) -> Path:
    """Write the occupied cells as an OctoMap ``.bt`` file."""
    path = Path(path)
    path.write_bytes(bt_bytes(decomp))
    return path


def fcl_octree_data(decomp: CellDecomposition) -> list[int]:
    """The data stream as python-fcl's ``fcl.OcTree(resolution, data)`` wants it."""
    return np.frombuffer(bt_data(decomp)[0], dtype=np.int8).tolist()


def to_octomap(decomp: CellDecomposition):  # -> octomap.OcTree
    """The occupied cells as an ``octomap.OcTree`` (through OctoMap's own reader)."""
    import octomap

    fd, name = tempfile.mkstemp(suffix=".bt")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(bt_bytes(decomp))
        tree = octomap.OcTree(decomp.resolution_m)
        if not tree.readBinary(name.encode()):
            raise ValueError("OctoMap refused the written .bt stream")
        return tree
    finally:
        os.unlink(name)
