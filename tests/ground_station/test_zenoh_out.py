"""The monitor's zenoh output on loopback: alerts, health, the state queryable, liveliness."""

from __future__ import annotations

import json
import socket
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import zenoh

from ground_station.zenoh_out import ZenohOutError, ZenohPublisher, health_to_json
from protocols.alerts import AlertKind, AlertRecord, AlertState, from_json
from protocols.keys import RoverKeys, wheel_of_health_key
from protocols.zenoh_config import LOOPBACK_HOST, loopback_config, open_session, wait_for_peer
from tests.waits import liveliness_token_seen, until, wait_for_queryable


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK_HOST, 0))
        return int(s.getsockname()[1])


def record(seq: int, state: AlertState = AlertState.SUSPECTED) -> AlertRecord:
    return AlertRecord(rover="rover1", wheel=2, kind=AlertKind.SHORT_CIRCUIT, state=state,
                       model="B", ratio=0.3, t=10.0 + seq, detail="test", seq=seq)


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def publisher(port: int) -> Iterator[ZenohPublisher]:
    with ZenohPublisher("rover1", loopback_config(listen_port=port)) as pub:
        yield pub


@pytest.fixture
def subscriber_session(publisher: ZenohPublisher, port: int) -> Iterator[zenoh.Session]:
    with open_session(loopback_config(connect_ports=[port])) as session:
        assert wait_for_peer(session, 2.0)
        yield session


def test_subscriber_receives_alerts_in_order(
    publisher: ZenohPublisher, subscriber_session: zenoh.Session
) -> None:
    sub = subscriber_session.declare_subscriber(RoverKeys().alert)
    got: list[AlertRecord] = []

    def drain() -> None:
        sample = sub.try_recv()
        while sample is not None:
            got.append(from_json(sample.payload.to_bytes()))
            sample = sub.try_recv()

    def probe_arrived() -> bool:
        # Until the subscription has reached the publisher, puts are not routed to it.
        publisher.publish_alert(record(0))
        drain()
        return bool(got)

    assert until(probe_arrived)
    sent = [record(1), record(2, AlertState.CONFIRMED), record(3, AlertState.CLEARED)]
    for r in sent:
        publisher.publish_alert(r)

    def all_arrived() -> bool:
        drain()
        return any(r.seq == sent[-1].seq for r in got)

    assert until(all_arrived)
    assert [r for r in got if r.seq > 0] == sent
    assert publisher.alerts_published >= len(sent) + 1


def test_alert_of_another_rover_is_refused(publisher: ZenohPublisher) -> None:
    other = AlertRecord(rover="rover2", wheel=1, kind=AlertKind.TELEMETRY_LOST,
                        state=AlertState.CONFIRMED, model=None, ratio=None, t=0.0)
    with pytest.raises(ZenohOutError, match="rover2"):
        publisher.publish_alert(other)


def test_health_reaches_a_wildcard_subscriber(
    publisher: ZenohPublisher, subscriber_session: zenoh.Session
) -> None:
    sub = subscriber_session.declare_subscriber(RoverKeys().all_wheel_health)
    estimates = {"residual": np.float64(0.25), "statistic": 3.5, "state": AlertState.SUSPECTED,
                 "model": "B", "ratio": float("nan"), "current_a": 0.51,
                 "speed_rad_s": 16.2, "voltage_v": 7.0}

    def one_sample() -> Any:
        publisher.publish_health(3, estimates)  # until the subscription has reached us
        return sub.try_recv()

    sample = until(one_sample)
    assert sample is not None
    assert wheel_of_health_key(str(sample.key_expr)) == 3
    body = json.loads(sample.payload.to_bytes())
    assert body["wheel"] == 3 and body["residual"] == 0.25 and body["state"] == "suspected"
    assert body["ratio"] is None  # NaN is not JSON


def test_late_joiner_gets_the_state_from_the_polling_thread(port: int) -> None:
    calls: list[int] = []
    state = {"t": 42.0, "wheels": {"2": {"state": "confirmed", "model": "B"}}}

    def provider() -> dict[str, Any]:
        calls.append(threading.get_ident())
        return state

    stop = threading.Event()
    with ZenohPublisher("rover1", loopback_config(listen_port=port),
                        state_provider=provider) as pub:
        def loop() -> None:
            while not stop.is_set():
                if pub.poll() == 0:
                    stop.wait(0.001)

        thread = threading.Thread(target=loop, daemon=True)
        thread.start()
        try:
            with open_session(loopback_config(connect_ports=[port])) as late:
                assert wait_for_peer(late, 5.0)
                # The link is up before the state queryable is known (tests/waits.py).
                assert wait_for_queryable(late, RoverKeys().state)
                replies = list(late.get(RoverKeys().state, timeout=5.0))
        finally:
            stop.set()
            thread.join(timeout=5)
        assert pub.state_queries_answered == 1
    assert len(replies) == 1 and replies[0].ok is not None
    assert json.loads(replies[0].ok.payload.to_bytes()) == state
    assert set(calls) == {thread.ident}


def test_state_errors_are_replied_not_raised(port: int) -> None:
    def broken() -> dict[str, Any]:
        raise RuntimeError("detector not ready")

    for provider, text in ((None, "publishes no state"), (broken, "detector not ready")):
        with ZenohPublisher("rover1", loopback_config(listen_port=port),
                            state_provider=provider) as pub:
            with open_session(loopback_config(connect_ports=[port])) as late:
                assert wait_for_peer(late, 5.0)
                assert wait_for_queryable(late, RoverKeys().state)
                handler = late.get(RoverKeys().state, timeout=5.0)
                assert until(pub.poll) == 1
                replies = list(handler)
        assert len(replies) == 1 and replies[0].err is not None
        assert text in replies[0].err.payload.to_string()


def test_liveliness_token_visible_then_gone_after_close(port: int) -> None:
    pub = ZenohPublisher("rover1", loopback_config(listen_port=port))
    key = RoverKeys().alive_monitor
    with open_session(loopback_config(connect_ports=[port])) as watcher:
        assert wait_for_peer(watcher, 5.0)
        # The token's declaration may arrive after the link: poll, with a deadline.
        assert until(lambda: liveliness_token_seen(watcher, key))
        pub.close()
        assert until(lambda: not liveliness_token_seen(watcher, key))


def test_close_is_idempotent_and_final(port: int) -> None:
    pub = ZenohPublisher("rover1", loopback_config(listen_port=port))
    pub.publish_health(1, {"residual": 0.0})
    pub.close()
    pub.close()
    assert pub.closed
    with pytest.raises(ZenohOutError, match="closed"):
        pub.publish_alert(record(0))
    with pytest.raises(ZenohOutError, match="closed"):
        pub.poll()


def test_a_borrowed_session_stays_open(port: int) -> None:
    with open_session(loopback_config(listen_port=port)) as session:
        with ZenohPublisher("rover1", session=session):
            pass
        assert not session.is_closed()


def test_health_json_is_plain_and_checked() -> None:
    body = json.loads(health_to_json(4, {"speed_rad_s": np.float32(1.5), "x": [np.int64(2)],
                                         "statistic": float("inf")}))
    assert body == {"speed_rad_s": 1.5, "x": [2], "statistic": None, "wheel": 4}
    with pytest.raises(ValueError, match="wheel must be 1-4"):
        health_to_json(5, {})
    with pytest.raises(ZenohOutError, match="cannot publish"):
        health_to_json(1, {"bad": object()})
