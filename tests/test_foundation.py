"""The environment contract: ros2 run resolution, msgs_spec across processes, setup behaviour."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_packages_with_prefixes

from tests.rosutil import wait_for

ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = [
    ("fluid_sim_node", "fluid_sim_node", "fluid_sim"),
    ("controller_node", "controller_node", "ann_controller"),
    ("evolution_node", "evolution_node", "evolution"),
]


def ros2_run_path(package: str, executable: str) -> Path:
    """What `ros2 run package executable` executes: <prefix>/lib/<package>/<executable>."""
    prefix = Path(get_package_prefix(package))  # needs the ament index marker
    path = prefix / "lib" / package / executable
    assert path.is_file() and os.access(path, os.X_OK), f"{path} is not an executable file"
    return path


@pytest.mark.ros
@pytest.mark.parametrize("package, executable, node_name", EXECUTABLES)
def test_ros2_run_resolves_and_starts_each_node(package, executable, node_name, ros, tmp_path):
    assert package in get_packages_with_prefixes() and "msgs_spec" in get_packages_with_prefixes()
    path = ros2_run_path(package, executable)
    ns = f"/run_{package}_{os.getpid()}"
    log = tmp_path / "log"
    args = (
        ["--ros-args", "-r", f"__ns:={ns}", "-p", "server_wait:=60.0"]
        if package == "evolution_node"
        else ["--ros-args", "-r", f"__ns:={ns}"]
    )
    p = subprocess.Popen(
        [str(path), *args], stdout=open(log, "w"), stderr=subprocess.STDOUT, start_new_session=True
    )
    try:
        wait_for(
            lambda: (node_name, ns) in ros.get_node_names_and_namespaces(),
            30,
            f"node {ns}/{node_name} in the ROS graph",
        )
        p.send_signal(2)  # Ctrl-C: a clean exit, no traceback
        # The evolution node had not started its run (no simulator): that is an interrupted run.
        assert p.wait(15) == (130 if package == "evolution_node" else 0)
        assert "Traceback" not in log.read_text()
        if package == "evolution_node":
            # A node is in the graph before its constructor ends (rclpy's Node.__init__ joins
            # it): on a loaded machine the Ctrl-C can land while it is still being built. Either
            # way it says in one line that nothing of a run was done.
            said = log.read_text()
            assert (
                "interrupted before its first generation finished" in said
                or "interrupted while starting, before its first generation; nothing was run"
                in said
            ), said
    finally:
        if p.poll() is None:
            p.kill()


@pytest.mark.ros
@pytest.mark.parametrize("sig", [2, 15])
def test_signal_while_the_node_is_still_building_exits_cleanly(sig, ros, tmp_path):
    """The node joins the graph in Node.__init__, long before it spins: a world of 3000 fish
    takes seconds to build after that, so the signal lands mid-build every time (the race a
    fresh clone's cold start hit)."""
    path = ros2_run_path("fluid_sim_node", "fluid_sim_node")
    ns = f"/build_{sig}_{os.getpid()}"
    log = tmp_path / "log"
    p = subprocess.Popen(
        [str(path), "--ros-args", "-r", f"__ns:={ns}", "-p", "batch_size:=3000"],
        stdout=open(log, "w"),
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        wait_for(
            lambda: ("fluid_sim", ns) in ros.get_node_names_and_namespaces(),
            30,
            f"node {ns}/fluid_sim in the ROS graph",
        )
        p.send_signal(sig)
        assert p.wait(30) == 0
        text = log.read_text()
        assert "Traceback" not in text and "ready" not in text, text  # stopped before it was built
    finally:
        if p.poll() is None:
            p.kill()


@pytest.mark.ros
def test_msgs_spec_message_crosses_processes_intact(ros, procs, tmp_path):
    from evolution_node.node import STATS_QOS
    from msgs_spec.msg import GenerationStats

    topic = f"/foundation_{os.getpid()}/stats"
    got = []
    ros.create_subscription(GenerationStats, topic, got.append, STATS_QOS)
    script = tmp_path / "pub.py"
    script.write_text(
        textwrap.dedent(f"""
        import time, rclpy
        from msgs_spec.msg import GenerationStats, Genome
        from evolution_node.node import STATS_QOS
        rclpy.init()
        node = rclpy.create_node("foundation_pub")
        pub = node.create_publisher(GenerationStats, "{topic}", STATS_QOS)
        while pub.get_subscription_count() == 0:
            time.sleep(0.05)
        msg = GenerationStats(generation=7, evaluations=240, best_fitness=1.25, mean_fitness=-0.5,
                              worst_fitness=-3.0, best_distance=0.01, best_fitness_so_far=2.5,
                              best_genome=Genome(joints=2, values=[float(i) / 7 for i in
                              range(37)]))
        msg.header.frame_id = "world"
        pub.publish(msg)
        pub.wait_for_all_acked()
    """)
    )
    p = subprocess.run([sys.executable, str(script)], timeout=60, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    wait_for(lambda: got, 10, "the message")
    m = got[0]
    assert (m.generation, m.evaluations, m.best_fitness, m.mean_fitness, m.worst_fitness) == (
        7,
        240,
        1.25,
        -0.5,
        -3.0,
    )
    assert m.header.frame_id == "world" and m.best_genome.joints == 2
    assert list(m.best_genome.values) == [float(i) / 7 for i in range(37)]


def run_setup(env_extra: dict, path: str | None = None):
    env = dict(os.environ, **env_extra)
    if path is not None:
        env["PATH"] = path
    return subprocess.run(
        ["bash", str(ROOT / "tools" / "setup.sh")],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_second_setup_rebuilds_nothing():
    p = run_setup({"VENV": sys.prefix})
    assert p.returncode == 0, p.stderr
    assert "Python distribution up to date" in p.stdout and "msgs_spec up to date" in p.stdout
    assert "building" not in p.stdout and "installing" not in p.stdout


def fake_python(tmp_path: Path, version: str, include: str | None = None) -> Path:
    """A python that reports another version or include folder, else behaves as the real one."""
    real = Path(sys.base_prefix) / "bin" / f"python{sys.version_info[0]}.{sys.version_info[1]}"
    script = tmp_path / f"python{version}"
    inc = (
        f'if echo "$*" | grep -q Python.h; then echo "{include}/Python.h"; exit 0; fi'
        if include
        else ""
    )
    script.write_text(
        textwrap.dedent(f"""\
        #!/bin/bash
        if echo "$*" | grep -q version_info; then echo "{version}"; exit 0; fi
        {inc}
        exec "{real}" "$@"
    """)
    )
    script.chmod(0o755)
    return script


@pytest.mark.parametrize("version", ["3.13", "3.9"])
def test_setup_refuses_other_pythons(tmp_path, version):
    p = run_setup({"PYTHON": str(fake_python(tmp_path, version)), "VENV": str(tmp_path / "venv")})
    assert p.returncode != 0
    assert f"Python {version}" in p.stderr and "3.10, 3.11 or 3.12" in p.stderr
    assert not (tmp_path / "venv").exists()


def test_setup_takes_python_3_12_and_says_pybullet_compiles(tmp_path):
    """3.12 (Ubuntu 24.04's, under a Jazzy install) passes the version check; the run is stopped
    right after it by headers that are missing, before any venv is made."""
    py = fake_python(tmp_path, "3.12", include="/nonexistent/include")
    p = run_setup({"PYTHON": str(py), "VENV": str(tmp_path / "venv")})
    assert "Python 3.12: pybullet has no wheel for it and compiles from source" in p.stdout
    assert p.returncode != 0 and "Python.h not found" in p.stderr and "python3.12-dev" in p.stderr
    assert not (tmp_path / "venv").exists()


def test_setup_names_missing_python_headers(tmp_path):
    py = fake_python(tmp_path, "3.11", include="/nonexistent/include")
    p = run_setup({"PYTHON": str(py), "VENV": str(tmp_path / "venv")})
    assert p.returncode != 0 and "Python.h not found" in p.stderr and "python3.11-dev" in p.stderr


def test_setup_names_missing_cmake(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    import shutil

    for tool in ("bash", "dirname", "date", "cat", "sha256sum", "cut", "grep", "nproc"):
        found = shutil.which(tool)
        if found:
            (bin_dir / tool).symlink_to(found)
    this = f"python{sys.version_info[0]}.{sys.version_info[1]}"
    (bin_dir / this).symlink_to(Path(sys.base_prefix) / "bin" / this)
    p = run_setup({"VENV": str(tmp_path / "venv")}, path=str(bin_dir))
    assert (
        p.returncode != 0 and "cmake not found" in p.stderr and "apt-get install cmake" in p.stderr
    )
