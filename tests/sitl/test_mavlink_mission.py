"""Mission items on the wire and the mission protocol (upload, download, clear, set
current, timeouts and retries) in-process; home stays at seq 0 as ArduPilot keeps it."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.mavlink_mission import (
    MissionItemError,
    WireItem,
    item_from_wire,
    wire_from_item,
)
from sitl.mavlink_vehicle import DEFAULT_ORIGIN
from sitl.mission import DoJump, NavLoiterTime, NavLoiterTurns, NavLoiterUnlimited, NavWaypoint
from sitl.modes import FlightMode
from tests.sitl.mavlink_harness import GCS_COMPID, GCS_SYSID, InProcess, make_in_process, of_type

REL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
ORIGIN = DEFAULT_ORIGIN


def latlon_e7(north_m: float, east_m: float) -> tuple[int, int]:
    lat = ORIGIN.lat_rad + north_m / ORIGIN.north_radius_m
    lon = ORIGIN.lon_rad + east_m / ORIGIN.east_radius_m
    return round(math.degrees(lat) * 1e7), round(math.degrees(lon) * 1e7)


def item_int(seq: int, command: int, north_m: float = 0.0, east_m: float = 0.0,
             z: float = 100.0, frame: int = REL, p1: float = 0.0, p2: float = 0.0,
             p3: float = 0.0) -> mav.MAVLink_message:
    x, y = latlon_e7(north_m, east_m)
    return mav.MAVLink_mission_item_int_message(1, 1, seq, frame, command, 0, 1, p1, p2, p3,
                                                0.0, x, y, z, 0)


def plan() -> list[mav.MAVLink_message]:
    """Home, a waypoint, a 2-turn loiter (CCW, 60 m), a 10 s loiter, DO_JUMP to seq 1."""
    return [
        item_int(0, mav.MAV_CMD_NAV_WAYPOINT, frame=mav.MAV_FRAME_GLOBAL_INT, z=584.0),
        item_int(1, mav.MAV_CMD_NAV_WAYPOINT, 400.0, 100.0, 110.0),
        item_int(2, mav.MAV_CMD_NAV_LOITER_TURNS, 400.0, 600.0, 120.0, p1=2.0, p3=-60.0),
        item_int(3, mav.MAV_CMD_NAV_LOITER_TIME, -100.0, 300.0, 90.0, p1=10.0),
        item_int(4, mav.MAV_CMD_DO_JUMP, frame=mav.MAV_FRAME_MISSION, z=0.0, p1=1.0, p2=-1.0),
    ]


def upload(v: InProcess, items: list[mav.MAVLink_message]) -> list[Any]:
    """Answer the vehicle's MISSION_REQUESTs until it acknowledges."""
    got = v.exchange(mav.MAVLink_mission_count_message(1, 1, len(items), 0))
    everything = list(got)
    for _ in range(len(items) + 2):
        requests = of_type(got, "MISSION_REQUEST")
        if of_type(got, "MISSION_ACK") or not requests:
            break
        got = v.exchange(items[requests[-1].seq])
        everything += got
    return everything


def download(v: InProcess, legacy: bool = False) -> list[Any]:
    count = of_type(v.exchange(mav.MAVLink_mission_request_list_message(1, 1, 0)),
                    "MISSION_COUNT")[-1].count
    items = []
    for seq in range(count):
        request = (mav.MAVLink_mission_request_message if legacy
                   else mav.MAVLink_mission_request_int_message)(1, 1, seq, 0)
        kind = "MISSION_ITEM" if legacy else "MISSION_ITEM_INT"
        items.append(of_type(v.exchange(request), kind)[-1])
    v.exchange(mav.MAVLink_mission_ack_message(1, 1, 0, 0))
    return items


@pytest.fixture
def v() -> InProcess:
    return make_in_process()


# ------------------------------------------------------------ conversions
positions = st.tuples(st.floats(-20_000, 20_000), st.floats(-20_000, 20_000),
                      st.floats(1.0, 5000.0))


@settings(max_examples=100, deadline=None)
@given(positions, st.sampled_from(["wp", "unlim", "turns", "time"]),
       st.one_of(st.none(), st.floats(1.0, 500.0), st.floats(-500.0, -1.0)))
