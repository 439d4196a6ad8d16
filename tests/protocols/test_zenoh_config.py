"""Loopback-only zenoh configuration, bounded waits, authentication, and the key expressions."""

from __future__ import annotations

import json
import socket
import time

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.keys import (
    DEFAULT_ROVER_ID,
    KeyExprError,
    RoverKeys,
    check_rover_id,
    wheel_of_health_key,
)
from protocols.zenoh_config import (
    EMULATOR_PORT,
    LOOPBACK_HOST,
    MONITOR_PORT,
    UserPassword,
    ZenohSetupError,
    endpoint,
    loopback_config,
    loopback_settings,
    no_peer_message,
    open_session,
    read_credentials_file,
    tcp_port_open,
    wait_for_peer,
)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK_HOST, 0))
        return int(s.getsockname()[1])


def config_json(config: zenoh.Config, key: str) -> object:
    return json.loads(config.get_json(key))


LOCAL_PREFIX = f"tcp/{LOOPBACK_HOST}:"
ports = st.integers(min_value=1, max_value=65535)


# --------------------------------------------------------------------------------------------
# The generated configuration


def test_defaults_are_project_ports_not_zenohs() -> None:
    assert {EMULATOR_PORT, MONITOR_PORT} == {7450, 7451}
    assert 7447 not in (EMULATOR_PORT, MONITOR_PORT)
    assert endpoint(EMULATOR_PORT) == "tcp/127.0.0.1:7450"


@settings(max_examples=40, deadline=None)
@given(
    listen=st.none() | ports,
    connect=st.lists(ports, max_size=3),
    with_auth=st.booleans(),
)
def test_config_is_a_loopback_only_peer(
    listen: int | None, connect: list[int], with_auth: bool
) -> None:
    auth = UserPassword("op", "secret") if with_auth else None
    config = loopback_config(listen_port=listen, connect_ports=connect, auth=auth)
    assert config_json(config, "mode") == "peer"
    assert config_json(config, "scouting/multicast/enabled") is False
    assert config_json(config, "scouting/gossip/enabled") is False
    assert config_json(config, "scouting/delay") == 0
    listen_eps = config_json(config, "listen/endpoints")
    connect_eps = config_json(config, "connect/endpoints")
    # An explicit empty list: left unset, a zenoh peer listens on every interface.
    assert listen_eps == ([] if listen is None else [f"{LOCAL_PREFIX}{listen}"])
    assert connect_eps == [f"{LOCAL_PREFIX}{p}" for p in connect]
    usrpwd = config_json(config, "transport/auth/usrpwd")
    assert isinstance(usrpwd, dict)
    if auth is None:
        assert usrpwd["user"] is None and usrpwd["password"] is None
    else:
        assert (usrpwd["user"], usrpwd["password"]) == (auth.user, auth.password)


def test_settings_hold_exactly_the_documented_keys(tmp_path) -> None:  # type: ignore[no-untyped-def]
    base = {"mode", "scouting/multicast/enabled", "scouting/gossip/enabled", "scouting/delay",
            "listen/endpoints", "connect/endpoints"}
    assert set(loopback_settings()) == base
    dictionary = tmp_path / "users.txt"
    dictionary.write_text("op:secret\n")
    full = loopback_settings(7450, [7451], UserPassword("op", "secret"), dictionary)
    assert set(full) == base | {"transport/auth/usrpwd/user", "transport/auth/usrpwd/password",
                                "transport/auth/usrpwd/dictionary_file"}
    config = loopback_config(7450, [7451], UserPassword("op", "secret"), dictionary)
    for key, value in full.items():
        assert config_json(config, key) == value


@pytest.mark.parametrize("port", [0, -1, 65536, True, "7450", 7450.0])
def test_bad_ports_are_refused(port: object) -> None:
    with pytest.raises(ZenohSetupError, match="port must be"):
        loopback_settings(listen_port=port)  # type: ignore[arg-type]
    with pytest.raises(ZenohSetupError, match="port must be"):
        loopback_settings(connect_ports=[port])  # type: ignore[list-item]


def test_missing_dictionary_file_is_said_before_zenoh(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ZenohSetupError, match="does not exist"):
        loopback_config(listen_port=free_port(), usrpwd_dictionary_file=tmp_path / "none.txt")


# --------------------------------------------------------------------------------------------
# Credentials


def test_password_stays_out_of_repr() -> None:
    creds = UserPassword("op", "hunter2")
    assert "hunter2" not in repr(creds)
    assert "op" in repr(creds)


def test_credentials_parse_and_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    assert UserPassword.parse("op:se:cret") == UserPassword("op", "se:cret")
    path = tmp_path / "creds"
    path.write_text("# comment\n\nop:secret\n")
    assert read_credentials_file(path) == UserPassword("op", "secret")
    path.write_text("# nothing\n")
    with pytest.raises(ZenohSetupError, match="no user:password"):
        read_credentials_file(path)
    with pytest.raises(ZenohSetupError, match="cannot read"):
        read_credentials_file(tmp_path / "missing")


@pytest.mark.parametrize("user,password", [("", "x"), ("a:b", "x"), ("op", ""), ("op", "a\nb")])
def test_bad_credentials_are_refused(user: str, password: str) -> None:
    with pytest.raises(ZenohSetupError):
        UserPassword(user, password)
    with pytest.raises(ZenohSetupError):
        UserPassword.parse("no colon here")


