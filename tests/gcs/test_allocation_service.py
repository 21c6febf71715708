"""Task allocation served over MQTT (gcs.allocation_service) and flown by a SITL team.

Unit tests: the command schemas and their refusals, the plan against the solver itself, the
route missions' geometry, the solver off the event loop. Integration: a real Mosquitto (the
fixture of tests/gcs/mosquitto_broker.py), a two-aircraft `sitl team` process plus a third
aircraft in a `sitl run` process of its own, a LinkManager and the MQTT bridge: refusals and
a partial answer on the reply topic, an allocation uploaded as missions (read back), a target
added, and the third aircraft killed -- its targets are shared by the others. Last, `gcs fly
examples/team.toml` flies three aircraft over seven targets and keeps them apart.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import subprocess
import sys
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import aiomqtt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flighttest.fly import free_udp_port
from flighttest.team_flight import TEAM_RATES_HZ
from gcs.allocation_commands import AllocateArgs
from gcs.allocation_fleet import LinkFleet, route_mission
from gcs.allocation_plan import plan_allocation
from gcs.allocation_request import MAX_TIME_LIMIT_S, AllocationRequest, VehiclePose, cost_weights
from gcs.allocation_service import AllocationService, serve_allocation
from gcs.link import LinkConfig, LinkManager
from gcs.mqtt import MqttBridge, MqttConfig
from gcs.mqtt_commands import CommandRejected, parse_command
from gcs.operator_commands import default_registry
from guidance.allocation_problem import AllocationProblem, Target
from guidance.allocation_search import solve
from sitl.mavlink_vehicle import DEFAULT_ORIGIN
from tests.gcs.mosquitto_broker import MosquittoBroker, mosquitto_available
from vision.geodesy import GeodeticOrigin, geodetic_from_ned, ned_from_geodetic

ROOT = Path(__file__).resolve().parents[2]
PYTHON = sys.executable
PREFIX = "t"


def _vehicle(system_id: int, north: float = 0.0, east: float = 0.0, **kw: Any) -> dict[str, Any]:
    return {"system_id": system_id, "north_m": north, "east_m": east, "heading_deg": 0.0,
            "speed_mps": 13.0, **kw}


def _targets(n: int, north0: float = 300.0) -> list[dict[str, Any]]:
    return [{"id": f"t{k}", "north_m": north0 + 97.0 * k, "east_m": (-1) ** k * 61.0 * k}
            for k in range(n)]


def _allocate(args: dict[str, Any]) -> bytes:
    return json.dumps({"id": "r1", "command": "allocate", "args": args}).encode()


# ------------------------------------------------------------------------------ schemas
def test_allocate_command_parses_into_a_validated_request() -> None:
    cmd = parse_command(_allocate({
        "vehicles": [_vehicle(1), _vehicle(2, 0.0, 300.0, turn_radius_m=35.0,
                                          max_range_m=4000.0)],
        "targets": _targets(3), "cost": "collision", "time_limit_s": 0.5,
        "altitude_m": 90.0, "action": "plan"}), 1, default_registry())
    assert isinstance(cmd.args, AllocateArgs)
    request = cmd.args.request
    assert [v.system_id for v in request.vehicles] == [1, 2]
    assert request.vehicles[1].turn_radius_m == 35.0
    assert request.vehicles[1].max_range_m == 4000.0
    assert request.weights == cost_weights("collision")
    assert request.weights.gamma_m_s2 == 0.0 and request.weights.beta_m3 > 0.0
    assert request.time_limit_s == 0.5 and request.altitude_m == 90.0
    assert request.fly is False


@pytest.mark.parametrize(("args", "fragment"), [
    ({"vehicles": [], "targets": _targets(2)}, "no vehicles"),
    ({"vehicles": [_vehicle(1)], "targets": []}, "no targets"),
    ({"vehicles": [_vehicle(1), _vehicle(1, 5.0)], "targets": _targets(2)},
     "duplicate vehicle system_id(s) [1]"),
    ({"vehicles": [_vehicle(1)], "targets": [*_targets(2), _targets(1)[0]]},
     "duplicate target id(s) ['t0']"),
    ({"vehicles": [_vehicle(1)], "targets": _targets(2), "time_limit_s": 0},
     "time_limit_s must be > 0"),
    ({"vehicles": [_vehicle(1)], "targets": _targets(2), "time_limit_s": MAX_TIME_LIMIT_S + 1},
     "time_limit_s must be > 0 and <= 30"),
    ({"vehicles": [_vehicle(1, speed_mps=0.0)], "targets": _targets(1)}, "speed_mps"),
    ({"vehicles": [_vehicle(1, heading_deg=400.0)], "targets": _targets(1)}, "heading_deg"),
    ({"vehicles": [_vehicle(1)], "targets": _targets(1), "cost": "cheapest"}, "cost must be"),
    ({"vehicles": [_vehicle(1)], "targets": _targets(1), "wind": 3}, "unknown field(s) 'wind'"),
    ({"vehicles": [{"system_id": 1, "north_m": 0.0}], "targets": _targets(1)},
     "missing required field 'east_m'"),
    ({"vehicles": [_vehicle(1)], "targets": _targets(17)}, "at most 16"),
])
def test_bad_allocate_requests_are_refused_with_the_problem_named(args: dict[str, Any],
                                                                  fragment: str) -> None:
    with pytest.raises(CommandRejected) as info:
        parse_command(_allocate(args), 1, default_registry())
    assert fragment in info.value.reason
    assert info.value.request_id == "r1"


@pytest.mark.parametrize("number", [b"NaN", b"Infinity", b"1e400"])
def test_non_finite_poses_never_reach_the_solver(number: bytes) -> None:
    payload = (b'{"command": "allocate", "args": {"vehicles": [{"system_id": 1, "north_m": '
               + number + b', "east_m": 0, "heading_deg": 0, "speed_mps": 13}], '
               b'"targets": [{"id": "a", "north_m": 1, "east_m": 2}]}}')
    with pytest.raises(CommandRejected, match=r"finite|not allowed|not valid JSON"):
        parse_command(payload, 1, default_registry())


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from("abcdef"), min_size=1, max_size=8),
       st.lists(st.integers(1, 6), min_size=1, max_size=5))
def test_request_is_refused_exactly_when_an_id_repeats(names: list[str], ids: list[int]) -> None:
    args = {"vehicles": [_vehicle(i, 10.0 * k) for k, i in enumerate(ids)],
            "targets": [{"id": n, "north_m": 100.0 + 10.0 * k, "east_m": 0.0}
                        for k, n in enumerate(names)]}
    repeated = len(set(names)) < len(names) or len(set(ids)) < len(ids)
    try:
        cmd = parse_command(_allocate(args), 1, default_registry())
    except CommandRejected as exc:
        assert repeated and "duplicate" in exc.reason
    else:
        assert not repeated
        assert [t.id for t in cmd.args.request.targets] == names
        assert [v.system_id for v in cmd.args.request.vehicles] == ids


def test_add_target_command_is_registered_and_validated() -> None:
    registry = default_registry()
    assert {"allocate", "add_target"} <= set(registry.names())
    ok = parse_command(b'{"command": "add_target", "args": {"id": "n", "north_m": 5, '
                       b'"east_m": 6}}', 2, registry)
    assert ok.args.target == Target("n", 5.0, 6.0)
    with pytest.raises(CommandRejected, match="missing required field 'north_m'"):
        parse_command(b'{"command": "add_target", "args": {"id": "n", "east_m": 6}}', 2,
                      registry)


# ------------------------------------------------------------------------------ planning
def _request(n_targets: int = 7, **kw: Any) -> AllocationRequest:
    vehicles = (VehiclePose(1, 0.0, -300.0, 0.0, 13.0), VehiclePose(2, 0.0, 0.0, 0.3, 13.0),
                VehiclePose(3, 0.0, 300.0, -0.2, 13.0))
    targets = tuple(Target(t["id"], t["north_m"], t["east_m"]) for t in _targets(n_targets))
    return AllocationRequest(vehicles, targets, cost_weights("combined"), 5.0, **kw)


def test_plan_is_the_solvers_proven_optimum_for_the_same_problem() -> None:
    request = _request()
    plan = plan_allocation(request)
    problem = AllocationProblem(tuple(v.as_vehicle() for v in request.vehicles),
                                request.targets, request.weights)
    reference = solve(problem)
    assert plan.result.optimal and reference.optimal
    assert plan.result.cost.total_m == pytest.approx(reference.cost.total_m, rel=1e-12)
    assert [r.target_ids for r in plan.routes] == list(reference.routes)
    assert sorted(t for r in plan.routes for t in r.target_ids) == sorted(
        t.id for t in request.targets)
    for route in plan.routes:
        # The flown Dubins chain is never shorter than the straight route (J2's metric).
        assert route.dubins_m >= route.straight_m - 1e-9
        assert len(route.arrival_s) == len(route.target_ids)
        assert list(route.arrival_s) == sorted(route.arrival_s)


def test_targets_out_of_range_give_a_stated_partial_answer() -> None:
    base = _request(4)
    vehicles = tuple(VehiclePose(v.system_id, v.north_m, v.east_m, v.heading_rad, 13.0,
                                 max_range_m=2000.0) for v in base.vehicles)
    far = Target("far", 9000.0, 0.0)
    plan = plan_allocation(AllocationRequest(vehicles, (*base.targets, far), base.weights,
                                             1.0))
    assert plan.partial and list(plan.unassigned) == ["far"]
    assert "max_range_m" in plan.unassigned["far"]
    assert sorted(t for r in plan.routes for t in r.target_ids) == ["t0", "t1", "t2", "t3"]
    with pytest.raises(ValueError, match="no target is within any vehicle's max_range_m"):
        plan_allocation(AllocationRequest(vehicles, (far,), base.weights, 1.0))


def test_route_mission_flies_through_the_targets_and_loiters_over_the_last() -> None:
    targets = [(250.0, -350.0), (620.0, -420.0)]
    items = route_mission(targets, 80.0, DEFAULT_ORIGIN, (1.0, 2.0))
    assert [i.command for i in items] == [mavlink2.MAV_CMD_NAV_WAYPOINT] * 3 + [
        mavlink2.MAV_CMD_NAV_LOITER_UNLIM]
    back = [ned_from_geodetic(DEFAULT_ORIGIN, math.radians(i.x * 1e-7),
                              math.radians(i.y * 1e-7), DEFAULT_ORIGIN.alt_m)[:2] for i in items]
    # degE7 is 1.1 cm of latitude: the round trip is exact to that.
    for got, want in zip(back, [(1.0, 2.0), *targets, targets[-1]], strict=True):
        assert got == pytest.approx(want, abs=0.02)
    assert all(i.z == 80.0 for i in items[1:])
    empty = route_mission([], 60.0, DEFAULT_ORIGIN, (10.0, -20.0))
    assert [i.command for i in empty] == [mavlink2.MAV_CMD_NAV_WAYPOINT,
                                          mavlink2.MAV_CMD_NAV_LOITER_UNLIM]


async def test_solver_runs_off_the_event_loop_within_its_time_limit() -> None:
    service = AllocationService(LinkFleet([], DEFAULT_ORIGIN))
    # 16 targets with every cost term: over a second of work in the thread (Held-Karp
    # tables of 2^16 sets, every Dubins leg, the search), whichever way the search ends.
    request = replace_time(_request(16), 1.0)
    stalls: list[float] = []
    stop = asyncio.Event()

    async def ticker() -> None:
        loop = asyncio.get_running_loop()
        last = loop.time()
        while not stop.is_set():
            await asyncio.sleep(0.01)
            now = loop.time()
            stalls.append(now - last)
            last = now

    tick = asyncio.create_task(ticker())
    try:
        plan = await service.solve(request)
    finally:
        stop.set()
        await tick
        service.close()
    assert plan.result.stop_reason in ("time_limit", "optimal")
    assert sorted(t for r in plan.routes for t in r.target_ids) == sorted(
        t.id for t in request.targets)
    # The same solve on the loop would stall it for all of that time.
    assert len(stalls) > 20 and max(stalls) < 0.5
    with pytest.raises(ValueError, match="send 'allocate' first"):
        await service.add_target(Target("x", 1.0, 1.0))
    assert await service.vehicle_lost(7) is None


def replace_time(request: AllocationRequest, time_limit_s: float) -> AllocationRequest:
    return AllocationRequest(request.vehicles, request.targets, request.weights, time_limit_s)


def test_gcs_fly_refuses_a_team_without_allocation_targets(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from gcs.cli import main

    path = tmp_path / "team.toml"
    path.write_text(TEAM_SCENARIO.format(north=0.0, east=0.0) + TEAM_TABLES)
    assert main(["fly", "--scenario", str(path), "--report-dir", str(tmp_path / "r")]) == 2
    assert "needs an [allocation] table" in capsys.readouterr().err


# --------------------------------------------------------------------------- integration
TEAM_SCENARIO = """
name = "alloc_team"
duration_s = 200
seed = 3
[aircraft]
model = "kinematic"
airspeed_mps = 13.0
altitude_m = 70.0
north_m = {north}
east_m = {east}
[mission]
end_action = "loiter"
[parameters]
WP_LOITER_RAD = 40.0
[[waypoints]]
north_m = {north}
east_m = {east}
altitude_m = 70.0
action = "loiter_unlimited"
"""
TEAM_TABLES = """
[[team]]
name = "uav1"
system_id = 1
north_m = 0.0
east_m = -300.0
[[team]]
name = "uav2"
system_id = 2
north_m = 0.0
east_m = 0.0
"""


class Operator:
    """An operator's MQTT client recording what it sees on the prefix."""

    def __init__(self, client: aiomqtt.Client) -> None:
        self.client = client
        self.messages: list[tuple[str, Any]] = []

    def on(self, leaf: str) -> list[Any]:
        return [body for topic, body in self.messages if topic.endswith(leaf)]

    async def send(self, system_id: int, payload: dict[str, Any]) -> None:
        await self.client.publish(f"{PREFIX}/vehicle/{system_id}/command",
                                  json.dumps(payload), qos=1)

    async def reply(self, request_id: str, timeout_s: float = 20.0) -> dict[str, Any]:
        def found() -> Any:
            return [r for r in self.on("/reply") if r.get("id") == request_id]
        return (await _wait(found, timeout_s))[0]  # type: ignore[no-any-return]


