"""The terminal side of the monitors' live views: a rich ``Live`` on a terminal, else nothing
(the caller then prints a plain line now and then)."""

from __future__ import annotations

from typing import Any


def start_live(refresh_per_second: float) -> tuple[Any, Any]:
    """``(console, live)``: a stderr console, and a started ``Live`` if stderr is a terminal
    (else None)."""
    from rich.console import Console

    console = Console(stderr=True)
    if not console.is_terminal:
        return console, None
    from rich.live import Live

    live = Live(console=console, refresh_per_second=refresh_per_second, transient=False)
    live.start()
    return console, live
