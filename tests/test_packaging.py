"""A real ROS package set: manifests where rosdep and `ros2 pkg xml` look, and a launch file
whose every package, executable and parameter resolves and whose nodes, started with exactly the
command lines launch_ros builds from it, run an evolution to its end (no launch runtime installs
here, so the file is resolved the way `ros2 launch` resolves it)."""

from __future__ import annotations

import csv
import os
import re
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import (
    PackageNotFoundError,
    get_package_prefix,
    get_package_share_directory,
)
from catkin_pkg.package import parse_package

from controller_node.config import ControllerConfig
from evolution_node.config import EvolutionConfig
from fluid_sim_node.config import SimNodeConfig
from fluidfish.params import param_specs
from tests.rosutil import BIN, log_of, namespace, wait_for

NODE_CONFIGS = {
    "fluid_sim": SimNodeConfig,
    "ann_controller": ControllerConfig,
    "evolution": EvolutionConfig,
}
PACKAGES = ("fluid_sim_node", "controller_node", "evolution_node")


@pytest.mark.parametrize("package", PACKAGES + ("msgs_spec",))
def test_manifest_is_installed_and_its_ros_dependencies_resolve(package):
    manifest = Path(get_package_share_directory(package)) / "package.xml"
    pkg = parse_package(str(manifest))
    assert pkg.name == package and pkg.package_format == 3 and pkg.licenses
    deps = {d.name for d in pkg.exec_depends + pkg.build_depends + pkg.buildtool_depends}
    if package != "msgs_spec":
        assert {"rclpy", "msgs_spec"} <= deps
    else:
        assert "action_msgs" in deps  # msgs_spec has an action
    for name in deps:
        if name.startswith("python3-") or name in ("ament_cmake", "rosidl_default_generators"):
            continue  # rosdep keys, not ROS packages of this prefix
        try:
            get_package_prefix(name)
        except PackageNotFoundError:
            pytest.fail(f"{package} depends on {name}, which is not an installed ROS package")


def _resolve(text: str, args: dict) -> str:
    text = re.sub(
        r"\$\(find-pkg-share ([\w]+)\)", lambda m: get_package_share_directory(m.group(1)), text
    )
    return re.sub(r"\$\(var ([\w]+)\)", lambda m: args[m.group(1)], text)


LAUNCH = Path(get_package_share_directory("evolution_node")) / "launch" / "evolve.launch.xml"


def _launch_args(root, given: dict | None = None) -> dict:
    args = {a.get("name"): a.get("default") for a in root.findall("arg")}
    args.update(given or {})
    return {k: _resolve(v, args) for k, v in args.items()}


def _section(data: dict, node: str) -> dict:
    """What a params file gives node `node` in any namespace (the keys rcl matches there)."""
    for key in (f"/**/{node}", "/**"):
        if key in data:
            return data[key]["ros__parameters"]
    raise AssertionError(f"the params file has no /**/{node} (nor /**) section")


def launch_command_lines(given: dict) -> dict[str, list[str]]:
    """Each <node>'s command line as launch_ros 0.26 builds it (launch_ros/actions/node.py:
    `Node.__init__` puts `--ros-args -r __node:=NAME` after the executable, then
    `_perform_substitutions` appends `-r __ns:=NS`, the namespace made absolute ("" is "/"),
    then `--params-file ABS` per <param from>); the executable is where ExecutableInPackage
    finds it, `<prefix>/lib/<pkg>/<exec>`."""
    root = ET.parse(LAUNCH).getroot()
    args = _launch_args(root, given)
    lines = {}
    for node in root.findall("node"):
        argv = [
            str(
                Path(get_package_prefix(node.get("pkg")))
                / "lib"
                / node.get("pkg")
                / node.get("exec")
            ),
            "--ros-args",
            "-r",
            f"__node:={node.get('name')}",
        ]
        if node.get("namespace") is not None:
            ns = _resolve(node.get("namespace"), args).rstrip("/")
            argv += ["-r", f"__ns:={ns if ns.startswith('/') else '/' + ns}"]
        for param in node.findall("param"):
            argv += ["--params-file", os.path.abspath(_resolve(param.get("from"), args))]
        lines[node.get("name")] = argv
    return lines