async def _wait(predicate: Callable[[], Any], timeout_s: float) -> Any:
    async def poll() -> Any:
        while not (value := predicate()):
            await asyncio.sleep(0.02)
        return value
    return await asyncio.wait_for(poll(), timeout_s)


@contextlib.asynccontextmanager
async def _operator(port: int) -> AsyncIterator[Operator]:
    async with aiomqtt.Client("127.0.0.1", port, identifier="alloc-operator") as client:
        operator = Operator(client)
        await client.subscribe(f"{PREFIX}/#", qos=1)

        async def collect() -> None:
            async for msg in client.messages:
                raw = bytes(msg.payload) if isinstance(msg.payload, bytes | bytearray) else b""
                with contextlib.suppress(ValueError):
                    operator.messages.append((str(msg.topic), json.loads(raw)))

        task = asyncio.create_task(collect())
        try:
            yield operator
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
                await task


def _spawn(args: list[str]) -> subprocess.Popen[bytes]:
    return subprocess.Popen([PYTHON, "-m", "sitl", *args], cwd=ROOT, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _request_args(fleet: LinkFleet, ids: list[int], targets: list[dict[str, Any]],
                  **kw: Any) -> dict[str, Any]:
    vehicles = []
    for sid in ids:
        pos = fleet.position(sid)
        assert pos is not None
        vehicles.append(_vehicle(sid, pos[0], pos[1], heading_deg=math.degrees(pos[2])))
    return {"vehicles": vehicles, "targets": targets, "time_limit_s": 1.0, **kw}


@pytest.mark.integration
@pytest.mark.external
@pytest.mark.timeout(120)
@pytest.mark.skipif(not mosquitto_available(), reason="needs /usr/sbin/mosquitto")
async def test_allocation_over_mqtt_uploads_routes_adds_a_target_and_replans_on_loss(
        broker: MosquittoBroker, tmp_path: Path) -> None:
    port = free_udp_port()
    team_file = tmp_path / "team.toml"
    team_file.write_text(TEAM_SCENARIO.format(north=0.0, east=-300.0) + TEAM_TABLES)
    solo_file = tmp_path / "solo.toml"
    solo_file.write_text(TEAM_SCENARIO.format(north=0.0, east=300.0))
    url = f"udpout:127.0.0.1:{port}"
    team = _spawn(["team", "--scenario", str(team_file), "--mavlink", url, "--speedup", "3",
                   "--report-dir", str(tmp_path / "team")])
    solo = _spawn(["run", "--scenario", str(solo_file), "--mavlink", url, "--sysid", "3",
                   "--speedup", "3", "--report-dir", str(tmp_path / "solo")])
    config = LinkConfig(f"udpin:127.0.0.1:{port}", link_timeout_s=1.5,
                        message_rates_hz=TEAM_RATES_HZ, allowed_system_ids=frozenset({1, 2, 3}))
    # Far targets: nobody reaches one during the test, so every replan must cover them all.
    targets = _targets(5, north0=2500.0)
    try:
        async with LinkManager(config) as manager, _operator(broker.port) as op:
            fleet = LinkFleet([manager], DEFAULT_ORIGIN)
            service = AllocationService(fleet)
            mqtt = MqttConfig(broker.url, prefix=PREFIX, gcs_id="g1", backoff_initial_s=0.1,
                              backoff_max_s=0.4, seed=1, connect_timeout_s=2.0)
            async with MqttBridge(mqtt, vehicles=lambda: tuple(manager.vehicles)) as bridge:
                service.attach(bridge)
                watcher = asyncio.create_task(service.run([manager]))
                await bridge.wait_connected(10.0)
                await _wait(lambda: all(fleet.position(s) for s in (1, 2, 3)), 30.0)

                # Refusals, each with its reason, on the reply topic of the vehicle asked.
                refusals = {
                    "e1": ({"vehicles": [], "targets": targets}, "no vehicles"),
                    "e2": ({"vehicles": [_vehicle(1)], "targets": targets, "time_limit_s": 0},
                           "time_limit_s must be > 0"),
                    "e3": ({"vehicles": [_vehicle(1)], "targets": [targets[0], targets[0]]},
                           "duplicate target id"),
                    "e4": ({"vehicles": [_vehicle(9)], "targets": targets},
                           "[9] are not connected"),
                }
                for rid, (args, _) in refusals.items():
                    await op.send(1, {"id": rid, "command": "allocate", "args": args})
                for rid, (_, fragment) in refusals.items():
                    reply = await op.reply(rid)
                    assert reply["accepted"] is False and fragment in reply["reason"], reply

                # A stated partial answer: one target beyond every vehicle's range.
                partial_args = _request_args(fleet, [1, 2], [*targets[:2], {
                    "id": "moon", "north_m": 60000.0, "east_m": 0.0}], action="plan")
                for v in partial_args["vehicles"]:
                    v["max_range_m"] = 10000.0
                await op.send(2, {"id": "p1", "command": "allocate", "args": partial_args})
                partial = await op.reply("p1")
                assert partial["accepted"] and partial["result"]["partial"] is True
                assert partial["result"]["unassigned"][0]["target"] == "moon"
                assert partial["result"]["uploads"] == {}

                # The allocation, flown: each route is uploaded and reads back as sent.
                await op.send(1, {"id": "a1", "command": "allocate",
                                  "args": _request_args(fleet, [1, 2, 3], targets)})
                result = (await op.reply("a1"))["result"]
                assert result["uploads"] == {"1": "ok", "2": "ok", "3": "ok"}
                assert result["optimal"] is True
                by_id = {t["id"]: (t["north_m"], t["east_m"]) for t in targets}
                assigned = [t for a in result["assignment"] for t in a["targets"]]
                assert sorted(assigned) == sorted(by_id)
                for share in result["assignment"]:
                    link = manager.vehicle(share["system_id"])
                    assert link is not None
                    items = await link.download_mission()
                    assert len(items) == len(share["targets"]) + 2  # home + route + loiter
                    flown = [ned_from_geodetic(DEFAULT_ORIGIN, math.radians(i.x * 1e-7),
                                               math.radians(i.y * 1e-7), 0.0)[:2]
                             for i in items[1:-1]]
                    for got, tid in zip(flown, share["targets"], strict=True):
                        assert got == pytest.approx(by_id[tid], abs=0.05)
                    assert items[-1].command == mavlink2.MAV_CMD_NAV_LOITER_UNLIM

                # A target added: replanned from the present poses, everything still covered.
                await op.send(3, {"id": "n1", "command": "add_target",
                                  "args": {"id": "t9", "north_m": 2600.0, "east_m": 900.0}})
                added = await op.reply("n1")
                assert added["accepted"], added
                assert sorted(t for a in added["result"]["assignment"]
                              for t in a["targets"]) == sorted([*by_id, "t9"])
                await op.send(3, {"id": "n2", "command": "add_target",
                                  "args": {"id": "t9", "north_m": 1.0, "east_m": 1.0}})
                assert "already in the allocation" in (await op.reply("n2"))["reason"]

                # Vehicle 3 dies: the other two share every unvisited target.
                solo.kill()
                event = await _wait(lambda: [
                    e for e in op.on("/gcs/g1/events")
                    if e.get("kind") == "allocation_planned" and "vehicle 3 lost"
                    in e.get("detail", "")], 20.0)
                plan = event[0]["plan"]
                assert {a["system_id"] for a in plan["assignment"]} == {1, 2}
                assert sorted(t for a in plan["assignment"] for t in a["targets"]) == sorted(
                    [*by_id, "t9"])
                assert plan["uploads"] == {"1": "ok", "2": "ok"}
                assert [h["reason"] for h in service.history][-1] == "vehicle 3 lost"
                watcher.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await watcher
                service.close()
    finally:
        for proc in (team, solo):
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=10)
            if proc.stderr is not None:
                proc.stderr.close()


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.timeout(150)
def test_gcs_fly_team_visits_every_target_and_keeps_the_aircraft_apart(
        tmp_path: Path) -> None:
    report_dir = tmp_path / "team"
    done = subprocess.run(
        [PYTHON, "-m", "gcs", "fly", "--scenario", str(ROOT / "examples/team.toml"),
         "--speedup", "5", "--report-dir", str(report_dir)], cwd=ROOT, capture_output=True,
        text=True, timeout=140)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads((report_dir / "report.json").read_text())
    assert report["sitl_exit_status"] == 130 and report["allocation_error"] is None
    assert report["targets_visited"] == report["targets_total"] == 7
    assert report["min_separation_m"] >= report["separation_margin_m"] == 30.0
    assert report["separation_ok"] is True
    gaps = report["arrival_gaps_s"]
    assert len(gaps) == 6 and min(gaps) >= 0.0
    assert report["min_arrival_gap_s"] == pytest.approx(min(gaps))
    plan = report["allocations"][0]["result"]
    radius = 20.0
    names = {1: "uav1", 2: "uav2", 3: "uav3"}
    for share in plan["assignment"]:
        flown = report["distance_m"][names[share["system_id"]]]
        if not share["targets"]:
            assert flown is None
            continue
        # Passing within r of each of its k targets can cut at most 2 r per intermediate
        # target and r at the last one off the straight route from the upload position.
        k = len(share["targets"])
        assert flown >= share["straight_m"] - radius * (2 * k - 1)
        visited_by = [v["target"] for v in report["target_visits"]
                      if v["vehicle"] == names[share["system_id"]]]
        assert sorted(visited_by) == sorted(share["targets"])
    assert "targets visited: 7/7" in done.stdout


