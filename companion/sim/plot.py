"""3-D figures of engagements (``--plot PNG``), like the paper's figures 3-10.

matplotlib with the Agg backend (no display needed). Paths are drawn in the mission's
frame; one colour per law / vehicle, the target in black, intercept points as stars.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np

from companion.mission.model import BoxSpec, CylinderSpec, SphereSpec
from companion.navigation.world import occupancy_for
from companion.sim.offline import SimulationResult
from guidance.frames import enu_to_ned


def pyplot() -> ModuleType:
    """matplotlib's pyplot on the Agg backend (no display), imported only when a figure
    is drawn: the command line starts without it. Every figure of the package uses it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _ellipsoid(center: np.ndarray, C: np.ndarray, n_sigma: float = 3.0, n: int = 10):
    """Surface points of the ``n_sigma`` ellipsoid of covariance ``C`` around ``center``."""
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    radii = n_sigma * np.sqrt(np.clip(w, 0.0, None))
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    pts = center + (sphere * radii) @ V.T
    return pts[..., 0], pts[..., 1], pts[..., 2]


def _draw_uncertainty(ax, res: SimulationResult, conv, n_ellipsoids: int = 12) -> None:
    """The estimated target path (dashed) and 3-sigma position ellipsoids along it."""
    steps = [s for s in res.vehicles[0].steps if s.target.P is not None]
    if not steps:
        return
    est = conv(np.array([s.target.p_m for s in steps]))
    ax.plot(est[:, 0], est[:, 1], est[:, 2], color="gray", lw=0.8, ls="--",
            label="target estimate (3σ ellipsoids)")
    flip = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
    for s in steps[:: max(1, len(steps) // n_ellipsoids)]:
        assert s.target.P is not None  # the steps kept have a covariance
        C = s.target.P[:3, :3]
        C = flip @ C @ flip.T if conv is enu_to_ned else C
        x, y, z = _ellipsoid(conv(s.target.p_m), C)
        ax.plot_wireframe(x, y, z, color="gray", lw=0.3, alpha=0.6)


def _box_edges(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                  for z in (lo[2], hi[2])])
    pairs = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7),
             (0, 4), (1, 5), (2, 6), (3, 7)]
    return [c[[a, b]] for a, b in pairs]


def draw_obstacles(ax, mission, conv, cells: bool = False, max_cells: int = 4000) -> None:
    """The mission's primitives (spheres and cylinders as wireframes, boxes as edges)
    and, with ``cells`` or a map loaded from a ``.bt`` file, the occupied cells'
    centres (at most ``max_cells``, the largest first)."""
    grey = dict(color="dimgray", lw=0.5, alpha=0.6)
    u = np.linspace(0, 2 * np.pi, 16)
    for ob in mission.obstacles:
        if isinstance(ob, SphereSpec):
            v = np.linspace(0, np.pi, 9)
            x = ob.center_m[0] + ob.radius_m * np.outer(np.cos(u), np.sin(v))
            y = ob.center_m[1] + ob.radius_m * np.outer(np.sin(u), np.sin(v))
            z = ob.center_m[2] + ob.radius_m * np.outer(np.ones_like(u), np.cos(v))
            pts = conv(np.stack([x, y, z], axis=-1).reshape(-1, 3)).reshape((*x.shape, 3))
            ax.plot_wireframe(pts[..., 0], pts[..., 1], pts[..., 2], **grey)
        elif isinstance(ob, CylinderSpec):
            zs = ob.center_m[2] + np.array([-0.5, 0.5]) * ob.height_m
            x = ob.center_m[0] + ob.radius_m * np.outer(np.cos(u), np.ones(2))
            y = ob.center_m[1] + ob.radius_m * np.outer(np.sin(u), np.ones(2))
            z = np.outer(np.ones_like(u), zs)
            pts = conv(np.stack([x, y, z], axis=-1).reshape(-1, 3)).reshape((*x.shape, 3))
            ax.plot_wireframe(pts[..., 0], pts[..., 1], pts[..., 2], **grey)
        elif isinstance(ob, BoxSpec):
            half = 0.5 * np.asarray(ob.size_m)
            for e in _box_edges(ob.center_m - half, ob.center_m + half):
                e = conv(e)
                ax.plot(e[:, 0], e[:, 1], e[:, 2], **grey)
    from_file = mission.map is not None and mission.map.file is not None
    if cells or from_file:
        occ = occupancy_for(mission)
        if occ is None or not occ.n_occupied:
            return
        boxes = occ.occupied_boxes
        size = boxes[:, 1, 0] - boxes[:, 0, 0]
        keep = np.argsort(-size)[:max_cells]
        centres = conv(boxes[keep].mean(axis=1))
        ax.scatter(centres[:, 0], centres[:, 1], centres[:, 2], s=2, color="tab:red",
                   alpha=0.25, label=f"occupied cells ({len(boxes)})")


