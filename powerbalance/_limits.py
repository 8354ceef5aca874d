"""Refusing work that cannot fit: an estimate of the memory a request implies, checked before
anything is traced or allocated, so that a row of a million buildings or a band up to a megahertz
gets a one-line error naming the parameter instead of an out-of-memory crash minutes later."""

from __future__ import annotations

import os

__all__ = ["available_memory", "check_memory"]

# The part of the machine's memory one request may plan to use.
SHARE = 0.5


def available_memory() -> int:
    """The machine's physical memory in bytes (``POWERBALANCE_MEMORY`` overrides it; 8 GiB where
    the system does not say)."""
    override = os.environ.get("POWERBALANCE_MEMORY")
    if override:
        return int(float(override))
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def _gb(nbytes: float) -> str:
    return f"{nbytes / 1e9:.3g} GB"


def check_memory(needed: float, what: str, fix: str) -> None:
    """A ``ValueError`` if ``needed`` bytes exceed half the machine's memory. ``what`` names the
    request and the parameters behind it; ``fix`` says what to change."""
    limit = SHARE * available_memory()
    if needed > limit:
        raise ValueError(f"{what} would need about {_gb(needed)} of memory, more than half of this machine's "
                         f"{_gb(available_memory())}; {fix}")