# Zurich: far from the simulator's default site (Canberra), on the other side of the Earth.
FAR_SITE = (47.397742, 8.545594, 488.0)


@pytest.mark.integration
@pytest.mark.external
@pytest.mark.timeout(90)
@pytest.mark.skipif(not mosquitto_available(), reason="needs /usr/sbin/mosquitto")
async def test_targets_are_placed_about_the_vehicles_home_wherever_it_is_on_earth(
        broker: MosquittoBroker, tmp_path: Path) -> None:
    # The daemon's MQTT side (serve_allocation) over a SITL whose [site] is Zurich and whose
    # aircraft starts 200 m north, 100 m west of it: home is there, and so is the frame.
    port = free_udp_port()
    scenario = tmp_path / "far.toml"
    scenario.write_text(TEAM_SCENARIO.format(north=200.0, east=-100.0) + (
        "[site]\nlatitude_deg = {}\nlongitude_deg = {}\naltitude_m = {}\n".format(*FAR_SITE)))
    sitl = _spawn(["run", "--scenario", str(scenario), "--mavlink",
                   f"udpout:127.0.0.1:{port}", "--speedup", "3",
                   "--report-dir", str(tmp_path / "r")])
    config = LinkConfig(f"udpin:127.0.0.1:{port}", link_timeout_s=1.5,
                        message_rates_hz={**TEAM_RATES_HZ, "HOME_POSITION": 1.0})
    site = GeodeticOrigin.from_degrees(*FAR_SITE)
    home_lat, home_lon, home_alt = geodetic_from_ned(site, 200.0, -100.0, 0.0)
    home = GeodeticOrigin(home_lat, home_lon, home_alt)
    targets = _targets(3)
    try:
        async with LinkManager(config) as manager, _operator(broker.port) as op:
            mqtt = MqttConfig(broker.url, prefix=PREFIX, gcs_id="g1", backoff_initial_s=0.1,
                              backoff_max_s=0.4, seed=1, connect_timeout_s=2.0)
            async with MqttBridge(mqtt, vehicles=lambda: tuple(manager.vehicles)) as bridge:
                watcher = serve_allocation(bridge, [manager])
                await bridge.wait_connected(10.0)
                link = await _wait(lambda: manager.vehicle(1), 30.0)
                await _wait(lambda: link.telemetry.home is not None
                            and link.telemetry.home.source == "HOME_POSITION", 30.0)
                fleet = LinkFleet([manager])  # the same rule: system 1's home
                await _wait(lambda: fleet.position(1), 10.0)
                pos = fleet.position(1)
                assert pos is not None and math.hypot(pos[0], pos[1]) < 60.0, pos
                await op.send(1, {"id": "z1", "command": "allocate",
                                  "args": _request_args(fleet, [1], targets)})
                reply = await op.reply("z1")
                assert reply["accepted"], reply
                result = reply["result"]
                assert result["uploads"] == {"1": "ok"}
                assert result["origin"]["latitude_deg"] == pytest.approx(
                    math.degrees(home_lat), abs=1e-6)
                assert result["origin"]["longitude_deg"] == pytest.approx(
                    math.degrees(home_lon), abs=1e-6)
                items = await link.download_mission()
                by_id = {t["id"]: (t["north_m"], t["east_m"]) for t in targets}
                flown = [ned_from_geodetic(home, math.radians(i.x * 1e-7),
                                           math.radians(i.y * 1e-7), home.alt_m)[:2]
                         for i in items[1:-1]]
                wanted = [by_id[t] for t in result["assignment"][0]["targets"]]
                assert flown == [pytest.approx(w, abs=0.05) for w in wanted]
                # ... which is Zurich, not the simulator's default site.
                assert abs(items[1].x * 1e-7 - FAR_SITE[0]) < 0.05
                assert abs(items[1].y * 1e-7 - FAR_SITE[1]) < 0.05
                watcher.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await watcher
    finally:
        if sitl.poll() is None:
            sitl.kill()
        sitl.wait(timeout=10)
        if sitl.stderr is not None:
            sitl.stderr.close()