def draw_plans(ax, plans: list, conv, colour: str, faint: int = 8) -> int:
    """The global plans of one vehicle (``VehicleRun.plan_history``): the latest OK
    plan's polyline dashed, and up to ``faint`` earlier OK ones faintly; returns how
    many were drawn."""
    ok = [p for p in plans if p.ok and len(p.waypoints_m) >= 2]
    if not ok:
        return 0
    earlier = ok[:-1][:: max(1, len(ok[:-1]) // faint)] if len(ok) > 1 else []
    for p in earlier:
        w = conv(p.waypoints_m)
        ax.plot(w[:, 0], w[:, 1], w[:, 2], color=colour, lw=0.5, ls=":", alpha=0.35)
    w = conv(ok[-1].waypoints_m)
    ax.plot(w[:, 0], w[:, 1], w[:, 2], color=colour, lw=1.0, ls="--", alpha=0.9,
            label=f"plan at {ok[-1].t_s:.1f} s ({len(ok)} plans)")
    return 1 + len(earlier)


def plot_results(
    results: dict[str, SimulationResult], path: Path, title: str | None = None,
    cells: bool = False,
) -> None:
    """Draw every vehicle of every result (keyed by a label such as the law), the
    obstacles, and the occupied cells when ``cells``."""
    first = next(iter(results.values()))
    ned = first.mission.frame == "ned"
    conv = enu_to_ned if ned else np.asarray
    plt = pyplot()
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    n_target = max(r.n_steps for r in results.values()) + 1
    pg = conv(first.target.positions(n_target))
    ax.plot(pg[:, 0], pg[:, 1], pg[:, 2], color="black", lw=1.5, label="target")
    ax.scatter(*pg[0], color="black", marker="o", s=25)
    _draw_uncertainty(ax, first, conv)
    draw_obstacles(ax, first.mission, conv, cells)
    i = 0
    for label, res in results.items():
        for run in res.vehicles:
            c = colours[i % len(colours)]
            i += 1
            pv = conv(np.array(run.positions_m))
            name = label if len(res.vehicles) == 1 else f"{label}: {run.name}"
            if run.intercepted:
                name += f" ({run.time_s:.1f} s)"
            else:
                name += " (no intercept)"
            ax.plot(pv[:, 0], pv[:, 1], pv[:, 2], color=c, lw=1.2, label=name)
            ax.scatter(*pv[0], color=c, marker="^", s=25)
            draw_plans(ax, run.plan_history, conv, c)
            if run.intercept_point_m is not None:
                ax.scatter(*conv(run.intercept_point_m), color=c, marker="*", s=120,
                           edgecolor="black", linewidths=0.5)
    axes = ("north", "east", "down") if ned else ("east", "north", "up")
    ax.set_xlabel(f"x ({axes[0]}) [m]")
    ax.set_ylabel(f"y ({axes[1]}) [m]")
    ax.set_zlabel(f"z ({axes[2]}) [m]")
    if ned:
        ax.invert_zaxis()
    ax.set_title(title or first.mission.name)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