def test_launch_file_packages_executables_and_parameters_resolve():
    root = ET.parse(LAUNCH).getroot()
    args = _launch_args(root)
    nodes = root.findall("node")
    assert {n.get("name") for n in nodes} == set(NODE_CONFIGS)
    # The launch ends with the run: the evolution node's exit shuts it down (the simulator and
    # the controller serve until stopped), and nothing else ends it.
    assert {n.get("name"): n.get("on_exit") for n in nodes} == {
        "fluid_sim": None,
        "ann_controller": None,
        "evolution": "shutdown",
    }
    for node in nodes:
        exe = (
            Path(get_package_prefix(node.get("pkg"))) / "lib" / node.get("pkg") / node.get("exec")
        )
        assert exe.is_file() and os.access(exe, os.X_OK), exe  # what `ros2 run` would run
        declared = {s.name for s in param_specs(NODE_CONFIGS[node.get("name")])}
        for param in node.findall("param"):
            if param.get("from"):
                path = Path(_resolve(param.get("from"), args))
                assert path.is_file(), path
                data = yaml.safe_load(path.read_text())
                section = _section(data, node.get("name"))
                unknown = set(section) - declared
                assert not unknown, f"{node.get('name')} does not declare {unknown}"
                # ... and the values are ones the node accepts.
                NODE_CONFIGS[node.get("name")].from_params(section)
            else:
                assert param.get("name") in declared


@pytest.mark.ros
@pytest.mark.timeout(400)
def test_the_launch_files_command_lines_run_the_evolution_of_fluidfish_evolve(
    procs, ros, tmp_path
):
    """The three nodes started with the command lines launch_ros builds from the launch file
    (its default params file, shortened to 3 generations, in a namespace of the launch's
    `namespace` argument): one node of each name in the graph, the run ends with exit 0 while
    the simulator and the controller serve on (what on_exit="shutdown" ends), and its results
    equal `fluidfish evolve`'s for the same settings, bit for bit."""
    default = yaml.safe_load(
        (
            Path(get_package_share_directory("evolution_node")) / "config" / "evolve.yaml"
        ).read_text()
    )
    short = {"generations": 3, "population": 6, "steps": 60}
    _section(default, "evolution").update(short, out_dir=str(tmp_path / "launch"))
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(default))
    ns = namespace()
    lines = launch_command_lines({"params_file": str(params), "namespace": ns.lstrip("/")})
    started = {name: procs.spawn(argv, name=name) for name, argv in lines.items()}
    evo = started["evolution"]

    assert evo.wait(240) == 0, log_of(evo)  # (it refuses to run beside a second /fluid_sim)
    assert started["fluid_sim"].poll() is None and started["ann_controller"].poll() is None

    def graph():
        return sorted(n for n, space in ros.get_node_names_and_namespaces() if space == ns)

    pair = sorted(["fluid_sim", "fluid_sim_lockstep", "ann_controller", "ann_controller_lockstep"])
    wait_for(lambda: graph() == pair, 30, "one node of each name", graph)
    procs.stop()  # what the launch does at on_exit="shutdown"
    assert started["fluid_sim"].returncode == 0 and started["ann_controller"].returncode == 0

    cli = tmp_path / "cli"
    p = subprocess.run(
        [
            str(BIN / "fluidfish"),
            "evolve",
            "--seed",
            "1",
            "--out",
            str(cli),
            *[a for k, v in short.items() for a in (f"--{k}", str(v))],
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert p.returncode == 0, p.stderr
    launched = (tmp_path / "launch" / "generations.csv").read_text()
    assert len(list(csv.DictReader(launched.splitlines()))) == 3
    assert launched == (cli / "generations.csv").read_text()
    assert (tmp_path / "launch" / "best_genome.json").read_text() == (
        cli / "best_genome.json"
    ).read_text()
