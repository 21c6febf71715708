"""MAVLink 2 signing: the strict verifier (wireformat.signing), the key tools (gcs.signing)
and the codec with a key."""

from __future__ import annotations

import hashlib
import itertools
import math
import os
import stat
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.codec import CodecConfig, MavlinkCodec, SigningConfig
from gcs.signing import (
    ENV_SIGNING_KEY,
    apply_signing,
    codec_signing,
    key_from_environment,
    key_from_passphrase,
    load_key_file,
    main,
    setup_signing_message,
    write_key_file,
)
from sitl.modes import FlightMode
from tests.sitl.mavlink_harness import make_in_process
from vision.frames import quaternion_from_euler
from wireformat.signing import (
    ARDUPILOT_UNSIGNED_ALLOWED,
    MAX_STREAMS,
    REPLAY_WINDOW_TICKS,
    SIGNING_EPOCH_UNIX_S,
    accept_message_ids,
    install_signing,
    is_disable_key,
    signing_timestamp,
)

KEY = hashlib.sha256(b"test key").digest()
OTHER_KEY = hashlib.sha256(b"someone else").digest()
NOW_UNIX_S = 1_765_000_000.0


class Clock:
    def __init__(self, t: float = NOW_UNIX_S) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _mav(system_id: int = 255, component_id: int = 190) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


