"""An experiment's trials on a Dask cluster (`fluidfish experiment --scheduler ADDRESS`).

Each trial is one Dask task (`_task`) on a worker started from the project's environment
(`dask worker ADDRESS --nworkers N --nthreads 1`). The same `run_trial` runs there as in the
local pool, so a trial's folder is bit for bit the local run's, whatever the workers and the
order they finish in.

Where a trial's folder lives:

- **shared** (`--out` is visible to every worker at the same path; detected by a token file
  the client writes and every worker reads back, or said by `--shared-out yes`): the worker
  runs the trial in place, keeping its per-generation state, so a trial whose worker is killed
  continues mid-way on the next one, and `--resume` continues it too. A worker that joins
  later without the folder falls back to the next form for its trials.
- **not shared**: the worker runs the trial in a temporary folder, started from the client's
  copy of it (a trial interrupted earlier continues where it stopped), and returns the
  finished folder as a tar archive, which the client unpacks under `--out` atomically. A killed
  worker costs that trial's work since the copy it started from.

Faults: the scheduler reruns the task of a worker that died elsewhere (Dask's own
`allowed-failures`); a trial that raises is reported with its condition and trial, and the
others go on; a scheduler that goes away ends the client in one line naming `--resume`; Ctrl-C
or SIGTERM sets the run's stop event, which every trial checks after each generation (a running
Dask task cannot be cancelled from outside, so no worker computes a cancelled trial for more
than one generation), cancels the tasks and exits 130 or 143. Progress comes from the workers
as one message per finished generation on the run's Dask queue.
"""

from __future__ import annotations

import io
import os
import shutil
import sys
import tarfile
import tempfile
import time
import uuid
from dataclasses import replace
from pathlib import Path

from ..grid import ExperimentError, TrialSpec

__all__ = ["run_on_cluster", "connect", "TrialStopped", "SchedulerLost"]

#: s to wait for the scheduler when connecting
CONNECT_TIMEOUT = 10.0


#: s without the scheduler before the client gives up (Dask reconnects within it)
LOST_AFTER = 20.0
#: s before a dropped future is taken as the scheduler gone, and between two looks at the trials
DROPPED_LOOK_S, POLL_S = 1.0, 0.2


class TrialStopped(Exception):
    """A trial stopped by the run's stop event (the client's Ctrl-C)."""


class SchedulerLost(ExperimentError):
    """The client lost its scheduler for longer than LOST_AFTER."""


def connect(address: str, tls: dict | None = None):
    """A Dask client of the scheduler at `address` (tcp:// or tls://), or ExperimentError in one
    line. tls: {"ca_file", "cert", "key"} for a tls:// scheduler (else Dask's configuration)."""
    from distributed import Client
    from distributed.security import Security

    if not address.startswith(("tcp://", "tls://")):
        raise ExperimentError(
            f"--scheduler must be a tcp:// or tls:// address (e.g. tcp://10.0.0.5:8786), got "
            f"{address!r}"
        )
    security = None
    if tls:
        security = Security(
            tls_ca_file=tls["ca_file"],
            tls_client_cert=tls["cert"],
            tls_client_key=tls["key"],
            require_encryption=True,
        )
    elif address.startswith("tls://") and not _tls_configured():
        raise ExperimentError(
            f"the scheduler at {address} speaks TLS: give this client's certificates "
            "(--tls-ca-file, --tls-cert, --tls-key, or Dask's distributed.comm.tls "
            "configuration)"
        )
    try:
        return Client(address, security=security, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError, TypeError, ValueError) as exc:
        # The half-made client complains again when collected: this process reports it once.
        sys.unraisablehook = lambda _unraisable: None
        raise ExperimentError(
            f"cannot reach the Dask scheduler at {address}: {exc}".splitlines()[0]
        ) from None


def _tls_configured() -> bool:
    """Whether Dask's configuration gives this client TLS certificates."""
    import dask.config

    return bool(
        dask.config.get("distributed.comm.tls.ca-file", None)
        and dask.config.get("distributed.comm.tls.client.cert", None)
    )


def _shared(client, out: Path, mode: str) -> tuple[bool, str]:
    """Whether every worker sees `out` at the same path, and the token that proves it."""
    token = uuid.uuid4().hex
    probe = out / f".cluster-{token}"
    probe.write_text(token)
    if mode == "no":
        probe.unlink()
        return False, token
    if mode == "yes":
        return True, token
    seen = client.run(_sees, str(probe), token, on_error="return")
    return bool(seen) and all(v is True for v in seen.values()), token


def _sees(path: str, token: str) -> bool:
    try:
        return Path(path).read_text() == token
    except OSError:
        return False


def _pack(folder: Path) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        tar.add(folder, arcname="trial")
    return buf.getvalue()


def _unpack(data: bytes, dest: Path) -> None:
    """Extract a trial archive into `dest` atomically (the old folder replaced)."""
    aside = Path(tempfile.mkdtemp(prefix=".unpack-", dir=dest.parent))
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r") as tar:
            tar.extractall(aside, filter="data")
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(aside / "trial", dest)
    finally:
        shutil.rmtree(aside, ignore_errors=True)


