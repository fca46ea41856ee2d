"""`make bench`: the experiment on processes and on a Dask cluster (`fluidfish bench
--cluster`)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _small_experiment(out: str, trials: int, generations: int, engine: str, *how: str):
    """Wall time (s) of a small experiment (water, 2 joints) run `how`, or None if it failed."""
    t = time.perf_counter()
    p = subprocess.run(
        [str(Path(sys.prefix) / "bin" / "fluidfish"), "experiment", "density"]
        + ["--densities", "998.2", "--trials", str(trials), "--generations", str(generations)]
        + ["--engine", engine, "--out", out, *how],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    return time.perf_counter() - t if p.returncode == 0 else None


def experiment_scaling(trials: int = 4, generations: int = 5, engine: str = "pybullet") -> dict:
    """Wall time of the same small experiment (water, 2 joints) with --jobs 1 and --jobs 2."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for jobs in (1, 2):
            out[jobs] = _small_experiment(
                f"{tmp}/j{jobs}", trials, generations, engine, "--jobs", str(jobs)
            )
            if out[jobs] is None:
                return {}
    return out


def cluster_vs_local(pairs: int = 3, trials: int = 4, generations: int = 40) -> list:
    """(local --jobs 2, the same on two single-thread Dask workers) wall times in s, alternating
    pairs; a scheduler and two workers started on 127.0.0.1 for it and stopped after."""
    import signal
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    dask = str(Path(sys.prefix) / "bin" / "dask")
    procs = []
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        try:
            procs.append(
                subprocess.Popen(
                    [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port)]
                    + ["--no-dashboard"],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    start_new_session=True,
                )
            )
            for k in range(2):
                procs.append(
                    subprocess.Popen(
                        [dask, "worker", address, "--nthreads", "1", "--no-nanny"]
                        + ["--no-dashboard", "--name", f"bench{k}"],
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                        start_new_session=True,
                    )
                )
            from distributed import Client

            with Client(address, timeout=60, set_as_default=False) as c:
                c.wait_for_workers(2, timeout=120)
            for k in range(pairs):
                local = _small_experiment(
                    f"{tmp}/l{k}", trials, generations, "mujoco", "--jobs", "2"
                )
                remote = _small_experiment(
                    f"{tmp}/c{k}", trials, generations, "mujoco", "--scheduler", address
                )
                if local is None or remote is None:
                    return []
                out.append((local, remote))
        finally:
            for p in procs:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
    return out


def cluster_rows(pairs: int = 3) -> int:
    """`fluidfish bench --cluster`: two Dask workers against --jobs 2 (issue 23's goal)."""
    rows = cluster_vs_local(pairs)
    if not rows:
        print("   the Dask cluster run failed; see `fluidfish experiment --scheduler`")
        return 1
    ratios = sorted(a / b for a, b in rows)
    print(
        "   experiment trials on two single-thread Dask workers vs --jobs 2 (4 trials x 40 "
        "generations, water, MuJoCo): "
        + ", ".join(f"{a:.1f} s / {b:.1f} s" for a, b in rows)
        + f" = median {ratios[len(ratios) // 2]:.2f}x (goal >= 0.95x)",
        flush=True,
    )
    return 0
