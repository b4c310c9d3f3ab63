"""A typed ``numba.njit`` for the dynamics kernels (numba ships no type information)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


def njit(func: F) -> F:
    """Compile ``func`` in nopython mode with an on-disk cache; keeps the signature for mypy."""
    return cast(F, numba.njit(cache=True, nogil=True)(func))