def _task(spec: TrialSpec, run_id: str, shared: bool, token: str, start: bytes | None):
    """One trial on a worker: (its result, the folder as a tar archive or None when shared)."""
    from distributed import Event, Queue

    from .trial import run_trial

    progress_q, stop = Queue(f"fluidfish-progress-{run_id}"), Event(f"fluidfish-stop-{run_id}")

    def progress(_spec, _generation):
        progress_q.put(1)
        if stop.is_set():
            raise TrialStopped(f"{spec.condition.name} trial {spec.index}: stopped by the client")

    if shared and _sees(str(Path(spec.folder).parents[1] / f".cluster-{token}"), token):
        return run_trial(spec, progress), None
    with tempfile.TemporaryDirectory(prefix="fluidfish-trial-") as tmp:
        folder = Path(tmp) / "trial"
        if start is not None:
            _unpack(start, folder)
        result = run_trial(replace(spec, folder=str(folder)), progress)
        return result, _pack(folder)


def run_on_cluster(
    client,
    specs: list[TrialSpec],
    out: Path,
    total_trials: int,
    shared_mode: str = "auto",
    stream=None,
) -> tuple[list[dict], list[str]]:
    """Run `specs` as tasks on `client`'s cluster with the local run's progress bars; return the
    results and one line per trial that failed. KeyboardInterrupt (Ctrl-C, or the caller's
    SIGTERM) stops every trial within a generation, and is raised again."""
    from distributed import Event, Queue

    from evolution_node import state

    from .pool import progress_bars

    out = Path(out)
    run_id = uuid.uuid4().hex
    shared, token = _shared(client, out, shared_mode)
    progress_q, stop = (
        Queue(f"fluidfish-progress-{run_id}", client=client),
        Event(f"fluidfish-stop-{run_id}", client=client),
    )
    futures = _submit(client, specs, run_id, shared, token)
    gens_left = sum(s.generations - state.finished(s.folder) for s in specs)
    results, failed = [], []
    try:
        tbar, gbar = progress_bars(total_trials, len(specs), gens_left, stream)
        with tbar, gbar:
            pending, watch = set(futures), _SchedulerWatch(client)
            while pending:
                n = watch.progress(progress_q)
                if n:
                    gbar.update(n)
                done = {f for f in pending if f.done()}
                if any(f.status in ("cancelled", "lost") for f in done):
                    time.sleep(DROPPED_LOOK_S)  # the scheduler gone? Dask drops every future
                    if client.status != "running":
                        raise SchedulerLost()
                pending -= done
                for f in done:
                    _take(f, futures[f], results, failed)
                    tbar.update(1)
                if pending and not done:
                    time.sleep(POLL_S)
    except BaseException:
        _stop(client, stop, list(futures))
        raise
    finally:
        (out / f".cluster-{token}").unlink(missing_ok=True)
    return results, failed


def _submit(client, specs: list[TrialSpec], run_id: str, shared: bool, token: str) -> dict:
    """Every trial as a task (an interrupted one's folder packed along when the workers do not
    share it); {future: spec}."""
    futures = {}
    for s in specs:
        start = None
        if not shared and Path(s.folder).is_dir():  # an interrupted trial continues from here
            start = _pack(Path(s.folder))
        key = f"fluidfish-{s.condition.name}-trial{s.index:02d}-{run_id[:8]}"
        futures[client.submit(_task, s, run_id, shared, token, start, key=key, pure=False)] = s
    return futures


class _SchedulerWatch:
    """The trials' progress from the scheduler's queue, and SchedulerLost once the scheduler
    has been unreachable for LOST_AFTER s (or the client closed)."""

    def __init__(self, client) -> None:
        self.client, self.lost_since = client, None

    def progress(self, progress_q) -> int:
        """Generations finished since the last look (0 while the scheduler is unreachable)."""
        client = self.client
        try:
            n = len(progress_q.get(batch=True)) if client.status == "running" else 0
        except Exception:  # noqa: BLE001 - the scheduler's comm broke; judged below
            n = 0
        if client.status == "running":
            self.lost_since = None
        elif self.lost_since is None:
            self.lost_since = time.monotonic()
        elif time.monotonic() - self.lost_since > LOST_AFTER or client.status == "closed":
            raise SchedulerLost()
        return n


def _take(future, spec: TrialSpec, results: list, failed: list) -> None:
    """A finished task's result into `results` (its folder unpacked under --out when it was run
    aside), or one line into `failed`."""
    if future.status != "finished":
        exc = future.exception() if future.status == "error" else future.status
        failed.append(
            f"{spec.condition.name} trial {spec.index} failed on a worker: "
            + f"{type(exc).__name__}: {exc}".splitlines()[0]
        )
        return
    result, archive = future.result()
    if archive is not None:
        _unpack(archive, Path(spec.folder))
    results.append(result)


def _stop(client, stop, futures) -> None:
    """Tell every trial to stop at its next generation and cancel the tasks (best effort: the
    scheduler may be gone)."""
    try:
        stop.set()
        client.cancel(futures, force=True)
    except Exception:  # noqa: BLE001 - the scheduler is gone; its workers drop the tasks
        pass
