"""ROS domains claimed per process, so concurrent runs on one machine never share one."""

from __future__ import annotations

import fcntl
import tempfile
from pathlib import Path

__all__ = ["claim_domain"]


def claim_domain(first: int, count: int):
    """A ROS_DOMAIN_ID in [first, first + count) that no other process of this machine holds,
    and the open lock file that holds it (held until closed or the process ends)."""
    for domain in range(first, first + count):
        fh = open(Path(tempfile.gettempdir()) / f"fluidfish-domain-{domain}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return domain, fh
        except OSError:
            fh.close()
    raise RuntimeError(
        f"no free ROS domain in {first}..{first + count - 1}: too many concurrent runs"
    )
