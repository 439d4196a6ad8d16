"""Fleet session settings: local endpoints only, scouting off, modes, credentials, TLS."""

from __future__ import annotations

import pytest

from protocols.fleet_net import FleetNet, TlsFiles, check_endpoint, fleet_settings
from protocols.zenoh_config import UserPassword, ZenohSetupError


@pytest.mark.parametrize("text,expected", [
    ("7452", "tcp/127.0.0.1:7452"), ("tcp/127.0.0.1:1", "tcp/127.0.0.1:1"),
    ("tcp/198.18.0.2:7452", "tcp/198.18.0.2:7452"), ("tls/198.19.255.1:9", "tls/198.19.255.1:9"),
    ("tcp/[::1]:7000", "tcp/[::1]:7000")])
def test_local_endpoints_are_accepted(text: str, expected: str) -> None:
    assert check_endpoint(text) == expected


@pytest.mark.parametrize("text", ["tcp/0.0.0.0:7452", "tcp/10.0.0.1:7447", "tcp/198.20.0.1:1",
                                  "udp/127.0.0.1:1", "tcp/localhost:1", "tcp/127.0.0.1:0",
                                  "tcp/127.0.0.1", "127.0.0.1:7447"])
def test_other_endpoints_are_refused(text: str) -> None:
    with pytest.raises(ZenohSetupError):
        check_endpoint(text)


def test_allow_network_lets_an_address_through() -> None:
    assert check_endpoint("tcp/10.0.0.1:7447", allow_network=True) == "tcp/10.0.0.1:7447"


@pytest.mark.parametrize("mode", ["peer", "client", "router"])
def test_every_mode_keeps_scouting_and_gossip_off(mode: str) -> None:
    net = FleetNet(mode=mode, connect=("tcp/127.0.0.1:7452",))
    s = fleet_settings(net)
    assert s["mode"] == mode
    assert s["scouting/multicast/enabled"] is False and s["scouting/gossip/enabled"] is False
    assert s["listen/endpoints"] == [] and s["connect/endpoints"] == ["tcp/127.0.0.1:7452"]
    assert s["timestamping/enabled"] is True


def test_a_client_needs_a_router_and_listens_nowhere() -> None:
    with pytest.raises(ZenohSetupError):
        FleetNet(mode="client")
    with pytest.raises(ZenohSetupError):
        FleetNet(mode="client", listen=("7452",), connect=("7453",))
    with pytest.raises(ZenohSetupError):
        FleetNet(mode="gateway")


def test_credentials_and_tls_become_zenoh_settings() -> None:
    s = fleet_settings(FleetNet(listen=("tls/127.0.0.1:7452",), auth=UserPassword("u", "p"),
                                users_file="/x/users", tls=TlsFiles("ca.pem", "c.pem", "k.pem")))
    assert s["transport/auth/usrpwd/user"] == "u"
    assert s["transport/auth/usrpwd/password"] == "p"
    assert s["transport/auth/usrpwd/dictionary_file"] == "/x/users"
    assert s["transport/link/tls/root_ca_certificate"] == "ca.pem"
    assert s["transport/link/tls/listen_certificate"] == "c.pem"
    assert s["transport/link/tls/connect_private_key"] == "k.pem"
    assert s["transport/link/tls/enable_mtls"] is True
