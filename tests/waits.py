"""Bounded waits shared by the tests: every poll has a deadline, nothing sleeps for a guess.

zenoh pitfall behind :func:`wait_for_queryable` (measured with eclipse-zenoh 1.10.2): a peer
shows up in ``session.info.peers_zid()`` before that peer's declarations (queryables,
liveliness tokens, subscribers) have reached the session. A ``get`` sent in that window matches
nothing and ends at once with no reply at all; right after ``wait_for_peer`` that happened to
about 1 query in 200 here, more often on a loaded machine, and a liveliness ``get`` found no
token in about 1 of 100. Wait for the declaration itself, not for the link.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")

#: the deadline of a wait when nothing else is said (s); generous: it only bounds a failure
DEFAULT_TIMEOUT_S = 10.0


def until(condition: Callable[[], T], timeout_s: float = DEFAULT_TIMEOUT_S,
          poll_s: float = 0.005) -> T:
    """Poll ``condition`` until it returns something truthy or ``timeout_s`` passes.

    Returns the last value (falsy on timeout), so ``assert until(...)`` reads as the claim.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value or time.monotonic() >= deadline:
            return value
        time.sleep(poll_s)


def wait_for_queryable(session: Any, key_expr: str,
                       timeout_s: float = DEFAULT_TIMEOUT_S) -> bool:
    """True once ``session`` knows a queryable matching ``key_expr``, False at the deadline.

    Uses a querier's matching status: it turns true when the remote queryable's declaration
    has arrived, which is exactly when a ``get`` on ``key_expr`` is routed to it.
    """
    querier = session.declare_querier(key_expr)
    try:
        return bool(until(lambda: querier.matching_status.matching, timeout_s))
    finally:
        querier.undeclare()


def liveliness_token_seen(session: Any, key_expr: str, timeout_s: float = 0.5) -> bool:
    """Whether one liveliness ``get`` on ``key_expr`` finds a token (one try, bounded)."""
    return any(r.ok is not None for r in session.liveliness().get(key_expr, timeout=timeout_s))
