"""The guard's prefilter (obstacles/guard_prefilter.py, obstacles/avoidance.py): every
sure answer is right by brute force and by FCL, and the guard decides exactly as the
scalar path does, on random steps of random fields and on a flown mission."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest
import yaml

import obstacles.avoidance as avoidance
from companion.mission.loader import parse_mission_text
from companion.navigation.world import occupancy_for
from companion.sim.offline import simulate
from guidance.limits import FlightState, RateLimits
from obstacles.avoidance import Guard, GuardAction, GuardConfig, guard_step
from obstacles.braking import BrakeModel
from obstacles.brute_force import capsule_hits
from obstacles.decomposition import decompose
from obstacles.fcl_map import FCL_SLACK_M
from obstacles.guard_prefilter import FREE, HIT, UNSURE, GuardPrefilter, fan_capsules
from obstacles.occupancy import map_from_decomposition
from obstacles.primitives import Box, Cylinder, Sphere

BOUNDS = np.array([[-30.0, -30.0, 0.0], [30.0, 30.0, 40.0]])


def _field(seed: int) -> tuple[object, object]:
    """A random field of spheres, boxes (walls among them) and cylinders: the FCL
    octree map (what flies) and the brute-force map of the same decomposition."""
    rng = np.random.default_rng(seed)
    shapes: list[object] = []
    for _ in range(int(rng.integers(3, 8))):
        c = rng.uniform([-20, -20, 5], [20, 20, 35])
        kind = int(rng.integers(0, 3))
        if kind == 0:
            shapes.append(Sphere(c, float(rng.uniform(1.5, 6))))
        elif kind == 1:
            size = rng.uniform(0.6, 12, 3)
            size[int(rng.integers(0, 3))] = rng.uniform(0.6, 2.0)  # wall-like
            shapes.append(Box(c, size))
        else:
            shapes.append(Cylinder(c, float(rng.uniform(1, 4)), float(rng.uniform(5, 30))))
    decomp = decompose(shapes, 1.0, bounds_m=BOUNDS)
    return map_from_decomposition(decomp, "fcl_octree"), map_from_decomposition(decomp,
                                                                                "brute_force")


def _point_near(rng: np.random.Generator, occ: object, r: float) -> np.ndarray:
    """A point outside the margin, within a few metres of an occupied cell."""
    boxes = occ.occupied_boxes
    for _ in range(200):
        b = boxes[int(rng.integers(len(boxes)))]
        p = rng.uniform(b[0] - r - 4, b[1] + r + 4)
        p[2] = max(p[2], BOUNDS[0, 2] + 0.2)
        if not occ.sweep_hits(p, p, r):
            return p
    return np.array([0.0, 0.0, 39.0])


def _unit(rng: np.random.Generator) -> np.ndarray:
    u = rng.normal(size=3)
    return u / np.linalg.norm(u)


def _in(p: np.ndarray, box: np.ndarray) -> bool:
    return bool(np.all(p >= box[0]) and np.all(p <= box[1]))


def check_sure_answers(pf: GuardPrefilter, classify: Callable, occ: object, brute: object,
                       rng: np.random.Generator, n: int) -> dict[int, int]:
    """Classify ``n`` random candidate sets near the obstacles and check every sure
    answer: FREE -> each capsule is free by brute force (radius + FCL's slack) and by
    FCL; HIT -> some capsule touches by brute force and by FCL. Returns the counts."""
    counts = {FREE: 0, HIT: 0, UNSURE: 0}
    r = 1.5
    for _ in range(n):
        p = _point_near(rng, occ, r)
        K = int(rng.integers(1, 12))
        V = np.array([_unit(rng) * rng.uniform(0.3, 12) for _ in range(K)])
        v_flown = _unit(rng) * rng.uniform(0, 12)
        lagged = bool(rng.integers(0, 2))
        T, look = float(rng.uniform(0.05, 1.0)), float(rng.choice([0.0, 1.5]))
        caps = fan_capsules(V, v_flown, T, look, r, 30.0, lagged)
        st = classify(p, caps)
        if st is None:
            continue
        for k in range(K):
            counts[int(st[k])] += 1
            if st[k] == UNSURE:
                continue
            ends = [p + caps.ends[k, m] for m in range(caps.ends.shape[1]) if caps.valid[k, m]]
            rads = [caps.radius[k, m] for m in range(caps.ends.shape[1]) if caps.valid[k, m]]
            above = p[2] >= pf.floor_m
            below = [above and e[2] < pf.floor_m for e in ends]
            if pf.fence_m is not None and _in(p, pf.fence_m):  # the ray at T, the fan ends
                stops = [p + V[k] * T, *ends[1:]]
                below = [b or not _in(e, pf.fence_m) for b, e in zip(below, stops, strict=True)]
            bf = [capsule_hits(p, e, rho + FCL_SLACK_M, brute.occupied_boxes)
                  for e, rho in zip(ends, rads, strict=True)]
            fc = [occ.sweep_hits(p, e, rho) for e, rho in zip(ends, rads, strict=True)]
            if st[k] == FREE:
                assert not any(bf) and not any(fc) and not any(below), (p, V[k], "FREE")
            else:
                hard = [capsule_hits(p, e, rho, brute.occupied_boxes)
                        for e, rho in zip(ends, rads, strict=True)]
                assert any(h or b for h, b in zip(hard, below, strict=True)), (p, V[k], "HIT")
                assert any(f or b for f, b in zip(fc, below, strict=True)), (p, V[k], "HIT")
    return counts


# a geofence cutting through the field (a wall to the guard besides the floor, for the
# step and its stop): a fan end beyond it is HIT, the ray beyond it or near it UNSURE
KEEP_IN = np.array([[-18.0, -25.0, 3.0], [22.0, 16.0, 30.0]])


@pytest.mark.parametrize("keep_in", [None, KEEP_IN], ids=["floor", "fence"])
@pytest.mark.parametrize("seed", range(6))
def test_every_sure_answer_is_right_by_brute_force_and_fcl(seed, keep_in):
    occ, brute = _field(seed)
    pf = GuardPrefilter(occ, keep_in)
    counts = check_sure_answers(pf, pf.classify, occ, brute, np.random.default_rng(seed), 60)
    assert counts[FREE] > 20 and counts[HIT] > 20  # both answers were exercised
    assert counts[UNSURE] <= 0.05 * sum(counts.values())


def test_a_prefilter_that_wrongly_says_free_is_caught():
    """The check above fails for a prefilter that calls everything free."""
    occ, brute = _field(0)
    pf = GuardPrefilter(occ)

    def all_free(p: np.ndarray, caps: object) -> np.ndarray:
        return np.full(len(caps.unsure), FREE, dtype=np.int8)

    with pytest.raises(AssertionError):
        check_sure_answers(pf, all_free, occ, brute, np.random.default_rng(0), 60)


# the ideal vehicle, a lag, an acceleration bound, both: the stop time varies with speed
BRAKES = (BrakeModel(), BrakeModel(0.3, None, 0.5, 0.05), BrakeModel(0.0, 6.0, 0.5, 0.05),
          BrakeModel(0.3, 8.0, 0.5, 0.05))


def _random_step(rng: np.random.Generator, occ: object) -> tuple[GuardConfig, dict]:
    """A guard configuration (a third with a keep-in box) and one step's arguments
    near the obstacles."""
    box = None if rng.integers(0, 3) else tuple(tuple(float(x) for x in b) for b in KEEP_IN)
    brake = BRAKES[int(rng.integers(0, len(BRAKES)))]
    cfg = GuardConfig(radius_m=1.5, detection_range_m=float(rng.choice([20.0, 30.0])),
                      stop_time_s=float(rng.choice([0.0, 0.3, 0.9])), brake=brake,
                      lagged=bool(rng.integers(0, 2)), keep_in_m=box)
    finite = bool(rng.integers(0, 4))
    limits = RateLimits(0.5, 12.0, 1.0 if finite else math.inf, 1.2 if finite else math.inf)
    p = _point_near(rng, occ, cfg.radius_m)
    prev = FlightState(float(rng.choice([0.5, rng.uniform(0.5, 12)])),
                       float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-math.pi, math.pi)),
                       float(rng.choice([-1.0, 0.0, 1.0])))
    prop = FlightState(float(rng.uniform(1, 12)), float(rng.uniform(-0.5, 0.5)),
                       float(rng.uniform(-math.pi, math.pi)))
    target = p + _unit(rng) * rng.uniform(5, 80)
    if rng.integers(0, 3) == 0:  # level flight at a level target: candidates tie exactly
        prev = FlightState(prev.v_m_s, 0.0, prev.varpi_rad, prev.turn_sign)
        prop = FlightState(prop.v_m_s, 0.0, prop.varpi_rad)
        target[2] = p[2]
    step = {"p_m": p, "v_flown": prev.velocity + rng.normal(0, 2, 3), "prev": prev,
            "proposed": prop, "limits": limits, "Ts": float(rng.choice([0.05, 0.1])),
            "target_p_m": target}
    return cfg, step


def test_the_guard_decides_the_same_with_and_without_the_prefilter():
    """Thousands of random steps next to obstacles: flight state, action, candidates
    checked and the side remembered are identical."""
    n_steps, actions = 0, set()
    for seed in range(8):
        occ, _ = _field(100 + seed)
        rng = np.random.default_rng(seed)
        guards: dict[tuple, tuple[Guard, Guard]] = {}
        for _ in range(160):
            cfg, step = _random_step(rng, occ)
            key = (cfg.detection_range_m, cfg.stop_time_s, cfg.brake, cfg.lagged,
                   cfg.keep_in_m)
            if key not in guards:
                guards[key] = (Guard(occ, cfg), Guard(occ, dataclasses.replace(cfg,
                                                                                prefilter=False)))
            on, off = guards[key]
            side = None if rng.integers(0, 3) == 0 else _unit(rng)
            on._side = off._side = side
            a, b = guard_step(on, **step), guard_step(off, **step)
            assert a == b, (seed, step)
            assert (on._side is None) == (off._side is None)
            if on._side is not None:
                assert np.array_equal(on._side, off._side)
            n_steps += 1
            actions.add(a.action)
        assert any(g[0].prefilter.sure > 0 for g in guards.values())
    assert n_steps >= 1000
    assert {GuardAction.CLEAR, GuardAction.AVOID} <= actions


def test_over_the_box_cap_the_guard_falls_back_to_the_scalar_path():
    occ, _ = _field(3)
    rng = np.random.default_rng(3)
    for _ in range(60):
        cfg, step = _random_step(rng, occ)
        on, off = Guard(occ, cfg), Guard(occ, dataclasses.replace(cfg, prefilter=False))
        on.prefilter.max_boxes = 0
        assert guard_step(on, **step) == guard_step(off, **step)
    assert on.prefilter.overflows > 0 or on.prefilter.calls == 0


def _wall_gap_mission() -> object:
    """A wall across the approach with a gap beside the line of sight, a lagged vehicle
    without the planner."""
    m = {
        "name": "gap", "sample_time": 0.05, "max_time": 14, "capture_radius": 1.0,
        "vehicles": [{"name": "v", "position": [0, 0, 30], "speed": 12, "radius": 0.5,
                      "limits": {"v_min": 0.5, "v_max": 12, "M1": 1.0, "M2": 1.2},
                      "dynamics": {"time_constant": 0.3, "max_accel": 8},
                      "guidance": {"law": "parallel"}}],
        "target": {"position": [90, 5, 30], "speed": 3, "flight_path_angle": "0",
                   "heading": "0"},
        "obstacles": [{"box": {"center": [40, -43, 40], "size": [2, 114, 80]}},
                      {"box": {"center": [40, 67, 40], "size": [2, 66, 80]}}],
        "map": {"resolution": 1.0, "bounds": [[-20, -110, 0], [140, 110, 90]],
                "safety_margin": 1.0, "detection_range": 30,
                "planner": {"enabled": False}},  # the guard alone: it avoids on many steps
    }
    return parse_mission_text(yaml.safe_dump(m), "<gap>")


def test_a_flown_mission_decides_the_same_on_every_step(monkeypatch):
    """The simulator flies with the prefilter; on every step a twin guard without it
    gets the same inputs (and the same remembered side) and must decide the same."""
    mission = _wall_gap_mission()
    occ = occupancy_for(mission)
    real = avoidance.guard_step
    twins: dict[int, Guard] = {}
    seen: list[GuardAction] = []

    def both(guard: Guard, *args: object, **kw: object) -> object:
        twin = twins.setdefault(id(guard), Guard(guard.map, dataclasses.replace(
            guard.config, prefilter=False)))
        twin._side = guard._side
        expected = real(twin, *args, **kw)
        got = real(guard, *args, **kw)
        assert got == expected
        seen.append(got.action)
        return got

    monkeypatch.setattr(avoidance, "guard_step", both)
    simulate(mission, occupancy=occ, record=False)
    assert len(seen) > 100
    assert seen.count(GuardAction.AVOID) >= 5  # it really avoided