def test_wire_round_trip_preserves_items_to_the_degE7_resolution(
        pos: tuple[float, float, float], kind: str, radius: float | None) -> None:
    n, e, alt = pos
    item: Any = {"wp": NavWaypoint(n, e, alt),
            "unlim": NavLoiterUnlimited(n, e, alt, radius),
            "turns": NavLoiterTurns(n, e, alt, 3.0, radius),
            "time": NavLoiterTime(n, e, alt, 20.0, radius)}[kind]
    back: Any = item_from_wire(wire_from_item(item, ORIGIN), ORIGIN)
    assert type(back) is type(item)
    # 1e-7 degree is 1.1 cm of latitude: rounding costs at most half of it per axis.
    assert back.north_m == pytest.approx(n, abs=0.01)
    assert back.east_m == pytest.approx(e, abs=0.01)
    assert back.altitude_m == pytest.approx(alt, rel=1e-6)
    if not isinstance(item, NavWaypoint):
        assert back.radius_m == item.radius_m


def test_do_jump_targets_map_between_seq_and_index() -> None:
    wire = wire_from_item(DoJump(2, 5), ORIGIN)
    assert (wire.command, wire.param1, wire.param2) == (mav.MAV_CMD_DO_JUMP, 3.0, 5.0)
    assert item_from_wire(wire, ORIGIN) == DoJump(2, 5)


@pytest.mark.parametrize(("wire", "result"), [
    (WireItem(16, REL, x=95 * 10**7, y=0, z=50.0), mav.MAV_MISSION_INVALID_PARAM5_X),
    (WireItem(16, REL, x=-353632610, y=1900000000, z=50.0), mav.MAV_MISSION_INVALID_PARAM6_Y),
    (WireItem(16, REL, x=-353632610, y=1491652300, z=math.nan), mav.MAV_MISSION_INVALID_PARAM7),
    (WireItem(16, REL, x=-353632610, y=1491652300, z=-20.0), mav.MAV_MISSION_INVALID_PARAM7),
    (WireItem(16, REL, x=-343632610, y=1491652300, z=50.0), mav.MAV_MISSION_INVALID_PARAM5_X),
    (WireItem(22, REL, x=-353632610, y=1491652300, z=50.0), mav.MAV_MISSION_UNSUPPORTED),
    (WireItem(16, mav.MAV_FRAME_LOCAL_NED, z=50.0), mav.MAV_MISSION_UNSUPPORTED_FRAME),
    (WireItem(18, REL, param1=0.0, x=-353632610, y=1491652300, z=50.0),
     mav.MAV_MISSION_INVALID_PARAM1),
    (WireItem(17, REL, param3=math.nan, x=-353632610, y=1491652300, z=50.0),
     mav.MAV_MISSION_INVALID_PARAM3),
    (WireItem(177, mav.MAV_FRAME_MISSION, param1=0.0), mav.MAV_MISSION_INVALID_PARAM1),
    (WireItem(177, mav.MAV_FRAME_MISSION, param1=2.0, param2=-3.0),
     mav.MAV_MISSION_INVALID_PARAM2),
])
def test_impossible_items_are_refused_with_arduPilot_result_codes(wire: WireItem,
                                                                  result: int) -> None:
    with pytest.raises(MissionItemError) as info:
        item_from_wire(wire, ORIGIN)
    assert info.value.result == result


def test_legacy_mission_item_with_nan_latitude_is_refused() -> None:
    msg = mav.MAVLink_mission_item_message(1, 1, 1, 3, 16, 0, 1, 0, 0, 0, 0, math.nan, 149.0,
                                           50.0, 0)
    with pytest.raises(MissionItemError) as info:
        WireItem.from_message(msg)
    assert info.value.result == mav.MAV_MISSION_INVALID_PARAM5_X


# --------------------------------------------------------------- protocol
def test_download_of_the_scenario_mission_starts_with_home_at_seq_0(v: InProcess) -> None:
    items = download(v)
    assert len(items) == len(v.sim.mission.items) + 1
    home = items[0]
    assert (home.seq, home.command, home.frame) == (0, 16, mav.MAV_FRAME_GLOBAL_INT)
    assert home.z == pytest.approx(ORIGIN.alt_m)
    assert (items[1].x, items[1].y) == latlon_e7(500.0, 0.0)
    assert [m.seq for m in items] == list(range(len(items)))
    assert items[1].current == 1


