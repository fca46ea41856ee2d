"""The record `make bench` leaves: what `fluidfish bench` printed, under the machine it ran on,
when, at which commit and with which command (docs/bench.md). Numbers of speed belong to a
machine and a day; this file says both, so that a reader can weigh them."""

from __future__ import annotations

import os
import platform
import subprocess
import time
from pathlib import Path

__all__ = ["machine", "render", "Tee"]


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _commit(root: Path) -> str:
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "describe", "--always", "--dirty"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    return out.stdout.strip() or "unknown"


def machine(root: Path) -> dict:
    """The facts a speed figure depends on, as a reader would want them beside it."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count() or 0,
        "python": platform.python_version(),
        "system": f"{platform.system()} {platform.release()}",
        "load": "{:.2f} {:.2f} {:.2f}".format(*load),
        "commit": _commit(root),
    }


def render(printed: str, facts: dict, command: str, started: float, ended: float) -> str:
    """docs/bench.md's text: a header of facts, then the report exactly as it was printed."""
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(started))
    lines = [
        "# The last recorded benchmark",
        "",
        "Rendered by `fluidfish bench --record` (`make bench` keeps docs/bench.md); do not edit.",
        "Every ratio below was measured side by side in this one run; absolute rates drift with",
        "the machine's load. What each line measures and its goal: docs/performance.md.",
        "",
        "| | |",
        "|---|---|",
        f"| when | {stamp}, {ended - started:.0f} s |",
        f"| command | `{command}` |",
        f"| commit | {facts['commit']} |",
        f"| machine | {facts['cpu']}, {facts['cores']} cores, {facts['system']} |",
        f"| Python | {facts['python']} |",
        f"| load average at the start | {facts['load']} |",
        "",
        "```text",
        printed.rstrip("\n"),
        "```",
        "",
    ]
    return "\n".join(lines)


class Tee:
    """stdout, also kept: what the benchmark prints reaches the terminal as it goes and the
    record at the end."""

    def __init__(self, stream):
        self.stream, self.parts = stream, []

    def write(self, text: str) -> int:
        self.parts.append(text)
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()

    def isatty(self) -> bool:
        return self.stream.isatty()

    @property
    def text(self) -> str:
        return "".join(self.parts)

    def __getattr__(self, name):
        return getattr(self.stream, name)
