"""The python-can adapter: options, loopback safety, udp_multicast, garbage, virtual, vcan."""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import can
import pytest

from protocols.bus import (
    DEFAULT_CHANNEL,
    RECEIVE_BUFFER_BYTES,
    BusConfig,
    BusConfigError,
    ReceiveStats,
    add_bus_arguments,
    check_loopback,
    foreign_datagrams,
    frame_message,
    is_interface_local_group,
    open_bus,
    parse_bus_kwargs,
    receive_buffer_size,
    recv_safe,
)
from protocols.checker import FrameChecker, Verdict
from protocols.telemetry import encode_motor_telemetry


def _free_udp6_port() -> int:
    """A UDP port nothing on this machine is bound to now (the kernel's choice)."""
    with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
        s.bind(("::1", 0))
        return int(s.getsockname()[1])


# A port of its own per test process, on the default group, so parallel runs do not mix (a
# fixed or pid-derived number could be some other program's port).
PORT = _free_udp6_port()
#: how long the capture test reads packets after the last frame was sent (s)
CAPTURE_WINDOW_S = 1.0
RECV_TIMEOUT_S = 2.0


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return parser.parse_args(argv)


def local_config(**overrides: object) -> BusConfig:
    return BusConfig(bus_kwargs=(("port", PORT),), **overrides)  # type: ignore[arg-type]


def recv_until(bus: can.BusABC, arbitration_id: int, data: bytes) -> can.Message:
    """The first frame equal to (arbitration_id, data); others on the group are skipped."""
    for _ in range(1000):
        message = recv_safe(bus, RECV_TIMEOUT_S)
        assert message is not None, "no frame arrived"
        if message.arbitration_id == arbitration_id and bytes(message.data) == data:
            return message
    raise AssertionError("frame not seen")


# ---------------------------------------------------------------------------- options


def test_defaults_are_the_loopback_multicast_group() -> None:
    args = parse([])
    assert args.interface == "udp_multicast" and args.channel is None
    kwargs = BusConfig.from_args(args).can_kwargs()
    assert kwargs["interface"] == "udp_multicast"
    assert kwargs["channel"] == DEFAULT_CHANNEL == "ff11::726f:7665:7268:696c"
    assert kwargs["hop_limit"] == 0
    assert "bitrate" not in kwargs


def test_python_can_style_options() -> None:
    args = parse(
        [
            "-i",
            "virtual",
            "-c",
            "bench",
            "-b",
            "500000",
            "--bus-kwargs",
            "a=1",
            "b=2.5",
            "--bus-kwargs",
            "c=true",
            "long-name=text",
            "a=7",
        ]
    )
    config = BusConfig.from_args(args)
    assert config.interface == "virtual" and config.channel == "bench"
    kwargs = config.can_kwargs()
    assert kwargs["bitrate"] == 500000
    assert (kwargs["a"], kwargs["b"], kwargs["c"], kwargs["long_name"]) == (7, 2.5, True, "text")
    assert "hop_limit" not in kwargs
    assert parse_bus_kwargs(["port=43114", "fd=False"]) == {"port": 43114, "fd": False}
    with pytest.raises(BusConfigError):
        parse_bus_kwargs(["no-equals-sign"])


def test_interface_local_groups() -> None:
    assert is_interface_local_group(DEFAULT_CHANNEL)
    assert is_interface_local_group("ff01::1")
    for address in (
        "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173",
        "ff02::1",
        "239.74.163.2",
        "::1",
        "localhost",
        "fe80::1",
        "",
    ):
        assert not is_interface_local_group(address), address


@pytest.mark.parametrize(
    "argv",
    [
        ["--bus-kwargs", "hop_limit=1"],
        ["--bus-kwargs", "hop_limit=true"],
        ["-c", "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"],
        ["-c", "239.74.163.2"],
        ["-c", "ff02::1"],
        ["-i", "socketcand", "-c", "can0"],
        ["-i", "slcan", "-c", "socket://192.0.2.1:3333"],
    ],
)
def test_settings_that_leave_the_machine_are_refused(argv: list[str]) -> None:
    with pytest.raises(BusConfigError):
        BusConfig.from_args(parse(argv)).can_kwargs()
    with pytest.raises(BusConfigError):
        open_bus(parse(argv))
    # Only an explicit flag lifts the check (nothing is opened here).
    assert BusConfig.from_args(parse([*argv, "--allow-network"])).can_kwargs()


def test_check_loopback_accepts_local_buses() -> None:
    check_loopback({"interface": "udp_multicast", "channel": DEFAULT_CHANNEL, "hop_limit": 0})
    check_loopback({"interface": "virtual", "channel": "x"})
    check_loopback({"interface": "socketcan", "channel": "vcan0"})


# ---------------------------------------------------------------------------- udp_multicast


