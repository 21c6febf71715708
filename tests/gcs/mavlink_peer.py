"""A minimal MAVLink vehicle process for the link tests, on a real socket.

``python tests/gcs/mavlink_peer.py udpout:127.0.0.1:PORT [--sysid N] [--garbage]
[--change-sysid-after S --new-sysid M] [--duration S]`` or ``tcpin:127.0.0.1:PORT
[--drop-after S]``.

It sends HEARTBEAT (ArduPlane AUTO) and ATTITUDE at 10 Hz and answers COMMAND_LONG with
COMMAND_ACK(ACCEPTED). With ``--garbage`` it interleaves random bytes, truncated packets and
packets with a broken CRC into the stream. ``--change-sysid-after`` renumbers the vehicle
(as a SYSID_THISMAV change does); ``--reboot-after`` restarts its time_boot_ms at 0;
``--forged-clock-after S --forged-step-ms M --forged-per-tick K`` adds, for 2 s after S, K
ATTITUDE frames per tick stamped M ms off its clock (a forged or corrupted time, from the
vehicle's own address; the true frames go on between them). With
tcpin, ``--drop-after`` closes each accepted connection after S seconds (the server keeps
listening), like an autopilot's TCP port reset.
Prints ``READY <port>`` once its socket is up.
"""

from __future__ import annotations

import argparse
import random
import select
import socket
import sys
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("url")
    parser.add_argument("--sysid", type=int, default=1)
    parser.add_argument("--garbage", action="store_true")
    parser.add_argument("--change-sysid-after", type=float, default=None)
    parser.add_argument("--new-sysid", type=int, default=7)
    parser.add_argument("--drop-after", type=float, default=None)
    parser.add_argument("--reboot-after", type=float, default=None)
    parser.add_argument("--forged-clock-after", type=float, default=None)
    parser.add_argument("--forged-step-ms", type=int, default=600_000)
    parser.add_argument("--forged-per-tick", type=int, default=1)
    parser.add_argument("--duration", type=float, default=30.0)
    args = parser.parse_args()
    kind, host, port_text = args.url.split(":")
    rng = random.Random(4)
    mav = mavlink2.MAVLink(None, srcSystem=args.sysid, srcComponent=1)
    mav.robust_parsing = True

    server = None
    udp = None
    conn: socket.socket | None = None
    if kind == "tcpin":
        server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind((host, int(port_text)))
        server.listen(1)
        print(f"READY {server.getsockname()[1]}", flush=True)
    else:
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.bind(("127.0.0.1", 0))
        peer = (host, int(port_text))
        print(f"READY {udp.getsockname()[1]}", flush=True)

    def emit(data: bytes) -> None:
        nonlocal conn
        try:
            if udp is not None:
                udp.sendto(data, peer)
            elif conn is not None:
                conn.sendall(data)
        except OSError:
            if conn is not None:
                conn.close()
                conn = None

    def send(msg: mavlink2.MAVLink_message) -> None:
        packet = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        emit(bytes(packet))

    start = time.monotonic()
    connected_at = start
    next_tick = start
    renumbered = False
    boot = start
    rebooted = False
    while time.monotonic() - start < args.duration:
        now = time.monotonic()
        if (args.change_sysid_after is not None and not renumbered
                and now - start > args.change_sysid_after):
            mav.srcSystem = args.new_sysid
            renumbered = True
        if args.reboot_after is not None and not rebooted and now - start > args.reboot_after:
            boot = now
            rebooted = True
        if server is not None and conn is None:
            readable, _, _ = select.select([server], [], [], 0.05)
            if readable:
                conn, _ = server.accept()
                connected_at = time.monotonic()
            continue
        if (conn is not None and args.drop_after is not None
                and now - connected_at > args.drop_after):
            conn.close()
            conn = None
            continue
        if now >= next_tick:
            next_tick += 0.1
            boot_ms = int((now - boot) * 1000)
            send(mav.heartbeat_encode(mavlink2.MAV_TYPE_FIXED_WING,
                                      mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                      mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10,
                                      mavlink2.MAV_STATE_ACTIVE))
            send(mav.attitude_encode(boot_ms, 0.1, 0.02, 1.0, 0.0, 0.0, 0.0))
            if (args.forged_clock_after is not None
                    and 0.0 <= now - start - args.forged_clock_after < 2.0):
                for _ in range(args.forged_per_tick):
                    send(mav.attitude_encode(max(0, boot_ms + args.forged_step_ms),
                                             0.7, 0.0, 0.0, 0.0, 0.0, 0.0))
            if args.garbage:
                emit(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40))))
                packet = bytearray(mav.attitude_encode(boot_ms, 0.0, 0.0, 0.0, 0, 0, 0)
                                   .pack(mav))
                emit(bytes(packet[: len(packet) // 2]))
                packet[-1] ^= 0xFF
                emit(bytes(packet))
        sock = udp if udp is not None else conn
        if sock is None:
            continue
        readable, _, _ = select.select([sock], [], [], max(0.0, next_tick - time.monotonic()))
        if not readable:
            continue
        try:
            data = sock.recv(65536)
        except OSError:
            data = b""
        if not data and udp is None:
            if conn is not None:
                conn.close()
            conn = None
            continue
        for msg in mav.parse_buffer(data) or []:
            if msg.get_type() == "COMMAND_LONG":
                send(mav.command_ack_encode(msg.command, mavlink2.MAV_RESULT_ACCEPTED))
    return 0


if __name__ == "__main__":
    sys.exit(main())
