"""`fluidfish experiment --scheduler`: the trials on a real Dask cluster (a scheduler and
workers started as `dask` commands on 127.0.0.1), against a local run of the same experiment.

Every process a test starts is in its own session and is killed at the test's end, also on
failure (the `cluster` fixture).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fluidfish_lab.experiment import plan
from tests.netns import two_hosts  # noqa: F401 - the fixture of two hosts on this machine

BIN = Path(sys.prefix) / "bin"
FLUIDFISH = BIN / "fluidfish"
SMALL = ["density", "--densities", "1.2,998.2", "--trials", "2", "--generations", "3"]
SMALL += ["--population", "6"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """A Dask scheduler and workers on 127.0.0.1, each a process of its own session."""

    def __init__(self, tmp: Path, security: dict | None = None) -> None:
        self.tmp, self.procs, self.security = tmp, [], security or {}
        self.proto = "tls" if security else "tcp"
        self.address = f"{self.proto}://127.0.0.1:{free_port()}"

    def _start(self, name: str, cmd: list[str]) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "w")
        p = subprocess.Popen(
            cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True, cwd=self.tmp
        )
        self.procs.append(p)
        return p

    def _tls_flags(self, who: str) -> list[str]:
        if who not in self.security:
            return []
        ca, cert, key = self.security[who]
        return ["--tls-ca-file", ca, "--tls-cert", cert, "--tls-key", key]

    def scheduler(self) -> subprocess.Popen:
        host, port = self.address.split("://")[1].split(":")
        p = self._start(
            "scheduler",
            [str(BIN / "dask"), "scheduler", "--host", host, "--port", port, "--no-dashboard"]
            + (["--protocol", "tls"] if self.proto == "tls" else [])
            + self._tls_flags("scheduler"),
        )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", int(port))) == 0:
                    return p
            time.sleep(0.2)
        raise AssertionError("the scheduler did not listen: " + self.log("scheduler"))

    def worker(
        self, name: str, who: str = "worker", death_timeout: float = 60
    ) -> subprocess.Popen:
        return self._start(
            name,
            [str(BIN / "dask"), "worker", self.address, "--nthreads", "1", "--no-nanny"]
            + ["--no-dashboard", "--name", name, "--death-timeout", str(death_timeout)]
            + self._tls_flags(who),
        )

    def client(self):
        from distributed import Client
        from distributed.security import Security

        sec = None
        if "client" in self.security:
            ca, cert, key = self.security["client"]
            sec = Security(
                tls_ca_file=ca, tls_client_cert=cert, tls_client_key=key, require_encryption=True
            )
        return Client(self.address, security=sec, timeout=30, set_as_default=False)

    def up(self, *workers: str) -> "Cluster":
        """The scheduler and `workers`, all joined."""
        self.scheduler()
        self.workers = {name: self.worker(name) for name in workers}
        self.wait_for_workers(len(workers))
        return self

    def wait_for_workers(self, n: int) -> None:
        with self.client() as c:
            c.wait_for_workers(n, timeout=90)

    def log(self, name: str) -> str:
        path = self.tmp / f"{name}.log"
        return path.read_text()[-2000:] if path.exists() else ""

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        for p in self.procs:
            p.wait(timeout=30)


@pytest.fixture
def cluster(tmp_path):
    made = []

    def make(security=None) -> Cluster:
        c = Cluster(tmp_path, security)
        made.append(c)
        return c

    yield make
    for c in made:
        c.stop()


def fluidfish(*args: str, timeout: float = 600, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(FLUIDFISH), *args], capture_output=True, text=True, timeout=timeout, **kw
    )


def run_files(out: Path) -> dict[str, bytes]:
    """Every file of an experiment folder but timing.json (the machine's, not the run's)."""
    return {
        str(f.relative_to(out)): f.read_bytes()
        for f in sorted(out.rglob("*"))
        if f.is_file() and f.name != "timing.json"
    }


def local(tmp_path_factory, args: list[str]) -> Path:
    """The experiment `args` run locally (--jobs 2): what a cluster's run must equal."""
    out = tmp_path_factory.mktemp("local") / "xp"
    p = fluidfish("experiment", *args, "--jobs", "2", "--out", str(out))
    assert p.returncode == 0, p.stderr
    return out


@pytest.fixture(scope="module")
def local_run(tmp_path_factory) -> Path:
    return local(tmp_path_factory, SMALL)


@pytest.mark.parametrize("shared", ["auto", "no"])
def test_two_workers_give_the_local_runs_files_bit_for_bit(cluster, local_run, tmp_path, shared):
    """The same seeds on a cluster of two single-thread workers: every file of the experiment
    folder (results, generations, states, trial bags, summaries) equal to the local run's, with
    the trials written in place (auto: the workers see --out) or shipped back (no)."""
    c = cluster().up("w0", "w1")
    out = tmp_path / "xp"
    p = fluidfish(
        "experiment", *SMALL, "--out", str(out), "--scheduler", c.address, "--shared-out", shared
    )
    assert p.returncode == 0, p.stderr + c.log("w0")
    assert f"on the Dask cluster at {c.address}" in p.stdout
    assert run_files(out) == run_files(local_run)