def test_two_buses_on_the_default_group_exchange_frames() -> None:
    data = encode_motor_telemetry(1, 0.5, 12.0, 7.0, 3)
    with open_bus(local_config()) as sender, open_bus(local_config()) as receiver:
        sender.send(frame_message(0x201, data))
        got = recv_until(receiver, 0x201, data)
        assert got.timestamp > 0 and not got.is_extended_id
        # A sender hears its own frames back (multicast loopback).
        assert recv_until(sender, 0x201, data).arbitration_id == 0x201
        assert FrameChecker().check_message(got).verdict is Verdict.INITIAL


def test_receive_buffer_is_enlarged() -> None:
    with open_bus(local_config()) as bus:
        got = receive_buffer_size(bus)
    rmem_max = (
        int(Path("/proc/sys/net/core/rmem_max").read_text()) if sys.platform == "linux" else 0
    )
    if got < RECEIVE_BUFFER_BYTES and os.geteuid() != 0 and rmem_max < RECEIVE_BUFFER_BYTES:
        pytest.skip(f"net.core.rmem_max is {rmem_max} and not root")
    assert got >= RECEIVE_BUFFER_BYTES
    with open_bus(local_config(), receive_buffer_bytes=0) as plain:
        assert receive_buffer_size(plain) < got


def test_udp_multicast_cannot_drop_own_frames() -> None:
    with pytest.raises(BusConfigError):
        open_bus(local_config(), receive_own_messages=False)
    with open_bus(local_config(), receive_own_messages=True) as bus:
        assert bus.channel_info


def test_frames_cross_processes() -> None:
    data = encode_motor_telemetry(2, 0.1, 1.0, 2.0, 0)
    script = textwrap.dedent(
        f"""
        from protocols.bus import BusConfig, frame_message, open_bus
        with open_bus(BusConfig(bus_kwargs=(("port", {PORT}),))) as bus:
            for _ in range(3):
                bus.send(frame_message(0x202, bytes.fromhex("{data.hex()}")))
        """
    )
    with open_bus(local_config()) as receiver:
        child = subprocess.run([sys.executable, "-c", script], timeout=30, check=True)
        assert child.returncode == 0
        got = recv_until(receiver, 0x202, data)
    assert got.dlc == 8


def test_a_garbage_datagram_does_not_kill_recv_safe() -> None:
    data = encode_motor_telemetry(3, 0.2, 3.0, 4.0, 1)
    with open_bus(local_config()) as bus, socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as raw:
        raw.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, 0)
        # First show that python-can's own recv() raises on it ...
        raw.sendto(b"\xc1 not msgpack", (DEFAULT_CHANNEL, PORT))
        with pytest.raises(can.CanOperationError):
            for _ in range(100):  # skip frames of anyone else on the group
                bus.recv(RECV_TIMEOUT_S)
        # ... then that recv_safe counts it and goes on.
        stats = ReceiveStats()
        raw.sendto(b"\x93\x01\x02\x03", (DEFAULT_CHANNEL, PORT))  # msgpack, but not a frame
        raw.sendto(bytes(range(0xC1, 0xE9)), (DEFAULT_CHANNEL, PORT))  # 40 fixed bytes
        bus.send(frame_message(0x203, data))
        for _ in range(100):
            message = recv_safe(bus, RECV_TIMEOUT_S, stats)
            assert message is not None
            if message.arbitration_id == 0x203 and bytes(message.data) == data:
                break
        assert stats.malformed >= 1 and stats.frames >= 1


def _packed(arbitration_id: int, data: bytes) -> bytes:
    """A datagram exactly as python-can's udp_multicast sends a frame."""
    from can.interfaces.udp_multicast.utils import pack_message

    return pack_message(can.Message(arbitration_id=arbitration_id, data=data,
                                    is_extended_id=False))


@pytest.mark.parametrize("family,address", [(socket.AF_INET6, "::1"),
                                            (socket.AF_INET, "127.0.0.1")])
def test_a_unicast_datagram_to_the_bus_port_is_no_frame(family: int, address: str) -> None:
    forged = encode_motor_telemetry(4, 30.0, 0.0, 0.0, 9)
    genuine = encode_motor_telemetry(4, 0.4, 12.0, 7.0, 9)
    with open_bus(local_config()) as bus, socket.socket(family, socket.SOCK_DGRAM) as raw:
        raw.sendto(_packed(0x204, forged), (address, PORT))
        raw.sendto(_packed(0x204, forged), (address, PORT))
        bus.send(frame_message(0x204, genuine))
        seen = []
        for _ in range(100):
            message = recv_safe(bus, RECV_TIMEOUT_S)
            assert message is not None
            seen.append(bytes(message.data))
            if seen[-1] == genuine:
                break
        assert forged not in seen and seen[-1] == genuine
        assert foreign_datagrams(bus) == 2


