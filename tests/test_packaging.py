"""A real ROS package set: manifests where rosdep and `ros2 pkg xml` look, and a launch file
whose every package, executable and parameter resolves (no launch runtime installs here, so the
contract is checked the way `ros2 launch` would resolve it)."""
from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_prefix, get_package_share_directory
from catkin_pkg.package import parse_package

from controller_node.config import ControllerConfig
from evolution_node.config import EvolutionConfig
from fluid_sim_node.config import SimNodeConfig
from fluidfish.params import param_specs

NODE_CONFIGS = {"fluid_sim": SimNodeConfig, "ann_controller": ControllerConfig, "evolution": EvolutionConfig}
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
        assert "action_msgs" in deps           # msgs_spec has an action
    for name in deps:
        if name.startswith("python3-") or name in ("ament_cmake", "rosidl_default_generators"):
            continue                            # rosdep keys, not ROS packages of this prefix
        try:
            get_package_prefix(name)
        except PackageNotFoundError:
            pytest.fail(f"{package} depends on {name}, which is not an installed ROS package")


def _resolve(text: str, args: dict) -> str:
    text = re.sub(r"\$\(find-pkg-share ([\w]+)\)", lambda m: get_package_share_directory(m.group(1)), text)
    return re.sub(r"\$\(var ([\w]+)\)", lambda m: args[m.group(1)], text)


def test_launch_file_packages_executables_and_parameters_resolve():
    launch = Path(get_package_share_directory("evolution_node")) / "launch" / "evolve.launch.xml"
    root = ET.parse(launch).getroot()
    args = {a.get("name"): a.get("default") for a in root.findall("arg")}
    args = {k: _resolve(v, args) for k, v in args.items()}
    nodes = root.findall("node")
    assert {n.get("name") for n in nodes} == set(NODE_CONFIGS)
    for node in nodes:
        exe = Path(get_package_prefix(node.get("pkg"))) / "lib" / node.get("pkg") / node.get("exec")
        assert exe.is_file() and os.access(exe, os.X_OK), exe            # what `ros2 run` would run
        declared = {s.name for s in param_specs(NODE_CONFIGS[node.get("name")])}
        for param in node.findall("param"):
            if param.get("from"):
                path = Path(_resolve(param.get("from"), args))
                assert path.is_file(), path
                data = yaml.safe_load(path.read_text())
                section = data.get(node.get("name"), data.get("/**", {}))["ros__parameters"]
                unknown = set(section) - declared
                assert not unknown, f"{node.get('name')} does not declare {unknown}"
                # ... and the values are ones the node accepts.
                NODE_CONFIGS[node.get("name")].from_params(section)
            else:
                assert param.get("name") in declared