def test_upload_replaces_the_flown_mission_and_download_returns_it(v: InProcess) -> None:
    got = upload(v, plan())
    assert [a.type for a in of_type(got, "MISSION_ACK")] == [mav.MAV_MISSION_ACCEPTED]
    requested = [r.seq for r in of_type(got, "MISSION_REQUEST")]
    assert requested == [0, 1, 2, 3, 4]
    flown: Any = v.sim.mission.items
    assert isinstance(flown[0], NavWaypoint) and flown[0].north_m == pytest.approx(400, abs=0.01)
    assert flown[1] == NavLoiterTurns(flown[1].north_m, flown[1].east_m, 120.0, 2.0, -60.0)
    assert isinstance(flown[2], NavLoiterTime) and flown[2].time_s == 10.0
    assert flown[3] == DoJump(0, -1)
    back = download(v)
    sent = plan()
    for a, b in zip(back[1:], sent[1:], strict=True):
        assert (a.command, a.frame, a.x, a.y, a.z, a.param1, a.param2, a.param3) == (
            b.command, b.frame, b.x, b.y, b.z, b.param1, b.param2, b.param3)
    legacy = download(v, legacy=True)
    assert legacy[1].x == pytest.approx(back[1].x / 1e7)


def test_uploaded_mission_is_flown_in_auto(v: InProcess) -> None:
    upload(v, plan())
    v.run(60.0)
    assert v.sim.waypoints_reached >= 1
    # Reached at ArduPlane's turn distance before the corner, at most WP_RADIUS.
    assert v.sim.passes[0].index == 0
    assert v.sim.passes[0].distance_m <= v.sim.params["WP_RADIUS"]


def test_upload_with_a_bad_item_is_refused_and_keeps_the_old_mission(v: InProcess) -> None:
    old = v.sim.mission
    items = plan()
    items[2] = item_int(2, mav.MAV_CMD_NAV_WAYPOINT, z=math.nan)
    got = upload(v, items)
    acks = of_type(got, "MISSION_ACK")
    assert [a.type for a in acks] == [mav.MAV_MISSION_INVALID_PARAM7]
    assert v.sim.mission is old
    assert v.vehicle.counters["mavlink_rejected_mission_item"] == 1
    assert any("item 2" in m.text for m in of_type(got, "STATUSTEXT"))


def test_do_jump_past_the_end_is_refused_as_invalid(v: InProcess) -> None:
    items = plan()
    items[4] = item_int(4, mav.MAV_CMD_DO_JUMP, frame=mav.MAV_FRAME_MISSION, p1=9.0, p2=1.0)
    got = upload(v, items)
    assert [a.type for a in of_type(got, "MISSION_ACK")] == [mav.MAV_MISSION_INVALID]


def test_legacy_mission_item_answers_are_accepted(v: InProcess) -> None:
    items: list[mav.MAVLink_message] = []
    for m in plan():
        items.append(mav.MAVLink_mission_item_message(
            1, 1, m.seq, m.frame - 3 if m.frame in (5, 6) else m.frame, m.command, 0, 1,
            m.param1, m.param2, m.param3, m.param4, m.x / 1e7, m.y / 1e7, m.z, 0))
    got = upload(v, items)
    assert [a.type for a in of_type(got, "MISSION_ACK")] == [mav.MAV_MISSION_ACCEPTED]
    assert len(v.sim.mission.items) == 4


def test_unanswered_requests_are_retried_then_the_upload_times_out(v: InProcess) -> None:
    got = v.exchange(mav.MAVLink_mission_count_message(1, 1, 3, 0))
    assert [r.seq for r in of_type(got, "MISSION_REQUEST")] == [0]
    v.wall.now_s = 1.5
    assert [r.seq for r in of_type(v.run(0.04), "MISSION_REQUEST")] == [0]
    got = v.exchange(plan()[0])
    assert [r.seq for r in of_type(got, "MISSION_REQUEST")] == [1]
    got = v.exchange(plan()[0])  # a duplicate: ask again for the one we need
    assert [r.seq for r in of_type(got, "MISSION_REQUEST")] == [1]
    v.wall.now_s = 11.0
    got = v.run(0.04)
    assert [a.type for a in of_type(got, "MISSION_ACK")] == [mav.MAV_MISSION_OPERATION_CANCELLED]
    assert of_type(v.run(3.0), "MISSION_REQUEST") == []


