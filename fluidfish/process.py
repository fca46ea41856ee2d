"""Child processes that never outlive their parent: the node processes `fluidfish` starts."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from .lifecycle import die_with_parent

__all__ = ["NodeProcesses", "node_command"]

#: s between two looks at processes that were asked to stop
POLL_S = 0.05


def node_command(executable: str) -> list[str]:
    """The command starting a node: the console script next to this interpreter."""
    return [str(Path(sys.prefix) / "bin" / executable)]


class NodeProcesses:
    """Processes started together and stopped together (SIGINT, then SIGTERM, then SIGKILL)."""

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, argv: list[str], env: dict | None = None, **kw) -> subprocess.Popen:
        """Start a child in a session of its own that also dies with this process (SIGKILL too)."""
        proc = subprocess.Popen(
            argv, env=env, start_new_session=True, preexec_fn=die_with_parent, **kw
        )
        self.procs.append((name, proc))
        return proc

    def stop(self, grace: float = 5.0) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [p for _, p in self.procs if p.poll() is None]
            if not alive:
                return
            for p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + grace
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(POLL_S)

    def __enter__(self) -> "NodeProcesses":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
