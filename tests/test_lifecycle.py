"""The node processes' signal handling without ROS (fluidfish/lifecycle.py): a Ctrl-C that
lands where Python cannot raise it (a callback C code makes, such as llvmlite's ctypes hooks
while numba compiles a kernel) is raised again once the callback returned, never printed and
dropped."""

from __future__ import annotations

import subprocess
import sys

import pytest

#: In a process of its own: the node's Ctrl-C handler, then a real ctypes callback whose code is
#: llvmlite's object-cache hook (its name and file), inside which SIGINT arrives.
SCRIPT = r"""
import ctypes, signal, sys
from fluidfish.lifecycle import record_and_interrupt

received = []
record_and_interrupt(received, 30.0, lambda code: code)
ns = {}
exec(compile(
    "def {name}(data):\n"
    "    import signal\n"
    "    signal.raise_signal(signal.SIGINT)\n"
    "    for _ in range(1000):\n"
    "        pass\n",
    "/site-packages/{part}/binding/executionengine.py", "exec"), ns)
hook = ctypes.CFUNCTYPE(None, ctypes.c_void_p)(ns["{name}"])
try:
    hook(None)  # C calls the Python function back, as LLVM calls numba's cache hook
    for _ in range(10**7):  # the put-off interrupt comes within a millisecond or so
        pass
    print("not interrupted")
except KeyboardInterrupt:
    print("interrupted", len(received))
"""


@pytest.mark.parametrize(
    "part, name, known",
    [
        ("llvmlite", "_raw_object_cache_notify", True),
        ("llvmlite", "_raw_object_cache_getbuffer", True),
        ("elsewhere", "plain_function", False),
    ],
)
def test_a_ctrl_c_inside_a_c_callback_is_raised_after_it(part, name, known):
    p = subprocess.run(
        [sys.executable, "-c", SCRIPT.replace("{part}", part).replace("{name}", name)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    if known:  # deferred out of the callback, raised once, counted once
        assert "Exception ignored" not in p.stderr, p.stderr
        assert p.stdout.strip() == "interrupted 1", (p.stdout, p.stderr)
    else:  # what the deferral prevents: raised in a callback it does not know, ctypes prints
        # the KeyboardInterrupt and drops it
        assert "Exception ignored on calling ctypes callback" in p.stderr, p.stderr
        assert p.stdout.strip() == "not interrupted", (p.stdout, p.stderr)