# --------------------------------------------------------------------------------------------
# Real sessions on loopback


def test_sessions_link_over_loopback_only() -> None:
    port = free_port()
    with open_session(loopback_config(listen_port=port)) as server, \
            open_session(loopback_config(connect_ports=[port])) as client:
        assert wait_for_peer(client, 2.0)
        assert wait_for_peer(server, 2.0)
        links = client.info.links() + server.info.links()
        assert links
        for link in links:
            assert str(link.src).startswith(LOCAL_PREFIX)
            assert str(link.dst).startswith(LOCAL_PREFIX)
            if link.interfaces:
                assert list(link.interfaces) == ["lo"]


def test_data_flows_between_loopback_peers() -> None:
    port = free_port()
    with open_session(loopback_config(listen_port=port)) as server, \
            open_session(loopback_config(connect_ports=[port])) as client:
        assert wait_for_peer(client, 2.0)
        sub = client.declare_subscriber("test/zc/**")
        deadline = time.monotonic() + 3.0
        got = None
        while got is None and time.monotonic() < deadline:
            server.put("test/zc/x", b"hello")
            got = sub.try_recv()
            time.sleep(0.01)
        assert got is not None and got.payload.to_bytes() == b"hello"


def test_listen_port_in_use_is_one_clear_error() -> None:
    port = free_port()
    with open_session(loopback_config(listen_port=port)):
        with pytest.raises(ZenohSetupError, match="already in use"):
            open_session(loopback_config(listen_port=port), "the second listener")


def test_wait_for_peer_is_bounded_with_nothing_there() -> None:
    port = free_port()
    with open_session(loopback_config(connect_ports=[port])) as client:
        assert wait_for_peer(client, 0.05) is False
        assert wait_for_peer(client, 0.0) is False
    assert tcp_port_open(port) is False
    assert no_peer_message("emulator", port, False, False, "rover1") == (
        f"no emulator answering on tcp/127.0.0.1:{port} (rover rover1)")


def test_right_password_connects_wrong_one_is_diagnosed(tmp_path) -> None:  # type: ignore[no-untyped-def]
    dictionary = tmp_path / "users.txt"
    dictionary.write_text("op:secret\n")
    port = free_port()
    with open_session(loopback_config(listen_port=port, usrpwd_dictionary_file=dictionary)):
        good = UserPassword("op", "secret")
        with open_session(loopback_config(connect_ports=[port], auth=good)) as client:
            assert wait_for_peer(client, 2.0)
        bad = UserPassword("op", "wrong")
        with open_session(loopback_config(connect_ports=[port], auth=bad)) as client:
            # The pitfall: open() succeeded, yet there is no peer.
            assert wait_for_peer(client, 0.3) is False
        assert tcp_port_open(port) is True
        message = no_peer_message("emulator", port, True, tcp_port_open(port), "rover1")
        assert message.startswith("authentication failed or no emulator")


# --------------------------------------------------------------------------------------------
# Key expressions


def test_keys_of_a_rover() -> None:
    keys = RoverKeys()
    assert keys.rover_id == DEFAULT_ROVER_ID == "rover1"
    assert keys.control == "rover/rover1/control"
    assert keys.alert == "rover/rover1/alert"
    assert [keys.wheel_health(w) for w in (1, 4)] == [
        "rover/rover1/wheel/1/health", "rover/rover1/wheel/4/health"]
    assert keys.state == "rover/rover1/state"
    assert keys.alive_emulator == "rover/rover1/alive/emulator"
    assert keys.alive_monitor == "rover/rover1/alive/monitor"


@pytest.mark.parametrize("bad", ["", "a/b", "r*", "r$", "r#", "r?", "@admin", "a b", "a\tb",
                                 "x\x00"])
def test_bad_rover_ids_are_refused(bad: str) -> None:
    with pytest.raises(KeyExprError, match="rover id"):
        check_rover_id(bad)
    with pytest.raises(KeyExprError):
        RoverKeys(bad)


@pytest.mark.parametrize("wheel", [0, 5, True, "1", 1.0])
def test_bad_wheels_are_refused(wheel: object) -> None:
    with pytest.raises(KeyExprError, match="wheel must be 1-4"):
        RoverKeys().wheel_health(wheel)  # type: ignore[arg-type]


@settings(max_examples=200, deadline=None)
@given(rover_id=st.text(min_size=1, max_size=20))
def test_every_accepted_id_makes_valid_zenoh_keys(rover_id: str) -> None:
    try:
        keys = RoverKeys(rover_id)
    except KeyExprError:
        return
    wildcard = zenoh.KeyExpr("rover/*/alive/*")
    for key in (keys.control, keys.alert, keys.state, keys.alive_emulator, keys.alive_monitor):
        zenoh.KeyExpr(key)  # raises on an invalid key expression
    assert wildcard.intersects(zenoh.KeyExpr(keys.alive_emulator))
    assert zenoh.KeyExpr(keys.all_wheel_health).includes(zenoh.KeyExpr(keys.wheel_health(3)))
    assert wheel_of_health_key(keys.wheel_health(3)) == 3
    assert wheel_of_health_key(keys.alert) is None
