"""ROS domains claimed per process, so concurrent runs on one machine never share one."""

from __future__ import annotations

import fcntl
import tempfile
from pathlib import Path

__all__ = ["claim_domain", "domain_id_problem"]

#: The largest ROS_DOMAIN_ID whose DDS ports fit (7400 + 250 x id + offsets <= 65535).
MAX_DOMAIN_ID = 232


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


def domain_id_problem(value: str | None) -> str | None:
    """What is wrong with a ROS_DOMAIN_ID value, in one line, or None (unset and '' are the
    default domain 0)."""
    if value is None or value.strip() == "":
        return None
    try:
        domain = int(value)
    except ValueError:
        domain = None
    if domain is None or not 0 <= domain <= MAX_DOMAIN_ID:
        return (
            f"ROS_DOMAIN_ID={value} is not a ROS domain: DDS maps domain d to UDP ports "
            f"7400 + 250 d, so it must be an integer 0-{MAX_DOMAIN_ID} (0-101 keeps clear of "
            "Linux's ephemeral ports)"
        )
    return None
