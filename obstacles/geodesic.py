"""The obstacle-aware oracle: geodesic distance over free space and ``t*_obs``.

The straight-line oracle (:mod:`guidance.oracle`, docs/spec/guidance-math.md §7) ignores
obstacles: ``t* = min{t : |p_G(t) - p_V0| <= v_max t + R_c}``. Here the straight line is
replaced by the shortest path of the vehicle's *centre* through the free space of the
cell decomposition (clearance > ``R`` = body radius + safety margin, what the guard
keeps): ``t*_obs = min{t : D(p_G(t)) <= v_max t + R_c}`` with ``D`` the geodesic distance
from the vehicle's start (docs/spec/cli.md, ``oracle_obstacles_time_s``). No vehicle of
speed <= v_max that keeps its clearance can capture earlier, whatever its law.

How ``D`` is computed (:func:`geodesic_field`):

1. a uniform lattice over the workspace (spacing ``resolution / 2`` by default, bounded
   to 2e7 nodes by coarsening; :mod:`obstacles.geodesic_lattice` says why the paths
   stay inside the workspace);
2. its free mask: nodes whose *exact* clearance is ``> R - delta``, ``delta = h sqrt(3)``
   (the lattice cell's diagonal; conservative towards a lower bound: every gap the
   vehicle can pass stays open; see :mod:`obstacles.geodesic_lattice`). When
   ``delta >= R`` (a lattice coarsened past ``R / sqrt(3)``) nothing is blocked and the
   field is the straight-line distance: still a lower bound, no longer informative;
3. scikit-fmm's second-order fast marching (``skfmm.distance``, order 2) from a sphere of
   radius ``2 h`` around the start, the blocked nodes masked out; unreached nodes are inf.

Accuracy (tested in tests/unit/obstacles/test_geodesic.py): in open space the marched
distance is within ``0.5 h`` of ``|p - start|`` (order 2; measured 0 .. +0.12 m at
``h = 0.5`` after the clamp) and is clamped below by it. Around an obstacle the marching
errs *high* by about 0.6-1.0 m per 2 rad of wrapping at ``h = 0.25-0.5`` (first order
next to the mask, shrinking slowly with ``h``); the mask's ``delta`` pays for it: behind
a wall with a gap the marched distance lies between the analytic shortest path at
clearance ``R - delta`` and the one at ``R`` (0.7 m below the latter at ``h = 0.5``,
0.2 m at ``h = 0.25``), and below brute-force-checked paths (a hand polyline, Dijkstra
grid paths on random sphere fields). So ``t*_obs`` is a lower bound of what a vehicle
keeping clearance ``R`` can do on every case tested, not a proof; and ``>= t*`` always.

:meth:`GeodesicField.distance_m` interpolates the node distances trilinearly (inf where
any corner is blocked or unreached); outside the lattice (the space there is free) it
is ``min_q D(q) + |p - q|`` over the nodes ``q`` of the faces ``p`` is beyond, less
``sqrt(2) h`` (a lower bound); inf under the floor.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import skfmm

from obstacles.decomposition import CellDecomposition
from obstacles.geodesic_lattice import MAX_POINTS, Lattice, blocked_mask, choose_lattice

__all__ = ["CACHE_FIELDS", "MAX_TIMES", "GeodesicField", "geodesic_field", "oracle_obstacles_time"]

MAX_TIMES = 10_000_000  # time grid points the oracle evaluates at most (t_max / dt)
_CHUNK_FIRST = 64  # target positions of the first batch; doubling up to _CHUNK
_CHUNK = 4096  # target positions evaluated per batch at most (stops at the first hit)
_BISECTIONS = 44  # halvings of the bracketing step (dt / 2**44: ~1e-14 s for dt = 0.05)
CACHE_FIELDS = 2  # fields kept by geodesic_field (2e7 nodes: 80 MB each)
_FIELDS: list[tuple[tuple[Any, ...], GeodesicField]] = []  # oldest first
_FACE_BLOCK = 16  # face nodes per block side in the outside-the-lattice search
_CORNERS = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)], dtype=np.int64)


@dataclass(frozen=True, eq=False)
class GeodesicField:
    """Shortest-path distances of the vehicle's centre from ``start_m`` over free space.

    ``nodes_m``: float32 per lattice node (inf: blocked or unreached). ``start_free``:
    False when a corner of the start's lattice cell is blocked (then every distance is
    inf and the oracle is None).
    """

    lattice: Lattice
    start_m: np.ndarray
    start_free: bool
    nodes_m: np.ndarray
    build_s: float
    _cache: dict[str, Any] = dataclasses.field(default_factory=dict, repr=False,
                                               compare=False)

    @property
    def spacing_m(self) -> float:
        return self.lattice.spacing_m

    @property
    def coarsened(self) -> bool:
        """True when the 2e7-node bound made the spacing coarser than asked."""
        return self.lattice.coarsened

    @property
    def n_points(self) -> int:
        return self.lattice.n_points

    def summary(self) -> dict[str, Any]:
        """What the field is made of (for logs and the benchmark)."""
        lat = self.lattice
        return {"spacing_m": lat.spacing_m, "requested_spacing_m": lat.requested_spacing_m,
                "coarsened": lat.coarsened, "points": lat.n_points,
                "shape": list(lat.shape), "radius_m": lat.radius_m,
                "inflation_m": round(lat.inflation_m, 6), "start_free": self.start_free,
                "build_s": round(self.build_s, 3)}

    def _inside(self, p: np.ndarray) -> np.ndarray:
        """Trilinear interpolation at points inside the lattice box (inf if a corner is)."""
        lat = self.lattice
        n = np.asarray(lat.shape)
        f = (p - lat.origin_m) / lat.spacing_m
        i0 = np.clip(np.floor(f).astype(np.int64), 0, n - 2)
        w = np.clip(f - i0, 0.0, 1.0)
        out = np.zeros(len(p))
        blocked = np.zeros(len(p), dtype=bool)
        for c in _CORNERS:
            idx = i0 + c
            v = self.nodes_m[idx[:, 0], idx[:, 1], idx[:, 2]].astype(float)
            wt = np.prod(np.where(c == 1, w, 1.0 - w), axis=1)
            inf = np.isinf(v)
            blocked |= inf
            out += np.where(inf, 0.0, v) * wt
        return np.where(blocked, np.inf, out)

    def distance_m(self, p_m: Any) -> np.ndarray:
        """``(k,)`` geodesic distance from the start to each of ``(k, 3)`` points, m."""
        p = np.atleast_2d(np.asarray(p_m, dtype=float))
        euclid = np.linalg.norm(p - self.start_m, axis=1)
        if not self.start_free:
            return np.full(len(p), np.inf)
        lat = self.lattice
        inside = np.all((p >= lat.origin_m - 1e-9) & (p <= lat.hi_m + 1e-9), axis=1)
        d = np.full(len(p), np.inf)
        if inside.any():
            d[inside] = self._inside(np.clip(p[inside], lat.origin_m, lat.hi_m))
        for i in np.flatnonzero(~inside & (p[:, 2] >= lat.origin_m[2] - 1e-9)):
            d[i] = self._outside(p[i])
        return np.where(np.isfinite(d), np.maximum(d, euclid), np.inf)

    def _faces(self) -> list[tuple[int, int, dict[str, np.ndarray]]]:
        """``(axis, side, blocks)`` of the lattice's five open faces (not the floor), each
        cut into blocks of ``_FACE_BLOCK**2`` nodes (padded with inf): node points and
        distances, and per block its least distance, that node and its rectangle (for
        :meth:`_outside`'s pruning). Built once."""
        if "faces" not in self._cache:
            lat = self.lattice
            ax = lat.axes_m()
            B = _FACE_BLOCK
            faces = []
            for a in range(3):
                for side in (0, 1):
                    if a == 2 and side == 0:
                        continue  # the floor: nothing comes from under the ground
                    i_a = 0 if side == 0 else lat.shape[a] - 1
                    b1, b2 = [b for b in range(3) if b != a]
                    vals = np.take(self.nodes_m, i_a, axis=a).astype(float)  # (n1, n2)
                    n1, n2 = vals.shape
                    m1, m2 = -(-n1 // B) * B, -(-n2 // B) * B
                    pad = np.full((m1, m2), np.inf)
                    pad[:n1, :n2] = vals
                    g1 = lat.origin_m[b1] + np.arange(m1) * lat.spacing_m
                    g2 = lat.origin_m[b2] + np.arange(m2) * lat.spacing_m
                    pts = np.empty((m1, m2, 3))
                    pts[..., a] = ax[a][i_a]
                    pts[..., b1] = g1[:, None]
                    pts[..., b2] = g2[None, :]
                    vb = pad.reshape(m1 // B, B, m2 // B, B).swapaxes(1, 2).reshape(-1, B * B)
                    pb = (pts.reshape(m1 // B, B, m2 // B, B, 3).swapaxes(1, 2)
                          .reshape(-1, B * B, 3))
                    arg = np.argmin(vb, axis=1)
                    rows = np.arange(len(vb))
                    faces.append((a, side, {
                        "pts": pb, "vals": vb, "dmin": vb[rows, arg], "rep": pb[rows, arg],
                        "lo": pb[:, 0], "hi": pb[:, -1]}))
            self._cache["faces"] = faces
        return self._cache["faces"]

    def _outside(self, p: np.ndarray) -> float:
        """A point outside the lattice box (the space there is free): the path leaves the
        box last through a face ``p`` is beyond, straight on from a node ``q`` of it, so
        ``min_q D(q) + |p - q|``, less ``sqrt(2) h`` (the exit point may lie between
        nodes) to stay a lower bound. Exact minimum by block pruning: a block whose
        least distance plus the distance to its rectangle exceeds some node's value is
        skipped, so a point costs the blocks of a face plus a few blocks' nodes."""
        lat = self.lattice
        best = math.inf
        for a, side, f in self._faces():
            beyond = p[a] > lat.hi_m[a] if side else p[a] < lat.origin_m[a]
            if not beyond:
                continue
            ub = float(np.min(f["dmin"] + np.linalg.norm(f["rep"] - p, axis=1)))
            gap = np.maximum(np.maximum(f["lo"] - p, p - f["hi"]), 0.0)
            cand = np.flatnonzero(f["dmin"] + np.linalg.norm(gap, axis=1) <= min(ub, best))
            if len(cand):
                tot = f["vals"][cand] + np.linalg.norm(f["pts"][cand] - p, axis=2)
                best = min(best, float(np.min(tot)))
        return best - math.sqrt(2.0) * lat.spacing_m

    def capture_distance_m(self, p_m: Any, capture_radius_m: float) -> np.ndarray:
        """``(k,)`` a lower bound of the least ``D(y)`` over the capture ball around each
        point (``|y - p| <= capture_radius_m``, ``y`` a point the centre may occupy).

        Two bounds: the lattice nodes within ``R_c + h sqrt(3)/2`` of ``p`` (every such
        ``y`` is that close to a free node: ``D(y) >= D(node) - h sqrt(3)/2``), and, when
        all those nodes are free and reached (the ball is in free space, so the segment
        ``y -> p`` is free), ``D(p) - R_c``; the larger holds, and ``|p - s| - R_c``
        below both. Stencil: the nodes within ``R_c + h sqrt(3)`` of the nearest node.
        """
        p = np.atleast_2d(np.asarray(p_m, dtype=float))
        rc = float(capture_radius_m)
        lat = self.lattice
        h = lat.spacing_m
        base = self.distance_m(p)
        euclid = np.maximum(np.linalg.norm(p - self.start_m, axis=1) - rc, 0.0)
        if not self.start_free:
            return base
        reach = rc + h * math.sqrt(3.0) / 2
        m = math.ceil(reach / h) + 1
        r1 = np.arange(-m, m + 1)
        offs = np.stack(np.meshgrid(r1, r1, r1, indexing="ij"), -1).reshape(-1, 3)
        # p is within h sqrt(3)/2 of its nearest node c: only offsets that close to the ball
        offs = offs[np.linalg.norm(offs, axis=1) * h <= reach + h * math.sqrt(3.0) / 2 + 1e-9]
        c = np.rint((p - lat.origin_m) / h).astype(np.int64)
        idx = c[:, None, :] + offs[None]  # (k, S, 3)
        near = np.linalg.norm(lat.origin_m + idx * h - p[:, None, :], axis=2) <= reach
        n = np.asarray(lat.shape)
        under = idx[..., 2] < 0  # below the floor: no vehicle there, ignored
        out_box = np.any((idx < 0) | (idx >= n), axis=2) & ~under
        ok = near & ~under & ~out_box
        safe = np.clip(idx, 0, n - 1)
        vals = self.nodes_m[safe[..., 0], safe[..., 1], safe[..., 2]].astype(float)
        vals = np.where(ok, vals, np.inf)
        lb_nodes = np.min(vals, axis=1) - h * math.sqrt(3.0) / 2
        ball_free = np.all(~near | under | (ok & np.isfinite(vals)), axis=1)
        lb_ball = np.where(ball_free, base - rc, -np.inf)
        d = np.maximum(lb_nodes, lb_ball)
        leaves = np.any(near & out_box, axis=1)  # the ball leaves the lattice: free there
        d = np.where(leaves, base - rc, d)
        return np.where(np.isfinite(d), np.maximum(d, euclid), np.inf)


def geodesic_field(decomp: CellDecomposition, radius_m: float, start_m: Any,
                   spacing_m: float | None = None,
                   max_points: int = MAX_POINTS) -> GeodesicField:
    """The geodesic distance field from ``start_m`` (module doc: lattice, mask, marching).

    ``radius_m``: R, the clearance the centre keeps (body radius + safety margin);
    ``spacing_m``: lattice spacing (default ``resolution / 2``); ``max_points``: node
    bound, reached by coarsening (``field.coarsened`` says so). Cost: about 3 us a node
    for the marching on a loaded 2-core machine (2e7 nodes: one to two minutes), plus
    the mask. The last :data:`CACHE_FIELDS` fields are kept, keyed by the decomposition
    object itself and the other arguments (a campaign's runs of one map and one start
    share one field; the node array is read-only).
    """
    s = np.asarray(start_m, dtype=float).reshape(3)
    key = (decomp, float(radius_m), tuple(s.tolist()), spacing_m, int(max_points))
    for k, cached in _FIELDS:
        if k[0] is decomp and k[1:] == key[1:]:
            return cached
    built = _build_field(decomp, float(radius_m), s, spacing_m, int(max_points))
    _FIELDS.append((key, built))
    del _FIELDS[:-CACHE_FIELDS]
    return built


def _build_field(decomp: CellDecomposition, radius_m: float, s: np.ndarray,
                 spacing_m: float | None, max_points: int) -> GeodesicField:
    t0 = time.perf_counter()
    lat = choose_lattice(decomp, radius_m, spacing_m, max_points, include_m=s)
    blocked = blocked_mask(decomp, lat)
    n = np.asarray(lat.shape)
    f = (s - lat.origin_m) / lat.spacing_m
    start_free = bool(np.all(f >= -1e-9) and np.all(f <= n - 1 + 1e-9))
    if start_free:
        i0 = np.clip(np.floor(f).astype(np.int64), 0, n - 2)
        cells = i0 + _CORNERS
        start_free = not bool(np.any(blocked[cells[:, 0], cells[:, 1], cells[:, 2]]))
    nodes = np.full(lat.shape, np.inf, dtype=np.float32)
    if start_free:
        h = lat.spacing_m
        r0 = 2 * h
        ax = lat.axes_m()
        phi = np.sqrt((ax[0] - s[0])[:, None, None] ** 2 + (ax[1] - s[1])[None, :, None] ** 2
                      + (ax[2] - s[2])[None, None, :] ** 2) - r0
        if blocked.any():
            d = skfmm.distance(np.ma.MaskedArray(phi, blocked), dx=h, order=2)
            nodes = np.ma.filled(d + r0, np.inf).astype(np.float32)
            nodes[blocked] = np.inf
        else:  # nothing in the way: the distance is the straight line, no marching
            nodes = (phi + r0).astype(np.float32)
    nodes.flags.writeable = False
    return GeodesicField(lat, s.copy(), start_free, nodes, time.perf_counter() - t0)


def oracle_obstacles_time(field: GeodesicField, target_at: Callable[[float], np.ndarray],
                          v_max_m_s: float, t_max_s: float, dt_s: float,
                          capture_radius_m: float = 0.0) -> float | None:
    """``t*_obs``: the least ``t`` with ``D(p_G(t)) <= v_max t + R_c`` (None: none by t_max).

    ``D(p_G) - R_c`` is :meth:`GeodesicField.capture_distance_m` (the nearest the
    centre may be to the capture ball; with ``R_c = 0`` it is ``D(p_G)`` itself).
    Pass the mission's ``capture_radius`` to compare with :mod:`guidance.oracle` (which
    counts it). The condition is checked on the grid ``t = 0, dt, 2 dt, ...`` (and
    ``t_max``), in batches, and the first step where it holds is refined by bisection;
    a crossing that opens and closes again within one ``dt`` is not seen, so ``dt`` is
    the resolution (the simulator's sample time is natural). Bounded: at most
    :data:`MAX_TIMES` grid points (else ValueError) and 44 bisection steps.
    """
    v, T, dt = float(v_max_m_s), float(t_max_s), float(dt_s)
    if not (v > 0 and dt > 0 and T >= 0 and math.isfinite(T)):
        raise ValueError(f"oracle needs v_max > 0, dt > 0, finite t_max >= 0; got "
                         f"{v_max_m_s!r}, {dt_s!r}, {t_max_s!r}")
    n = math.ceil(T / dt - 1e-9)
    if n + 1 > MAX_TIMES:
        raise ValueError(f"oracle time grid of {n + 1} points exceeds {MAX_TIMES}")
    if not field.start_free:
        return None

    def gap(ts: np.ndarray) -> np.ndarray:
        pts = np.array([np.asarray(target_at(float(t)), dtype=float) for t in ts])
        return field.capture_distance_m(pts, capture_radius_m) - v * ts

    k0, size = 0, _CHUNK_FIRST
    while k0 <= n:  # batches of growing size: ceil(log2(n / 64)) + n / 4096 at most
        ts = np.minimum(np.arange(k0, min(n + 1, k0 + size)) * dt, T)
        hit = np.flatnonzero(gap(ts) <= 0.0)
        if not len(hit):
            k0, size = k0 + size, min(2 * size, _CHUNK)
            continue
        k = k0 + int(hit[0])
        if k == 0:
            return 0.0
        lo, hi = (k - 1) * dt, min(k * dt, T)
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            if mid <= lo or mid >= hi:
                break
            if gap(np.array([mid]))[0] <= 0.0:
                hi = mid
            else:
                lo = mid
        return hi
    return None