def _attitude_target(sender: mavlink2.MAVLink, time_boot_ms: int = 1) -> bytes:
    msg = mavlink2.MAVLink_set_attitude_target_message(time_boot_ms, 1, 1, 71,
                                                       [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)
    return bytes(msg.pack(sender))


def _accepted(receiver: mavlink2.MAVLink, packet: bytes) -> list[str]:
    msgs = receiver.parse_buffer(packet) or []
    return [m.get_type() for m in msgs if m.get_type() != "BAD_DATA"]


def test_signed_packets_verify_and_unsigned_ones_are_refused_and_counted() -> None:
    sender, receiver, intruder = _mav(), _mav(1, 1), _mav(66, 190)
    install_signing(sender, KEY, 2, wall_clock=Clock())
    counters = install_signing(receiver, KEY, 0, wall_clock=Clock())
    assert _accepted(receiver, _attitude_target(sender)) == ["SET_ATTITUDE_TARGET"]
    assert _accepted(receiver, _attitude_target(intruder)) == []
    assert counters.accepted_signed == 1 and counters.refused_unsigned == 1
    assert counters.refused == 1


def test_wrong_key_and_tampered_signature_are_refused_as_bad_signature() -> None:
    good, forger, receiver = _mav(), _mav(), _mav(1, 1)
    install_signing(good, KEY, 0, wall_clock=Clock())
    install_signing(forger, OTHER_KEY, 0, wall_clock=Clock())
    counters = install_signing(receiver, KEY, 0, wall_clock=Clock())
    assert _accepted(receiver, _attitude_target(forger)) == []
    packet = bytearray(_attitude_target(good))
    packet[-1] ^= 0x01
    assert _accepted(receiver, bytes(packet)) == []
    assert counters.refused_bad_signature == 2 and counters.refused_unsigned == 0


def test_a_replayed_signed_packet_is_refused() -> None:
    sender, receiver = _mav(), _mav(1, 1)
    install_signing(sender, KEY, 0, wall_clock=Clock())
    counters = install_signing(receiver, KEY, 0, wall_clock=Clock())
    first = _attitude_target(sender)
    second = _attitude_target(sender)
    assert _accepted(receiver, first) == ["SET_ATTITUDE_TARGET"]
    assert _accepted(receiver, second) == ["SET_ATTITUDE_TARGET"]
    assert _accepted(receiver, first) == []
    assert _accepted(receiver, second) == []
    assert counters.refused_replay == 2 and counters.accepted_signed == 2


def test_a_forged_packet_cannot_poison_the_stream_of_the_real_sender() -> None:
    """pymavlink stores a stream's timestamp before checking the signature; ours checks the
    signature first, so a far-future forgery leaves the genuine stream working."""
    sender, receiver = _mav(), _mav(1, 1)
    install_signing(sender, KEY, 0, wall_clock=Clock())
    counters = install_signing(receiver, KEY, 0, wall_clock=Clock())
    forger = _mav()
    install_signing(forger, OTHER_KEY, 0, wall_clock=Clock(NOW_UNIX_S + 10 * 365 * 86400))
    assert _accepted(receiver, _attitude_target(sender)) == ["SET_ATTITUDE_TARGET"]
    for _ in range(5):
        assert _accepted(receiver, _attitude_target(forger)) == []
    assert _accepted(receiver, _attitude_target(sender)) == ["SET_ATTITUDE_TARGET"]
    assert counters.refused_bad_signature == 5 and counters.refused_replay == 0


def test_new_stream_more_than_a_minute_old_is_refused_within_the_window_accepted() -> None:
    receiver_clock = Clock()
    receiver = _mav(1, 1)
    counters = install_signing(receiver, KEY, 0, wall_clock=receiver_clock)
    stale, recent = _mav(255, 190), _mav(255, 191)
    install_signing(stale, KEY, 0, wall_clock=Clock(NOW_UNIX_S - 61.0))
    install_signing(recent, KEY, 0, wall_clock=Clock(NOW_UNIX_S - 59.0))
    assert _accepted(receiver, _attitude_target(stale)) == []
    assert _accepted(receiver, _attitude_target(recent)) == ["SET_ATTITUDE_TARGET"]
    assert counters.refused_stale_stream == 1
    # The window follows the receiver's wall clock even while the link is quiet.
    receiver_clock.t += 120.0
    late = _mav(255, 192)
    install_signing(late, KEY, 0, wall_clock=Clock(NOW_UNIX_S + 30.0))
    assert _accepted(receiver, _attitude_target(late)) == []
    assert counters.refused_stale_stream == 2
    assert REPLAY_WINDOW_TICKS == 60 * 100_000


def test_outgoing_timestamps_increase_and_track_the_wall_clock_even_backwards() -> None:
    clock = Clock()
    sender = _mav()
    install_signing(sender, KEY, 7, wall_clock=clock)

    def stamp(packet: bytes) -> tuple[int, int]:
        return packet[-13], int.from_bytes(packet[-12:-6], "little")

    stamps = []
    for step in (0.0, 0.0, 5.0, -30.0, 0.0):
        clock.t += step
        link_id, value = stamp(_attitude_target(sender))
        assert link_id == 7
        stamps.append(value)
    assert all(b > a for a, b in itertools.pairwise(stamps))
    assert stamps[0] == signing_timestamp(NOW_UNIX_S)
    assert stamps[2] >= signing_timestamp(NOW_UNIX_S + 5.0)
    assert signing_timestamp(SIGNING_EPOCH_UNIX_S + 1.0) == 100_000


def test_stream_table_is_bounded() -> None:
    receiver = _mav(1, 1)
    counters = install_signing(receiver, KEY, 0, wall_clock=Clock())
    for comp in range(MAX_STREAMS + 3):
        sender = _mav(200, comp)
        install_signing(sender, KEY, 0, wall_clock=Clock())
        receiver.parse_buffer(_attitude_target(sender))
    assert len(receiver.signing.stream_timestamps) == MAX_STREAMS
    assert counters.refused_stream_table_full == 3


def test_ardupilot_policy_lets_only_radio_status_through_unsigned() -> None:
    receiver, radio = _mav(1, 1), _mav(51, 68)
    counters = install_signing(receiver, KEY, 0, wall_clock=Clock(),
                               accept_unsigned=accept_message_ids(ARDUPILOT_UNSIGNED_ALLOWED))
    status = mavlink2.MAVLink_radio_status_message(200, 190, 80, 20, 15, 0, 0)
    assert _accepted(receiver, bytes(status.pack(radio))) == ["RADIO_STATUS"]
    assert _accepted(receiver, _attitude_target(radio)) == []
    assert counters.accepted_unsigned == 1 and counters.refused_unsigned == 1


@settings(max_examples=100, deadline=None)
@given(index=st.integers(min_value=1), flip=st.integers(min_value=1, max_value=255))
def test_no_single_byte_corruption_of_a_signed_packet_is_accepted(index: int, flip: int) -> None:
    sender, receiver = _mav(), _mav(1, 1)
    install_signing(sender, KEY, 0, wall_clock=Clock())
    install_signing(receiver, KEY, 0, wall_clock=Clock())
    packet = bytearray(_attitude_target(sender))
    position = 1 + index % (len(packet) - 1)  # byte 0 is the start marker
    packet[position] ^= flip
    accepted = receiver.parse_buffer(bytes(packet)) or []
    assert [m for m in accepted if m.get_type() == "SET_ATTITUDE_TARGET"] == []


def test_codec_with_a_key_signs_everything_and_counts_refusals() -> None:
    vehicle = MavlinkCodec(CodecConfig(system_id=1, component_id=1,
                                       signing=codec_signing(KEY, link_id=1)))
    gcs = MavlinkCodec(CodecConfig(signing=codec_signing(KEY)))
    heartbeat = vehicle.mav.heartbeat_encode(1, 3, 0, 0, 4)
    packet = vehicle.encode(heartbeat)
    assert packet[2] & mavlink2.MAVLINK_IFLAG_SIGNED
    assert [m.get_type() for m in gcs.decode(packet)] == ["HEARTBEAT"]
    assert gcs.decode(packet) == []  # the same packet again: a replay
    unsigned = MavlinkCodec(CodecConfig(system_id=1, component_id=1))
    assert gcs.decode(unsigned.encode(unsigned.mav.heartbeat_encode(1, 3, 0, 0, 4))) == []
    counters = gcs.signing_counters
    assert counters is not None
    assert counters.refused_replay == 1 and counters.refused_unsigned == 1
    assert gcs.stats.bad_packets == 2
    assert KEY.hex() not in repr(gcs.config) and repr(KEY) not in repr(gcs.config)
    assert "key=set" in repr(gcs.mav.signing)


def test_apply_signing_with_accept_unsigned_still_refuses_bad_signatures() -> None:
    receiver, forger, plain = _mav(1, 1), _mav(), _mav()
    counters = apply_signing(receiver, SigningConfig(KEY, accept_unsigned=True), Clock())
    install_signing(forger, OTHER_KEY, 0, wall_clock=Clock())
    assert _accepted(receiver, _attitude_target(plain)) == ["SET_ATTITUDE_TARGET"]
    assert _accepted(receiver, _attitude_target(forger)) == []
    assert counters.accepted_unsigned == 1 and counters.refused_bad_signature == 1


def test_key_files_hex_raw_and_bad_never_echo_the_key(tmp_path: Path) -> None:
    hex_file = tmp_path / "hex.key"
    hex_file.write_text(KEY.hex().upper() + "\n")
    assert load_key_file(hex_file) == KEY
    raw_file = tmp_path / "raw.key"
    raw_file.write_bytes(KEY)
    assert load_key_file(raw_file) == KEY
    for content in (KEY.hex()[:-2], "zz" * 32, "x" * 5000):
        bad = tmp_path / "bad.key"
        bad.write_text(content)
        with pytest.raises(ValueError, match="signing key") as info:
            load_key_file(bad)
        assert content[:16] not in str(info.value)
    with pytest.raises(OSError):
        load_key_file(tmp_path / "missing.key")


def test_passphrase_environment_and_key_file_writing(tmp_path: Path) -> None:
    assert key_from_passphrase("correct horse") == hashlib.sha256(b"correct horse").digest()
    with pytest.raises(ValueError, match="empty"):
        key_from_passphrase("")
    assert key_from_environment({ENV_SIGNING_KEY: KEY.hex()}) == KEY
    assert key_from_environment({}) is None
    with pytest.raises(ValueError, match=ENV_SIGNING_KEY) as info:
        key_from_environment({ENV_SIGNING_KEY: "abc"})
    assert "abc" not in str(info.value)
    path = tmp_path / "new.key"
    assert main(["keygen", str(path)]) == 0
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert len(load_key_file(path)) == 32
    assert main(["keygen", str(path)]) == 2
    with pytest.raises(FileExistsError):
        write_key_file(path, KEY)


def test_setup_signing_message_carries_key_and_initial_timestamp() -> None:
    gcs = _mav()
    msg = setup_signing_message(gcs, 1, 1, KEY, unix_s=NOW_UNIX_S)
    decoded = _mav(1, 1).parse_buffer(bytes(msg.pack(gcs)))[0]
    assert decoded.get_type() == "SETUP_SIGNING"
    assert bytes(decoded.secret_key) == KEY
    assert decoded.initial_timestamp == signing_timestamp(NOW_UNIX_S)
    assert not is_disable_key(bytes(decoded.secret_key), decoded.initial_timestamp)
    assert is_disable_key(bytes(32), 0)
    with pytest.raises(ValueError, match="disable"):
        setup_signing_message(gcs, 1, 1, bytes(32))


# ------------------------------------------- both sides: the daemon's codec and the signed SITL
class SignedLink:
    """The signed in-process SITL, the daemon's signed codec, and an unsigned intruder that
    writes into the same connection."""

    def __init__(self) -> None:
        self.v = make_in_process(signing_key=KEY)
        self.gcs = MavlinkCodec(CodecConfig(signing=codec_signing(KEY)))
        self.intruder = MavlinkCodec(CodecConfig())  # the same ids as the GCS, no key
        self.received: list[Any] = []

    def send(self, codec: MavlinkCodec, msg: Any) -> bytes:
        packet = codec.encode(msg)
        self.v.conn.inject(packet)
        return packet

    def run(self, seconds: float) -> list[Any]:
        self.v.sim.run_until(self.v.sim.time_s + seconds)
        got: list[Any] = []
        for data in self.v.conn.take():
            got.extend(self.gcs.decode(data))
        self.received.extend(got)
        return got


def _set_mode(codec: MavlinkCodec, mode: FlightMode) -> Any:
    return codec.mav.command_long_encode(1, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0, 1, int(mode),
                                         0, 0, 0, 0, 0)


def _roll_target(codec: MavlinkCodec, roll_rad: float) -> Any:
    q = [float(x) for x in quaternion_from_euler(roll_rad, 0.0, 0.0)]
    return codec.mav.set_attitude_target_encode(0, 1, 1, 71, q, 0, 0, 0, 0)


def _acks(messages: list[Any]) -> list[int]:
    return [m.command for m in messages if m.get_type() == "COMMAND_ACK"]


def test_signed_sitl_ignores_unsigned_intruder_and_refuses_replays_on_the_same_link() -> None:
    link = SignedLink()
    vehicle = link.v.vehicle
    first = link.run(1.0)
    assert {m.get_type() for m in first} >= {"HEARTBEAT", "ATTITUDE"}
    assert all(m.get_signed() for m in first)
    start_mode = link.v.sim.mode
    assert start_mode != FlightMode.RTL

    link.send(link.intruder, _set_mode(link.intruder, FlightMode.RTL))
    link.send(link.intruder, _roll_target(link.intruder, -0.5))
    got = link.run(0.5)
    assert link.v.sim.mode == start_mode and _acks(got) == []
    assert vehicle.signing_counters.refused_unsigned == 2

    guided = link.send(link.gcs, _set_mode(link.gcs, FlightMode.GUIDED))
    assert _acks(link.run(0.2)) == [mavlink2.MAV_CMD_DO_SET_MODE]
    assert link.v.sim.mode == FlightMode.GUIDED
    for _ in range(8):  # the operator banks right, the intruder keeps trying left
        link.send(link.gcs, _roll_target(link.gcs, math.radians(20)))
        link.send(link.intruder, _roll_target(link.intruder, math.radians(-40)))
        link.run(0.5)
    assert math.degrees(float(link.v.sim.state.roll_rad[0])) == pytest.approx(20.0, abs=3.0)

    link.send(link.gcs, _set_mode(link.gcs, FlightMode.LOITER))
    link.run(0.2)
    assert FlightMode(link.v.sim.mode) == FlightMode.LOITER
    link.v.conn.inject(guided)  # the recorded, genuinely signed GUIDED command again
    assert _acks(link.run(0.3)) == []
    assert FlightMode(link.v.sim.mode) == FlightMode.LOITER
    assert vehicle.signing_counters.refused_replay == 1
    assert vehicle.signing_counters.refused_unsigned == 2 + 8
    assert link.gcs.signing_counters is not None
    assert link.gcs.signing_counters.refused == 0
    report = vehicle.signing_report()
    assert report["signing_refused_replay"] == 1 and report["signing_accepted_signed"] == 1 + 8 + 1


def test_signed_sitl_accepts_unsigned_radio_status_and_signs_prepacked_video() -> None:
    link = SignedLink()
    radio = MavlinkCodec(CodecConfig(system_id=51, component_id=68))
    link.send(radio, radio.mav.radio_status_encode(200, 190, 80, 20, 15, 0, 0))
    link.run(0.1)
    assert link.v.vehicle.signing_counters.accepted_unsigned == 1
    camera = mavlink2.MAVLink(None, srcSystem=1, srcComponent=100)
    packet = bytes(mavlink2.MAVLink_encapsulated_data_message(0, bytes(range(253))).pack(camera))
    link.v.vehicle.send_packed([packet])
    got = [m for m in link.run(0.1) if m.get_type() == "ENCAPSULATED_DATA"]
    assert len(got) == 1 and got[0].get_signed()
    assert bytes(got[0].data) == bytes(range(253))


def test_setup_signing_provisions_an_unsigned_sitl_and_then_only_signed_traffic_counts() -> None:
    v = make_in_process()
    gcs_plain = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    v.send(setup_signing_message(gcs_plain, 1, 1, KEY))
    v.run(0.1)
    assert v.vehicle.signing_key == KEY
    signed = MavlinkCodec(CodecConfig(signing=codec_signing(KEY)))
    v.conn.take()
    v.send(command_long_mode(FlightMode.LOITER))  # unsigned: ignored now
    v.run(0.2)
    assert FlightMode(v.sim.mode) != FlightMode.LOITER
    v.conn.inject(signed.encode(_set_mode(signed, FlightMode.LOITER)))
    v.run(0.2)
    assert v.sim.mode == FlightMode.LOITER
    # The all-zero key, signed with the current one, switches signing off again.
    off = signed.mav.setup_signing_encode(1, 1, [0] * 32, 0)
    v.conn.inject(signed.encode(off))
    v.run(0.1)
    assert v.vehicle.signing_key is None
    v.send(command_long_mode(FlightMode.RTL))
    v.run(0.2)
    assert v.sim.mode == FlightMode.RTL


def command_long_mode(mode: FlightMode) -> Any:
    return mavlink2.MAVLink_command_long_message(1, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0, 1,
                                                 int(mode), 0, 0, 0, 0, 0)


def test_sitl_cli_refuses_a_bad_signing_key_file_as_bad_input(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sitl.cli import main as sitl_main
    from sitl.cli import parse_run_options

    bad = tmp_path / "bad.key"
    bad.write_text("deadbeef" * 3)
    scenario = Path(__file__).resolve().parents[2] / "examples" / "square.toml"
    for path in (bad, tmp_path / "missing.key"):
        status = sitl_main(["run", "--scenario", str(scenario), "--signing-key-file", str(path)])
        err = capsys.readouterr().err
        assert status == 2 and "--signing-key-file" in err and str(path) in err
        assert "deadbeef" not in err
    good = tmp_path / "good.key"
    write_key_file(good, KEY)
    options = parse_run_options(["run", "--scenario", str(scenario),
                                 "--signing-key-file", str(good)])
    assert options.signing_key_file == good
