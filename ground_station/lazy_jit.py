"""Kernels of modules that must not import numba when they are imported."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any


def njit_at_first_use(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` compiled (``detector_bank._njit``: cached on disk, keyed on ``fn``'s own file)
    the first time it is called; numba is imported only then."""
    compiled: list[Callable[..., Any]] = []

    @functools.wraps(fn)
    def call(*args: Any) -> Any:
        if not compiled:
            from ground_station.detector_bank import _njit

            compiled.append(_njit(fn))
        return compiled[0](*args)

    return call
