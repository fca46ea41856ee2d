"""Child processes that never outlive their parent."""
from __future__ import annotations

import signal

__all__ = ["die_with_parent"]


def die_with_parent() -> None:
    """In a child (before exec, or at a pool worker's start): ask Linux for SIGTERM when the
    parent dies (PR_SET_PDEATHSIG), so no node or worker outlives a `fluidfish` killed with
    SIGKILL. Elsewhere than Linux it does nothing: the parent's own stop is all there is."""
    import ctypes

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
