"""Write the OctoMap ``.bt`` files the obstacle missions load (``map.file``).

``pillars.bt``: a row of square pillars and a low bridge between two of them, the
world of ``config/missions/obstacles/bt_pillars.yaml``. Made from primitives with the
project's own cell decomposition and ``.bt`` writer (obstacles/octomap_file.py), then
read back through OctoMap to check it. Run: ``.venv/bin/python config/maps/make_maps.py``.
"""

from __future__ import annotations

from pathlib import Path

from obstacles.decomposition import decompose
from obstacles.octomap_file import read_bt_occupied, write_bt
from obstacles.primitives import Box

HERE = Path(__file__).resolve().parent


def pillars() -> list[Box]:
    shapes = [Box(center_m=(70.0, y, 30.0), size_m=(6.0, 6.0, 60.0))
              for y in (-40.0, -20.0, 0.0, 20.0, 40.0)]
    shapes.append(Box(center_m=(70.0, 10.0, 22.0), size_m=(6.0, 20.0, 4.0)))  # the bridge
    return shapes


def main() -> None:
    decomp = decompose(pillars(), resolution_m=1.0,
                       bounds_m=[[0.0, -64.0, 0.0], [128.0, 64.0, 64.0]])
    path = write_bt(decomp, HERE / "pillars.bt")
    back = read_bt_occupied(path)
    print(f"{path.name}: {decomp.n_occupied} occupied cells written, "
          f"{len(back.boxes_m)} occupied leaves read back")


if __name__ == "__main__":
    main()