def test_without_the_filter_python_can_takes_a_unicast_datagram() -> None:
    # The hole the filter closes, shown on python-can's own bus.
    forged = encode_motor_telemetry(4, 30.0, 0.0, 0.0, 9)
    with can.Bus(interface="udp_multicast", channel=DEFAULT_CHANNEL, port=PORT,
                 hop_limit=0) as bus, socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as raw:
        raw.sendto(_packed(0x204, forged), ("::1", PORT))
        for _ in range(100):
            message = bus.recv(RECV_TIMEOUT_S)
            assert message is not None
            if bytes(message.data) == forged:
                break
        else:
            raise AssertionError("the unicast datagram was not received")


# ---------------------------------------------------------------------------- recv_safe logic


class ScriptedBus:
    """A fake bus whose recv() replays a script of messages and exceptions."""

    def __init__(self, script: list[object]) -> None:
        self.script = list(script)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if not self.script:
            return None
        item = self.script.pop(0)
        if isinstance(item, BaseException):
            raise item
        assert item is None or isinstance(item, can.Message)
        return item


def operation_error(cause: BaseException) -> can.CanOperationError:
    error = can.CanOperationError("could not unpack received message")
    error.__cause__ = cause
    return error


def test_recv_safe_skips_content_errors_and_raises_socket_errors() -> None:
    good = frame_message(0x201, bytes(8))
    stats = ReceiveStats()
    bus = ScriptedBus([operation_error(ValueError("x")), operation_error(TypeError("y")), good])
    assert recv_safe(bus, 1.0, stats) is good  # type: ignore[arg-type]
    assert (stats.malformed, stats.frames) == (2, 1)
    assert "y" in stats.last_error
    assert recv_safe(ScriptedBus([]), 0.0) is None  # type: ignore[arg-type]
    broken = ScriptedBus([operation_error(OSError("interface down"))])
    with pytest.raises(can.CanOperationError):
        recv_safe(broken, 1.0, stats)  # type: ignore[arg-type]
    # Garbage after the deadline: polled, counted, and the call still ends.
    flood = ScriptedBus([operation_error(ValueError("z"))] * 5000)
    assert recv_safe(flood, 0.0, stats) is None  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- virtual, vcan


def test_virtual_interface() -> None:
    config = BusConfig(interface="virtual", channel=f"rover-hil-test-{os.getpid()}")
    data = encode_motor_telemetry(4, 1.0, 2.0, 3.0, 5)
    with open_bus(config, receive_own_messages=True) as a, open_bus(config) as b:
        a.send(frame_message(0x204, data))
        got = recv_safe(b, RECV_TIMEOUT_S)
        own = recv_safe(a, RECV_TIMEOUT_S)
    assert got is not None and bytes(got.data) == data and got.arbitration_id == 0x204
    assert own is not None and bytes(own.data) == data


def test_frame_message_is_checked() -> None:
    message = frame_message(0x201, bytes(8), timestamp_s=1.5)
    assert (message.arbitration_id, message.dlc, message.timestamp) == (0x201, 8, 1.5)
    with pytest.raises(ValueError):
        frame_message(0x800, bytes(8))
    with pytest.raises(ValueError):
        frame_message(0x201, bytes(9))


@pytest.mark.skipif(not Path("/sys/class/net/vcan0").exists(), reason="no vcan0 on this machine")
def test_socketcan_vcan0() -> None:
    data = encode_motor_telemetry(1, 0.5, 1.0, 7.0, 2)
    config = BusConfig(interface="socketcan", channel="vcan0")
    with open_bus(config) as a, open_bus(config) as b:
        a.send(frame_message(0x201, data))
        got = recv_until(b, 0x201, data)
    assert got.channel == "vcan0"


@pytest.mark.skipif(
    not sys.platform.startswith("linux") or os.geteuid() != 0, reason="packet capture needs root"
)
def test_default_bus_frames_appear_on_no_network_device() -> None:
    marker = b"rhil\x5a\xa5\x01"  # fixed, unlikely in anyone else's packet
    control = b"rover-hil control probe"
    eth_p_all = 0x0003
    with socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(eth_p_all)) as capture:
        capture.settimeout(0.2)
        # Control: a datagram to the loopback address shows up on lo, so capturing works.
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as probe:
            probe.sendto(control, ("::1", PORT + 1))
        with open_bus(local_config()) as bus:
            for _ in range(5):
                bus.send(frame_message(0x201, marker + b"\x00"))
            recv_until(bus, 0x201, marker + b"\x00")
        # Everything sent is queued in the capture socket by now; read it within a deadline
        # (the machine's own traffic could otherwise keep a read-until-quiet loop going).
        seen: list[tuple[str, bytes]] = []
        deadline = time.monotonic() + CAPTURE_WINDOW_S
        while time.monotonic() < deadline:
            try:
                packet, address = capture.recvfrom(65535)
            except TimeoutError:
                continue
            seen.append((address[0], packet))
    assert any(control in packet for _, packet in seen), "capture saw nothing"
    leaked = [device for device, packet in seen if marker in packet and device != "lo"]
    assert leaked == []
