"""Child processes that never outlive their parent: the node processes `fluidfish` starts."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["die_with_parent", "default_signals_and_die_with_parent", "NodeProcesses", "node_command"]


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """In a child (before exec, or at a pool worker's start): ask Linux for `sig` (SIGTERM: the
    child stops cleanly) when the parent dies (PR_SET_PDEATHSIG), so no node or worker outlives
    a `fluidfish` killed with SIGKILL. A child that ignores SIGTERM asks for SIGKILL. Elsewhere
    than Linux it does nothing: the parent's own stop is all there is."""
    import ctypes

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(sig))   # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def node_command(executable: str) -> list[str]:
    """The command starting a node: the console script next to this interpreter."""
    return [str(Path(sys.prefix) / "bin" / executable)]


def default_signals_and_die_with_parent() -> None:
    """preexec_fn of a `fluidfish` child of a process that ignores Ctrl-C and SIGTERM (a pool
    worker): the child takes both again (an ignored disposition survives exec) and stops
    cleanly when its parent dies."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent()


class NodeProcesses:
    """Processes started together and stopped together (SIGINT, then SIGTERM, then SIGKILL)."""

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, argv: list[str], env: dict | None = None, **kw) -> subprocess.Popen:
        """Start a child in a session of its own that also dies with this process (SIGKILL too)."""
        proc = subprocess.Popen(argv, env=env, start_new_session=True, preexec_fn=die_with_parent, **kw)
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
                time.sleep(0.05)

    def __enter__(self) -> "NodeProcesses":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