def test_items_without_an_upload_are_counted_and_ignored(v: InProcess) -> None:
    old = v.sim.mission
    got = v.exchange(plan()[1])
    assert of_type(got, "MISSION_ACK") == [] and v.sim.mission is old
    assert v.vehicle.counters["mavlink_rejected_mission_protocol"] == 1


def test_clear_all_leaves_home_only_and_auto_loiters_over_home(v: InProcess) -> None:
    got = v.exchange(mav.MAVLink_mission_clear_all_message(1, 1, 0))
    assert of_type(got, "MISSION_ACK")[-1].type == mav.MAV_MISSION_ACCEPTED
    assert len(download(v)) == 1
    v.run(120.0)
    p, home = v.sim.position, v.sim.home
    assert math.hypot(p.north_m - home.north_m, p.east_m - home.east_m) < 200.0
    assert of_type(v.run(1.0), "MISSION_CURRENT")[-1].seq == 0


def test_set_current_by_message_and_by_command(v: InProcess) -> None:
    got = v.exchange(mav.MAVLink_mission_set_current_message(1, 1, 3))
    assert v.sim.current_item == 2
    assert of_type(got, "MISSION_CURRENT")[-1].seq == 3
    got = v.exchange(mav.MAVLink_command_long_message(
        1, 1, mav.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 2, 0, 0, 0, 0, 0, 0))
    assert of_type(got, "COMMAND_ACK")[-1].result == mav.MAV_RESULT_ACCEPTED
    assert v.sim.current_item == 1
    got = v.exchange(mav.MAVLink_command_long_message(
        1, 1, mav.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 9, 0, 0, 0, 0, 0, 0))
    assert of_type(got, "COMMAND_ACK")[-1].result == mav.MAV_RESULT_DENIED
    assert v.sim.current_item == 1


def test_switching_back_to_auto_resumes_the_current_item(v: InProcess) -> None:
    v.exchange(mav.MAVLink_mission_set_current_message(1, 1, 2))
    v.sim.set_mode(FlightMode.LOITER)
    v.run(20.0)
    v.sim.set_mode(FlightMode.AUTO)
    assert v.sim.current_item == 1
    assert of_type(v.run(1.0), "MISSION_CURRENT")[-1].seq == 2


def test_fence_and_rally_types_are_empty_and_uploads_refused(v: InProcess) -> None:
    got = v.exchange(mav.MAVLink_mission_request_list_message(1, 1, 1))
    assert of_type(got, "MISSION_COUNT")[-1].count == 0
    got = v.exchange(mav.MAVLink_mission_count_message(1, 1, 3, 2))
    assert of_type(got, "MISSION_ACK")[-1].type == mav.MAV_MISSION_UNSUPPORTED
    got = v.exchange(mav.MAVLink_mission_request_int_message(1, 1, 0, 1))
    assert of_type(got, "MISSION_ACK")[-1].type == mav.MAV_MISSION_UNSUPPORTED
    assert not of_type(got, "MISSION_ITEM_INT")


def test_mission_messages_come_addressed_to_the_requesting_gcs(v: InProcess) -> None:
    got = v.exchange(mav.MAVLink_mission_request_list_message(1, 1, 0))
    count = of_type(got, "MISSION_COUNT")[-1]
    assert (count.target_system, count.target_component) == (GCS_SYSID, GCS_COMPID)


def test_guided_fly_to_item_moves_the_guided_point_in_guided_only(v: InProcess) -> None:
    fly_to = item_int(0, mav.MAV_CMD_NAV_WAYPOINT, 250.0, -150.0, 80.0)
    fly_to.current = 2
    got = v.exchange(fly_to)
    assert of_type(got, "MISSION_ACK")[-1].type == mav.MAV_MISSION_ERROR
    assert v.sim.mode == FlightMode.AUTO
    v.sim.set_mode(FlightMode.GUIDED)
    got = v.exchange(fly_to)
    assert of_type(got, "MISSION_ACK")[-1].type == mav.MAV_MISSION_ACCEPTED
    g = v.sim.guided_point
    assert g.north_m == pytest.approx(250.0, abs=0.02)
    assert g.east_m == pytest.approx(-150.0, abs=0.02)
    assert g.altitude_m == 80.0
