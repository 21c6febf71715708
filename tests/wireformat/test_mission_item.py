"""The one mission item form both ends use (wireformat.mission_item)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.link import MissionItemInt as GcsItem
from sitl.mavlink_mission import WireItem
from wireformat.mission_item import MissionItemError, MissionItemInt


def test_the_ground_station_and_the_vehicle_share_one_definition() -> None:
    assert WireItem is MissionItemInt and GcsItem is MissionItemInt


def test_an_item_survives_the_wire_nan_included() -> None:
    item = MissionItemInt(mav.MAV_CMD_NAV_LOITER_UNLIM, param3=math.nan, x=-353632610,
                          y=1491652300, z=80.0)
    codec = mav.MAVLink(None, srcSystem=255)
    for legacy in (False, True):
        msg = item.to_message(3, 1, 1, legacy=legacy)
        back = MissionItemInt.from_message(codec.decode(bytearray(msg.pack(codec))))
        assert math.isnan(back.param3)  # the vehicle sees it, to refuse it
        assert (back.command, back.z) == (item.command, item.z)
        # MISSION_ITEM carries degrees as float32: about 1 m here, degE7 exact otherwise.
        tolerance = 200 if legacy else 0
        assert abs(back.x - item.x) <= tolerance and abs(back.y - item.y) <= tolerance


def test_a_legacy_item_with_a_nan_latitude_cannot_become_degE7() -> None:
    msg = MissionItemInt(16, x=0, y=0, z=50.0).to_message(1, 1, 1, legacy=True)
    msg.x = math.nan
    with pytest.raises(MissionItemError) as info:
        MissionItemInt.from_message(msg)
    assert info.value.result == mav.MAV_MISSION_INVALID_PARAM5_X
