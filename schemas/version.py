"""The installed nutmon version, for `nutmon --version` and what the recordings say wrote them."""

from __future__ import annotations

from functools import cache

__all__ = ["nutmon_version"]


@cache
def nutmon_version() -> str:
    """pyproject's version of the installed package, or "unknown" when run from a bare source tree."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("nutmon")
    except PackageNotFoundError:
        return "unknown"
