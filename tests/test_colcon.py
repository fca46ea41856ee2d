"""The repository as a ROS user builds it: a fresh copy as a colcon workspace's src/ member,
`colcon build`, `install/setup.bash` sourced, and the installed executables run (an episode
scored as the venv's, a node that starts and stops on Ctrl-C), importing the workspace's
install, not the repository."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
pytestmark = pytest.mark.skipif(
    not (VENV / "bin" / "colcon").exists(), reason="colcon is not installed (make setup does)"
)


def _copy_tracked(dest: Path) -> None:
    """The repository's tracked files (what a clone holds), not its venv or runs."""
    files = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
    ).stdout.split(b"\0")
    for f in filter(None, files):
        src = ROOT / f.decode()
        if src.is_file():
            (dest / f.decode()).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / f.decode())


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp("ws")
    _copy_tracked(ws / "src" / "fluidfish")
    env = dict(
        os.environ,
        PATH=f"{VENV / 'bin'}:{os.environ['PATH']}",
        AMENT_PREFIX_PATH=str(VENV),
        CMAKE_PREFIX_PATH=str(VENV),
    )
    listed = subprocess.run(
        ["colcon", "list", "--names-only"], cwd=ws, env=env, capture_output=True, text=True
    )
    assert sorted(listed.stdout.split()) == [
        "controller_node",
        "evolution_node",
        "fluid_sim_node",
        "msgs_spec",
    ], listed.stderr
    p = subprocess.run(
        ["colcon", "build"], cwd=ws, env=env, capture_output=True, text=True, timeout=1200
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return ws


def sourced(ws: Path, command: str, **kw) -> subprocess.CompletedProcess:
    """`command` in bash after `source install/setup.bash`, the venv's prefix kept after the
    workspace's (the ROS messages and rclpy's type support are the venv's)."""
    script = (
        f"source {ws / 'install' / 'setup.bash'} && "
        f'export AMENT_PREFIX_PATH="$AMENT_PREFIX_PATH:{VENV}" && cd {ws} && {command}'
    )
    env = dict(os.environ)
    env.pop("AMENT_PREFIX_PATH", None)
    return subprocess.run(["bash", "-c", script], env=env, capture_output=True, text=True, **kw)


def test_the_installed_executables_run_an_episode_from_the_workspace(workspace):
    ws = workspace
    lib = ws / "install" / "evolution_node" / "lib" / "evolution_node"
    p = sourced(ws, f"{lib / 'fluidfish'} episode --steps 60 --gait sine:2:45", timeout=300)
    assert p.returncode == 0, p.stderr
    here = subprocess.run(
        [str(VENV / "bin" / "fluidfish"), "episode", "--steps", "60", "--gait", "sine:2:45"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert json.loads(p.stdout)["fitness"] == json.loads(here.stdout)["fitness"]
    where = sourced(
        ws,
        f"{VENV / 'bin' / 'python'} -c 'import evolution_node, fluidfish, fluid_sim_node, "
        "msgs_spec; print(evolution_node.__file__, fluidfish.__file__, msgs_spec.__file__)'",
        timeout=120,
    )
    assert where.returncode == 0, where.stderr
    assert all(str(ws / "install") in f for f in where.stdout.split()), where.stdout
    share = ws / "install" / "evolution_node" / "share" / "evolution_node"
    assert (share / "launch" / "evolve.launch.xml").is_file()
    assert (
        ws / "install" / "fluid_sim_node" / "share" / "ament_index" / "resource_index"
    ).is_dir()
    # The lab's report renders from the installed package's own templates.
    report = sourced(
        ws,
        f"cd {ROOT} && {lib / 'fluidfish'} report --check && cd / && "
        f"{VENV / 'bin' / 'python'} -c 'import fluidfish_lab.analysis.report.prose as p; "
        "print(p.FOLDER)'",
        timeout=120,
    )
    assert report.returncode == 0, report.stderr
    assert "is up to date" in report.stdout
    assert str(ws / "install") in report.stdout.splitlines()[-1], report.stdout


def test_an_installed_node_starts_and_stops_on_ctrl_c(workspace, tmp_path):
    ws = workspace
    exe = ws / "install" / "fluid_sim_node" / "lib" / "fluid_sim_node" / "fluid_sim_node"
    log = tmp_path / "sim.log"
    script = (
        f"source {ws / 'install' / 'setup.bash'} && "
        f'export AMENT_PREFIX_PATH="$AMENT_PREFIX_PATH:{VENV}" && '
        f"exec {exe} --ros-args -r __ns:=/colcon{os.getpid()}"
    )
    env = dict(os.environ)
    env.pop("AMENT_PREFIX_PATH", None)
    with open(log, "w") as out:
        p = subprocess.Popen(["bash", "-c", script], env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while "fluid_sim" not in log.read_text() and time.monotonic() < deadline:
            assert p.poll() is None, log.read_text()
            time.sleep(0.2)
        assert "engine" in log.read_text(), log.read_text()
        p.send_signal(signal.SIGINT)
        assert p.wait(30) == 0, log.read_text()
    finally:
        if p.poll() is None:
            p.kill()
