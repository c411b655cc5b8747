"""A stand-alone MAVSDK 4 client that flies a vehicle in offboard velocity control.

It uses no parnav code on purpose: it is the outside world's view of ``parnav sitl``.
Steps: connect, wait for health, arm, take off, stream a velocity setpoint, start
offboard, fly a commanded NED velocity for a few seconds, check that the position moved
in that direction by roughly ``|v| T``, stop offboard (hold). Prints one JSON object on
stdout; exit status 0 only when every check passed. Every wait is bounded.

    python mavsdk_client.py udpin://127.0.0.1:14540 --north 2 --east 1 --seconds 3
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

STEP_TIMEOUT_S = 15.0


class CheckFailed(Exception):
    pass


async def first_matching(agen, predicate, timeout_s: float, what: str):
    """The first item of an async generator that satisfies ``predicate`` (bounded)."""

    async def scan():
        async for item in agen:
            if predicate(item):
                return item
        raise CheckFailed(f"{what}: stream ended")

    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except TimeoutError:
        raise CheckFailed(f"{what}: not within {timeout_s} s") from None
    finally:
        await agen.aclose()


async def step(coro, what: str):
    try:
        return await asyncio.wait_for(coro, STEP_TIMEOUT_S)
    except TimeoutError:
        raise CheckFailed(f"{what}: no answer within {STEP_TIMEOUT_S} s") from None


async def fly(args: argparse.Namespace, report: dict) -> None:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(args.url)
        system = await mavsdk.first_autopilot(timeout_s=args.connect_timeout)
        if system is None:
            raise CheckFailed("no autopilot discovered")
        kind = await system.autopilot_type()  # from the heartbeat's autopilot field
        report["autopilot"] = getattr(kind, "name", str(kind))
        if report["autopilot"] != args.autopilot.upper():
            raise CheckFailed(f"MAVSDK sees a {report['autopilot']} autopilot")
        telemetry = TelemetryAsync(system)
        action = ActionAsync(system)
        offboard = OffboardAsync(system)

        latest: dict = {}

        async def follow_position():
            async for pv in telemetry.subscribe_position_velocity_ned():
                latest["pv"] = pv
                latest["t"] = time.monotonic()

        async def follow_mode():
            async for mode in telemetry.subscribe_flight_mode():
                latest["mode"] = mode

        tasks = [asyncio.create_task(follow_position()), asyncio.create_task(follow_mode())]
        try:
            health = await first_matching(
                telemetry.subscribe_health(),
                lambda h: h.is_global_position_ok and h.is_home_position_ok, 10.0,
                "health (global position and home)")
            report["armable"] = bool(health.is_armable)

            await step(action.arm(), "arm")
            await first_matching(telemetry.subscribe_armed(), bool, 5.0, "armed state")
            report["armed"] = True

            await step(action.set_takeoff_altitude(args.takeoff_alt), "set takeoff altitude")
            await step(action.takeoff(), "takeoff")
            await first_matching(
                telemetry.subscribe_position_velocity_ned(),
                lambda pv: -pv.position.down_m >= args.takeoff_alt - 0.5, 20.0,
                "climb to take-off altitude")
            report["took_off"] = True

            await step(offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)),
                       "first setpoint")
            await asyncio.sleep(1.5)  # PX4 wants the setpoint stream for about 1 s first
            await step(offboard.start(), "offboard start")
            want = FlightMode.OFFBOARD
            await first_matching(telemetry.subscribe_flight_mode(),
                                 lambda m: m == want, 5.0, "offboard mode in heartbeat")
            report["offboard"] = True
            await asyncio.sleep(0.5)

            p0 = latest["pv"].position
            v = (args.north, args.east, args.down)
            yaw_deg = math.degrees(math.atan2(args.east, args.north))
            await step(offboard.set_velocity_ned(VelocityNedYaw(*v, yaw_deg)), "velocity")
            await asyncio.sleep(args.seconds)
            p1 = latest["pv"].position
            await step(offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, yaw_deg)),
                       "zero velocity")
            d = (p1.north_m - p0.north_m, p1.east_m - p0.east_m, p1.down_m - p0.down_m)
            dist = math.sqrt(sum(x * x for x in d))
            speed = math.sqrt(sum(x * x for x in v))
            cos = sum(a * b for a, b in zip(d, v, strict=True)) / max(dist * speed, 1e-9)
            report.update(displacement_ned_m=[round(x, 3) for x in d],
                          distance_m=round(dist, 3), expected_m=round(speed * args.seconds, 3),
                          direction_cos=round(cos, 5))
            if cos < 0.98:
                raise CheckFailed(f"moved {d}, not along the commanded {v}")
            if not 0.6 * speed * args.seconds <= dist <= 1.2 * speed * args.seconds:
                raise CheckFailed(f"moved {dist:.2f} m for {speed * args.seconds:.2f} m")

            await step(offboard.stop(), "offboard stop")
            stop_mode = FlightMode.HOLD
            await first_matching(telemetry.subscribe_flight_mode(),
                                 lambda m: m == stop_mode, 5.0,
                                 "hold (PX4) / brake (ArduPilot) after offboard stop")
            report["stopped"] = True
            await asyncio.sleep(0.5)
            report["final_mode"] = getattr(latest.get("mode"), "name", None)
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("url", help="MAVSDK connection URL, e.g. udpin://127.0.0.1:14540")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--north", type=float, default=2.0)
    p.add_argument("--east", type=float, default=1.0)
    p.add_argument("--down", type=float, default=0.0)
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--takeoff-alt", type=float, default=5.0)
    p.add_argument("--connect-timeout", type=float, default=10.0)
    args = p.parse_args()
    report: dict = {"ok": False}
    try:
        asyncio.run(fly(args, report))
        report["ok"] = True
    except CheckFailed as exc:
        report["error"] = str(exc)
    except Exception as exc:  # a MAVSDK error: report it, do not hide it
        report["error"] = f"{type(exc).__name__}: {exc}"
    print(json.dumps(report), flush=True)
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
