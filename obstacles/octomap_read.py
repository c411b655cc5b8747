"""Reading an OctoMap ``.bt`` file: its occupied leaves as boxes (a mission's ``map.file``).

The format and the rounding of OctoMap's single-precision coordinates are described in
:mod:`obstacles.octomap_file`, which writes the same files. This module has no project
imports, so that :mod:`obstacles.decomposition` can read a map file while the writer
imports the decomposition.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

BT_HEADER = b"# Octomap OcTree binary file"


@dataclass(frozen=True)
class BtOccupancy:
    """Occupied leaves of a ``.bt`` file: (K, 2, 3) boxes and the file's resolution."""

    resolution_m: float
    boxes_m: np.ndarray
    depths: np.ndarray  # (K,) OctoMap depth of each leaf (16 = finest)


def read_bt_occupied(path: str | Path) -> BtOccupancy:
    """Occupied leaves of an OctoMap binary file (``map.file``)."""
    import octomap

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"map file not found: {path}")
    with path.open("rb") as f:
        if not f.readline().startswith(BT_HEADER):
            raise ValueError(f"{path} is not an OctoMap binary (.bt) file")
    tree = octomap.OcTree(0.1)
    if not tree.readBinary(str(path).encode()):
        raise ValueError(f"OctoMap could not read {path}")
    res = float(tree.getResolution())
    centers, sizes, depths = [], [], []
    if tree.size() > 0:
        for it in tree.begin_leafs():
            if tree.isNodeOccupied(it):
                centers.append(it.getCoordinate())
                sizes.append(it.getSize())
                depths.append(it.getDepth())
    # OctoMap reports single-precision coordinates: recover the exact grid indices
    c = np.array(centers, float).reshape(-1, 3)
    n = np.rint(np.array(sizes, float) / res).astype(np.int64).reshape(-1, 1)
    i = np.rint(c / res - 0.5 * n).astype(np.int64)
    boxes = np.stack([i * res, (i + n) * res], axis=1)
    return BtOccupancy(res, boxes, np.array(depths, np.int64))