def _trial_rows(out: Path) -> dict[str, int]:
    return {
        str(f.parent.relative_to(out)): len(f.read_text().splitlines())
        for f in out.glob("*/trial-*/generations.csv")
    }


def _wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


@contextlib.contextmanager
def client_process(address: str, out: Path, *args: str):
    """`fluidfish experiment ARGS --out OUT --scheduler ADDRESS` running, its session killed on
    leaving (also on failure)."""
    proc = subprocess.Popen(
        [str(FLUIDFISH), "experiment", *args, "--out", str(out), "--scheduler", address],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


LONG = ["density", "--densities", "998.2", "--generations", "2000", "--population", "6"]

LONGER = ["density", "--densities", "998.2", "--trials", "2", "--generations", "40"]
LONGER += ["--population", "6"]


@pytest.fixture(scope="module")
def longer_local(tmp_path_factory) -> Path:
    return local(tmp_path_factory, LONGER)


def test_a_worker_killed_mid_trial_is_replaced_and_the_results_are_undisturbed(
    cluster, longer_local, tmp_path
):
    """SIGKILL the worker running a trial after a few generations: the scheduler gives its task
    to the other worker, which continues the trial from its saved state in the shared --out,
    and every file equals the undisturbed local run's."""
    c = cluster().up("w0", "w1")
    workers = c.workers
    out = tmp_path / "xp"
    with client_process(c.address, out, *LONGER) as client_proc:
        rows = _wait_for(
            lambda: [
                k
                for k, n in _trial_rows(out).items()
                if n >= 5 and not (out / k / "result.json").exists()
            ],
            240,
            "a trial 4 generations in",
        )
        with c.client() as cl:
            processing = cl.processing()
            names = {w["id"]: addr for addr, w in cl.scheduler_info()["workers"].items()}
        trial = rows[0].split("trial-")[1]
        running = [
            addr for addr, keys in processing.items() if any(f"trial{trial}" in k for k in keys)
        ]
        assert running, processing
        victim = next(n for n, addr in names.items() if addr == running[0])
        workers[victim].kill()
        workers[victim].wait(timeout=30)
        _, stderr = client_proc.communicate(timeout=600)
    assert client_proc.returncode == 0, stderr
    assert run_files(out) == run_files(longer_local)


def test_a_trial_that_raises_is_reported_and_the_others_go_on(cluster, tmp_path):
    """A trial whose folder cannot be used (here a file where its folder should be): its task
    fails on the worker, the client names its condition and trial, finishes the others and
    exits 2 with a line that says how to run the failed ones again."""
    c = cluster()
    c.scheduler()
    c.worker("w0")
    c.wait_for_workers(1)
    out = tmp_path / "xp"
    plan(out, "density", 2, 3, 6, 1, "rcga", "pressure", False, False, [998.2], engine="mujoco")
    (out / "rho998.2-j2").mkdir()
    (out / "rho998.2-j2" / "trial-01").write_text("not a trial folder")
    p = fluidfish(
        "experiment", "--resume", "--out", str(out), "--scheduler", c.address, timeout=300
    )
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert any(
        line.startswith("fluidfish experiment: rho998.2-j2 trial 1 failed on a worker: ")
        for line in lines
    ), p.stderr
    assert lines[-1].endswith(
        f"1 trial(s) failed (above); the others are done. Run them again with: {FLUIDFISH} "
        f"experiment --resume --out {out} --scheduler {c.address}"
    )
    assert (out / "rho998.2-j2" / "trial-00" / "result.json").exists()


def test_ctrl_c_on_the_client_stops_every_trial_and_exits_130(cluster, tmp_path):
    """Ctrl-C: exit 130 with the command that continues; within a generation or two no worker
    computes any trial of it (their generations stop growing, the scheduler holds no task)."""
    c = cluster().up("w0", "w1")
    out = tmp_path / "xp"
    with client_process(c.address, out, *LONG, "--trials", "2") as client_proc:
        _wait_for(
            lambda: len(_trial_rows(out)) == 2 and min(_trial_rows(out).values()) >= 3,
            240,
            "both trials running",
        )
        client_proc.send_signal(signal.SIGINT)
        _, stderr = client_proc.communicate(timeout=120)
    assert client_proc.returncode == 130, stderr
    assert (
        stderr.strip()
        .splitlines()[-1]
        .endswith(
            f"Continue with: {FLUIDFISH} experiment --resume --out {out} --scheduler {c.address}"
        )
    )

    # A generation under way finishes, then the trial sees the stop: the cluster goes idle
    # (however long that generation takes on a loaded machine), and nothing writes after.
    def idle() -> bool:
        with c.client() as cl:
            return all(not keys for keys in cl.processing().values())

    _wait_for(idle, 120, "the cluster idle after the stop")
    before = _trial_rows(out)
    assert idle() and _trial_rows(out) == before


def test_a_scheduler_that_goes_away_ends_the_client_in_one_line(cluster, tmp_path):
    c = cluster()
    sched = c.scheduler()
    c.worker("w0", death_timeout=5)
    c.wait_for_workers(1)
    out = tmp_path / "xp"
    with client_process(c.address, out, *LONG, "--trials", "1") as client_proc:
        _wait_for(lambda: _trial_rows(out) and min(_trial_rows(out).values()) >= 3, 240, "a run")
        os.killpg(sched.pid, signal.SIGKILL)
        _, stderr = client_proc.communicate(timeout=180)
    assert client_proc.returncode == 2, stderr
    last = stderr.strip().splitlines()[-1]
    assert last == (
        f"fluidfish experiment: error: the Dask scheduler at {c.address} went away; the "
        f"finished "
        f"trials are saved in {out}. Continue with: {FLUIDFISH} experiment --resume --out {out} "
        f"--scheduler {c.address}"
    )


def _certificates(tmp: Path) -> dict:
    """A CA and certificates signed by it for the scheduler, a worker and the client (openssl)."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed: it makes this test's certificates")
    d = tmp / "tls"
    d.mkdir(parents=True)
    (d / "san.ext").write_text("subjectAltName=IP:127.0.0.1\n")

    def ssl(*args):
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=d)

    ssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem",
        "-days", "1", "-subj", "/CN=fluidfish-test-ca")  # fmt: skip
    out = {}
    for who in ("scheduler", "worker", "client"):
        ssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{who}.key", "-out", f"{who}.csr",
            "-subj", "/CN=127.0.0.1")  # fmt: skip
        ssl("x509", "-req", "-in", f"{who}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
            "-CAcreateserial", "-out", f"{who}.pem", "-days", "1",
            "-extfile", "san.ext")  # fmt: skip
        out[who] = (str(d / "ca.pem"), str(d / f"{who}.pem"), str(d / f"{who}.key"))
    return out


def test_a_tls_scheduler_refuses_a_worker_and_a_client_without_certificates(cluster, tmp_path):
    """A scheduler on tls:// with certificates of a CA of the test's: a worker without them
    never joins (it gives up), `fluidfish experiment` without them is refused in one line, and
    with them a worker and the experiment run as on tcp://."""
    certs = _certificates(tmp_path)
    c = cluster(certs)
    c.scheduler()
    bare = c.worker("bare", who="nobody", death_timeout=8)
    assert bare.wait(timeout=120) != 0
    with c.client() as cl:
        assert cl.scheduler_info()["workers"] == {}
    out = tmp_path / "xp"
    p = fluidfish("experiment", *SMALL, "--out", str(out), "--scheduler", c.address, timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert p.stderr.startswith(f"fluidfish experiment: error: the scheduler at {c.address} speaks")
    wrong = _certificates(tmp_path / "other")["client"]  # another CA's certificates: refused
    p = fluidfish(
        "experiment", *SMALL, "--out", str(out), "--scheduler", c.address,
        "--tls-ca-file", wrong[0], "--tls-cert", wrong[1], "--tls-key", wrong[2], timeout=120,
    )  # fmt: skip
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert p.stderr.startswith(
        f"fluidfish experiment: error: cannot reach the Dask scheduler at {c.address}"
    )
    c.worker("w0")
    c.wait_for_workers(1)
    ca, cert, key = certs["client"]
    p = fluidfish(
        "experiment", *SMALL, "--out", str(tmp_path / "ok"), "--scheduler", c.address,
        "--tls-ca-file", ca, "--tls-cert", cert, "--tls-key", key,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "ok" / "summary.json").exists()


def test_a_worker_on_another_host_joined_by_a_veth_pair(two_hosts, local_run, tmp_path):  # noqa: F811
    """Two network namespaces joined by a veth pair: the scheduler and the client in one, the
    worker in the other, every trial shipped back over the link (--shared-out no): the local
    run's files bit for bit."""
    a, b, _ = two_hosts
    address = f"tcp://10.77.0.1:{free_port()}"
    dask = str(BIN / "dask")
    procs = []
    try:
        for ns, cmd in (
            (a, [dask, "scheduler", "--host", "10.77.0.1", "--port", address.rsplit(":", 1)[1]]),
            (b, [dask, "worker", address, "--nthreads", "1", "--no-nanny", "--name", "far"]),
        ):
            procs.append(
                subprocess.Popen(
                    ["ip", "netns", "exec", ns, *cmd, "--no-dashboard"],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    start_new_session=True,
                )
            )
            time.sleep(2)
        out = tmp_path / "xp"
        p = subprocess.run(
            ["ip", "netns", "exec", a, str(FLUIDFISH), "experiment", *SMALL, "--out", str(out)]
            + ["--scheduler", address, "--shared-out", "no"],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert p.returncode == 0, p.stderr
        assert run_files(out) == run_files(local_run)
    finally:
        for proc in procs:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
